"""What the fleet's page shows live: each vehicle where it is, its heading, mode, battery, order and path so far.

``LiveMap`` watches the vehicles of a service (``agent.serve.Service``, one, or a fleet's) from their telemetry: its
thread (``run``) samples them 20 times a second, and each vehicle's path since its order began is kept (points
``TRAIL_STEP_M`` apart at least, its delivery and its way home). ``snapshot`` is what the page's event stream sends
(``agent.page``): the vehicles, the newest orders and their states, the closest any two vehicles came; ``map`` is the
world drawn from its objects (``sim.map_view``) with the vehicles' pads.
"""

from __future__ import annotations

import math
import threading
import time

from sim.map_view import map_of
from sitl_bridge.px4 import mode_name

TRAIL_STEP_M = 0.5
"""A vehicle's path keeps a point where it has moved this far from the last one, metres."""
TRAIL_MAX_POINTS = 4000
"""A path longer than this keeps every other point (a long flight stays a few tens of kB on the page)."""
ORDERS_SHOWN = 50
"""The snapshot carries the newest orders, this many (the whole book is ``GET /orders``)."""
SAMPLE_INTERVAL_S = 0.05
"""How often ``run`` reads the vehicles' positions, wall seconds (20 a second: a path keeps its shape at 10x)."""
MAX_STREAMS = 16
"""Pages watching at once; one more is answered 503 (each holds a thread of the HTTP server)."""


class Trail:
    """One vehicle's path, [north, east] metres, since the order ``order`` began (None: since the service started)."""

    def __init__(self):
        self.order: int | None = None
        self.points: list[list[float]] = []

    def follow(self, order: int | None, north_m: float, east_m: float) -> None:
        """Add the vehicle's position; a new order starts a new path."""
        if order is not None and order != self.order:
            self.order, self.points = order, []
        if self.points:
            last = self.points[-1]
            if math.hypot(north_m - last[0], east_m - last[1]) < TRAIL_STEP_M:
                return
        self.points.append([round(north_m, 2), round(east_m, 2)])
        if len(self.points) > TRAIL_MAX_POINTS:
            self.points = self.points[::2] + ([] if len(self.points) % 2 else [self.points[-1]])


def vehicle_view(service) -> dict:
    """What the page shows of one vehicle (its ``Service``): where it is in the mission frame (metres; altitude above
    home), its heading (degrees from north), the autopilot's mode and arming, its battery as reported, its state, its
    order, its pad and the vehicle it gives way to (``agent.fleet``), if any."""
    tel = service.link.telemetry if service.link is not None else None
    pos = service.where_ned()
    remaining, _ = service.reported_charge()
    att = tel.attitude if tel is not None else None
    return {
        "index": service.vehicle, "state": service.state, "halted": service.halted, "order": service.current,
        "pad": [service.pad.north_m, service.pad.east_m],
        "north_m": None if pos is None else round(float(pos[0]), 2),
        "east_m": None if pos is None else round(float(pos[1]), 2),
        "alt_m": None if pos is None else round(float(-pos[2]), 2),
        "heading_deg": None if att is None else round(math.degrees(att.yaw) % 360.0, 1),
        "mode": None if tel is None or tel.heartbeat is None else mode_name(tel.mode),
        "armed": None if tel is None or tel.heartbeat is None else tel.armed,
        "battery_pct": None if math.isnan(remaining) else round(remaining * 100),
        "giving_way_to": service.giving_way_to,
    }


class LiveMap:
    """The live view of ``services`` (each a ``Service``: its vehicle, link and pad; or a dispatcher's view of a
    companion in another process, ``agent.companions.RemoteVehicle``; each's ``view()`` is ``vehicle_view``'s) over
    ``book``; ``fleet`` (an
    ``agent.fleet.Fleet``, or None) gives the closest approach."""

    def __init__(self, services, book, fleet=None):
        self.services, self.book, self.fleet = list(services), book, fleet
        self.trails = [Trail() for _ in self.services]
        self.closed = threading.Event()
        """Set when the service stops: every stream ends."""
        self._lock = threading.Lock()
        self._streams = 0
        self._map: dict | None = None
        self.seq = 0

    def run(self, interval_s: float = SAMPLE_INTERVAL_S) -> None:
        """Sample the vehicles every ``interval_s`` until ``closed`` is set (a thread's body)."""
        while not self.closed.wait(interval_s):
            self.sample()

    def sample(self) -> None:
        """Each vehicle's position into its path."""
        for service, trail in zip(self.services, self.trails):
            pos = service.where_ned()
            if pos is not None:
                with self._lock:
                    trail.follow(service.current, float(pos[0]), float(pos[1]))

    def snapshot(self) -> dict:
        """The vehicles (each with its path), the newest orders, the counts by state and the closest approach."""
        vehicles = [s.view() for s in self.services]
        with self._lock:
            for v, trail in zip(vehicles, self.trails):
                v["path"], v["path_order"] = list(trail.points), trail.order
            self.seq += 1
            seq = self.seq
        closest = None if self.fleet is None or math.isinf(self.fleet.closest_m) else round(self.fleet.closest_m, 2)
        return {"seq": seq, "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "vehicles": vehicles,
                "orders": [o.as_json() for o in self.book.latest(ORDERS_SHOWN)], "counts": self.book.counts(),
                "closest_approach_m": closest}

    def map(self) -> dict:
        """The world's map (``sim.map_view.map_of``: its streets, buildings, addresses and fence, made once) and the
        vehicles' pads (as they are now: a real autopilot's is where it stood when its link came up)."""
        first = self.services[0]
        if self._map is None:
            from sim.addresses import addresses_of
            view = map_of(first.world, addresses_of(first.world), first.base.geofence)
            view["mission"] = first.base.name
            self._map = view
        return {**self._map, "pads": [{"index": s.vehicle, "north_m": s.pad.north_m, "east_m": s.pad.east_m,
                                       "radius_m": first.base.goal_radius_m} for s in self.services]}

    def open_stream(self) -> bool:
        """Count a page that starts watching; False (and not counted) if ``MAX_STREAMS`` watch already."""
        with self._lock:
            if self._streams >= MAX_STREAMS:
                return False
            self._streams += 1
            return True

    def close_stream(self) -> None:
        with self._lock:
            self._streams -= 1
