"""The fleet's dispatcher: which vehicle flies which order, and when; the pads it stands on."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from agent.energy_check import ChargeCheck
from agent.fleet import (
    CONFLICT_M,
    CORRIDOR_SEPARATION_M,
    GIVE_WAY_CLIMB_M,
    RELEASE_M,
    TAKEOFF_CLEAR_M,
    Fleet,
    give_way_alt_m,
    segment_distance_m,
)
from agent.orders import OrderBook, OrderRequest
from sim.geometry import segment_clearance
from sim.mission import Start
from sim.pads import PAD_SPACING_M, fleet_pads
from sim.world_loader import load_world


def test_segment_distance():
    assert segment_distance_m((0, 0), (10, 0), (5, -5), (5, 5)) == 0.0  # crossing
    assert segment_distance_m((0, 0), (10, 0), (0, 3), (10, 3)) == pytest.approx(3.0)  # parallel
    assert segment_distance_m((0, 0), (10, 0), (13, 4), (20, 4)) == pytest.approx(5.0)  # end to end
    assert segment_distance_m((0, 0), (0, 0), (3, 4), (3, 4)) == pytest.approx(5.0)  # two points


@dataclass(eq=False)
class Vehicle:
    """What the dispatcher reads of a vehicle's companion (``agent.serve.Service``)."""

    vehicle: int
    pad: Start
    charged: bool = True
    flying: object = None
    halted: str | None = None
    state: str = "idle"
    asked: list = field(default_factory=list)

    def from_pad_m(self, ne) -> float:
        return math.hypot(ne[0] - self.pad.north_m, ne[1] - self.pad.east_m)

    def charge_check(self, order) -> ChargeCheck:
        return ChargeCheck(self.charged, 10.0, 20.0 if self.charged else 5.0)

    def way_out(self, order):
        return self.streets.get(order.address)

    streets: dict = field(default_factory=dict)
    """The street point each address is left by (``Service.way_out``)."""


def fleet_of(*pads, book=None) -> tuple[Fleet, list[Vehicle]]:
    fleet = Fleet(book or OrderBook(":memory:"), log=lambda text: None)
    vehicles = [Vehicle(i, Start(n, e, 0.0)) for i, (n, e) in enumerate(pads)]
    for v in vehicles:
        fleet.add(v)
    return fleet, vehicles


def test_the_nearest_idle_vehicle_with_the_charge_gets_the_order():
    fleet, (a, b) = fleet_of((0.0, 0.0), (0.0, 40.0))
    order, _ = fleet.book.submit(OrderRequest(address="x"), 0.0, 60.0)
    assert fleet.next_for(a) is None  # b is nearer: a leaves it
    assert fleet.next_for(b).id == order.id and b.flying.id == order.id
    fleet.book.submit(OrderRequest(address="y"), 0.0, 70.0)
    b.charged = False
    b.flying = None
    fleet.book.move(order.id, "cancelled")
    assert fleet.next_for(b) is None and fleet.next_for(a).address == "y"  # b cannot make it: a, farther, goes


def test_crossing_trips_take_turns_and_apart_ones_fly_at_once():
    fleet, (a, b) = fleet_of((0.0, 0.0), (0.0, 40.0))
    east, _ = fleet.book.submit(OrderRequest(address="east"), 0.0, 80.0)    # b's: nearer
    along, _ = fleet.book.submit(OrderRequest(address="along"), 0.0, 60.0)  # a's corridor would run over b's
    west, _ = fleet.book.submit(OrderRequest(address="west"), 0.0, -40.0)   # a's corridor 40 m from b's
    assert fleet.next_for(b).id == east.id
    fleet.book.move(east.id, "flying")
    b.state = f"flying order {east.id}"
    assert fleet.apart_m(fleet.corridor(a, along), fleet.corridor(b, east)) < CORRIDOR_SEPARATION_M
    assert fleet.next_for(a).id == west.id  # the older "along" waits for b; "west" goes now
    fleet.book.move(west.id, "flying")
    a.flying, b.flying, b.state = None, None, "idle"  # b home again
    got = fleet.next_for(b)
    assert got.id == along.id  # now the nearest idle vehicle takes it


def test_the_way_back_by_the_street_is_part_of_the_corridor():
    """Two deliveries 16 m apart whose addresses are left by street points 2 m apart (as 1 and 2 Main Street's,
    where two vehicles of a 40-order run came within 1.7 m on their way home): they take turns."""
    fleet, (a, b) = fleet_of((0.0, 0.0), (20.0, -3.0))
    for v in (a, b):
        v.streets = {"1 Main Street": (15.7, -5.3), "2 Main Street": (13.5, -4.8)}
    one, _ = fleet.book.submit(OrderRequest(address="2 Main Street"), 13.5, 1.0)
    two, _ = fleet.book.submit(OrderRequest(address="1 Main Street"), 15.7, -15.0)
    assert fleet.next_for(b).id == one.id
    fleet.book.move(one.id, "flying")
    b.state = "flying order 1"
    straight = [fleet.corridor(a, two)[0]], [fleet.corridor(b, one)[0]]
    assert fleet.apart_m(*straight) >= CORRIDOR_SEPARATION_M  # the straight legs alone would have let both go
    assert fleet.next_for(a) is None


def test_pads_are_apart_on_the_streets_and_clear_from_the_ground_up():
    world = load_world("neighborhood")
    pads = fleet_pads(world, (0.0, 0.0), 8, 5.0, bounds_ne=(-7.0, -57.0, 147.0, 7.0))
    assert pads[0] == (0.0, 0.0) and len(set(pads)) == 8
    ne = np.array(pads)
    gaps = np.hypot(*(ne[:, None, :] - ne[None, :, :]).transpose(2, 0, 1))
    assert gaps[~np.eye(8, dtype=bool)].min() >= PAD_SPACING_M
    for n, e in pads:
        column, _ = segment_clearance(world.kind, world.params, np.array([n, e, 0.0]), np.array([n, e, -5.0]), 0.1)
        assert column > 1.5
    with pytest.raises(ValueError, match="street room for"):
        fleet_pads(world, (0.0, 0.0), 200, 5.0)


# ---------------------------------------------------------------------- tactical separation
@dataclass(eq=False)
class Flier:
    """What the dispatcher's separation reads of a vehicle in the air (``agent.serve.Service``)."""

    vehicle: int
    pos: tuple | None
    """Mission frame NED, metres; None: on the ground."""
    agent_flying: bool = True
    """Its agent flies it (it can give way)."""
    trip_started: float = 0.0
    giving_way_to: int | None = None
    world: object = None
    base: object = None

    def in_the_air(self):
        return None if self.pos is None else np.asarray(self.pos, float)

    def where_ned(self):
        return np.asarray(self.pos if self.pos is not None else (0.0, 0.0, 0.0), float)


def fliers(*vehicles: Flier) -> Fleet:
    world = load_world("neighborhood")
    from sim.mission_loader import resolve_mission
    base = resolve_mission(str(Path(__file__).resolve().parents[1] / "missions" / "D1.yaml"))
    fleet = Fleet(OrderBook(":memory:"), log=lambda text: None)
    for v in vehicles:
        v.world, v.base = world, base
        fleet.services.append(v)
    return fleet


def test_the_later_trip_gives_way_climbing_where_the_air_above_is_clear_and_flies_on_once_apart():
    first = Flier(0, (40.0, -15.0, -5.0), trip_started=1.0)  # over Main Street, dispatched first
    later = Flier(1, (40.0, -5.0, -5.0), trip_started=2.0)  # 10 m east of it
    fleet = fliers(first, later)
    assert fleet.advise(first, first.in_the_air()) is None  # the first trip has the right of way
    alt = fleet.advise(later, later.in_the_air())
    assert alt == GIVE_WAY_CLIMB_M + 5.0 and later.giving_way_to == 0 and fleet.gave_way == 1
    later.pos = (40.0, -5.0, -alt)  # up there; the other passes under, then away
    assert fleet.advise(later, later.in_the_air()) == alt  # where it is already: holds
    first.pos = (40.0, -5.0 - RELEASE_M + 0.5, -5.0)  # beyond CONFLICT_M, within RELEASE_M: still holds
    assert fleet.advise(later, later.in_the_air()) == alt and fleet.gave_way == 1
    first.pos = (40.0, -5.0 - RELEASE_M - 0.5, -5.0)
    assert fleet.advise(later, later.in_the_air()) is None and later.giving_way_to is None
    first.pos = None  # landed: in nobody's way
    assert fleet.advise(later, later.in_the_air()) is None


def test_a_vehicle_its_agent_does_not_fly_has_the_right_of_way_and_a_blocked_climb_holds_level():
    landing = Flier(0, (20.0, -3.0, -3.0), agent_flying=False, trip_started=5.0)  # landing at its pad, the later trip
    passing = Flier(1, (20.0, -10.0, -5.0), trip_started=1.0)
    fleet = fliers(landing, passing)
    assert fleet.advise(passing, passing.in_the_air()) is not None and passing.giving_way_to == 0  # 7 m apart
    assert fleet.advise(landing, landing.in_the_air()) is None
    passing.pos = (20.0, -3.0 - CONFLICT_M - 0.5, -5.0)  # farther than CONFLICT_M: it had not given way yet
    passing.giving_way_to = None
    assert fleet.advise(passing, passing.in_the_air()) is None
    # under a tree's canopy the column up is not clear: it holds at its altitude
    spec = passing.world.spec
    tree = spec.trees[0]
    pos = np.array([tree.north_m, tree.east_m, -(tree.canopy_bottom_m - 1.0)])
    clear_m, _ = segment_clearance(passing.world.kind, passing.world.params, pos,
                                   pos - [0.0, 0.0, GIVE_WAY_CLIMB_M + 5.0], 0.1)
    assert clear_m < 1.0
    assert give_way_alt_m(passing.world, passing.base, pos, [pos + [5.0, 0.0, 0.0]]) == pytest.approx(-pos[2])
    # the climb would come nearer a vehicle that is up there already: it holds level
    up = np.array([40.0, -5.0, -5.0])
    assert give_way_alt_m(passing.world, passing.base, up, [up + [6.0, 0.0, -GIVE_WAY_CLIMB_M]]) == 5.0


def test_a_vehicle_takes_off_only_with_no_other_in_the_air_near():
    on_pad = Flier(0, None)  # on the ground at (0, 0)
    overhead = Flier(1, (5.0, 0.0, -5.0))
    fleet = fliers(on_pad, overhead)
    assert not fleet.clear_for_take_off(on_pad)
    overhead.pos = (TAKEOFF_CLEAR_M + 1.0, 0.0, -5.0)
    assert fleet.clear_for_take_off(on_pad)
    overhead.pos = None
    assert fleet.clear_for_take_off(on_pad)
