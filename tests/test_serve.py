"""The delivery service (``agent.serve``): orders over HTTP, flown one after another, nothing lost."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest
from pymavlink import mavutil

from agent.orders import CANCELLED, FAILED, FLYING, QUEUED, RETURNED, OrderBook, OrderError, StateError, parse_order
from agent.testing.serve_process import ServiceProcess

ROOT = Path(__file__).resolve().parents[1]
ADDRESSES = ("4 Main Street", "1 Main Street", "2 Main Street")
"""Three of the built-in neighbourhood's addresses near the pad, on both sides of Main Street: short flights, and
the generalist's returns from them have not failed (farther ones sometimes do: bench/serve_orders.py)."""


# ---------------------------------------------------------------------- orders and their book
@pytest.mark.parametrize("body, field", [
    ([1, 2], None),
    ({"address": "9 Main Street", "speed": 3}, "speed"),
    ({"address": "9 Main Street", "lat_deg": 41.2}, "address"),
    ({"address": "  "}, "address"),
    ({}, "address"),
    ({"lat_deg": 41.2}, "lon_deg"),
    ({"lat_deg": 91.0, "lon_deg": 1.0}, "lat_deg"),
    ({"lat_deg": "41", "lon_deg": 1.0}, "lat_deg"),
    ({"lat_deg": 41.0, "lon_deg": float("nan")}, "lon_deg"),
    ({"address": "9 Main Street", "drop": "parachute"}, "drop"),
    ({"address": "9 Main Street", "key": ""}, "key"),
    ({"address": "9 Main Street", "key": "k" * 201}, "key"),
])
def test_a_malformed_order_is_refused_naming_its_field(body, field):
    with pytest.raises(OrderError) as e:
        parse_order(body)
    assert e.value.field == field and e.value.status == 400 and e.value.reason


def test_the_order_book_keeps_states_keys_and_transitions_across_a_reopen(tmp_path):
    db = tmp_path / "orders.sqlite"
    book = OrderBook(db)
    first, new = book.submit(parse_order({"address": "9 Main Street", "key": "k1"}), 87.5, -15.0)
    again, new_again = book.submit(parse_order({"address": "4 West Street", "key": "k1"}), 31.7, -43.0)
    assert new and not new_again and again == first  # the same key is the same order, whatever else it says
    second, _ = book.submit(parse_order({"lat_deg": 41.2759, "lon_deg": 1.9869}), 20.0, -15.0)
    assert [o.id for o in book.list(QUEUED)] == [first.id, second.id] and book.next_queued() == first
    book.move(first.id, FLYING, "flying to the address", str(tmp_path / "orders" / "1"))
    with pytest.raises(StateError):
        book.move(first.id, CANCELLED)  # a flying order cannot be cancelled
    with pytest.raises(StateError):
        book.move(second.id, RETURNED)  # nor can a queued one be returned
    book.close()

    book = OrderBook(db)  # as a service started again after a SIGKILL finds it
    assert book.get(first.id).state == FLYING and book.get(second.id).state == QUEUED
    (lost,) = book.recover()
    assert lost.id == first.id and lost.state == FAILED and "service stopped" in lost.reason
    assert lost.record == str(tmp_path / "orders" / "1")
    assert book.next_queued().id == second.id and book.recover() == []
    book.close()


# ---------------------------------------------------------------------- the service, end to end
class Service(ServiceProcess):
    """``python -m agent.serve --out OUT ARGS`` (``ServiceProcess``), ready, and its HTTP API."""

    def __init__(self, *args: str, out: Path):
        super().__init__("--out", str(out), *args)
        assert self.ready.wait(120.0), self.output()


DROPS = ("land", "gripper", "land")
"""How the three orders are left: the second by the embedded vehicle's gripper, from the air."""


def test_three_orders_over_http_are_delivered_in_order_and_the_vehicle_ends_at_home(tmp_path):
    """Against the embedded bridge (lockstep, as fast as it goes, no noise: the time a vehicle idles between
    orders depends on the machine, and with noise on it would change the flights): three orders submitted over
    HTTP are flown one after another (there and back; the second released by the gripper over its point, and
    flown home from the air), bad orders are refused with 4xx and a reason and never queued, and the vehicle
    ends on the pad, disarmed, with every flight's record written, each naming the vehicle's ULog."""
    svc = Service("--speed", "max", "--no-noise", out=tmp_path)
    try:
        for i, (address, drop) in enumerate(zip(ADDRESSES, DROPS)):
            status, order = svc.call("POST", "/orders", {"address": address.lower(), "key": f"o{i}", "drop": drop})
            assert status == 201 and order["state"] == QUEUED and order["address"] == address, order
        status, again = svc.call("POST", "/orders", {"address": ADDRESSES[0], "key": "o0"})
        assert status == 200 and again["id"] == 1  # the same key: the same order, not a second delivery
        refused = [svc.call("POST", "/orders", {"address": "99 Nowhere Lane"}),
                   svc.call("POST", "/orders", {"lat_deg": 41.3, "lon_deg": 1.99}),  # 2.7 km north: outside the fence
                   svc.call("POST", "/orders", raw=b"{not json"),
                   svc.call("POST", "/orders", {"address": ADDRESSES[0], "drop": "parachute"}),
                   svc.call("DELETE", "/orders/99")]
        assert [s for s, _ in refused] == [422, 422, 400, 400, 404], refused
        assert refused[0][1]["field"] == "address" and "9 Main Street" in refused[0][1]["error"]
        assert refused[1][1]["field"] == "lat_deg" and "outside the geofence" in refused[1][1]["error"]
        svc.wait_for(lambda: all(o["state"] == RETURNED for o in svc.orders()), 600.0, "three deliveries and returns")
        orders = svc.orders()
        assert [o["address"] for o in orders] == list(ADDRESSES) and len(orders) == 3  # nothing else was queued
        status = svc.wait_for(lambda: (s := svc.call("GET", "/status")[1])["vehicle"] == "idle" and s, 30.0, "idle")
        assert status["armed"] is False and status["from_pad_m"] <= 4.0, status  # the goal radius + landing drift
        delivered = [line for line in svc.lines if ": delivered to " in line]
        assert delivered == [f"order {i + 1}: delivered to {a}" for i, a in enumerate(ADDRESSES)], svc.output()
        assert status["gripper"] is True and "released by the gripper" in orders[1]["reason"], (status, orders[1])
    finally:
        svc.stop()
    logs = []  # the vehicle's ULog of each flight, as its record names it: one per arming
    for o in orders:
        for leg in ("delivery", "return"):
            record = json.loads((Path(o["record"]) / leg / "result.json").read_text())
            gripper = leg == "delivery" and o["drop"] == "gripper"
            assert record["outcome"] == "success" and record["landed"] is not gripper, (o["id"], leg, record)
            assert record["dropped"] is gripper and (not gripper or record["drop_miss_m"] < 1.0), record
            assert (Path(o["record"]) / leg / "flight.jsonl").stat().st_size > 0
            logs.append(Path(record["vehicle_log"]["copy"]))
    # a log per arming: the gripper's delivery and its return from the air share one
    assert logs[2] == logs[3] and len(set(logs)) == 5, logs
    assert all(p.parent.parent == tmp_path / "vehicle" / "log" and p.exists() for p in logs), logs
    assert sum("in the air already" in line for line in svc.lines) == 1, svc.output()  # home from the drop, once
    assert (tmp_path / "orders.sqlite").exists() and (tmp_path / "service.tlog").stat().st_size > 0


def test_a_service_based_in_another_world_and_home_delivers_to_a_point_given_by_latitude_and_longitude(tmp_path):
    """``--world town:3 --home LAT,LON,ALT``: the pad is the street point nearest the world's middle
    (``based_in``), the embedded vehicle starts on it, and an order given by latitude and longitude (an
    address's point, projected around the new home) is delivered there by the gripper and flown home: the
    service, the dispatcher and the autopilot share the home, or the flight would start kilometres outside
    its fence. The service flies the generalist's ONNX export (ONNX Runtime, ``agent.onnx_model``)."""
    from agent.serve import service_mission
    from sim.addresses import address_named
    from sim.geodesy import MapProjection
    from sim.world_loader import load_mission_world
    home = "47.3977,8.5456,488"
    base = service_mission("missions/D1.yaml", "town:3", home)
    point = address_named(load_mission_world(base), "3 Hill Street")
    lat, lon = MapProjection(47.3977, 8.5456).reproject(point.north_m, point.east_m)
    svc = Service("--world", "town:3", "--home", home, "--speed", "max", "--no-noise", "--model",
                  "models/generalist/last.onnx", out=tmp_path)
    try:
        assert "network: models/generalist/last.onnx (OnnxQNetwork)" in svc.lines, svc.output()
        status = svc.wait_for(lambda: (s := svc.call("GET", "/status")[1])["vehicle"] == "idle" and s, 60.0, "idle")
        assert status["world"] == "town:3" and status["from_pad_m"] < 0.5, status
        assert abs(status["north_m"] - base.start.north_m) < 0.5 and abs(status["east_m"] - base.start.east_m) < 0.5
        status, order = svc.call("POST", "/orders", {"lat_deg": lat, "lon_deg": lon, "drop": "gripper"})
        assert status == 201 and abs(order["north_m"] - point.north_m) < 0.01, order
        orders = svc.wait_for(lambda: (o := svc.orders())[0]["state"] == RETURNED and o, 300.0,
                              "the delivery and the return")
    finally:
        svc.stop()
    record = json.loads((Path(orders[0]["record"]) / "delivery" / "result.json").read_text())
    assert record["outcome"] == "success" and record["dropped"] and record["drop_miss_m"] < 1.0, record
    (tmp_path / "junk.onnx").write_bytes(b"junk")
    errors = {}
    for flag, value in (("--world", "atlantis:3"), ("--home", "47.3977"), ("--home", "95,8.5"),
                        ("--model", str(tmp_path / "junk.onnx"))):
        bad = subprocess.run([sys.executable, "-m", "agent.serve", flag, value, "--out", str(tmp_path / "bad")],
                             cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert bad.returncode == 2 and "agent.serve:" in bad.stderr, (flag, value, bad.stderr)
        errors[value] = bad.stderr
    assert "--home" in errors["95,8.5"] and "lat_deg" in errors["95,8.5"], errors
    assert "junk.onnx: cannot read the ONNX model" in errors[str(tmp_path / "junk.onnx")], errors


REAL_PLACE = "osm:tests/data/osm/kirchberg.osm"
REAL_ADDRESSES = ("7 Haydnstraße", "6 Haydnstraße", "4 Haydnstraße")
"""Three addresses of a real place (``tests/data/osm``) 12-26 m from its pad."""


def test_a_service_in_a_real_place_delivers_three_orders_by_its_addresses(tmp_path):
    """``--world osm:EXTRACT``: the vehicle is based on the real place's pad, its home the map's origin, and three
    orders given by the extract's own addresses (one by latitude and longitude, as a shop's system would give it)
    are delivered and flown home; ``--home`` elsewhere is refused."""
    from agent.serve import service_mission
    from sim.addresses import address_named
    from sim.geodesy import MapProjection
    from sim.world_loader import load_mission_world
    base = service_mission("missions/D1.yaml", REAL_PLACE)
    assert (base.home.lat_deg, base.home.lon_deg) == (48.136, 10.0695)
    third = address_named(load_mission_world(base), REAL_ADDRESSES[2])
    lat, lon = MapProjection(48.136, 10.0695).reproject(third.north_m, third.east_m)
    svc = Service("--world", REAL_PLACE, "--speed", "max", "--no-noise", out=tmp_path)
    try:
        for address in REAL_ADDRESSES[:2]:
            status, order = svc.call("POST", "/orders", {"address": address.lower()})
            assert status == 201 and order["address"] == address, order
        status, order = svc.call("POST", "/orders", {"lat_deg": lat, "lon_deg": lon})
        assert status == 201 and abs(order["north_m"] - third.north_m) < 0.01, order
        status, refused = svc.call("POST", "/orders", {"address": "12 Goethestraße"})  # its outline is cut open
        assert status == 422 and "9 Goethestraße" in refused["error"], refused  # five it has
        svc.wait_for(lambda: all(o["state"] == RETURNED for o in svc.orders()), 600.0, "three deliveries and returns")
        orders = svc.orders()
    finally:
        svc.stop()
    for o in orders:
        record = json.loads((Path(o["record"]) / "delivery" / "result.json").read_text())
        assert record["outcome"] == "success", (o, record)
    bad = subprocess.run([sys.executable, "-m", "agent.serve", "--world", REAL_PLACE, "--home", "47.0,8.0",
                          "--out", str(tmp_path / "bad")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--home" in bad.stderr and "real place" in bad.stderr, bad.stderr


def test_a_service_killed_during_a_delivery_marks_it_and_goes_on_with_the_queue(tmp_path):
    """agent.serve against ``sitl_bridge serve`` (an autopilot that outlives its companion, as a PX4 does; in
    lockstep, which lets the clock run on 1 s after a companion stops answering), killed with SIGKILL while the
    second order is in the air, then started again: the second order is
    marked failed with what is known, the vehicle is brought home, the third is delivered, and no order is
    lost or flown twice."""
    from sitl_bridge.testing.process import ServeProcess, serve_ports

    off, gcs, cam = serve_ports()
    with ServeProcess("--speed", "8", "--lockstep", "--no-noise", "--offboard-port", str(off), "--gcs-port", str(gcs),
                      "--camera-port", str(cam)) as bridge:  # lockstep: a loaded machine cannot starve a flight
        assert bridge.ready.wait(60.0), bridge.output()
        texts, done = [], threading.Event()
        ground = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=246)

        def ground_station():  # what the operator's ground station is told
            while not done.is_set():
                m = ground.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
                if m is not None:
                    texts.append(m.text)
        listener = threading.Thread(target=ground_station, daemon=True)
        listener.start()
        link = ("--connect", f"udpin://127.0.0.1:{off}", "--camera", f"udp://127.0.0.1:{cam}")
        svc = Service(*link, out=tmp_path)
        try:
            for i, address in enumerate(ADDRESSES):
                assert svc.call("POST", "/orders", {"address": address, "key": f"o{i}"})[0] == 201
            # the third "agent has control": order 1 there, order 1 back, order 2 there
            svc.wait_for(lambda: sum("the agent has control" in line for line in svc.lines) >= 3, 300.0,
                         "the second delivery in offboard")
            svc.wait_for(lambda: (svc.call("GET", "/status")[1]["from_pad_m"] or 0.0) > 10.0, 60.0,
                         "the vehicle 10 m from the pad")  # so that it must be flown home after the restart
            assert svc.orders()[1]["state"] == FLYING
            status, refused = svc.call("POST", "/orders", {"address": ADDRESSES[0], "drop": "gripper"})
            assert status == 422 and refused["field"] == "drop" and "no gripper" in refused["error"], refused
            svc.proc.kill()
            svc.proc.wait(30)
        finally:
            svc.stop()
        first_run = list(svc.lines)
        svc = Service(*link, out=tmp_path)  # started again: same folder, same autopilot
        try:
            svc.wait_for(lambda: svc.orders()[2]["state"] == RETURNED, 600.0, "the third delivery and its return")
            status = svc.wait_for(lambda: (s := svc.call("GET", "/status")[1])["vehicle"] == "idle" and s, 30.0,
                                  "idle")
            assert status["armed"] is False and status["from_pad_m"] <= 4.0, status  # the goal radius + landing drift
            orders = svc.orders()
        finally:
            svc.stop()
        second_run = list(svc.lines)
        done.set()
        listener.join(5.0)
        ground.close()
    assert [o["state"] for o in orders] == [RETURNED, FAILED, RETURNED], orders
    assert "service stopped" in orders[1]["reason"]
    killed = json.loads((Path(orders[1]["record"]) / "delivery" / "result.json").read_text())
    assert killed["outcome"] == "in_flight"  # what agent.fly's record says of a flight killed in the air
    flown = [line.split(":")[0] for line in first_run + second_run if ": flying to " in line]
    assert flown == ["order 1", "order 2", "order 3"], (first_run, second_run)  # each once
    assert any("order 2: failed" in line for line in second_run) and any(
        "offboard: the agent has control" in line for line in second_run[:second_run.index(
            next(line for line in second_run if "order 3: flying to" in line))]), second_run  # flown home first
    assert f"order 3: delivered to {ADDRESSES[2]}"[:50] in texts, texts  # the companion's STATUSTEXT, forwarded


def test_sigterm_to_the_service_and_its_bridge_during_a_take_off_ends_it_and_every_path_is_answered(tmp_path):
    """What systemd does to stop a service -- SIGTERM to every process of its group at once -- during a take-off
    (the embedded bridge's child killed while the service waits on it): the service ends within 10 s (it hung for
    good when its bridge's stop Event waited on the dead child), the order in the air marked failed with why
    (it stayed 'flying' until the next start). Before that, paths that once closed the
    connection unanswered (an ID past SQLite's integers, non-ASCII digits) are answered 404."""
    svc = Service("--speed", "1", "--no-noise", out=tmp_path)
    try:
        for path in ("/orders/99999999999999999999999", "/orders/\u00b2", "/orders/-1"):
            status, body = svc.call("GET", urllib.parse.quote(path))
            assert status == 404 and "error" in body, (path, status, body)
        assert svc.call("DELETE", "/orders/99999999999999999999999")[0] == 404
        assert svc.call("POST", "/orders", {"address": ADDRESSES[0]})[0] == 201
        svc.wait_for(lambda: any("taking off" in line for line in svc.lines), 60.0, "the take-off")
        started = time.monotonic()
        os.killpg(svc.proc.pid, signal.SIGTERM)
        svc.proc.wait(10.0)
        assert time.monotonic() - started < 10.0
    finally:
        svc.stop()
    assert "agent.serve: stopping; order 1, in the air, marked failed" in svc.output(), svc.output()
    book = OrderBook(tmp_path / "orders.sqlite")
    (order,) = book.list()
    assert order.state == FAILED and "stopped (SIGTERM or Ctrl-C)" in order.reason, order
    book.close()


@pytest.mark.parametrize("to_group", [True, False])
def test_sigterm_ends_a_fleet_with_one_vehicle_in_the_air_and_one_on_its_pad_within_5_s(tmp_path, to_group):
    """``--vehicles 2`` at 1x, one vehicle climbing with its order and the other on its pad: SIGTERM (to the process
    group, as systemd does, or to the main process) ends the fleet within 5 s; the order in the air is marked failed
    with why, and the bridge's own count is written."""
    svc = Service("--vehicles", "2", "--speed", "1", "--no-noise", out=tmp_path)
    try:
        assert svc.call("POST", "/orders", {"address": ADDRESSES[0]})[0] == 201
        svc.wait_for(lambda: any(line.endswith("taking off to 5 m") for line in svc.lines), 60.0, "a take-off")
        svc.wait_for(lambda: sorted(v["armed"] for v in svc.call("GET", "/status")[1]["vehicles"]) == [False, True],
                     30.0, "one vehicle armed, the other not")
        started = time.monotonic()
        os.killpg(svc.proc.pid, signal.SIGTERM) if to_group else svc.proc.send_signal(signal.SIGTERM)
        svc.proc.wait(10.0)
        took_s = time.monotonic() - started
    finally:
        svc.stop()
    assert took_s < 5.0, (took_s, svc.output())
    assert "agent.serve: stopping; order 1, in the air, marked failed" in svc.output(), svc.output()
    book = OrderBook(tmp_path / "orders.sqlite")
    (order,) = book.list()
    book.close()
    assert order.state == FAILED and "stopped (SIGTERM or Ctrl-C)" in order.reason, order
    assert "sim_time_s" in json.loads((tmp_path / "bridge_stats.json").read_text())


def test_with_a_token_a_request_without_it_gets_401_and_changes_nothing(tmp_path):
    """--token-file: every request without the token, or with another, is answered 401 (WWW-Authenticate: Bearer)
    and queues or cancels nothing; with it, the API answers. Serving beyond loopback without a token, or with a
    token file that holds none, is refused at the start, naming the flag or the file."""
    token = "doorstep-" + "k" * 24
    (tmp_path / "token").write_text(token + "\n")
    svc = Service("--token-file", str(tmp_path / "token"), "--speed", "max", "--no-noise", out=tmp_path / "svc")
    try:
        for method, path, body in (("GET", "/orders", None), ("GET", "/status", None),
                                   ("POST", "/orders", {"address": ADDRESSES[0]}), ("DELETE", "/orders/1", None),
                                   ("PUT", "/orders/1", None)):
            for given in (None, "doorstep-" + "x" * 24):
                status, answer = svc.call(method, path, body, token=given)
                assert status == 401 and "token" in answer["error"], (method, path, given, status, answer)
        assert svc.call("GET", "/orders", token=token) == (200, {"orders": []})  # nothing was queued
        status, order = svc.call("POST", "/orders", {"address": ADDRESSES[0]}, token=token)
        assert status == 201 and order["state"] == QUEUED
    finally:
        svc.stop()
    (tmp_path / "short").write_text("abc\n")
    for flags, expected in ((("--http", "0.0.0.0:0"), "needs --token-file"),
                            (("--token-file", str(tmp_path / "short")), "short: expected a token of at least 16")):
        bad = subprocess.run([sys.executable, "-m", "agent.serve", *flags, "--out", str(tmp_path / "bad")], cwd=ROOT,
                             capture_output=True, text=True, timeout=120)
        assert bad.returncode == 2 and expected in bad.stderr, (flags, bad.stderr)


def test_an_order_waits_on_the_pad_until_the_pack_holds_its_trip_with_px4s_reserve(tmp_path):
    """The embedded vehicle's pack at 17 % of full (PX4 reads 26 %): the trip to 4 Main Street and back needs more
    than the pack holds above PX4's low-battery reserve (``agent.energy_check``), so the order stays queued and the
    vehicle on its pad, charging, until it does; then it is flown, delivered and the vehicle comes home."""
    svc = Service("--speed", "max", "--no-noise", "--battery-charge", "0.17", out=tmp_path)
    try:
        status, order = svc.call("POST", "/orders", {"address": ADDRESSES[0]})
        assert status == 201, order
        waiting = svc.wait_for(lambda: (s := svc.call("GET", "/status")[1])["vehicle"].startswith("charging") and s,
                               60.0, "the order to wait for charge")
        battery = waiting["battery"]
        assert battery["order"] == order["id"] and battery["ok"] is False and battery["have_wh"] < battery["need_wh"]
        assert svc.orders()[0]["state"] == QUEUED
        svc.wait_for(lambda: svc.orders()[0]["state"] == RETURNED, 600.0, "the delivery once charged")
        said = [line for line in svc.lines if line.startswith(f"order {order['id']}: ")]
        waits = f"order {order['id']}: waits on the pad, battery low"
        charged = f"order {order['id']}: charged enough, flying"
        assert said[0] == waits and said.count(waits) == 1 and charged in said, said
        assert said.index(charged) < said.index(f"order {order['id']}: delivered to {ADDRESSES[0]}"), said
        status = svc.call("GET", "/status")[1]
        assert status["battery"]["ok"] is True and status["battery"]["remaining_pct"] > 26, status
    finally:
        svc.stop()


def test_a_fleet_of_two_delivers_four_orders_apart_and_both_vehicles_fly(tmp_path):
    """``agent.serve --vehicles 2``: the embedded bridge's two vehicles in one airspace, each on a pad of its own (20 m
    apart), one dispatcher behind the one API. Four orders: each flown by the nearest idle vehicle whose trip keeps
    clear of the other's corridor, so both fly, and at once where their corridors allow; every order delivered and
    its vehicle home; no collision of any kind, and the two never within 3 m (the bridge's own count, written when
    it stops, and the dispatcher's from telemetry)."""
    svc = Service("--vehicles", "2", "--speed", "max", "--no-noise", out=tmp_path)
    addresses = ("4 Main Street", "2 West Street", "6 Main Street", "1 West Street")
    try:
        for address in addresses:
            assert svc.call("POST", "/orders", {"address": address})[0] == 201
        svc.wait_for(lambda: all(o["state"] == RETURNED for o in svc.orders()), 600.0, "four deliveries and returns")
        status = svc.call("GET", "/status")[1]
        assert [v["index"] for v in status["vehicles"]] == [0, 1] and status["closest_approach_m"] >= 3.0, status
        assert status["vehicles"][1]["pad"] == [20.0, -3.0], status
        orders = svc.orders()
        assert {o["vehicle"] for o in orders} == {0, 1}, orders
    finally:
        assert svc.stop() == 0, svc.output()
    seen = json.loads((tmp_path / "bridge_stats.json").read_text())
    assert seen["collisions"] == [] and seen["drone_collisions"] == 0, seen["collisions"]
    assert seen["closest_approach"]["distance_m"] >= 3.0, seen["closest_approach"]
    assert {p.name for p in (tmp_path / "vehicle").iterdir()} == {"0", "1"}  # each vehicle's ULogs


def test_a_fleet_of_real_autopilots_one_companion_per_connect_delivers_from_the_pads_they_stand_on(tmp_path):
    """``--connect`` and ``--camera`` once per vehicle against ``sitl_bridge serve --vehicles 2 --shared-airspace``
    (autopilots that run on their own, as PX4s do; lockstep, at 4x: its clock runs on after 1 s without an answer,
    which a loaded machine must not reach): each companion takes its vehicle's pad where it stands, one
    dispatcher gives the two orders, both vehicles fly and every order comes back returned. A --camera missing for
    one of the links is refused at the start, naming the flags."""
    from sitl_bridge.testing.process import ServeProcess, serve_ports

    off, gcs, cam = serve_ports()
    with ServeProcess("--vehicles", "2", "--shared-airspace", "--pad", "0,0", "--pad", "20,-3", "--speed", "4",
                      "--lockstep", "--no-noise", "--offboard-port", str(off), "--gcs-port", str(gcs),
                      "--camera-port", str(cam)) as bridge:
        assert bridge.ready.wait(60.0), bridge.output()
        links = [flag for i in range(2) for flag in ("--connect", f"udpin://127.0.0.1:{off + i}",
                                                     "--camera", f"udp://127.0.0.1:{cam + i}")]
        svc = Service(*links, out=tmp_path)
        try:
            svc.wait_for(lambda: all(v["vehicle"] == "idle" for v in svc.call("GET", "/status")[1]["vehicles"]),
                         60.0, "both companions connected")
            status = svc.call("GET", "/status")[1]
            pads = [v["pad"] for v in status["vehicles"]]
            assert [[round(c) for c in p] for p in pads] == [[0, 0], [20, -3]], pads
            for address in ("4 Main Street", "2 West Street"):
                assert svc.call("POST", "/orders", {"address": address})[0] == 201
            svc.wait_for(lambda: all(o["state"] in (RETURNED, FAILED) for o in svc.orders()), 300.0, "both orders")
            orders = svc.orders()
        finally:
            assert svc.stop() == 0, svc.output()
    assert [o["state"] for o in orders] == [RETURNED, RETURNED], (orders, svc.output())
    assert {o["vehicle"] for o in orders} == {0, 1}, orders
    bad = subprocess.run([sys.executable, "-m", "agent.serve", *links[:6], "--out", str(tmp_path / "bad")], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "one --camera per --connect" in bad.stderr, bad.stderr
