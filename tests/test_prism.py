"""Buildings of any footprint: ear-clipping triangulation (``sim.polygon``), the ``TRIPRISM`` primitive in the ray
caster and the distance kernel, and what stands on them (collisions, the planner's grid).

The references here know nothing of triangles: a point is in a building when it is inside the footprint polygon
(crossing number) and between the building's heights; a distance is the distance to the polygon's outline
combined with the heights; a ray's first hit is found by marching along it in small steps.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import pytest

from sim.camera import CameraModel, render_depth
from sim.config import ConfigError
from sim.dynamics import EVENT_COLLISION, EVENT_NONE, Setpoint, VehicleState, VelocityLoop, fly
from sim.geometry import nearest_obstacle, ray_hit, signed_distance
from sim.planner import occupancy, shortest_path
from sim.polygon import footprint_problem, signed_area, triangulate
from sim.world import (
    PARAMS_WIDTH,
    TRIPRISM,
    Building,
    WorldError,
    WorldSpec,
    compile_world,
    dump_world_spec,
    load_world_spec,
)
from sim.worldgen import clear_columns

CAM = CameraModel()

CONVEX = ((0.0, 0.0), (2.0, 5.0), (6.0, 7.0), (11.0, 4.0), (9.0, -2.0), (4.0, -3.0))
SQUARE_WITH_STRAIGHT_VERTICES = ((0.0, 0.0), (0.0, 3.0), (0.0, 6.0), (5.0, 6.0), (10.0, 6.0), (10.0, 0.0),
                                 (7.0, 0.0), (3.0, 0.0))
L_SHAPE = ((0.0, 0.0), (10.0, 0.0), (10.0, 4.0), (4.0, 4.0), (4.0, 8.0), (0.0, 8.0))
U_SHAPE = ((0.0, 0.0), (12.0, 0.0), (12.0, 9.0), (9.0, 9.0), (9.0, 3.0), (3.0, 3.0), (3.0, 9.0), (0.0, 9.0))
COMB = ((0.0, 0.0), (0.0, 14.0), (10.0, 14.0), (10.0, 12.0), (3.0, 12.0), (3.0, 10.0), (10.0, 10.0), (10.0, 8.0),
        (3.0, 8.0), (3.0, 6.0), (10.0, 6.0), (10.0, 4.0), (3.0, 4.0), (3.0, 2.0), (10.0, 2.0), (10.0, 0.0))
COMB_WITH_STRAIGHT_VERTICES = COMB[:1] + ((0.0, 5.0), (0.0, 7.5)) + COMB[1:] + ((5.0, 0.0),)
SHAPES = {"convex": CONVEX, "square_straight": SQUARE_WITH_STRAIGHT_VERTICES, "L": L_SHAPE, "U": U_SHAPE,
          "comb": COMB, "comb_straight": COMB_WITH_STRAIGHT_VERTICES}


def star(n: int, rng: np.random.Generator, centre=(0.0, 0.0), r=(2.0, 6.0)) -> tuple[tuple[float, float], ...]:
    """A random star-shaped (so simple, mostly non-convex) polygon of n vertices."""
    ang = np.sort(rng.uniform(0.0, 2 * math.pi, n))
    rad = rng.uniform(*r, n)
    return tuple((centre[0] + float(a), centre[1] + float(b)) for a, b in zip(rad * np.cos(ang), rad * np.sin(ang)))


def moved(footprint, north_m: float, east_m: float, yaw_deg: float = 0.0):
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return tuple((north_m + c * n - s * e, east_m + s * n + c * e) for n, e in footprint)


# ---------------------------------------------------------------------------------------------
# Brute-force references (no triangles)
# ---------------------------------------------------------------------------------------------


@nb.njit(cache=False)
def _in_polygon(poly, n, e):
    """Crossing number: the point (n, e) inside the polygon (V, 2)."""
    inside = False
    m = poly.shape[0]
    for i in range(m):
        an, ae = poly[i, 0], poly[i, 1]
        bn, be = poly[(i + 1) % m, 0], poly[(i + 1) % m, 1]
        if (ae > e) != (be > e) and n < an + (e - ae) * (bn - an) / (be - ae):
            inside = not inside
    return inside


@nb.njit(cache=False)
def _march(polys, starts, heights, o, dirs, step, max_t, out):
    """First sample t = k * step (k >= 0) where o + t d lies in a building (footprint ``polys[starts[b]:starts[b+1]]``,
    NED z in [heights[b, 0], heights[b, 1]]); ``inf`` if none up to ``max_t``."""
    for r in range(dirs.shape[0]):
        out[r] = np.inf
        k = 0
        while k * step <= max_t:
            t = k * step
            x, y, z = o[0] + t * dirs[r, 0], o[1] + t * dirs[r, 1], o[2] + t * dirs[r, 2]
            hit = False
            for b in range(heights.shape[0]):
                if heights[b, 0] <= z <= heights[b, 1] and _in_polygon(polys[starts[b]:starts[b + 1]], x, y):
                    hit = True
                    break
            if hit:
                out[r] = t
                break
            k += 1


def march_depth(buildings, pos, yaw, step: float) -> np.ndarray:
    """(N, H, W) planar depth by ray marching (the ground and the clip range exact, as the camera's)."""
    polys = np.concatenate([np.asarray(b.footprint_m, float) for b in buildings])
    starts = np.cumsum([0] + [len(b.footprint_m) for b in buildings]).astype(np.int64)
    heights = np.array([[-b.height_m, -b.min_height_m] for b in buildings])
    u, v = CAM.ray_offsets()
    out = np.empty((len(yaw), v.size, u.size))
    for n, (o, psi) in enumerate(zip(pos, yaw)):
        fwd, right = np.array([math.cos(psi), math.sin(psi), 0.0]), np.array([-math.sin(psi), math.cos(psi), 0.0])
        dirs = (fwd + u[None, :, None] * right + v[:, None, None] * np.array([0.0, 0.0, 1.0])).reshape(-1, 3)
        t = np.empty(dirs.shape[0])
        _march(polys, starts, heights, np.asarray(o, float), dirs, step, CAM.max_range_m, t)
        with np.errstate(divide="ignore"):
            ground = np.where(dirs[:, 2] > 0.0, -o[2] / dirs[:, 2], np.inf)
        out[n] = np.minimum(np.minimum(t, ground), CAM.max_range_m).reshape(v.size, u.size)
    return out


def outline_distance(poly, n: float, e: float) -> float:
    p = np.asarray(poly, float)
    a, b = p, np.roll(p, -1, axis=0)
    ab = b - a
    s = np.clip(((n - a[:, 0]) * ab[:, 0] + (e - a[:, 1]) * ab[:, 1]) / (ab ** 2).sum(1), 0.0, 1.0)
    return float(np.min(np.hypot(a[:, 0] + s * ab[:, 0] - n, a[:, 1] + s * ab[:, 1] - e)))


def building_distance(b: Building, x: float, y: float, z: float) -> float:
    """Signed distance to an extruded polygon: its outline in the plane with the z slab."""
    d_xy = outline_distance(b.footprint_m, x, y)
    if _in_polygon(np.asarray(b.footprint_m, float), x, y):
        d_xy = -d_xy
    d_z = max(-b.height_m - z, z + b.min_height_m)
    if d_xy <= 0.0 and d_z <= 0.0:
        return max(d_xy, d_z)
    return math.hypot(max(d_xy, 0.0), max(d_z, 0.0))


def triangle_area(poly, tri) -> float:
    (an, ae), (bn, be), (cn, ce) = (poly[i] for i in tri)
    return 0.5 * ((bn - an) * (ce - ae) - (be - ae) * (cn - an))


# ---------------------------------------------------------------------------------------------
# 1. Triangulation
# ---------------------------------------------------------------------------------------------


def _check_cover(poly, rng: np.random.Generator) -> None:
    tris = triangulate(poly)
    areas = np.array([triangle_area(poly, t) for t in tris])
    assert tris.dtype == np.int64 and tris.shape[1] == 3
    assert np.all(areas > 0.0), "every triangle turns from north towards east and has an area"
    assert areas.sum() == pytest.approx(abs(signed_area(poly)), rel=1e-12, abs=1e-12)
    # and no two overlap: a point inside the polygon lies inside exactly one triangle, one outside in none
    p = np.asarray(poly, float)
    pts = rng.uniform(p.min(0) - 1.0, p.max(0) + 1.0, size=(400, 2))
    arr = np.asarray(poly, float)
    for q in pts:
        count = sum(_in_polygon(arr[t], q[0], q[1]) for t in tris)
        assert count == int(_in_polygon(arr, q[0], q[1])), (q, count)


@pytest.mark.parametrize("name", list(SHAPES))
@pytest.mark.parametrize("winding", [1, -1])
def test_triangles_cover_the_footprint_exactly(name, winding):
    poly = SHAPES[name][::winding]
    assert footprint_problem(poly) is None
    _check_cover(poly, np.random.default_rng(1))
    straight = {"square_straight": 4, "comb_straight": 3}.get(name, 0)
    assert 1 <= len(triangulate(poly)) <= len(poly) - 2 - straight  # vertices on a straight stretch are cut out


def test_random_star_shaped_footprints_are_covered_exactly():
    rng = np.random.default_rng(5)
    for n in (3, 4, 7, 12, 30):
        for _ in range(4):
            poly = star(n, rng)
            if footprint_problem(poly) is None:
                _check_cover(poly, rng)


BAD = {
    "two vertices": ((0.0, 0.0), (1.0, 1.0)),
    "bow tie": ((0.0, 0.0), (4.0, 4.0), (4.0, 0.0), (0.0, 4.0)),
    "closing vertex repeated": ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 0.0)),
    "vertex twice": ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (2.0, 2.0), (4.0, 0.0), (6.0, -2.0)),
    "all on a line": ((0.0, 0.0), (1.0, 1.0), (3.0, 3.0)),
    "a spike": ((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (4.0, 8.0), (4.0, 6.0), (0.0, 4.0)),
    "touching itself": ((0.0, 0.0), (6.0, 0.0), (6.0, 6.0), (3.0, 0.0), (0.0, 6.0)),
    "not finite": ((0.0, 0.0), (4.0, math.nan), (4.0, 4.0)),
}


@pytest.mark.parametrize("name", list(BAD))
def test_bad_footprints_are_refused_naming_the_field(name):
    with pytest.raises(ConfigError) as err:
        Building(BAD[name], height_m=6.0).validate()
    assert err.value.field == "footprint_m", err.value


def test_a_world_file_with_a_bad_building_names_the_building_and_the_field(tmp_path):
    path = tmp_path / "w.yaml"
    path.write_text("name: w\nbuildings:\n  - {footprint_m: [[0, 0], [4, 0], [4, 4]], height_m: 6}\n"
                    "  - {footprint_m: [[0, 0], [4, 4], [4, 0], [0, 4]], height_m: 6}\n")
    with pytest.raises(WorldError, match=r"w\.yaml: buildings\[1\]\.footprint_m: is not simple"):
        load_world_spec(path)
    for row, field in (("{footprint_m: [[0, 0], [4, 0], [4, 4]], height_m: 0}", "buildings[0].height_m"),
                       ("{footprint_m: [[0, 0], [4, 0], [4, 4]], height_m: 5, min_height_m: 5}",
                        "buildings[0].min_height_m"),
                       ("{footprint_m: [[0, 0], [4, 0], [4, .nan]], height_m: 5}", "buildings[0].footprint_m[2][1]"),
                       ("{footprint_m: [[0, 0], [4, 0]], height_m: 5}", "buildings[0].footprint_m")):
        path.write_text(f"name: w\nbuildings:\n  - {row}\n")
        with pytest.raises(WorldError) as err:
            load_world_spec(path)
        assert err.value.field == field, err.value


def test_buildings_go_through_a_world_file_and_compile_to_prisms_labelled_house(tmp_path):
    spec = WorldSpec("b", buildings=(Building(moved(U_SHAPE, 3.0, -4.0, 17.0), 7.5),
                                     Building(L_SHAPE[::-1], 12.0, min_height_m=3.0)))
    path = tmp_path / "b.yaml"
    path.write_text(dump_world_spec(spec))
    back = load_world_spec(path)
    assert len(back.buildings) == 2 and back.buildings[1] == spec.buildings[1]
    assert np.allclose(back.buildings[0].footprint_m, spec.buildings[0].footprint_m, atol=1e-3)
    world = compile_world(back)
    assert world.params.shape == (6 + 4, PARAMS_WIDTH) and set(world.kind) == {TRIPRISM}
    assert set(world.label) == {0}  # "house"
    assert np.allclose(world.params[6:, 6:], [-12.0, -3.0])
    lo, hi = np.asarray(L_SHAPE).min(0), np.asarray(L_SHAPE).max(0)
    assert np.allclose(world.aabb[6:, [0, 1]].min(0), lo) and np.allclose(world.aabb[6:, [3, 4]].max(0), hi)


# ---------------------------------------------------------------------------------------------
# 2. The kernels against the references
# ---------------------------------------------------------------------------------------------


TOWN = (Building(moved(L_SHAPE, 8.0, -14.0), 6.0),
        Building(moved(U_SHAPE, -16.0, -12.0, 30.0)[::-1], 9.0),
        Building(moved(COMB_WITH_STRAIGHT_VERTICES, -6.0, 6.0, -12.0), 4.5),
        Building(star(9, np.random.default_rng(2), centre=(14.0, 10.0), r=(2.0, 5.0)), 11.0, min_height_m=2.5))


@pytest.fixture(scope="module")
def town():
    assert all(footprint_problem(b.footprint_m) is None for b in TOWN)
    return compile_world(WorldSpec("town", buildings=TOWN))


def _poses(rng: np.random.Generator, n: int):
    bearing, dist = rng.uniform(-math.pi, math.pi, n), rng.uniform(12.0, 24.0, n)
    pos = np.c_[1.0 + dist * np.cos(bearing), -1.0 + dist * np.sin(bearing), rng.uniform(-11.0, -1.0, n)]
    yaw = np.arctan2(-1.0 - pos[:, 1], 1.0 - pos[:, 0]) + rng.uniform(-0.6, 0.6, n)
    return pos, yaw


def test_depth_matches_a_ray_march_on_every_pixel(town):
    pos, yaw = _poses(np.random.default_rng(11), 30)
    clear = np.array([nearest_obstacle(town.kind, town.params, *p)[0] > 0.3 for p in pos])
    pos, yaw = pos[clear][:10], yaw[clear][:10]
    # and from inside the U's courtyard, looking about, and under the raised star
    pos = np.vstack([pos, [moved(((6.0, 4.5),), -16.0, -12.0, 30.0)[0] + (-3.0,), [14.0, 10.0, -1.0]]])
    yaw = np.append(yaw, [0.4, 2.0])
    assert len(yaw) == 12 and all(nearest_obstacle(town.kind, town.params, *p)[0] > 0.3 for p in pos)
    step = 0.005
    got = render_depth(town, pos, yaw, CAM).astype(np.float64)
    ref = march_depth(TOWN, pos, yaw, step)
    empty = render_depth(compile_world(WorldSpec("empty")), pos, yaw, CAM)
    assert np.mean(got < empty - 0.1) > 0.3  # the buildings fill a good part of the views
    err = got - ref  # the march's first sample inside lies up to one step past the entry
    worst = np.unravel_index(np.argmax(np.abs(err + step / 2)), err.shape)
    assert np.all((err <= 1e-5) & (err >= -step - 1e-5)), (worst, got[worst], ref[worst])
    for n in (0, 10, 11):  # one camera at a time (the serial kernel) gives the same frame
        assert np.array_equal(render_depth(town, pos[n:n + 1], yaw[n:n + 1], CAM)[0], got[n].astype(np.float32))


def test_the_cameras_culling_loses_no_prism_and_ray_hit_knows_them(town):
    """Every pixel of ``render_depth`` is the nearest ``ray_hit`` over every primitive and the ground (no culling)."""
    pos, yaw = np.array([[-3.0, -20.0, -4.0], [14.0, 10.0, -1.0]]), np.array([1.2, -2.5])
    got = render_depth(town, pos, yaw, CAM)
    u, v = CAM.ray_offsets()
    for n, ((ox, oy, oz), psi) in enumerate(zip(pos, yaw)):
        for r in range(v.size):
            for c in range(u.size):
                dx, dy = math.cos(psi) - u[c] * math.sin(psi), math.sin(psi) + u[c] * math.cos(psi)
                best = min(-oz / v[r] if v[r] > 0.0 else math.inf, CAM.max_range_m)
                for i in range(town.size):
                    best = min(best, ray_hit(town.kind[i], town.params[i], ox, oy, oz, dx, dy, v[r], 0.0, 20.0))
                assert got[n, r, c] == np.float32(best), (n, r, c)
    assert np.mean(got < CAM.max_range_m - 1.0) > 0.3


def test_signed_distance_is_exact_outside_and_inside_below_zero(town):
    rng = np.random.default_rng(4)
    lo, hi = town.aabb[:, :3].min(0) - 3.0, town.aabb[:, 3:].max(0) + 3.0
    starts = np.cumsum([0] + [len(triangulate(b.footprint_m)) for b in TOWN])
    outside = inside = 0
    for p in rng.uniform(lo, hi, size=(3000, 3)):
        for k, b in enumerate(TOWN):
            ref = building_distance(b, *p)
            got = min(signed_distance(town.kind[i], town.params[i], *p) for i in range(starts[k], starts[k + 1]))
            if ref > 0.0:
                assert got == pytest.approx(ref, abs=1e-9), (k, p)
                outside += 1
            else:  # the nearest prism's wall may be inside the building: the sign is exact, the depth a bound
                assert ref - 1e-9 <= got <= 1e-9, (k, p, got, ref)
                inside += 1
        d, _ = nearest_obstacle(town.kind, town.params, *p)
        assert d == pytest.approx(min(-p[2], min(building_distance(b, *p) for b in TOWN)), abs=1e-9) or d <= 0.0
    assert inside > 50 and outside > 3000


def test_the_box_of_each_prism_holds_it(town):
    rng = np.random.default_rng(0)
    for i in range(town.size):
        lo, hi = town.aabb[i, :3], town.aabb[i, 3:]
        for p in rng.uniform(lo - 1.0, hi + 1.0, size=(300, 3)):
            if signed_distance(town.kind[i], town.params[i], *p) < 0.0:
                assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)


# ---------------------------------------------------------------------------------------------
# 3. What stands on them: collisions and the planner
# ---------------------------------------------------------------------------------------------


U_BUILDING = Building(U_SHAPE, 8.0)
"""Its base east 0..3 (north 0..12), its arms north 0..3 and 9..12 (east 3..9), the courtyard between them open
to the east."""


def test_a_vehicle_flies_into_the_notch_and_hits_its_back_wall():
    world = compile_world(WorldSpec("u", buildings=(U_BUILDING,)))
    # vehicle 0 flies west into the courtyard's mouth along its middle (north 6), vehicle 1 hovers in the courtyard
    st = VehicleState.hovering(np.array([[6.0, 14.0, -4.0], [6.0, 6.0, -4.0]]), np.zeros(2))
    sp = Setpoint(np.array([[0.0, -2.0, 0.0], [0.0, 0.0, 0.0]]), np.zeros(2), np.full(2, -4.0), np.ones(2, bool))
    far = np.array([-1e3, -1e3, -1e3, 1e3, 1e3, 1e3])
    event, _, clearance = fly(st, sp, 10.0, VelocityLoop(), world, active=np.ones(2, bool), wind_ned=np.zeros(3),
                              radius_m=0.4, fence_ned=far)
    assert event[0] == EVENT_COLLISION and event[1] == EVENT_NONE
    n, e = st.pos_ned[0, :2]
    assert 3.0 + 0.4 - 0.1 < e <= 3.0 + 0.4 and 3.0 < n < 9.0  # at the back wall (east 3), between the arms
    assert clearance[1] == pytest.approx(3.0, abs=0.05)  # in the middle: 3 m from the back wall and from each arm


def test_the_grid_blocks_the_walls_and_leaves_the_courtyard_free():
    world = compile_world(WorldSpec("u", buildings=(U_BUILDING,)))
    grid = occupancy(world, 4.0, (-5.0, -5.0, 20.0, 20.0), 0.4)
    for ne, blocked in (((6.0, 1.5), True), ((1.5, 6.0), True), ((10.5, 6.0), True),  # the base and the two arms
                        ((6.0, 6.0), False), ((8.0, 4.0), False), ((4.0, 8.0), False),  # the courtyard
                        ((6.0, 10.0), False), ((15.0, 1.5), False)):  # its mouth, and outside
        assert grid.blocked[grid.cell_of(*ne)] == blocked, ne
    above = occupancy(world, 9.0, (-5.0, -5.0, 20.0, 20.0), 0.4)
    assert not above.blocked.any()
    path = shortest_path(grid, (6.0, -3.0), (6.0, 6.0))  # from west of the base into the courtyard: round an arm
    # round the corners (12, 0), (12, 9) and (9, 9) at the drone's radius, then in (the grid's corners lie up to a
    # cell farther out)
    round_an_arm = math.hypot(6.4, 2.6) + 9.8 + 3.8 + math.hypot(2.6, 3.4)
    assert round_an_arm - 0.5 < path.length_m < round_an_arm + 2.0, path.length_m


def test_clearing_a_column_takes_away_the_building_that_stands_in_it():
    spec = WorldSpec("u", buildings=(U_BUILDING, Building(moved(L_SHAPE, 30.0, 0.0), 5.0)))
    assert clear_columns(spec, [(6.0, 6.0)], 2.0).buildings == spec.buildings  # the courtyard is free ground
    assert clear_columns(spec, [(6.0, 6.0)], 3.5).buildings == spec.buildings[1:]
    assert clear_columns(spec, [(1.0, 1.0)], 0.5).buildings == spec.buildings[1:]


def test_the_map_draws_a_building_and_its_outline(tmp_path):
    from sim.draw import draw_world, plt

    world = compile_world(WorldSpec("u", buildings=(U_BUILDING,)))
    fig, ax = plt.subplots()
    draw_world(ax, world)
    assert len(ax.patches) == world.size + 1  # its triangles filled, and the outline over them
    outline = ax.patches[-1].get_xy()[:-1]  # east, north (the closing vertex repeated by matplotlib)
    assert np.allclose(outline[:, ::-1], U_SHAPE)
    draw_world(ax, world, alt_m=9.0)  # above the roof: nothing more drawn
    assert len(ax.patches) == world.size + 1
    plt.close(fig)
