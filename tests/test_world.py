"""The neighbourhood makes the task real (SPEC's layout rules) and the generator is seeded."""

import numpy as np
import pytest

from sim.geometry import segment_clearance, signed_distance
from sim.mission_loader import load_mission
from sim.towngen import generate_town
from sim.world import BUILTIN_DIR, LABELS, compile_world, load_world_spec
from sim.world_loader import load_world
from sim.worldgen import generate_neighborhood

RADIUS_M = 0.4


def obstacles_on_line(world, dest_ne, alt_m, step_m=0.05):
    """Primitive indices within the drone radius of the straight line from (0, 0) to dest at alt_m."""
    a = np.array([0.0, 0.0, -alt_m])
    b = np.array([dest_ne[0], dest_ne[1], -alt_m])
    pts = a + np.linspace(0.0, 1.0, int(np.linalg.norm(b - a) / step_m) + 1)[:, None] * (b - a)
    hits = set()
    for i in range(world.size):
        for p in pts:
            if signed_distance(world.kind[i], world.params[i], p[0], p[1], p[2]) <= RADIUS_M:
                hits.add(i)
                break
    return hits


def test_straight_line_to_d1_hits_three_obstacles_including_a_cable(neighborhood):
    hits = obstacles_on_line(neighborhood, (137.0, -48.0), 5.0)
    labels = [LABELS[neighborhood.label[i]] for i in hits if LABELS[neighborhood.label[i]] != "roof"]
    assert len(labels) >= 3, labels
    assert "cable" in labels


def test_straight_line_to_d3_is_clear(neighborhood):
    clearance, _ = segment_clearance(neighborhood.kind, neighborhood.params, np.array([0.0, 0.0, -5.0]),
                                     np.array([137.0, -5.0, -5.0]), 0.05)
    assert clearance > RADIUS_M


def test_no_fence_altitude_clears_the_d1_line(neighborhood, repo_root):
    fence = load_mission(repo_root / "missions" / "D1.yaml").geofence
    for alt in np.arange(fence.alt_min_m, fence.alt_max_m + 1e-9, 0.1):
        clearance, _ = segment_clearance(neighborhood.kind, neighborhood.params, np.array([0.0, 0.0, -alt]),
                                         np.array([137.0, -48.0, -alt]), 0.05)
        assert clearance <= RADIUS_M, f"the D1 line is clear at {alt:.1f} m"


def test_cables_cross_the_cruise_altitude(neighborhood):
    cables = neighborhood.params[neighborhood.label == LABELS.index("cable")]
    alts = -cables[:, [2, 5]]
    crossing = (alts.min(axis=1) < 5.0) & (alts.max(axis=1) > 5.0)
    assert crossing.sum() >= 2


def test_start_and_destinations_are_free(neighborhood):
    for n, e in [(0, 0), (137, -48), (60, -15), (137, -5)]:
        clearance, _ = segment_clearance(neighborhood.kind, neighborhood.params, np.array([n, e, -0.5]),
                                         np.array([n, e, -12.0]), 0.05)
        assert clearance > RADIUS_M, (n, e)


def test_builtin_world_has_every_kind_of_object():
    spec = load_world_spec(BUILTIN_DIR / "neighborhood.yaml")
    for kind in ("houses", "trees", "poles", "cables", "cars", "fences"):
        assert len(getattr(spec, kind)) >= 3, kind


def test_generator_is_seeded_and_varied():
    a, b, c = generate_neighborhood(1), generate_neighborhood(1), generate_neighborhood(2)
    assert a == b
    assert a != c
    wa, wc = compile_world(a), compile_world(c)
    assert wa.size > 100 and wc.size > 100


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_generated_worlds_keep_start_and_goal_clear(seed):
    world = load_world(f"procedural:{seed}", keep_clear_ne_m=((0.0, 0.0), (137.0, -48.0)))
    for n, e in [(0, 0), (137, -48)]:
        clearance, _ = segment_clearance(world.kind, world.params, np.array([n, e, -0.5]),
                                         np.array([n, e, -12.0]), 0.05)
        assert clearance > RADIUS_M
    labels = {LABELS[i] for i in world.label}
    assert {"house", "canopy", "cable", "pole", "car", "fence"} <= labels


def test_aabb_bounds_every_primitive(neighborhood):
    rng = np.random.default_rng(0)
    for i in range(neighborhood.size):
        lo, hi = neighborhood.aabb[i, :3], neighborhood.aabb[i, 3:]
        pts = rng.uniform(lo - 2.0, hi + 2.0, size=(200, 3))
        for p in pts:
            inside = signed_distance(neighborhood.kind[i], neighborhood.params[i], *p) < 0
            if inside:
                assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)


TOWNS = range(60)


@pytest.fixture(scope="module")
def towns():
    return {seed: generate_town(seed) for seed in TOWNS}


def test_a_town_is_its_seed_alone(towns):
    assert generate_town(7) == towns[7] and generate_town(8) != towns[7]
    assert load_world("town:7").spec.streets == towns[7].streets


def test_towns_differ_in_plan_not_only_in_what_stands_on_it(towns):
    n_streets = {len(t.streets) for t in towns.values()}
    yaws = [t.houses[0].yaw_deg % 90.0 for t in towns.values()]
    on_axes = sum(y == 0.0 for y in yaws)
    assert len(n_streets) >= 3, n_streets  # one long street and no cross street up to a grid with cross streets
    assert 0.15 * len(TOWNS) <= on_axes <= 0.6 * len(TOWNS)  # some grids run north/east, most are turned off it
    assert max(min(y, 90.0 - y) for y in yaws) > 30.0
    assert sum(any("Close" in s.name for s in t.streets) for t in towns.values()) >= 0.2 * len(TOWNS)  # dead ends
    lengths = [np.hypot(*np.subtract(s.to_m, s.from_m)) for t in towns.values() for s in t.streets]
    assert min(lengths) < 60.0 and max(lengths) > 180.0
    for t in towns.values():  # the street a default mission takes off from: the first one passes through (0, 0)
        (a_n, a_e), (b_n, b_e) = t.streets[0].from_m, t.streets[0].to_m
        assert abs((b_n - a_n) * -a_e - (b_e - a_e) * -a_n) / np.hypot(b_n - a_n, b_e - a_e) < 1e-3
    kinds = ("houses", "trees", "poles", "cables", "cars", "fences")
    for kind in kinds:  # every kind of object of the built-in neighbourhood stands in nearly every town
        assert sum(len(getattr(t, kind)) > 0 for t in towns.values()) >= 0.9 * len(TOWNS), kind


def test_nothing_stands_on_a_towns_streets_but_cars(towns):
    for seed in range(0, 60, 6):
        world = compile_world(towns[seed])
        solid = np.isin(world.label, [LABELS.index(k) for k in ("house", "roof", "trunk", "canopy", "pole", "fence")])
        kind, params = world.kind[solid], np.ascontiguousarray(world.params[solid])
        for street in towns[seed].streets:
            a, b = np.array([*street.from_m, -1.0]), np.array([*street.to_m, -1.0])
            inset = (b - a) / np.linalg.norm(b - a) * street.width_m / 2  # what stands past an end is off the street
            clearance, _ = segment_clearance(kind, params, a + inset, b - inset, 0.5)  # the centre line, 1 m up
            assert clearance > street.width_m / 2 - 0.5, (seed, street.name, clearance)
        houses = [h for h in towns[seed].houses]
        centres = np.array([[h.north_m, h.east_m] for h in houses])
        gaps = np.hypot(*(centres[:, None] - centres[None]).transpose(2, 0, 1)) + np.eye(len(houses)) * 1e9
        assert gaps.min() > 8.0  # no two houses on one lot


def test_a_towns_cables_cross_the_cruise_altitude(towns):
    crossing = [any(min(c.from_m[2], c.to_m[2]) < 5.0 < max(c.from_m[2], c.to_m[2]) for c in t.cables)
                for t in towns.values()]
    assert sum(crossing) >= 0.6 * len(TOWNS)
