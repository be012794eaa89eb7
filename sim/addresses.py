"""Addresses: a world's delivery points, one per house, in front of its door on the street side.

A house's door faces the nearest street that runs along one of its walls (``WorldSpec.streets``).
Its delivery point lies on the ground ``SETBACK_M`` out from that wall, at the middle of the wall or,
where something is in the way, slid along it; a point counts only if its approach is clear: nothing
within ``CLEARANCE_M`` of the vertical column from the ground to the cruise altitude, nor of the
straight line at the cruise altitude from above it to the street's centre line. A house with no such
point along its front has no address (``unaddressed``).

Numbers run along each street from its ``from_m`` end: odd on the left-hand side, even on the right
(looking from ``from_m`` to ``to_m``), so a name reads ``"3 Main Street"``.

A building (``WorldSpec.buildings``, a real place's, ``sim.osm``) has the address its map gives it,
``"12 Hauptstraße"`` from its ``housenumber`` and ``street``; its front is the edge of its footprint nearest
a street of that name that it faces (within ``MAX_BUILDING_GAP_M``; else the nearest street of any name),
its delivery point found along that edge by the same rule as a house's, its approach the straight line to
the nearest point of that street. A second building with the same address has none (``duplicates``).
Pure functions of the world: the same world gives the same addresses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.geometry import segment_clearance
from sim.polygon import signed_area
from sim.world import Building, House, Street, World

SETBACK_M = 2.0
"""How far in front of the front wall the delivery point lies, metres."""
CLEARANCE_M = 1.5
"""Nothing comes closer than this to the point's column or its approach from the street, metres."""
CRUISE_ALT_M = 5.0
"""The altitude the approach is checked at (the missions' cruise altitude), metres above the ground."""
SLIDE_STEP_M = 0.5
WALL_MARGIN_M = 1.0
"""A point slides along the front wall at most to this far from its corners."""
MAX_STREET_GAP_M = 25.0
"""A wall farther than this from a street's centre line does not face it."""
SAMPLE_M = 0.25
PARALLEL_TOLERANCE = 1e-4
"""A street runs along a wall when the cosine between the street and the wall's normal is below this (coordinates
written to the millimetre turn a 200 m street by about 5e-6 rad)."""
MAX_BUILDING_GAP_M = 40.0
"""A building's edge farther than this from a street's centre line does not face it (real front gardens)."""
MIN_EDGE_M = 2.0
"""A building's edge shorter than this is no front."""
FACING_COS = 0.5
"""An edge faces a street when the line from its middle to the street's nearest point lies within 60 degrees
of its outward normal."""


@dataclass(frozen=True)
class Address:
    """A delivery point: its name, where it is (north/east metres, on the ground) and what it belongs to."""

    name: str
    north_m: float
    east_m: float
    street: str
    house: int
    """Index of the house in ``WorldSpec.houses`` (-1: a building's)."""
    street_ne: tuple[float, float] = (math.nan, math.nan)
    """Where its approach meets the street's centre line (north, east metres): the straight line at the cruise
    altitude from above the point to here is clear, so a vehicle leaving the address can fly it first."""
    building: int = -1
    """Index of the building in ``WorldSpec.buildings`` (-1: a house's)."""


@dataclass(frozen=True)
class _Front:
    """A house's wall facing a street: the wall's line, the outward normal, how far the street is."""

    house: int
    street: int
    outward_ne: tuple[float, float]
    wall_mid_ne: tuple[float, float]
    half_length_m: float
    gap_m: float
    along_m: float
    """Position along the street from its ``from_m`` end (for the numbering)."""
    left: bool


def _walls(h: House):
    """(outward normal, wall midpoint, half length) of the four walls of a house (turned by its ``yaw_deg``)."""
    hl, hw = h.length_m / 2, h.width_m / 2
    if h.yaw_deg == 0.0:  # exact, as on a north/east plan
        a, b = (1.0, 0.0), (0.0, 1.0)
    else:
        yaw = math.radians(h.yaw_deg)
        a, b = (math.cos(yaw), math.sin(yaw)), (-math.sin(yaw), math.cos(yaw))
    walls = []
    for (un, ue), half_out, half_along in ((a, hl, hw), (b, hw, hl)):
        for sign in (1.0, -1.0):
            walls.append(((sign * un, sign * ue), (h.north_m + sign * half_out * un, h.east_m + sign * half_out * ue),
                          half_along))
    return tuple(walls)


def _front(index: int, h: House, streets: tuple[Street, ...]) -> _Front | None:
    """The wall of ``h`` that faces the nearest street, if any street runs along one of its walls."""
    best = None
    for s_index, s in enumerate(streets):
        a, b = np.asarray(s.from_m, float), np.asarray(s.to_m, float)
        direction = (b - a) / np.linalg.norm(b - a)
        for outward, mid, half in _walls(h):
            normal = np.asarray(outward)
            if abs(float(direction @ normal)) > PARALLEL_TOLERANCE:
                continue  # the street does not run along this wall
            along = float((np.asarray(mid) - a) @ direction)
            if not 0.0 <= along <= float(np.linalg.norm(b - a)):
                continue
            gap = float((a + along * direction - np.asarray(mid)) @ normal)  # from the wall out to the centre line
            if not s.width_m / 2 < gap <= MAX_STREET_GAP_M:
                continue
            if best is None or gap < best.gap_m:
                d = np.asarray(mid) - a
                left = direction[0] * d[1] - direction[1] * d[0] < 0.0  # NE is left-handed: west of north
                best = _Front(index, s_index, outward, mid, half, gap, along, left)
    return best


def _clear_point(world: World, front: _Front, cruise_alt_m: float) -> tuple[tuple[float, float],
                                                                         tuple[float, float]] | None:
    """The first clear delivery point along ``front``, from the middle of the wall outwards, and where its
    approach meets the street's centre line (both north, east)."""
    normal = np.asarray(front.outward_ne)
    return _first_clear(world, np.asarray(front.wall_mid_ne), normal, front.half_length_m,
                        lambda ne: ne + (front.gap_m - SETBACK_M) * normal, cruise_alt_m)


def _first_clear(world: World, mid, normal, half_length_m: float, street_of, cruise_alt_m: float):
    """The first clear delivery point ``SETBACK_M`` out from the wall through ``mid`` (outward ``normal``), from its
    middle outwards, and where its approach ends (``street_of(point)``, on the street's centre line, monotone
    along the wall); both (north, east), None if no point along the wall is clear."""
    tangent = np.array([-normal[1], normal[0]])
    reach = max(half_length_m - WALL_MARGIN_M, 0.0)
    offsets = [0.0]
    for k in range(1, int(reach / SLIDE_STEP_M) + 1):
        offsets += [k * SLIDE_STEP_M, -k * SLIDE_STEP_M]
    # the primitives that can come within CLEARANCE_M of any point and approach along this front
    ends = [mid + SETBACK_M * normal + reach * tangent, mid + SETBACK_M * normal - reach * tangent]
    corners = np.array(ends + [street_of(p) for p in ends])
    lo, hi = corners.min(axis=0) - CLEARANCE_M - SAMPLE_M, corners.max(axis=0) + CLEARANCE_M + SAMPLE_M
    box = world.aabb
    near = (box[:, 0] <= hi[0]) & (box[:, 3] >= lo[0]) & (box[:, 1] <= hi[1]) & (box[:, 4] >= lo[1])
    kind, params = world.kind[near], np.ascontiguousarray(world.params[near])
    for offset in offsets:
        ne = mid + SETBACK_M * normal + offset * tangent
        ground = np.array([ne[0], ne[1], 0.0])
        above = np.array([ne[0], ne[1], -cruise_alt_m])
        street = np.array([*street_of(ne), -cruise_alt_m])
        column, _ = segment_clearance(kind, params, ground, above, SAMPLE_M)
        if column <= CLEARANCE_M:
            continue
        approach, _ = segment_clearance(kind, params, above, street, SAMPLE_M)
        if approach > CLEARANCE_M:
            return ((float(round(ne[0], 3)), float(round(ne[1], 3))),
                    (float(round(street[0], 3)), float(round(street[1], 3))))
    return None


def _nearest_on(street: Street, p) -> np.ndarray:
    """The point of ``street``'s centre line nearest ``p`` (north, east)."""
    a, b = np.asarray(street.from_m, float), np.asarray(street.to_m, float)
    t = float(np.clip((np.asarray(p, float) - a) @ (b - a) / float((b - a) @ (b - a)), 0.0, 1.0))
    return a + t * (b - a)


def _building_front(b: Building, streets: tuple[Street, ...]):
    """(wall middle, outward normal, half length, street index) of the edge of ``b``'s footprint nearest a street it
    faces -- a street named as its address's if one lies within ``MAX_BUILDING_GAP_M``, else any street -- or None."""
    fp = np.asarray(b.footprint_m, float)
    turn = 1.0 if signed_area(b.footprint_m) > 0.0 else -1.0
    best = {True: None, False: None}
    for i in range(len(fp)):
        p, q = fp[i], fp[(i + 1) % len(fp)]
        length = float(np.hypot(*(q - p)))
        if length < MIN_EDGE_M:
            continue
        mid = (p + q) / 2
        d = (q - p) / length
        normal = turn * np.array([d[1], -d[0]])  # to the right of a ring turning from north towards east
        for s_index, street in enumerate(streets):
            to = _nearest_on(street, mid) - mid
            gap = float(np.hypot(*to))
            if not street.width_m / 2 < gap <= MAX_BUILDING_GAP_M or to @ normal < FACING_COS * gap:
                continue
            named = street.name.casefold() == b.street.casefold()
            if best[named] is None or gap < best[named][0]:
                best[named] = (gap, mid, normal, length / 2, s_index)
    found = best[True] or best[False]
    return None if found is None else found[1:]


def _natural(number: str) -> tuple:
    """Sort key of a house number: "2" < "10" < "10a"."""
    digits = "".join(ch for ch in number if ch.isdigit())
    return (int(digits) if digits else math.inf, number)


def find_building_addresses(world: World, cruise_alt_m: float = CRUISE_ALT_M) -> tuple[tuple[Address, ...],
                                                                                    tuple[int, ...], int]:
    """(the addresses of the world's buildings in street and number order, the indices of buildings with no address
    or no clear delivery point, how many named an address another building had first)."""
    spec = world.spec
    addresses, unaddressed, seen, duplicates = [], [], set(), 0
    order = sorted(range(len(spec.buildings)),
                   key=lambda i: (spec.buildings[i].street.casefold(), _natural(spec.buildings[i].housenumber), i))
    for i in order:
        b = spec.buildings[i]
        name = f"{b.housenumber} {b.street}"
        if not b.housenumber:
            unaddressed.append(i)
            continue
        if name.casefold() in seen:
            duplicates += 1
            unaddressed.append(i)
            continue
        front = _building_front(b, spec.streets)
        point = None if front is None else _first_clear(
            world, front[0], front[1], front[2], lambda ne, s=spec.streets[front[3]]: _nearest_on(s, ne), cruise_alt_m)
        if point is None:
            unaddressed.append(i)
            continue
        seen.add(name.casefold())
        (north, east), street_ne = point
        addresses.append(Address(name, north, east, b.street, -1, street_ne, i))
    return tuple(addresses), tuple(sorted(unaddressed)), duplicates


def find_addresses(world: World, cruise_alt_m: float = CRUISE_ALT_M) -> tuple[tuple[Address, ...], tuple[int, ...]]:
    """(the world's addresses in street and number order, the houses' then the buildings'
    (``find_building_addresses``), the indices of houses without one)."""
    spec = world.spec
    fronts = [_front(i, h, spec.streets) for i, h in enumerate(spec.houses)]
    addresses, unaddressed = [], []
    for s_index, street in enumerate(spec.streets):
        for left in (True, False):
            side = sorted((f for f in fronts if f is not None and f.street == s_index and f.left == left),
                          key=lambda f: f.along_m)
            for k, f in enumerate(side):
                point = _clear_point(world, f, cruise_alt_m)
                if point is None:
                    unaddressed.append(f.house)
                    continue
                number = 2 * k + (1 if left else 2)
                (north, east), street_ne = point
                addresses.append(Address(f"{number} {street.name}", north, east, street.name, f.house, street_ne))
    unaddressed += [i for i, f in enumerate(fronts) if f is None]
    if spec.buildings:
        addresses += find_building_addresses(world, cruise_alt_m)[0]
    return tuple(addresses), tuple(sorted(unaddressed))


_KEPT = "_addresses"
"""Where ``addresses_of`` keeps a world's addresses: in the world itself (it is immutable), as
``functools.cached_property`` keeps a value."""


def addresses_of(world: World) -> tuple[Address, ...]:
    """The world's delivery points, one per house with a clear approach from its street (``find_addresses``),
    found once per world and kept with it."""
    found = world.__dict__.get(_KEPT)
    if found is None:
        found = world.__dict__[_KEPT] = find_addresses(world)[0]
    return found


def keep_addresses(world: World, of: World) -> World:
    """``world`` (a copy of ``of`` with more primitives, such as moving traffic) given the addresses of ``of``: no
    one delivers to a passing car. Returns ``world``."""
    world.__dict__[_KEPT] = addresses_of(of)
    return world


def address_named(world: World, name: str) -> Address:
    """The address called ``name``; KeyError listing a few valid names if there is none."""
    found = addresses_of(world)
    for a in found:
        if a.name.casefold() == name.casefold():
            return a
    few = ", ".join(repr(a.name) for a in found[:5])
    raise KeyError(f"no address {name!r} in world {world.name!r} ({len(found)} addresses, e.g. {few})")
