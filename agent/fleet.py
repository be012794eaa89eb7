"""A fleet's dispatcher: one order book, many vehicles, each order to the vehicle that should fly it, apart.

``Fleet`` holds the services of its vehicles (``agent.serve.Service``, one per vehicle, each with its own link,
camera and pad) over one ``OrderBook``. A vehicle that is idle on its pad asks ``next_for``; it is given the oldest
queued order for which it is the best vehicle -- the nearest idle one to the order whose pack holds the trip with
PX4's reserve (``agent.energy_check``) -- and whose corridor keeps apart from every vehicle in the air:

- **strategic separation**: a trip's corridor is the segment from its vehicle's pad to the order's point and the way
  back, by the address's street point (where the agent departs from after a delivery); an order waits while its
  corridor comes within ``CORRIDOR_SEPARATION_M`` of the corridor of a vehicle that is flying or returning. The
  pads are ``sim.pads.PAD_SPACING_M`` apart, so vehicles whose trips lead away from each other fly at once, and
  two whose trips cross take turns. An order whose point a halted vehicle lies beside (``WRECK_CLEAR_M``) waits.
- **tactical**: while the agents fly, the dispatcher keeps them apart as they go (``advise``, asked at each of a
  vehicle's decisions): a vehicle that comes within ``CONFLICT_M`` of one that has the right of way gives way -- it
  holds where it is, climbing ``GIVE_WAY_CLIMB_M`` where the air above it is clear, until the other is
  ``RELEASE_M`` away, then comes down to the cruise altitude and its agent flies on. The right of way: a vehicle
  that cannot give way (taking off, landing, flying to a point on the autopilot's own guidance) before one whose
  agent flies; between two agents, the trip dispatched first. A vehicle on the ground does not take off while
  another is in the air within ``TAKEOFF_CLEAR_M`` (``clear_for_take_off``): the air over a pad is its own
  vehicle's while it climbs.
- and each vehicle is in the others' depth cameras (``sitl_bridge --shared-airspace``), which the agent, its shield
  and its navigator read as any other obstacle.

``closest_m`` keeps the closest two vehicles came, by their telemetry (LOCAL_POSITION_NED, one frame for all), as
a dispatcher sees its fleet.

Here the vehicles' companions are threads of the dispatcher's process (``agent.serve --vehicles N``, or one
``--connect`` per vehicle); ``agent.companions.RemoteFleet`` is the same dispatcher over companions in processes of
their own that report over HTTP (``agent.dispatch``).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from agent.orders import QUEUED, Order, OrderBook, OrderError, parse_order
from sim.vehicle_bodies import closest_pair

CORRIDOR_SEPARATION_M = 10.0
"""Two trips whose corridors (pad to point) come nearer than this are not flown at once."""
CONFLICT_M = 12.0
"""A vehicle gives way to one with the right of way that comes this near, horizontally, metres: two agents at 3 m/s
closing head on need 2 s (a decision and the climb) to be apart by height."""
RELEASE_M = 15.0
"""A vehicle giving way flies on once the other is this far, horizontally, metres."""
GIVE_WAY_CLIMB_M = 3.5
"""A vehicle giving way climbs this much above the cruise altitude where the air above it is clear (of the world's
objects by ``CLIMB_CLEARANCE_M``, and under the fence's ceiling by as much): 3.5 m apart in height at least."""
CLIMB_CLEARANCE_M = 1.0
TAKEOFF_CLEAR_M = 12.0
"""A vehicle on the ground takes off only with no other vehicle in the air this near, horizontally, metres."""
WRECK_CLEAR_M = 5.0
"""An order waits while a halted vehicle (one its service could not bring home: crashed, or landed where it
stopped) lies this near its point, horizontally, metres: no vehicle is sent to land beside it."""


def segment_distance_m(a0, a1, b0, b1) -> float:
    """The shortest distance between segments a0-a1 and b0-b1 in the plane (north, east metres)."""
    a0, a1, b0, b1 = (np.asarray(p, dtype=float) for p in (a0, a1, b0, b1))

    def point_to_segment(p, s0, s1) -> float:
        d = s1 - s0
        t = 0.0 if not d.any() else float(np.clip(np.dot(p - s0, d) / np.dot(d, d), 0.0, 1.0))
        return float(np.linalg.norm(p - (s0 + t * d)))

    def cross(o, p, q) -> float:
        return float((p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0]))
    if (cross(a0, a1, b0) * cross(a0, a1, b1) < 0) and (cross(b0, b1, a0) * cross(b0, b1, a1) < 0):
        return 0.0  # they cross
    return min(point_to_segment(a0, b0, b1), point_to_segment(a1, b0, b1), point_to_segment(b0, a0, a1),
               point_to_segment(b1, a0, a1))


class Fleet:
    """The dispatcher of ``services`` (one per vehicle, ``Service.vehicle`` its index) over ``book``."""

    def __init__(self, book: OrderBook, log=print):
        self.book, self.log = book, log
        self.services: list = []
        self._lock = threading.Lock()
        self.closest_m = math.inf
        """The closest any two vehicles have come, centre to centre, by their telemetry, metres."""
        self.gave_way = 0
        """Times a vehicle gave way to another (``advise``)."""
        self._said_wrecked: set[int] = set()

    def add(self, service) -> None:
        service.fleet = self
        self.services.append(service)

    # ------------------------------------------------------------------ the assignment
    def corridor(self, service, order: Order) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """The segments a trip flies: pad to point, and back by the address's street point (``Service.way_out``)
        where it has one."""
        pad, point = (service.pad.north_m, service.pad.east_m), (order.north_m, order.east_m)
        street = service.way_out(order)
        if street is None:
            return [(pad, point)]
        street = tuple(map(float, street))
        return [(pad, point), (point, street), (street, pad)]

    def _busy_corridors(self, me) -> list:
        return [self.corridor(s, s.flying) for s in self.services if s is not me and s.flying is not None]

    @staticmethod
    def apart_m(a: list, b: list) -> float:
        """How near two trips' corridors come, metres."""
        return min(segment_distance_m(*sa, *sb) for sa in a for sb in b)

    def _idle(self) -> list:
        return [s for s in self.services if s.flying is None and not s.halted and s.state == "idle"]

    def best_for(self, order: Order):
        """The idle vehicle nearest the order whose pack holds its trip, or None."""
        for s in sorted(self._idle(), key=lambda s: (s.from_pad_m((order.north_m, order.east_m)), s.vehicle)):
            if s.charge_check(order).ok:
                return s
        return None

    def next_for(self, me) -> Order | None:
        """The order ``me`` (an idle vehicle on its pad) should fly now, marked as its own (``me.flying``), or None."""
        with self._lock:
            busy = self._busy_corridors(me)
            for order in self.book.list(QUEUED):
                if self.best_for(order) is not me:
                    continue
                mine = self.corridor(me, order)
                if any(self.apart_m(mine, other) < CORRIDOR_SEPARATION_M for other in busy) or self._wrecked(order):
                    continue
                return self.hand_over(me, order)
        return None

    def _wrecked(self, order: Order) -> bool:
        """Whether a halted vehicle lies within ``WRECK_CLEAR_M`` of the order's point (said once an order)."""
        for s in self.services:
            pos = s.where_ned() if s.halted else None
            away_m = math.inf if pos is None else math.hypot(pos[0] - order.north_m, pos[1] - order.east_m)
            if away_m < WRECK_CLEAR_M:
                if order.id not in self._said_wrecked:
                    self._said_wrecked.add(order.id)
                    self.log(f"order {order.id} waits: halted vehicle {s.vehicle} lies {away_m:.1f} m from its point")
                return True
        return False

    def hand_over(self, me, order: Order) -> Order | None:
        """Give ``order`` to ``me`` (under the dispatcher's lock): marked as its own until its trip ends; None if it
        cannot be given."""
        me.flying, me.trip_started = order, time.monotonic()
        return order

    # ------------------------------------------------------------------ tactical separation (the vehicles' threads)
    @staticmethod
    def right_of_way(service) -> tuple:
        """Sorts first what goes first: a vehicle whose agent is not flying it (it cannot give way), then the trip
        dispatched first."""
        return (1 if service.agent_flying else 0, service.trip_started, service.vehicle)

    def advise(self, me, pos_ned: np.ndarray) -> float | None:
        """What ``me``'s agent does at this decision (``agent.flight.Flight.traffic``): None, fly on; or the altitude
        above home to hold at while a vehicle with the right of way passes (``give_way_alt_m``)."""
        mine = self.right_of_way(me)
        others = []
        for o in self.services:
            pos = None if o is me else o.in_the_air()
            if pos is None:
                continue
            near_m = RELEASE_M if me.giving_way_to == o.vehicle else CONFLICT_M
            if math.hypot(pos[0] - pos_ned[0], pos[1] - pos_ned[1]) < near_m and self.right_of_way(o) < mine:
                others.append((o.vehicle, pos))
        if not others:
            if me.giving_way_to is not None:
                self.log(f"vehicle {me.vehicle} flies on")
            me.giving_way_to = None
            return None
        nearest = min(others, key=lambda vp: float(np.linalg.norm(vp[1] - pos_ned)))
        if me.giving_way_to != nearest[0]:
            self.log(f"vehicle {me.vehicle} gives way to vehicle {nearest[0]} "
                     f"({float(np.linalg.norm(nearest[1] - pos_ned)):.1f} m)")
            self.gave_way += 1
        me.giving_way_to = nearest[0]
        return give_way_alt_m(me.world, me.base, pos_ned, [p for _, p in others])

    def clear_for_take_off(self, me) -> bool:
        """Whether ``me``, on the ground, may take off: no other vehicle in the air within ``TAKEOFF_CLEAR_M``."""
        here = me.where_ned()
        if here is None:
            return True
        for o in self.services:
            pos = None if o is me else o.in_the_air()
            if pos is not None and math.hypot(pos[0] - here[0], pos[1] - here[1]) < TAKEOFF_CLEAR_M:
                return False
        return True

    # ------------------------------------------------------------------ orders in (the HTTP API's threads)
    def submit(self, body) -> tuple[Order, bool]:
        """As ``Service.submit`` (the first vehicle's checks: the address, the fence, a gripper), and no order on any
        vehicle's pad."""
        request = parse_order(body)
        first = self.services[0]
        north, east, _ = first.dispatcher.place(request)
        for s in self.services[1:]:
            if s.from_pad_m((north, east)) <= s.base.goal_radius_m:
                raise OrderError("address" if request.address is not None else "lat_deg",
                                 f"the point is on vehicle {s.vehicle}'s pad (within {s.base.goal_radius_m:g} m)", 422)
        return first.submit(body)

    # ------------------------------------------------------------------ what the dispatcher sees
    def watch(self) -> None:
        """The closest approach so far, from the vehicles' latest positions (one frame: the bridge's)."""
        pos = [p for p in (s.where_ned() for s in self.services) if p is not None]
        self.closest_m = min(self.closest_m, closest_pair(np.array(pos))[0])

    def status(self) -> dict:
        vehicles = [s.status() for s in self.services]
        return {"vehicles": vehicles, "orders": self.book.counts(),
                "closest_approach_m": None if math.isinf(self.closest_m) else round(self.closest_m, 2),
                "gave_way": self.gave_way,
                "halted": next((v["halted"] for v in vehicles if v["halted"]), None)}


def give_way_alt_m(world, mission, pos_ned: np.ndarray, others: list[np.ndarray]) -> float:
    """The altitude above home at which a vehicle at ``pos_ned`` holds to let ``others`` (positions, NED) by: the
    cruise altitude plus ``GIVE_WAY_CLIMB_M`` if the column up to it is clear of ``world``'s objects and under the
    fence's ceiling, and that is farther from the others than where it is; else where it is. Pure."""
    from sim.geometry import segment_clearance
    here_m = float(-pos_ned[2])
    up_m = mission.cruise_alt_m + GIVE_WAY_CLIMB_M
    if up_m > mission.geofence.alt_max_m - CLIMB_CLEARANCE_M:
        return here_m
    top = np.array([pos_ned[0], pos_ned[1], -up_m])
    clear_m, _ = segment_clearance(world.kind, world.params, np.asarray(pos_ned, float), top, 0.1)
    if clear_m <= CLIMB_CLEARANCE_M:
        return here_m

    def apart(p) -> float:
        return min(float(np.linalg.norm(o - p)) for o in others)
    return up_m if apart(top) > apart(np.asarray(pos_ned, float)) else here_m
