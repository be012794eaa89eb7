"""Procedural neighbourhoods: ``seed -> WorldSpec`` of the same kind as the built-in one.

The street plan is fixed so that the paper's missions stay meaningful (take-off at (0, 0) on the
east pavement of a street running north; destinations in front of houses), and everything on it is
drawn from the seed: house sizes, heights and roofs, lot lengths, trees, pole spacing, service
drops (cables that slant from the pole tops down to the house walls, crossing the cruise
altitude), parked cars, garden fences. ``keep_clear_ne_m`` points (start, destinations) get a clear
vertical column so a mission's start and delivery spot are never inside an object.

Plan (east metres): street A [-9, -1]; east row of houses from +3; west row W1 with front walls at
-17; back gardens; row W2 backing onto it with front walls at -41 facing street B [-50, -43]; row W3
west of street B from -52. A cross street runs east-west at north [126, 146].
"""

from __future__ import annotations

import math

import numpy as np

from sim.polygon import distance_to_polygon
from sim.world import Building, Cable, Car, GardenFence, House, Pole, Street, Tree, WorldSpec, car_yaw_deg

STREET_A_EAST_M = (-9.0, -1.0)
STREET_B_EAST_M = (-50.0, -43.0)
W1_FRONT_EAST_M = -17.0
W2_FRONT_EAST_M = -41.0
ROWS_NORTH_M = (8.0, 124.0)
STREETS = (Street("Main Street", (-10.0, -5.0), (175.0, -5.0), 8.0),
           Street("West Street", (-10.0, -46.5), (175.0, -46.5), 7.0),
           Street("Cross Street", (136.0, -65.0), (136.0, 15.0), 20.0))
"""The plan's streets (the built-in neighbourhood has the same): street A, street B and the cross street."""


def _row(rng, front_east_m: float, facing: int, north_range=ROWS_NORTH_M):
    """Houses along north with their front walls on ``front_east_m``; ``facing`` +1 east, -1 west."""
    houses = []
    north = north_range[0] + rng.uniform(0.0, 4.0)
    while True:
        length = rng.uniform(8.0, 12.0)
        if north + length > north_range[1]:
            break
        depth = rng.uniform(8.0, 10.0)
        height = rng.choice([3.0, 6.0, 6.0, 6.0, 9.0]) + rng.uniform(-0.3, 0.3)
        roof = rng.choice([0.0, 1.5, 2.0, 2.5])
        centre_e = front_east_m - facing * depth / 2
        houses.append(House(north_m=north + length / 2, east_m=centre_e, length_m=length, width_m=depth,
                            height_m=round(height, 2), roof_m=float(roof)))
        north += length + rng.uniform(6.0, 9.0)
    return houses


CLEAR_RADIUS_M = 2.0
"""The radius of the columns kept clear at a mission's start and destination, metres."""


def generate_neighborhood(seed: int, keep_clear_ne_m=((0.0, 0.0),), clear_radius_m: float = CLEAR_RADIUS_M,
                          name: str | None = None) -> WorldSpec:
    """A neighbourhood drawn from ``seed`` (same seed, same world)."""
    rng = np.random.default_rng(seed)
    rows = {"E": _row(rng, 3.0, -1), "W1": _row(rng, W1_FRONT_EAST_M, +1), "W2": _row(rng, W2_FRONT_EAST_M, -1),
            "W3": _row(rng, -52.0, +1), "N-E": _row(rng, 3.0, -1, (148.0, 170.0)),
            "N-W1": _row(rng, W1_FRONT_EAST_M, +1, (148.0, 170.0)),
            "N-W2": _row(rng, W2_FRONT_EAST_M, -1, (148.0, 170.0))}
    houses = [h for row in rows.values() for h in row]
    trees, poles, cables, cars, fences = [], [], [], [], []

    # street poles with a distribution line at 8-9 m, and service drops to the adjacent house fronts
    for street_east, front_east, row in ((-10.5, W1_FRONT_EAST_M, rows["W1"]), (-42.5, W2_FRONT_EAST_M, rows["W2"])):
        spacing = rng.uniform(25.0, 35.0)
        line_alt = rng.uniform(8.0, 9.0)
        norths = np.arange(rng.uniform(0.0, 10.0), 150.0, spacing)
        for i, n in enumerate(norths):
            poles.append(Pole(north_m=float(n), east_m=street_east, height_m=round(line_alt + 0.5, 2)))
            if i:
                cables.append(Cable(from_m=(float(norths[i - 1]), street_east, line_alt),
                                    to_m=(float(n), street_east, line_alt)))
            near = sorted((abs(h.north_m - n), k) for k, h in enumerate(row) if abs(h.north_m - n) < h.length_m / 2 + 6)
            if near and rng.uniform() < 0.8:
                h = row[near[0][1]]
                drop_n = float(np.clip(n + rng.uniform(-4, 4), h.north_m - h.length_m / 2 + 1,
                                       h.north_m + h.length_m / 2 - 1))
                cables.append(Cable(from_m=(float(n), street_east, line_alt),
                                    to_m=(round(drop_n, 2), front_east, round(rng.uniform(3.0, 4.5), 2))))
    # a street-A crossing line above the street (high enough for the cruise altitude)
    for n in rng.uniform(20.0, 120.0, size=2):
        cables.append(Cable(from_m=(float(n), -10.5, 8.5), to_m=(float(n) + rng.uniform(-3, 3), 3.0, 7.5)))
    # trees: front yards of W1 and E rows, back gardens (some tall), along street B
    for _ in range(rng.integers(10, 16)):
        trees.append(_tree(rng, rng.uniform(5.0, 125.0), rng.uniform(-16.0, -12.5), tall=False))
    for _ in range(rng.integers(8, 14)):
        trees.append(_tree(rng, rng.uniform(5.0, 125.0), rng.uniform(-30.5, -27.5), tall=rng.uniform() < 0.4))
    for _ in range(rng.integers(4, 8)):
        trees.append(_tree(rng, rng.uniform(10.0, 125.0), rng.uniform(5.0, 9.0), tall=False, max_r=1.5))
    for _ in range(rng.integers(4, 8)):
        trees.append(_tree(rng, rng.uniform(10.0, 125.0), rng.uniform(-51.5, -51.0), tall=False, max_r=1.0))
    # parked cars along the streets
    for street in (STREET_A_EAST_M, STREET_B_EAST_M):
        for n in rng.uniform(5.0, 140.0, size=rng.integers(4, 8)):
            side = street[0] + 1.2 if rng.uniform() < 0.5 else street[1] - 1.2
            cars.append(Car(north_m=round(float(n), 2), east_m=side, heading="north"))
    # garden fences: W1 front line and the back-garden line
    for h in rows["W1"]:
        n0, n1 = h.north_m - h.length_m / 2 - 2.0, h.north_m + h.length_m / 2 + 2.0
        fences.append(GardenFence(from_m=(round(n0, 2), -11.0), to_m=(round(n1, 2), -11.0), height_m=1.2))
    fences.append(GardenFence(from_m=(ROWS_NORTH_M[0], -29.0), to_m=(ROWS_NORTH_M[1], -29.0), height_m=1.8))

    spec = WorldSpec(name=name or f"procedural:{seed}", streets=STREETS, houses=tuple(houses), trees=tuple(trees),
                     poles=tuple(poles), cables=tuple(cables), cars=tuple(cars), fences=tuple(fences))
    return clear_columns(spec, keep_clear_ne_m, clear_radius_m)


def _tree(rng, north: float, east: float, tall: bool, max_r: float = 3.0) -> Tree:
    r = rng.uniform(min(1.2, 0.6 * max_r), max_r)
    trunk = rng.uniform(1.5, 3.0) if not tall else rng.uniform(4.0, 6.0)
    top = trunk + rng.uniform(3.0, 5.0) if not tall else rng.uniform(13.0, 15.0)
    return Tree(north_m=round(float(north), 2), east_m=round(float(east), 2),
                trunk_radius_m=round(rng.uniform(0.15, 0.35), 2),
                trunk_height_m=round(trunk + 0.5, 2), canopy_radius_m=round(r, 2), canopy_bottom_m=round(trunk, 2),
                canopy_top_m=round(top, 2))


def _horizontal_extent(obj):
    """(north_min, east_min, north_max, east_max) of an object, for clearing."""
    if isinstance(obj, House):
        return (obj.north_m - obj.length_m / 2, obj.east_m - obj.width_m / 2,
                obj.north_m + obj.length_m / 2, obj.east_m + obj.width_m / 2)
    if isinstance(obj, Tree):
        r = max(obj.canopy_radius_m, obj.trunk_radius_m)
        return obj.north_m - r, obj.east_m - r, obj.north_m + r, obj.east_m + r
    if isinstance(obj, Pole):
        return (obj.north_m - obj.radius_m, obj.east_m - obj.radius_m,
                obj.north_m + obj.radius_m, obj.east_m + obj.radius_m)
    if isinstance(obj, Car):
        hl, hw = (obj.length_m / 2, obj.width_m / 2) if obj.heading == "north" else (obj.width_m / 2, obj.length_m / 2)
        return obj.north_m - hl, obj.east_m - hw, obj.north_m + hl, obj.east_m + hw
    if isinstance(obj, GardenFence):
        return (min(obj.from_m[0], obj.to_m[0]), min(obj.from_m[1], obj.to_m[1]),
                max(obj.from_m[0], obj.to_m[0]), max(obj.from_m[1], obj.to_m[1]))
    raise TypeError(obj)


def _turned_rectangle(obj):
    """(centre, half along, half across, yaw degrees) of a turned house or car, else None."""
    if isinstance(obj, House) and obj.yaw_deg != 0.0:
        return (obj.north_m, obj.east_m), obj.length_m / 2, obj.width_m / 2, obj.yaw_deg
    if isinstance(obj, Car) and obj.yaw_deg != 0.0:
        return (obj.north_m, obj.east_m), obj.length_m / 2, obj.width_m / 2, car_yaw_deg(obj)
    return None


def _rectangle_point_distance(centre_ne, half_a_m: float, half_b_m: float, yaw_deg: float, p) -> float:
    yaw = math.radians(yaw_deg)
    dn, de = p[0] - centre_ne[0], p[1] - centre_ne[1]
    a = abs(math.cos(yaw) * dn + math.sin(yaw) * de) - half_a_m
    b = abs(-math.sin(yaw) * dn + math.cos(yaw) * de) - half_b_m
    return math.hypot(max(a, 0.0), max(b, 0.0))


def _segment_point_distance(a, b, p) -> float:
    a, b, p = np.asarray(a[:2], float), np.asarray(b[:2], float), np.asarray(p, float)
    ab = b - a
    s = 0.0 if not ab.any() else float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(a + s * ab - p))


def clear_columns(spec: WorldSpec, points_ne_m, radius_m: float) -> WorldSpec:
    """Drop every object (and cable) that comes within ``radius_m`` of any point, horizontally."""

    def clear(obj) -> bool:
        if isinstance(obj, Building):
            return all(distance_to_polygon(obj.footprint_m, p) > radius_m for p in points_ne_m)
        if isinstance(obj, Cable) or (isinstance(obj, GardenFence) and obj.from_m[0] != obj.to_m[0]
                                      and obj.from_m[1] != obj.to_m[1]):
            return all(_segment_point_distance(obj.from_m, obj.to_m, p) > radius_m for p in points_ne_m)
        turned = _turned_rectangle(obj)
        if turned is not None:
            return all(_rectangle_point_distance(*turned, p) > radius_m for p in points_ne_m)
        n0, e0, n1, e1 = _horizontal_extent(obj)
        return all(math.hypot(max(n0 - p[0], 0, p[0] - n1), max(e0 - p[1], 0, p[1] - e1)) > radius_m
                   for p in points_ne_m)

    return WorldSpec(name=spec.name, streets=spec.streets, **{key: tuple(o for o in getattr(spec, key) if clear(o))
                                        for key in ("houses", "trees", "poles", "cables", "cars", "fences",
                                                    "buildings")})
