"""Towns: procedural neighbourhoods whose street plan is drawn from the seed too (``town:SEED``).

``sim.worldgen`` (``procedural:SEED``) keeps one plan -- two streets running north and a cross street
-- and draws what stands on it. A town draws the plan first, in a frame of its own (``u`` along its
long streets, ``v`` across, metres), then everything on it, then turns the whole onto north/east:

- **the grid**: its orientation (on the north/east axes in about a third of towns, else anywhere in
  [-90, 90) degrees off north); one to three long parallel streets, each of its own length and
  width, staggered along ``u``, with blocks of its own depth between them;
- **cross streets**: none to two, across every long street or ending at one (a T junction); and
  sometimes a short dead-end close off a long street;
- **on each side of each street**: houses on lots of drawn frontage and setback, with heights and
  roofs (a house never stands on a street, nor within 3 m of another), front-yard and back-garden
  trees (some tall), poles on one side of a long street carrying a line at 8-9 m with service drops
  slanting down to the house fronts across the cruise altitude, cables across the street, cars
  parked at the kerb along the street, garden fences on some lot fronts and along the back gardens
  between two rows.

The first long street's centre line passes through the origin, 5 m from its start, so a mission's
default take-off at (0, 0) is on a street. Houses, cars and fences of a grid turned off the axes are
turned with it (``House.yaw_deg``, ``Car.yaw_deg``, diagonal ``GardenFence``). Pure: the same seed gives
the same town.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.world import Cable, Car, GardenFence, House, Pole, Street, Tree, WorldSpec

STREET_NAMES = ("Main Street", "Oak Avenue", "Elm Street", "Mill Lane", "Church Road", "Park Avenue",
                "Station Road", "Hill Street", "Willow Way", "Maple Drive", "Bridge Street", "King Street",
                "Queen Street", "Green Lane")
CLOSE_NAMES = ("Cedar Close", "Orchard Close", "Rowan Close", "Beech Close")
AXIS_ALIGNED_FRACTION = 0.35
"""The share of towns whose grid lies on the north/east axes (streets running north or east)."""
HOUSE_GAP_M = 3.0
"""Houses stand at least this far apart (and this far off any street's edge, less their setback)."""
KERB_GAP_M = 1.0
"""Trees, poles' lines of houses and fences keep this far off a street's edge, metres."""


@dataclass(frozen=True)
class _Rect:
    """An axis-aligned rectangle in the town's own frame (u along the long streets, v across), metres."""

    u0: float
    v0: float
    u1: float
    v1: float

    def grown(self, m: float) -> _Rect:
        return _Rect(self.u0 - m, self.v0 - m, self.u1 + m, self.v1 + m)

    def overlaps(self, other: _Rect) -> bool:
        return self.u0 < other.u1 and other.u0 < self.u1 and self.v0 < other.v1 and other.v0 < self.v1

    def contains(self, u: float, v: float) -> bool:
        return self.u0 <= u <= self.u1 and self.v0 <= v <= self.v1


@dataclass(frozen=True)
class _Street:
    """A street in the town's frame: along ``u`` (``along_u``) or along ``v``, from ``a`` to ``b`` on the other
    coordinate ``at``."""

    name: str
    along_u: bool
    at: float
    a: float
    b: float
    width_m: float

    @property
    def rect(self) -> _Rect:
        h = self.width_m / 2
        if self.along_u:
            return _Rect(self.a, self.at - h, self.b, self.at + h)
        return _Rect(self.at - h, self.a, self.at + h, self.b)

    def point(self, s: float, off: float) -> tuple[float, float]:
        """(u, v) of the point ``s`` along the street from ``a``, ``off`` across (to +v or +u)."""
        return (self.a + s, self.at + off) if self.along_u else (self.at + off, self.a + s)


def _plan(rng: np.random.Generator) -> list[_Street]:
    """The streets: the long ones first (the first at v = 0), then the cross streets and closes."""
    names = [str(n) for n in rng.permutation(STREET_NAMES)]
    n_long = int(rng.integers(1, 4))
    streets, v = [], 0.0
    for k in range(n_long):
        if k:
            v += float(rng.uniform(40.0, 56.0))
        u0 = float(rng.uniform(-20.0, 20.0)) if k else 0.0
        length = float(rng.uniform(90.0, 200.0))
        streets.append(_Street(names.pop(), True, v, u0, u0 + length, float(rng.uniform(6.0, 10.0))))
    long = list(streets)
    u_lo, u_hi = max(s.a for s in long) + 20.0, min(s.b for s in long) - 20.0
    v_lo, v_hi = long[0].at - 28.0, long[-1].at + 28.0
    for _ in range(int(rng.integers(0, 3))):
        if u_hi <= u_lo:
            break
        u = float(rng.uniform(u_lo, u_hi))
        if any(not s.along_u and abs(s.at - u) < 35.0 for s in streets):
            continue
        width = float(rng.uniform(7.0, 12.0))
        if rng.uniform() < 0.6:
            a, b = v_lo, v_hi  # across every long street
        else:  # a T junction: from one long street out past the outermost one on one side
            end = long[int(rng.integers(len(long)))]
            a, b = (end.at, v_hi) if rng.uniform() < 0.5 else (v_lo, end.at)
        streets.append(_Street(names.pop(), False, u, a, b, width))
    if rng.uniform() < 0.5:  # a dead-end close off one long street
        base = long[int(rng.integers(len(long)))]
        u = float(rng.uniform(base.a + 25.0, base.b - 25.0))
        if not any(not s.along_u and abs(s.at - u) < 30.0 for s in streets):
            length = float(rng.uniform(30.0, 55.0))
            side = 1.0 if rng.uniform() < 0.5 else -1.0
            a, b = sorted((base.at, base.at + side * length))
            streets.append(_Street(str(rng.choice(CLOSE_NAMES)), False, u, a, b, float(rng.uniform(6.0, 8.0))))
    return streets


def _tree(rng, u: float, v: float, tall: bool, max_r: float) -> tuple[float, float, dict]:
    r = float(rng.uniform(min(1.2, 0.6 * max_r), max_r))
    trunk = float(rng.uniform(1.5, 3.0) if not tall else rng.uniform(4.0, 6.0))
    top = trunk + float(rng.uniform(3.0, 5.0)) if not tall else float(rng.uniform(13.0, 15.0))
    return u, v, dict(trunk_radius_m=round(float(rng.uniform(0.15, 0.35)), 2), trunk_height_m=round(trunk + 0.5, 2),
                      canopy_radius_m=round(r, 2), canopy_bottom_m=round(trunk, 2), canopy_top_m=round(top, 2))


def generate_town(seed: int, name: str | None = None) -> WorldSpec:
    """The town ``seed`` (module docstring): same seed, same town; nothing cleared."""
    rng = np.random.default_rng([seed, 0x70E4])
    streets = _plan(rng)
    houses, fronts = _houses(rng, streets)
    trees, fences = _gardens(rng, streets, houses, fronts)
    poles, cables = _power_lines(rng, streets, fronts)
    cars = _parked_cars(rng, streets)
    return _turn(rng, seed, name, streets, houses, trees, poles, cables, cars, fences)


def _free(rect: _Rect, street_rects: list[_Rect], houses: list, street_gap: float, house_gap: float) -> bool:
    """Whether ``rect`` keeps ``street_gap`` metres off every street and ``house_gap`` off every house (so far)."""
    return (not any(rect.overlaps(r.grown(street_gap)) for r in street_rects)
            and not any(rect.overlaps(h[0].grown(house_gap)) for h in houses))


def _houses(rng: np.random.Generator, streets: list[_Street]) -> tuple[list, list]:
    """Houses along both sides of every street, long streets first, on lots of drawn frontage and setback:
    (houses [(rect, height m, roof m)], fronts [(street index, side, front offset from the centre line m,
    lot start along the street m, frontage m, setback m)]), one front per house."""
    street_rects = [s.rect for s in streets]
    houses, fronts = [], []
    for k, st in enumerate(streets):
        length = st.b - st.a
        for side in (1.0, -1.0):
            s = float(rng.uniform(2.0, 8.0))
            while True:
                frontage = float(rng.uniform(8.0, 13.0))
                if s + frontage > length - 2.0:
                    break
                setback = float(rng.uniform(3.5, 7.0))
                depth = float(rng.uniform(8.0, 11.0))
                near = st.width_m / 2 + setback
                (u0, v0), (u1, v1) = st.point(s, side * near), st.point(s + frontage, side * (near + depth))
                rect = _Rect(min(u0, u1), min(v0, v1), max(u0, u1), max(v0, v1))
                if _free(rect, street_rects, houses, setback - 0.01, HOUSE_GAP_M):
                    height = float(rng.choice([3.0, 6.0, 6.0, 6.0, 9.0])) + float(rng.uniform(-0.3, 0.3))
                    houses.append((rect, round(height, 2), float(rng.choice([0.0, 1.5, 2.0, 2.5]))))
                    fronts.append((k, side, near, s, frontage, setback))
                s += frontage + float(rng.uniform(5.0, 9.0))
    return houses, fronts


def _gardens(rng: np.random.Generator, streets: list[_Street], houses: list, fronts: list) -> tuple[list, list]:
    """Front-yard and back-garden trees and garden fences on some lot fronts, then back-garden fences midway
    between two long streets: (trees [(u, v, ``Tree`` keywords)], fences [((u, v), (u, v), height m)])."""
    street_rects = [s.rect for s in streets]
    trees, fences = [], []

    def add_tree(tree) -> None:
        u, v, kw = tree
        r = kw["canopy_radius_m"]
        if _free(_Rect(u - r, v - r, u + r, v + r), street_rects, houses, KERB_GAP_M, 0.5):
            trees.append(tree)

    def add_fence(a, b, height_m: float) -> None:
        fences.extend(_fence_runs(a, b, height_m, street_rects, houses))

    for (rect, _, _), (k, side, near, s, frontage, setback) in zip(houses, fronts):
        st = streets[k]
        if rng.uniform() < 0.45:
            r_max = min(2.5, (setback - KERB_GAP_M) / 2)
            along = s + (frontage + r_max + 1.0 if rng.uniform() < 0.5 else -r_max - 1.0)
            add_tree(_tree(rng, *st.point(along, side * (st.width_m / 2 + KERB_GAP_M + 0.1 + r_max)), False, r_max))
        if rng.uniform() < 0.5:
            depth = abs((rect.v1 - rect.v0) if st.along_u else (rect.u1 - rect.u0))
            add_tree(_tree(rng, *st.point(s + float(rng.uniform(0.0, frontage)),
                                          side * (near + depth + float(rng.uniform(4.0, 7.0)))),
                           rng.uniform() < 0.35, 3.0))
        if setback >= 4.5 and rng.uniform() < 0.4:
            off = side * (st.width_m / 2 + KERB_GAP_M + 0.1)
            add_fence(st.point(s - 2.0, off), st.point(s + frontage + 2.0, off), 1.2)
    long = [s for s in streets if s.along_u]
    for a, b in zip(long, long[1:]):
        if rng.uniform() < 0.7:
            v = (a.at + b.at) / 2
            add_fence((max(a.a, b.a), v), (min(a.b, b.b), v), 1.8)
    return trees, fences


def _fence_runs(a, b, height_m: float, street_rects: list[_Rect], houses: list) -> list:
    """A fence from ``a`` to ``b`` (u, v), in the runs of it that cross no street and no house: sampled about
    every metre, the runs of at least 3 m, each ((u, v), (u, v), ``height_m``)."""
    n = max(int(math.hypot(b[0] - a[0], b[1] - a[1])), 1)
    pts = [(a[0] + (b[0] - a[0]) * i / n, a[1] + (b[1] - a[1]) * i / n) for i in range(n + 1)]
    ok = [not any(r.grown(KERB_GAP_M).contains(*p) for r in street_rects)
          and not any(h[0].grown(0.5).contains(*p) for h in houses) for p in pts]
    runs = []
    i = 0
    while i <= n:
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 <= n and ok[j + 1]:
            j += 1
        if j - i >= 3:
            runs.append((pts[i], pts[j], height_m))
        i = j + 1
    return runs


def _power_lines(rng: np.random.Generator, streets: list[_Street], fronts: list) -> tuple[list, list]:
    """Poles on one side of some long streets with their lines and service drops, then up to two cables across
    long streets: (poles [(u, v, height m)], cables [((u, v, alt m), (u, v, alt m))])."""
    street_rects = [s.rect for s in streets]
    poles, cables = [], []
    for k, st in enumerate(streets):
        if not st.along_u or rng.uniform() > 0.8:
            continue
        line_poles, line_cables = _pole_line(rng, k, streets, street_rects, fronts)
        poles += line_poles
        cables += line_cables
    long = [s for s in streets if s.along_u]
    for i in rng.permutation(len(long))[: int(rng.integers(0, 3))]:
        st = long[int(i)]
        s = float(rng.uniform(10.0, st.b - st.a - 10.0))
        a = st.point(s, -(st.width_m / 2 + 0.6))
        b = st.point(s + float(rng.uniform(-3.0, 3.0)), st.width_m / 2 + 3.0)
        cables.append(((*a, 8.5), (*b, 7.5)))
    return poles, cables


def _pole_line(rng: np.random.Generator, k: int, streets: list[_Street], street_rects: list[_Rect],
               fronts: list) -> tuple[list, list]:
    """The poles on one side of long street ``k``: a line at 8-9 m spanning the junctions, service drops to the
    house fronts on that side. Returns (poles [(u, v, height m)], cables [((u, v, alt m), (u, v, alt m))])."""
    st = streets[k]
    poles, cables = [], []
    side = 1.0 if rng.uniform() < 0.5 else -1.0
    off = side * (st.width_m / 2 + 0.6)
    line_alt = float(rng.uniform(8.0, 9.0))
    spacing = float(rng.uniform(25.0, 35.0))
    prev = None
    for s in np.arange(float(rng.uniform(0.0, 10.0)), st.b - st.a, spacing):
        u, v = st.point(float(s), off)
        if any(r.grown(0.5).contains(u, v) for j, r in enumerate(street_rects) if j != k):
            continue  # not in a junction: the line spans it
        poles.append((u, v, round(line_alt + 0.5, 2)))
        if prev is not None:
            cables.append(((*prev, line_alt), (u, v, line_alt)))
        prev = (u, v)
        near = [(abs(f[3] + f[4] / 2 - s), i) for i, f in enumerate(fronts)
                if f[0] == k and f[1] == side and abs(f[3] + f[4] / 2 - s) < f[4] / 2 + 6.0]
        if near and rng.uniform() < 0.8:
            f = fronts[min(near)[1]]
            drop_s = float(np.clip(s + rng.uniform(-4.0, 4.0), f[3] + 1.0, f[3] + f[4] - 1.0))
            cables.append(((u, v, line_alt), (*st.point(drop_s, side * f[2]), float(rng.uniform(3.0, 4.5)))))
    return poles, cables


def _parked_cars(rng: np.random.Generator, streets: list[_Street]) -> list:
    """Cars parked at the kerb of every street, clear of the junctions: [(u, v, along u)]."""
    street_rects = [s.rect for s in streets]
    cars = []
    for k, st in enumerate(streets):
        for s in rng.uniform(4.0, st.b - st.a - 4.0, size=int(rng.integers(2, 7))):
            side = 1.0 if rng.uniform() < 0.5 else -1.0
            u, v = st.point(float(s), side * (st.width_m / 2 - 1.2))
            if any(r.grown(3.0).contains(u, v) for j, r in enumerate(street_rects) if j != k):
                continue
            cars.append((u, v, st.along_u))
    return cars


def _turn(rng, seed, name, streets, houses, trees, poles, cables, cars, fences) -> WorldSpec:
    """The town's frame onto north/east: a drawn orientation, the first street's (5, 0) at the origin."""
    axis = rng.uniform() < AXIS_ALIGNED_FRACTION
    yaw_deg = float(rng.choice([0.0, 90.0])) if axis else round(float(rng.uniform(-90.0, 90.0)), 3)
    yaw = math.radians(yaw_deg)
    c, s = (1.0, 0.0) if yaw_deg == 0.0 else (0.0, 1.0) if yaw_deg == 90.0 else (math.cos(yaw), math.sin(yaw))
    u_origin = streets[0].a + 5.0

    def ne(u: float, v: float) -> tuple[float, float]:
        u -= u_origin
        return round(c * u - s * v, 3), round(s * u + c * v, 3)

    def yaw_plus(extra: float) -> float:
        return round(yaw_deg + extra, 3)

    def turned(extra: float = 0.0) -> float:
        """An object's yaw: 0 on a north-aligned grid (its length along u), else the grid's plus ``extra``."""
        return yaw_plus(extra) if yaw_deg or extra else 0.0

    out_streets = tuple(Street(st.name, ne(*st.point(0.0, 0.0)), ne(*st.point(st.b - st.a, 0.0)), round(st.width_m, 2))
                        for st in streets)
    out_houses = []
    for rect, height, roof in houses:
        n, e = ne((rect.u0 + rect.u1) / 2, (rect.v0 + rect.v1) / 2)
        out_houses.append(House(north_m=n, east_m=e, length_m=round(rect.u1 - rect.u0, 3),
                                width_m=round(rect.v1 - rect.v0, 3), height_m=height, roof_m=roof, yaw_deg=turned()))
    out_trees = tuple(Tree(*ne(u, v), **kw) for u, v, kw in trees)
    out_poles = tuple(Pole(*ne(u, v), height_m=h) for u, v, h in poles)
    out_cables = tuple(Cable((*ne(a[0], a[1]), round(a[2], 2)), (*ne(b[0], b[1]), round(b[2], 2))) for a, b in cables)
    out_cars = tuple(Car(*ne(u, v), heading="north", yaw_deg=turned(0.0 if along_u else 90.0))
                     for u, v, along_u in cars)
    out_fences = tuple(GardenFence(ne(*a), ne(*b), height_m=h) for a, b, h in fences)
    return WorldSpec(name=name or f"town:{seed}", streets=out_streets, houses=tuple(out_houses), trees=out_trees,
                     poles=out_poles, cables=out_cables, cars=out_cars, fences=out_fences)
