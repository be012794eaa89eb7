"""The fleet's page (``agent.page``): the map drawn from the world, the live stream, a real browser ordering from it.

The browser tests drive Debian's Chromium headless with Playwright (``agent.testing.browser``); without a Chromium
they skip, saying why, except under ``DOORSTEP_BROWSER=required`` (``.ci/run``), where they fail.
"""

from __future__ import annotations

import json
import math
import re
import socket
import urllib.request
from pathlib import Path

import pytest

from agent.live import MAX_STREAMS, TRAIL_MAX_POINTS, TRAIL_STEP_M, Trail
from agent.orders import RETURNED
from agent.page import sse_event
from agent.testing.browser import artifacts_dir, browser_missing, browser_required, chromium_page
from agent.testing.serve_process import ServiceProcess, first_state_event
from sim.addresses import addresses_of
from sim.map_view import map_of
from sim.mission_loader import resolve_mission
from sim.world_loader import load_mission_world

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------- the map and the live state, no browser
def test_the_map_has_every_object_of_the_world_and_its_addresses_in_the_mission_frame():
    mission = resolve_mission(str(ROOT / "missions" / "D1.yaml"))
    world = load_mission_world(mission)
    spec, found = world.spec, addresses_of(world)
    view = json.loads(json.dumps(map_of(world, found, mission.geofence)))  # JSON as sent
    assert len(view["buildings"]) == len(spec.houses) + len(spec.buildings) > 0
    assert [len(view[k]) for k in ("trees", "poles", "cables", "cars", "fences", "streets")] == [
        len(spec.trees), len(spec.poles), len(spec.cables), len(spec.cars), len(spec.fences), len(spec.streets)]
    house = spec.houses[0]
    corners = view["buildings"][0]
    assert len(corners) == 4 and all(len(p) == 2 for p in corners)
    assert [sum(p[0] for p in corners) / 4, sum(p[1] for p in corners) / 4] == pytest.approx(
        [house.north_m, house.east_m], abs=0.01)  # [north, east], about the house's centre
    assert {a["name"] for a in view["addresses"]} == {a.name for a in found}
    assert view["geofence"]["north_max_m"] == mission.geofence.north_max_m
    n0, e0, n1, e1 = view["bounds"]  # about the fence and every object
    f = mission.geofence
    assert n0 <= f.north_min_m and e0 <= f.east_min_m and n1 >= f.north_max_m and e1 >= f.east_max_m
    assert n0 <= world.aabb[:, 0].min() and n1 >= world.aabb[:, 3].max()


def test_a_vehicles_path_keeps_points_apart_starts_again_with_each_order_and_stays_bounded():
    trail = Trail()
    trail.follow(None, 0.0, 0.0)
    trail.follow(None, 0.1, 0.0)  # under TRAIL_STEP_M: not kept
    trail.follow(None, TRAIL_STEP_M, 0.0)
    assert trail.points == [[0.0, 0.0], [TRAIL_STEP_M, 0.0]] and trail.order is None
    trail.follow(7, 1.0, 1.0)  # order 7 begins: its own path
    assert trail.order == 7 and trail.points == [[1.0, 1.0]]
    trail.follow(None, 2.0, 1.0)  # the service clears its order once home: the path is still order 7's
    assert trail.order == 7 and trail.points[-1] == [2.0, 1.0]
    for i in range(3 * TRAIL_MAX_POINTS):
        trail.follow(7, 2.0 + i, 1.0)
    assert len(trail.points) <= TRAIL_MAX_POINTS and trail.points[0] == [1.0, 1.0]
    assert trail.points[-1] == [2.0 + 3 * TRAIL_MAX_POINTS - 1, 1.0]  # the vehicle's last position is kept


def test_a_server_sent_event_is_one_json_line_and_refuses_nan():
    assert sse_event("state", {"a": 1}, 3) == b'event: state\nid: 3\ndata: {"a":1}\n\n'
    with pytest.raises(ValueError):
        sse_event("state", {"a": math.nan})


class Service(ServiceProcess):
    def __init__(self, *args: str, out: Path):
        super().__init__("--out", str(out), *args)
        assert self.ready.wait(120.0), self.output()


def test_the_page_is_served_to_anyone_and_its_data_only_with_the_token_and_the_streams_are_bounded(tmp_path):
    """With ``--token-file``: ``/`` and the page's files answer without the token (they carry no data) and forbid
    loading anything from elsewhere (Content-Security-Policy); ``/map`` and ``/events`` answer 401 without it; with
    it, ``/events`` streams the state (every vehicle, the orders) as server-sent events. One page more than
    ``MAX_STREAMS`` is answered 503."""
    token = "doorstep-" + "p" * 24
    (tmp_path / "token").write_text(token + "\n")
    svc = Service("--token-file", str(tmp_path / "token"), "--speed", "max", "--no-noise", out=tmp_path / "svc")
    try:
        for path, kind in (("/", "text/html"), ("/map.js", "text/javascript"), ("/page.css", "text/css")):
            with urllib.request.urlopen(svc.url + path, timeout=10) as r:
                assert r.status == 200 and r.headers["Content-Type"].startswith(kind), (path, dict(r.headers))
                assert r.headers["Content-Security-Policy"].startswith("default-src 'self'")
                text = r.read().decode()
            links = re.findall(r'(?:src|href)="([^"]*)"', text) + re.findall(r'fetch\("([^"]*)"', text)
            assert all(link.startswith("/") for link in links), (path, links)  # nothing from elsewhere
        for path in ("/map", "/events"):
            assert svc.call("GET", path)[0] == 401, path
        status, view = svc.call("GET", "/map", token=token)
        assert status == 200 and view["pads"] == [{"index": 0, "north_m": 0.0, "east_m": 0.0, "radius_m": 3.0}]
        svc.wait_for(lambda: svc.call("GET", "/status", token=token)[1]["vehicle"] == "idle", 60.0, "the link")
        headers, state = first_state_event(svc.url, token)
        assert headers["Content-Type"] == "text/event-stream", headers
        (vehicle,) = state["vehicles"]
        assert vehicle["index"] == 0 and vehicle["mode"] is not None and vehicle["armed"] is False, vehicle
        assert state["orders"] == [] and not any(state["counts"].values()), state["counts"]

        def watch():
            """A page's stream, held open, or None if refused."""
            s = socket.create_connection(("127.0.0.1", int(svc.url.rsplit(":", 1)[1])), timeout=10)
            s.sendall(f"GET /events HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\n\r\n".encode())
            if s.recv(64).startswith(b"HTTP/1.0 200"):
                return s
            s.close()
            return None
        # that many pages watching (the one read above is let go once the server's next write finds it gone)
        held = [svc.wait_for(watch, 10.0, "a stream") for _ in range(MAX_STREAMS)]
        status, answer = svc.call("GET", "/events", token=token)
        assert status == 503 and "watching" in answer["error"], answer
        for s in held:
            s.close()
    finally:
        assert svc.stop() == 0, svc.output()


# ---------------------------------------------------------------------- in a real browser
@pytest.fixture
def page():
    missing = browser_missing()
    if missing:
        if browser_required():
            pytest.fail(f"DOORSTEP_BROWSER=required, but {missing}")
        pytest.skip(missing)
    with chromium_page() as p:
        yield p


VEHICLES_JS = """[...document.querySelectorAll('.vehicles .vehicle')].map(g => {
  const r = g.getBoundingClientRect();
  return {index: +g.dataset.index, north: +g.dataset.north, east: +g.dataset.east, state: g.dataset.state,
          x: r.x + r.width / 2, y: r.y + r.height / 2,
          path: +document.querySelector(`.trails polyline[data-index="${g.dataset.index}"]`).dataset.points};
})"""
ORDERS_JS = "[...document.querySelectorAll('#orders tbody tr')].map(r => [+r.dataset.order, r.dataset.state])"


def test_orders_placed_from_the_page_are_seen_flown_on_the_map_and_end_delivered(page, tmp_path):
    """A fleet of two (``--vehicles 2``) and its page in headless Chromium: the map is drawn from the world (every
    building and address), two orders are placed with the page's form, each vehicle is seen to move on the map
    (its marker's place on the screen, its path growing) and come back, and both orders end returned on the page,
    as the API says. Screenshots in flight and at the end go to ``$DOORSTEP_ARTIFACTS`` (CI's record) or tmp."""
    shots = artifacts_dir(tmp_path / "shots")
    svc = Service("--vehicles", "2", "--speed", "max", "--no-noise", out=tmp_path / "svc")
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        view = svc.call("GET", "/map")[1]
        page.goto(svc.url + "/")
        page.wait_for_selector("#live.on", timeout=30_000)
        assert page.locator(".buildings polygon").count() == len(view["buildings"]) > 0
        assert page.locator(".addresses circle").count() == len(view["addresses"])
        assert page.locator(".pads rect").count() == 2
        for i, address in enumerate(("4 Main Street", "2 West Street"), start=1):
            page.select_option("#order-address", address)
            page.click("#order-submit")
            page.wait_for_selector(f"#order-result[data-order='{i}']", timeout=10_000)
            assert page.inner_text("#order-result") == f"order {i}: queued ({address})"
        seen: dict[int, list[dict]] = {0: [], 1: []}
        mid_flight = None

        def done() -> bool:
            nonlocal mid_flight
            for v in page.evaluate(VEHICLES_JS):
                seen[v["index"]].append(v)
                pad = view["pads"][v["index"]]
                if mid_flight is None and math.hypot(v["north"] - pad["north_m"], v["east"] - pad["east_m"]) > 10:
                    mid_flight = shots / "page_in_flight.png"
                    page.screenshot(path=str(mid_flight))
            rows = page.evaluate(ORDERS_JS)
            return len(rows) == 2 and all(state == RETURNED for _, state in rows)
        svc.wait_for(done, 300.0, "both orders returned on the page")
        page.screenshot(path=str(shots / "page_delivered.png"))
        orders = svc.orders()
    finally:
        assert svc.stop() == 0, svc.output()
    assert {o["id"]: o["state"] for o in orders} == {1: RETURNED, 2: RETURNED}
    for index in {o["vehicle"] for o in orders}:
        samples, pad = seen[index], view["pads"][index]
        far = max(samples, key=lambda v: math.hypot(v["north"] - pad["north_m"], v["east"] - pad["east_m"]))
        assert math.hypot(far["north"] - pad["north_m"], far["east"] - pad["east_m"]) > 10.0, samples[-3:]
        assert math.hypot(far["x"] - samples[0]["x"], far["y"] - samples[0]["y"]) > 20.0  # pixels on the screen
        assert len({(v["north"], v["east"]) for v in samples}) >= 5, samples[-3:]
        assert max(v["path"] for v in samples) >= 10, samples[-3:]  # its path drawn as it flew
        home = samples[-1]
        assert math.hypot(home["north"] - pad["north_m"], home["east"] - pad["east_m"]) < 4.0, home
    assert mid_flight is not None and mid_flight.stat().st_size > 10_000
    assert errors == [], errors
    print(f"screenshots: {mid_flight}, {shots / 'page_delivered.png'}")


def test_a_page_without_the_token_asks_for_it_and_then_shows_the_vehicle(page, tmp_path):
    """With ``--token-file`` the page loads, finds its data refused, asks for the token; given it, it draws the map and
    goes live; a token in the address's fragment (``/#token=``) is taken at once and never sent in a URL."""
    token = "doorstep-" + "q" * 24
    (tmp_path / "token").write_text(token + "\n")
    svc = Service("--token-file", str(tmp_path / "token"), "--speed", "max", "--no-noise", out=tmp_path / "svc")
    try:
        page.goto(svc.url + "/")
        page.wait_for_selector("#token-form:not([hidden])", timeout=30_000)
        assert page.inner_text("#live") == "token needed" and page.locator(".buildings polygon").count() == 0
        page.fill("#token", token)
        page.click("#token-form button")
        page.wait_for_selector("#live.on", timeout=30_000)
        page.wait_for_selector(".vehicles .vehicle[data-state='idle']", timeout=30_000)
        assert page.locator(".buildings polygon").count() > 0
        fresh = page.context.browser.new_page()  # a new tab of its own: nothing kept from the first
        urls: list[str] = []
        fresh.on("request", lambda r: urls.append(r.url))
        fresh.goto(f"{svc.url}/#token={token}")
        fresh.wait_for_selector("#live.on", timeout=30_000)
        assert fresh.url == svc.url + "/" and not any(token in u for u in urls), urls
    finally:
        assert svc.stop() == 0, svc.output()
