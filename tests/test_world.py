"""The neighbourhood makes the task real (SPEC's layout rules) and the generator is seeded."""

import numpy as np
import pytest

from sim.geometry import segment_clearance, signed_distance
from sim.mission import load_mission
from sim.world import LABELS, compile_world, load_world, load_world_spec, BUILTIN_DIR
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
        clearance, _ = segment_clearance(world.kind, world.params, np.array([n, e, -0.5]), np.array([n, e, -12.0]), 0.05)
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
