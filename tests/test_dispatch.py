"""The dispatcher and its companions in processes of their own (``agent.dispatch``, ``agent.companions``,
``agent.companion``): orders given once, settled when either side starts again, and a real fleet over HTTP that
survives the SIGKILL of its dispatcher and of a companion in the air."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
import urllib.request
from http.server import ThreadingHTTPServer
from pathlib import Path

import pytest

from agent.api import handler_for
from agent.companion import DispatcherLink
from agent.companions import ENDURANCE_S, NEVER_HAD, SILENT_S, WRITE_OFF_S, RemoteFleet
from agent.live import LiveMap
from agent.orders import ASSIGNED, DELIVERED, FAILED, FLYING, QUEUED, RETURNED, OrderBook, OrderError
from agent.serve import LANDING_DRIFT_M, service_mission
from agent.testing.serve_process import ServiceProcess, first_state_event
from sim.world_loader import load_mission_world

BASE = service_mission("missions/D1.yaml")
WORLD = load_mission_world(BASE)


def report(session: str = "s0", ask=None, state: str = "idle", holds=None, pad=(0.0, 0.0), moves=(), **more) -> dict:
    """A companion's report as ``agent.companion.DispatcherLink`` sends it: on its pad, disarmed, charged."""
    return {"session": session, "ask": ask, "state": state, "holds": holds, "pad": list(pad),
            "position_ned": [pad[0], pad[1], 0.0], "armed": False, "agent_flying": False,
            "charge": {"remaining": 1.0, "current_a": 0.0}, "battery": {}, "moves": list(moves), **more}


def fleet_of(tmp_path: Path, vehicles: int = 2) -> tuple[RemoteFleet, OrderBook]:
    book = OrderBook(tmp_path / "orders.sqlite")
    return RemoteFleet(book, BASE, WORLD, vehicles, log=lambda text: None), book


def test_an_order_is_given_once_written_assigned_before_the_answer(tmp_path):
    fleet, book = fleet_of(tmp_path)
    order, _ = fleet.services[0].submit({"address": "4 Main Street"})
    answer = fleet.companion_report(0, report("a", ask="order"))  # vehicle 1 not heard from yet: not idle
    assert answer["order"]["id"] == order.id and answer["order"]["state"] == ASSIGNED
    assert book.get(order.id).state == ASSIGNED and book.get(order.id).vehicle == 0
    # the other vehicle asks: the order is taken; vehicle 0 holds it while it flies
    assert fleet.companion_report(1, report("b", ask="order", pad=(20.0, -3.0)))["order"] is None
    fleet.companion_report(0, report("a", state=f"flying order {order.id}", holds=order.id,
                                     moves=[{"order": order.id, "state": FLYING, "reason": "flying to the address",
                                             "record": "/r/1"}]))
    assert book.get(order.id).state == FLYING and book.get(order.id).record == "/r/1"


def test_a_session_s_first_report_settles_what_its_vehicle_was_given(tmp_path):
    """A companion started again (a new session) that holds nothing: its order given but never heard of goes back to
    the queue, its order in the air failed; an order it still holds (a dispatcher started again) stays."""
    fleet, book = fleet_of(tmp_path, 1)
    a, _ = fleet.services[0].submit({"address": "4 Main Street"})
    b, _ = fleet.services[0].submit({"address": "2 West Street"})
    c, _ = fleet.services[0].submit({"address": "6 Main Street"})
    for o in (a, b, c):
        book.move(o.id, ASSIGNED, "given", vehicle=0)
    book.move(b.id, FLYING, "flying")
    book.move(c.id, FLYING, "flying")
    fleet.companion_report(0, report("new", state=f"flying order {c.id}", holds=c.id))
    assert book.get(a.id).state == QUEUED and book.get(a.id).reason == NEVER_HAD.format(i=0)
    assert book.get(b.id).state == FAILED and "stopped during this flight" in book.get(b.id).reason
    assert book.get(c.id).state == FLYING
    # the same session again: nothing more is settled
    book.move(a.id, ASSIGNED, "given", vehicle=0)
    fleet.companion_report(0, report("new", holds=c.id))
    assert book.get(a.id).state == ASSIGNED


def test_a_move_sent_again_is_no_second_move_and_a_dispatcher_started_again_goes_on(tmp_path):
    fleet, book = fleet_of(tmp_path, 1)
    o, _ = fleet.services[0].submit({"address": "4 Main Street"})
    fleet.companion_report(0, report("a", ask="order"))
    moves = [{"order": o.id, "state": FLYING, "reason": "flying"},
             {"order": o.id, "state": DELIVERED, "reason": "delivered"}]
    said = []
    fleet.log = said.append
    assert fleet.companion_report(0, report("a", holds=o.id, moves=moves))["acked"] == 2
    again = RemoteFleet(book, BASE, WORLD, 1, log=said.append)  # the dispatcher killed and started again
    answer = again.companion_report(0, report("a", holds=o.id, moves=moves + [
        {"order": o.id, "state": RETURNED, "reason": "home"}]))  # the answer to the last report was lost
    assert answer["acked"] == 3 and book.get(o.id).state == RETURNED
    assert said == [], said  # nothing out of order


def test_a_companion_silent_for_longer_than_a_pack_lasts_has_its_orders_written_off(tmp_path):
    """Vehicle 0's companion stops reporting with an order flying and one assigned; vehicle 1's goes on. Before
    ``WRITE_OFF_S`` nothing moves; after it, both of vehicle 0's orders failed, vehicle 1's untouched. A dispatcher
    started again counts a companion it never heard from as silent since it started."""
    assert 900 < ENDURANCE_S < 1100 and WRITE_OFF_S > ENDURANCE_S  # the class's 132 Wh at 477 W of hover
    fleet, book = fleet_of(tmp_path, 2)
    a, _ = fleet.services[0].submit({"address": "4 Main Street"})
    b, _ = fleet.services[0].submit({"address": "2 West Street"})
    c, _ = fleet.services[0].submit({"address": "6 Main Street"})
    for o, i in ((a, 0), (c, 1)):
        book.move(o.id, ASSIGNED, "given", vehicle=i)
    book.move(a.id, FLYING, "flying")
    fleet.companion_report(0, report("a", state=f"flying order {a.id}", holds=a.id))
    fleet.companion_report(1, report("b", ask=None, holds=c.id))
    book.move(b.id, ASSIGNED, "given", vehicle=0)  # given as the companion fell silent: its answer never heard of
    fleet.services[0].heard -= WRITE_OFF_S - 60
    fleet.started -= WRITE_OFF_S + 1
    assert fleet.write_off_silent() == [] and book.get(a.id).state == FLYING
    fleet.services[0].heard -= 61
    assert sorted(fleet.write_off_silent()) == [a.id, b.id]
    assert {book.get(o.id).state for o in (a, b)} == {FAILED} and "written off" in book.get(a.id).reason
    assert book.get(c.id).state == ASSIGNED and fleet.write_off_silent() == []
    again = RemoteFleet(book, BASE, WORLD, 2, log=lambda text: None)  # started again; vehicle 1 not heard from
    assert again.write_off_silent() == []
    again.started -= WRITE_OFF_S
    assert again.write_off_silent() == [c.id] and book.get(c.id).state == FAILED


def test_a_silent_companion_is_given_nothing_and_a_bad_report_names_its_field(tmp_path):
    fleet, book = fleet_of(tmp_path, 1)
    fleet.services[0].submit({"address": "4 Main Street"})
    fleet.companion_report(0, report("a"))
    fleet.services[0].heard -= SILENT_S + 1
    assert fleet.services[0].state.startswith("silent")
    assert fleet.services[0].view()["state"].startswith("silent")
    with pytest.raises(OrderError) as e:
        fleet.companion_report(0, report("a", position_ned=[0, 0, float("nan")]))
    assert e.value.field == "position_ned" and e.value.status == 422
    with pytest.raises(OrderError) as e:
        fleet.companion_report(0, report("a", ask="fly anywhere"))
    assert e.value.field == "ask"
    with pytest.raises(OrderError) as e:
        fleet.companion_report(3, report("a"))
    assert e.value.status == 404 and "0 to 0" in e.value.reason
    assert fleet.companion_report(0, report("a", ask="order"))["order"] is not None  # heard again


def test_no_vehicle_is_sent_to_land_beside_a_halted_one(tmp_path):
    """Vehicle 1 halted where it crashed, 2 m from 9 Main Street (as in an hour's soak): an order there waits, an
    order elsewhere is given."""
    fleet, book = fleet_of(tmp_path)
    said = []
    fleet.log = said.append
    there, _ = fleet.services[0].submit({"address": "9 Main Street"})
    fleet.companion_report(1, report("b", state="halted", halted="the vehicle is not home: crashed",
                                     position_ned=[86.07, -13.33, 0.0], pad=(20.0, -3.0)))
    assert fleet.companion_report(0, report("a", ask="order"))["order"] is None
    assert book.get(there.id).state == QUEUED and any("halted vehicle 1 lies 2.2 m" in s for s in said), said
    elsewhere, _ = fleet.services[0].submit({"address": "2 West Street"})
    assert fleet.companion_report(0, report("a", ask="order"))["order"]["id"] == elsewhere.id


class _OnThePad:
    """What ``DispatcherLink`` reads of its ``Service``: a vehicle on its pad at (0, 0), idle, its link not yet up."""

    state, halted, flying, current, gripper, link, agent_flying, giving_way_to = ("idle", None, None, None, None,
                                                                                  None, False, None)

    def __init__(self):
        from agent.energy_check import Px4Battery
        from sim.mission import Start
        self.pad, self.px4_battery = Start(0.0, 0.0, 0.0), Px4Battery()

    def where_ned(self):
        return None

    def reported_charge(self):
        return 1.0, 0.0

    def view(self):
        return {"mode": None}

    def status(self):
        return {"vehicle": self.state}


def test_a_companion_keeps_its_moves_while_the_dispatcher_is_away_and_a_wrong_token_stops_it(tmp_path):
    """Over HTTP: the companion's link, given an order, moves it while its dispatcher is down; its moves reach the
    book, in order, once a dispatcher answers again on the same address; the token is asked of every report."""
    fleet, book = fleet_of(tmp_path, 1)
    token = "a-token-of-twenty-chars"
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler_for(fleet, LiveMap(fleet.services, book, fleet), token))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    port = server.server_address[1]
    order, _ = fleet.services[0].submit({"address": "4 Main Street"})
    said: list[str] = []
    service = _OnThePad()
    link = DispatcherLink(f"http://127.0.0.1:{port}", 0, token, log=said.append, timeout_s=1.0)
    link.attach(service)
    got = link.next_for(service)
    assert got.id == order.id and service.flying == got and book.get(order.id).state == ASSIGNED
    server.shutdown()
    server.server_close()
    link.move(order.id, FLYING, "flying to the address", "/r/1")
    link.move(order.id, DELIVERED, "delivered")
    assert link.get(order.id).state == DELIVERED and book.get(order.id).state == ASSIGNED
    assert link.reachable is False and any("lost" in s for s in said), said
    assert link.next_for(service) is None  # no new order without a dispatcher
    server = ThreadingHTTPServer(("127.0.0.1", port), handler_for(fleet, LiveMap(fleet.services, book, fleet), token))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        assert link.flush()
        assert book.get(order.id).state == DELIVERED and book.get(order.id).record == "/r/1"
        assert link.reachable is True and link.pending == []
        # the dispatcher's page: the vehicle's pad from its report, the vehicle and its order live
        url = f"http://127.0.0.1:{port}"
        req = urllib.request.Request(url + "/map", headers={"Authorization": f"Bearer {token}"})
        with urllib.request.urlopen(req, timeout=10) as r:
            assert [(p["north_m"], p["east_m"]) for p in json.loads(r.read())["pads"]] == [(0.0, 0.0)]
        _, state = first_state_event(url, token)
        assert state["vehicles"][0]["state"] == "idle" and state["vehicles"][0]["index"] == 0, state
        assert [(o["id"], o["state"]) for o in state["orders"]] == [(order.id, DELIVERED)], state
        wrong = DispatcherLink(f"http://127.0.0.1:{port}", 0, "not-the-token-at-all", log=said.append)
        wrong.attach(_OnThePad())
        assert wrong.next_for(wrong.service) is None and "401" in wrong.refused
    finally:
        server.shutdown()
        server.server_close()


# ---------------------------------------------------------------------- a fleet of processes over HTTP
PADS = ((0.0, 0.0), (20.0, -3.0))


class _Fleet:
    """``sitl_bridge serve`` with two vehicles in one airspace (autopilots that run on their own, lockstep at 4x),
    ``agent.dispatch --vehicles 2`` and a companion process for each (``agent.serve --dispatcher``)."""

    def __init__(self, tmp_path: Path):
        from sitl_bridge.testing.process import ServeProcess, serve_ports
        self.tmp = tmp_path
        self.off, gcs, self.cam = serve_ports()
        self.bridge = ServeProcess("--vehicles", "2", "--shared-airspace", *(f for p in PADS for f in (
            "--pad", f"{p[0]:g},{p[1]:g}")), "--speed", "4", "--lockstep", "--no-noise", "--offboard-port",
            str(self.off), "--gcs-port", str(gcs), "--camera-port", str(self.cam))
        self.dispatcher, self.companions = None, []
        try:
            assert self.bridge.ready.wait(60.0), self.bridge.output()
            self.dispatcher = self.start_dispatcher()
            self.port = self.dispatcher.url.rsplit(":", 1)[1]
            self.companions = [self.start_companion(i) for i in range(2)]
            self.dispatcher.wait_for(lambda: all(v["vehicle"] == "idle" for v in self.status()["vehicles"]), 90.0,
                                     "both companions idle on their pads")
        except BaseException:
            self.close()
            raise

    def start_dispatcher(self, *more: str) -> ServiceProcess:
        d = ServiceProcess("--vehicles", "2", "--out", str(self.tmp / "dispatch"), *more, module="agent.dispatch")
        if not d.ready.wait(60.0):
            d.stop()
            raise AssertionError(f"agent.dispatch did not start:\n{d.output()}")
        return d

    def start_companion(self, i: int) -> ServiceProcess:
        return ServiceProcess("--dispatcher", self.dispatcher.url, "--vehicle", str(i), "--connect",
                              f"udpin://127.0.0.1:{self.off + i}", "--camera", f"udp://127.0.0.1:{self.cam + i}",
                              "--out", str(self.tmp / f"companion{i}"))

    def status(self) -> dict:
        return self.dispatcher.call("GET", "/status")[1]

    def orders(self) -> dict[int, dict]:
        return {o["id"]: o for o in self.dispatcher.orders()}

    def flown(self, order_id: int) -> list[int]:
        """The companions whose records hold a delivery flight of the order."""
        return [i for i in range(2) if (self.tmp / f"companion{i}" / "orders" / str(order_id) / "delivery").is_dir()]

    def wait_for(self, cond, timeout_s: float, what: str):
        """As ``ServiceProcess.wait_for`` on the dispatcher, with every process's output if it times out."""
        try:
            return self.dispatcher.wait_for(cond, timeout_s, what)
        except AssertionError as e:
            raise AssertionError(f"{e}\n{self.output()}") from None

    def output(self) -> str:
        return "\n".join(f"--- {name}\n{p.output(60)}" for name, p in (
            ("dispatcher", self.dispatcher), *((f"companion {i}", c) for i, c in enumerate(self.companions))))

    def close(self) -> None:
        for p in (*self.companions, self.dispatcher, self.bridge):
            if p is not None:
                p.stop()


@pytest.fixture
def fleet(tmp_path):
    f = _Fleet(tmp_path)
    yield f
    f.close()


def _stopped_within(proc, sig: int) -> float:
    start = time.monotonic()
    os.kill(proc.pid, sig)
    proc.wait(30.0)
    return time.monotonic() - start


def test_a_dispatcher_killed_during_deliveries_and_started_again_loses_nothing_and_flies_nothing_twice(fleet):
    """Two orders; the dispatcher SIGKILLed while the first flies, and started again on its book and address 3 s
    later: the companions fly on meanwhile and tell it what became of their orders; both come back returned, each
    flown by one companion once. SIGTERM then ends the dispatcher within 5 s."""
    ids = [fleet.dispatcher.call("POST", "/orders", {"address": a})[1]["id"] for a in ("4 Main Street",
                                                                                      "2 West Street")]
    fleet.wait_for(lambda: any(o["state"] == FLYING for o in fleet.orders().values()), 60.0,
                              "an order flying")
    fleet.dispatcher.proc.kill()
    fleet.dispatcher.proc.wait(10.0)
    time.sleep(3.0)
    fleet.dispatcher = fleet.start_dispatcher("--http", f"127.0.0.1:{fleet.port}")
    fleet.wait_for(lambda: all(o["state"] in (RETURNED, FAILED) for o in fleet.orders().values()), 300.0,
                              "both orders back")
    orders = fleet.orders()
    assert [orders[i]["state"] for i in ids] == [RETURNED, RETURNED], (orders, fleet.output())
    assert [fleet.flown(i) for i in ids] == [[orders[i]["vehicle"]] for i in ids], (orders, fleet.output())
    assert _stopped_within(fleet.dispatcher.proc, signal.SIGTERM) < 5.0
    assert fleet.dispatcher.proc.returncode == 0, fleet.dispatcher.output()


def test_a_companion_killed_in_the_air_is_settled_when_it_starts_again_and_sigterm_stops_one_in_10_s(fleet):
    """An order flying; its companion SIGKILLed in the air (the autopilot's failsafe holds and lands it) and started
    again: the dispatcher marks the order failed with what is known, the companion brings its vehicle home; the
    order was flown once. A second order; its companion SIGTERMed in the air ends within 10 s and the order is
    marked failed in the dispatcher's book; the other, SIGTERMed on its pad, ends within 10 s too."""
    def in_the_air(i: int, out_m: float = 0.0):
        v = fleet.status()["vehicles"][i]
        return (v.get("armed") and (v.get("alt_m") or 0.0) > 3.0 and (v.get("from_pad_m") or 0.0) > out_m
                and v["vehicle"].startswith("flying"))

    # 9 Main Street, 68 m up the street from vehicle 1's pad: killed 10 m out, over the street
    first = fleet.dispatcher.call("POST", "/orders", {"address": "9 Main Street"})[1]["id"]
    fleet.wait_for(lambda: fleet.orders()[first]["state"] == FLYING, 60.0, "the order flying")
    i = fleet.orders()[first]["vehicle"]
    fleet.wait_for(lambda: in_the_air(i, 10.0), 60.0, "its vehicle in the air, 10 m out")
    fleet.companions[i].proc.kill()
    fleet.companions[i].proc.wait(10.0)
    fleet.companions[i] = fleet.start_companion(i)
    fleet.wait_for(lambda: fleet.orders()[first]["state"] == FAILED, 60.0, "the order settled")
    assert "companion stopped during this flight" in fleet.orders()[first]["reason"], fleet.orders()
    fleet.wait_for(lambda: fleet.status()["vehicles"][i]["vehicle"] in ("idle", "halted"), 240.0, "the vehicle home")
    assert fleet.status()["vehicles"][i]["vehicle"] == "idle", fleet.output()
    assert fleet.status()["vehicles"][i]["from_pad_m"] <= BASE.goal_radius_m + LANDING_DRIFT_M, fleet.status()
    assert fleet.flown(first) == [i]
    second = fleet.dispatcher.call("POST", "/orders", {"address": "2 West Street"})[1]["id"]
    fleet.wait_for(lambda: fleet.orders()[second]["state"] == FLYING, 60.0, "the second order flying")
    j = fleet.orders()[second]["vehicle"]
    fleet.wait_for(lambda: in_the_air(j), 60.0, "its vehicle in the air")
    assert _stopped_within(fleet.companions[j].proc, signal.SIGTERM) < 10.0, fleet.companions[j].output()
    assert fleet.companions[j].proc.returncode == 0, fleet.companions[j].output()
    order = fleet.orders()[second]
    assert order["state"] == FAILED and "stopped (SIGTERM or Ctrl-C)" in order["reason"], order
    on_its_pad = fleet.companions[1 - j]  # and one on the ground
    assert _stopped_within(on_its_pad.proc, signal.SIGTERM) < 10.0 and on_its_pad.proc.returncode == 0


def test_the_dispatcher_and_a_companion_refuse_what_they_cannot_serve_naming_the_flag(tmp_path):
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", *args, "--out", str(tmp_path)], cwd=root, capture_output=True,
                              text=True, timeout=120)
    beyond = run("agent.dispatch", "--http", "0.0.0.0:0")
    assert beyond.returncode == 2 and "needs --token-file" in beyond.stderr, beyond.stderr
    many = run("agent.dispatch", "--vehicles", "17")
    assert many.returncode == 2 and "--vehicles 17: expected 1 to 16" in many.stderr, many.stderr
    no_index = run("agent.serve", "--dispatcher", "http://127.0.0.1:9", "--connect", "udpin://127.0.0.1:14540")
    assert no_index.returncode == 2 and "--vehicle I" in no_index.stderr, no_index.stderr
    stray = run("agent.serve", "--vehicle", "1")
    assert stray.returncode == 2 and "give it with --dispatcher" in stray.stderr, stray.stderr
