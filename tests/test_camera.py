"""Behaviour tests of the forward depth camera (``sim.camera.render_depth``).

The reference renderer below is written independently of ``sim.geometry`` / ``sim.camera``: plain
vectorised NumPy over rays x primitives, each primitive's ray interval computed analytically, the
first hit ``t >= 0`` taken from it, and no culling at all. Comparing against it checks the
renderer's culling and batching as well as its intersection code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.camera import CABLE_WIDEN_PX, CameraModel, render_depth
from sim.geometry import signed_distance
from sim.world import (
    BOX,
    CAPSULE,
    CYLINDER,
    ELLIPSOID,
    OBOX,
    Cable,
    House,
    World,
    WorldSpec,
    compile_world,
    footprint_corners_ne,
)
from sim.world_loader import load_world

CAM = CameraModel()
U, V = CAM.ray_offsets()
H, W = CAM.band_rows, CAM.width
MAX_RANGE = CAM.max_range_m
WIDEN_PER_M = CABLE_WIDEN_PX * CAM.pixel_angle_rad


@pytest.fixture(scope="module")
def world():
    return load_world("neighborhood")


# ---------------------------------------------------------------------------------------------
# Independent brute-force reference
# ---------------------------------------------------------------------------------------------


def _rays(yaw: float) -> np.ndarray:
    """(H*W, 3) unnormalised ray directions, row-major, forward component 1."""
    fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    right = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    down = np.array([0.0, 0.0, 1.0])
    uu, vv = np.meshgrid(U, V)  # (H, W) each: uu[r, c] = U[c], vv[r, c] = V[r]
    d = fwd + uu[..., None] * right + vv[..., None] * down
    return d.reshape(-1, 3)


def _first_hit(t_in: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """First t >= 0 inside the interval [t_in, t_out] (0 if the origin is inside), inf if none."""
    ok = (t_in <= t_out) & (t_out >= 0.0)
    return np.where(ok, np.maximum(t_in, 0.0), np.inf)


def _slab_interval(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Interval of t where o + t d lies in [lo, hi]; o, d broadcast against lo, hi."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (lo - o) / d
        tb = (hi - o) / d
    t0 = np.minimum(ta, tb)
    t1 = np.maximum(ta, tb)
    inside = (o >= lo) & (o <= hi)
    par = d == 0.0
    t0 = np.where(par, np.where(inside, -np.inf, np.inf), t0)
    t1 = np.where(par, np.where(inside, np.inf, -np.inf), t1)
    return t0, t1


def _quadratic_interval(a, b, c):
    """Interval where a t^2 + 2 b t + c <= 0 (a > 0); empty (inf, -inf) where it has no real root."""
    h = b * b - a * c
    sh = np.sqrt(np.maximum(h, 0.0))
    t0 = np.where(h >= 0.0, (-b - sh) / a, np.inf)
    t1 = np.where(h >= 0.0, (-b + sh) / a, -np.inf)
    return t0, t1


def _ref_boxes(o, d, p):
    """Slab method. o (3,), d (R, 3), p (P, 8) -> (R, P)."""
    t0 = np.full((d.shape[0], p.shape[0]), -np.inf)
    t1 = np.full_like(t0, np.inf)
    for ax in range(3):
        a0, a1 = _slab_interval(o[ax], d[:, ax:ax + 1], p[None, :, ax], p[None, :, ax + 3])
        t0 = np.maximum(t0, a0)
        t1 = np.minimum(t1, a1)
    return _first_hit(t0, t1)


def _ref_cylinders(o, d, p):
    """Vertical capped cylinder: quadratic in the horizontal plane, then the z slab."""
    qx = o[0] - p[None, :, 0]
    qy = o[1] - p[None, :, 1]
    dx = d[:, 0:1]
    dy = d[:, 1:2]
    a = dx * dx + dy * dy  # > 0: every camera ray has a horizontal forward component of 1
    b = qx * dx + qy * dy
    c = qx * qx + qy * qy - p[None, :, 2] ** 2
    t0, t1 = _quadratic_interval(a, b, c)
    z0, z1 = _slab_interval(o[2], d[:, 2:3], p[None, :, 3], p[None, :, 4])
    return _first_hit(np.maximum(t0, z0), np.minimum(t1, z1))


def _ref_ellipsoids(o, d, p):
    """Axis-aligned ellipsoid: scale to the unit sphere."""
    q = (o[None, None, :] - p[None, :, 0:3]) / p[None, :, 3:6]  # (1, P, 3)
    e = d[:, None, :] / p[None, :, 3:6]  # (R, P, 3)
    a = (e * e).sum(-1)
    b = (q * e).sum(-1)
    c = (q * q).sum(-1) - 1.0
    return _first_hit(*_quadratic_interval(a, b, c))


def _ref_capsules(o, d, p, widen_per_m):
    """Exact ray-capsule intersection (finite cylinder on the segment + two end spheres), with the
    radius widened per ray to max(r, widen_per_m * s), s the Euclidean range along the ray of its
    closest approach to the cable's infinite axis line, clamped to [0, the ray's extent at max range]. Returns
    (t in units of d, the widened radius), both (R, P)."""
    ln = np.linalg.norm(d, axis=1, keepdims=True)  # (R, 1)
    uh = d / ln  # unit ray directions (R, 3)
    A = p[:, 0:3]
    B = p[:, 3:6]
    L = np.linalg.norm(B - A, axis=1)  # (P,)
    e = (B - A) / L[:, None]  # unit axis (P, 3)
    w = o[None, :] - A  # (P, 3): origin relative to A
    ue = uh @ e.T  # (R, P) u . e
    we = (w * e).sum(-1)[None, :]  # (1, P) w . e
    uw = uh @ w.T  # (R, P) u . w
    ww = (w * w).sum(-1)[None, :]
    # closest approach of the two lines o + s u and A + y e: minimise |w + s u - y e|^2
    den = 1.0 - ue * ue
    with np.errstate(divide="ignore", invalid="ignore"):
        s_close = np.where(den > 1e-12, (ue * we - uw) / den, -uw)
    s_close = np.clip(s_close, 0.0, MAX_RANGE * ln)  # the ray's extent: planar max range times |d|
    r = np.maximum(p[None, :, 6], widen_per_m * s_close)  # (R, P)
    r2 = r * r
    # infinite cylinder: |w_perp + s u_perp|^2 = r^2
    a = den
    b = uw - ue * we
    c = ww - we * we - r2
    with np.errstate(divide="ignore", invalid="ignore"):
        c0, c1 = _quadratic_interval(np.where(a > 1e-12, a, 1.0), b, c)
    # parallel ray: inside the infinite cylinder for all s or for none
    c0 = np.where(a > 1e-12, c0, np.where(c <= 0.0, -np.inf, np.inf))
    c1 = np.where(a > 1e-12, c1, np.where(c <= 0.0, np.inf, -np.inf))
    # restricted to the segment: 0 <= we + s ue <= L
    y0, y1 = _slab_interval(we, ue, 0.0, L[None, :])
    c0 = np.maximum(c0, y0)
    c1 = np.minimum(c1, y1)
    t_in, t_out = [c0], [c1]
    for centre in (A, B):
        wc = o[None, :] - centre  # (P, 3)
        bs = uh @ wc.T
        cs = (wc * wc).sum(-1)[None, :] - r2
        s0, s1 = _quadratic_interval(np.ones_like(bs), bs, cs)
        t_in.append(s0)
        t_out.append(s1)
    # the capsule is convex: the union of its three pieces' intervals is one interval
    t_in = np.stack(t_in)
    t_out = np.stack(t_out)
    nonempty = t_in <= t_out
    lo = np.where(nonempty, t_in, np.inf).min(0)
    hi = np.where(nonempty, t_out, -np.inf).max(0)
    return _first_hit(lo, hi) / ln, r


def reference_depth(world, pos, yaw, widen_per_m: float = WIDEN_PER_M, details: bool = False):
    """(N, H, W) float64 planar depth by brute force over every ray and every primitive.

    With ``details``, also (N, H, W) arrays: the Euclidean range of the first hit (inf if none) and
    the widened radius of the cable that gives the first hit (0 where it is not a cable).
    """
    pos = np.asarray(pos, dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64)
    out = np.empty((pos.shape[0], H, W))
    euclid = np.empty_like(out)
    cable_r = np.empty_like(out)
    kinds = {k: world.params[world.kind == k] for k in (BOX, CYLINDER, ELLIPSOID, CAPSULE)}
    for n in range(pos.shape[0]):
        o = pos[n]
        d = _rays(float(yaw[n]))
        if o[2] >= 0.0:
            best = np.zeros(d.shape[0])
        else:
            with np.errstate(divide="ignore"):
                best = np.where(d[:, 2] > 0.0, -o[2] / d[:, 2], np.inf)
        for k, fn in ((BOX, _ref_boxes), (CYLINDER, _ref_cylinders), (ELLIPSOID, _ref_ellipsoids)):
            if kinds[k].shape[0]:
                best = np.minimum(best, fn(o, d, kinds[k]).min(1))
        rad = np.zeros(d.shape[0])
        if kinds[CAPSULE].shape[0]:
            t_cap, r_cap = _ref_capsules(o, d, kinds[CAPSULE], widen_per_m)
            j = np.argmin(t_cap, axis=1)
            t_min = t_cap[np.arange(d.shape[0]), j]
            rad = np.where(t_min < best, r_cap[np.arange(d.shape[0]), j], 0.0)
            best = np.minimum(best, t_min)
        euclid[n] = (best * np.linalg.norm(d, axis=1)).reshape(H, W)
        cable_r[n] = rad.reshape(H, W)
        out[n] = np.minimum(best, MAX_RANGE).reshape(H, W)
    return (out, euclid, cable_r) if details else out


def _random_poses(rng: np.random.Generator, n: int):
    pos = np.stack([rng.uniform(-10.0, 150.0, n), rng.uniform(-60.0, 10.0, n), rng.uniform(-12.0, -1.0, n)], 1)
    yaw = rng.uniform(-math.pi, math.pi, n)
    return pos, yaw


def _near_cable_poses(world, rng: np.random.Generator, per_cable: int = 2):
    """Poses 2-15 m (horizontally) from each cable's midpoint, looking at it (+- a few degrees)."""
    caps = world.params[world.kind == CAPSULE]
    pos, yaw = [], []
    for p in caps:
        mid = (p[0:3] + p[3:6]) / 2
        axis = p[3:5] - p[0:2]
        perp = np.array([-axis[1], axis[0]]) / np.linalg.norm(axis)
        for _ in range(per_cable):
            dist = rng.uniform(2.0, 15.0)
            # mostly across the cable, sometimes oblique to it
            ang = rng.uniform(-0.8, 0.8) + (0.0 if rng.random() < 0.5 else math.pi)
            rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
            xy = mid[:2] + dist * (rot @ perp)
            z = float(np.clip(mid[2] + rng.uniform(-0.3, 0.3) * dist, -12.0, -1.0))
            to = mid[:2] - xy
            pos.append([xy[0], xy[1], z])
            yaw.append(math.atan2(to[1], to[0]) + rng.uniform(-0.1, 0.1))
    return np.array(pos), np.array(yaw)


def _without_cables(world):
    keep = world.kind != CAPSULE
    return World(world.name, world.kind[keep], world.params[keep], world.aabb[keep], world.label[keep], world.spec)


def _worst(got, ref, pos, yaw, mask=None) -> str:
    err = np.abs(got.astype(np.float64) - ref)
    if mask is not None:
        err = np.where(mask, err, 0.0)
    n, r, c = np.unravel_index(np.argmax(err), err.shape)
    return (f"max |render - reference| = {err.max():.4f} m at pose {pos[n].tolist()}, yaw {yaw[n]!r}, "
            f"pixel (row {r}, col {c}): got {got[n, r, c]:.4f}, expected {ref[n, r, c]:.4f}; "
            f"{np.count_nonzero(err >= 1e-3)} pixels off")


# ---------------------------------------------------------------------------------------------
# 1. Against the reference
# ---------------------------------------------------------------------------------------------


def test_reference_sees_a_cable_straight_ahead():
    """Sanity check of the reference itself: a cable 10 m ahead is hit just short of 10 m."""
    w = compile_world(WorldSpec("one_cable", cables=(Cable((10.0, -30.0, 5.0), (10.0, 30.0, 5.0)),)))
    ref = reference_depth(w, np.array([[0.0, 0.0, -5.0]]), np.array([0.0]))[0]
    assert np.all(ref.min(0) < 10.0) and np.all(ref.min(0) > 9.5)
    assert np.all(np.count_nonzero(ref < 10.0, axis=0) <= 2)


def test_matches_reference_at_random_poses(world):
    rng = np.random.default_rng(20240611)
    pos, yaw = _random_poses(rng, 24)
    got = render_depth(world, pos, yaw, CAM)
    ref = reference_depth(world, pos, yaw)
    assert got.dtype == np.float32 and got.shape == (24, H, W)
    assert np.abs(got.astype(np.float64) - ref).max() < 1e-3, _worst(got, ref, pos, yaw)


def test_matches_reference_near_cables(world):
    rng = np.random.default_rng(7)
    pos, yaw = _near_cable_poses(world, rng)
    got = render_depth(world, pos, yaw, CAM)
    ref = reference_depth(world, pos, yaw)
    assert np.abs(got.astype(np.float64) - ref).max() < 1e-3, _worst(got, ref, pos, yaw)
    # the comparison covers cables, not only houses, sky and ground
    assert np.count_nonzero(reference_depth(_without_cables(world), pos, yaw) > ref + 1e-3) >= 200


def test_object_near_the_image_edge_within_planar_range_is_seen():
    """A wall 15 m ahead (planar) seen in the rightmost columns, ~21 m away along those rays."""
    # box from forward 15 to 16, right 13.5 to 20 (columns ~94-99), tall
    w = compile_world(WorldSpec("edge", houses=(House(15.5, 16.75, 1.0, 6.5, 20.0),)))
    img = render_depth(w, np.array([[0.0, 0.0, -5.0]]), np.array([0.0]))[0]
    u_edge = 13.5 / 15.0
    cols = np.nonzero(U > u_edge + 0.01)[0]
    assert cols.size >= 3
    assert np.allclose(img[:, cols], 15.0, atol=1e-4), f"columns {cols.tolist()} read {np.unique(img[:, cols])}"


def test_cable_nearly_parallel_to_a_ray_is_not_inflated():
    """A 1 cm cable starting 3 m away along pixel (12, 60)'s ray, 1 m to its side and converging on it
    at 1 mrad, must not read nearer than ~3 m (widening by the closest approach of the infinite lines,
    uncapped, gave it a radius of ~12 m and depth 0)."""
    d = np.array([1.0, U[60], V[12]])
    d /= np.linalg.norm(d)
    side = np.cross(d, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    axis = d - 1e-3 * side
    axis /= np.linalg.norm(axis)
    o = np.array([0.0, 0.0, -5.0])
    a = o + side + 3.0 * axis
    b = a + 27.0 * axis
    w = compile_world(WorldSpec("parallel", cables=(Cable((a[0], a[1], -a[2]), (b[0], b[1], -b[2])),)))
    img = render_depth(w, o[None], np.array([0.0]))[0]
    nearest = np.linalg.norm(a - o)  # ~3.16 m, the nearest point of the cable
    assert img.min() > nearest / 1.5 - 0.1, f"min depth {img.min()} at {np.unravel_index(np.argmin(img), img.shape)}"


# ---------------------------------------------------------------------------------------------
# 2. Known answers
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, 180.0, -90.0])
def test_wall_ten_metres_ahead_reads_ten_in_every_pixel(yaw_deg):
    yaw = math.radians(yaw_deg)
    o = np.array([3.0, -4.0, -3.0])
    # a wall 1 m thick, 200 m wide, 20 m tall, its near face 10 m ahead, perpendicular to the heading
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    c = o[:2] + 10.5 * fwd
    along_n = abs(fwd[0]) > 0.5
    house = House(c[0], c[1], 1.0 if along_n else 200.0, 200.0 if along_n else 1.0, 20.0)
    w = compile_world(WorldSpec("wall", houses=(house,)))
    img = render_depth(w, o[None], np.array([yaw]))[0]
    # every ray meets the wall before the ground (ground >= 3 / 0.19 = 15.8 m away)
    np.testing.assert_allclose(img, 10.0, atol=1e-5)
    assert np.ptp(img, axis=1).max() < 1e-5  # planar depth: the same in every column


def test_empty_world_shows_max_range_above_and_ground_below():
    w = compile_world(WorldSpec("empty"))
    assert w.size == 0
    z = -2.0
    for yaw in (0.0, 1.234):
        img = render_depth(w, np.array([[5.0, -7.0, z]]), np.array([yaw]))[0]
        assert np.all(img[V < 0] == MAX_RANGE)  # the upper half: sky
        with np.errstate(divide="ignore"):
            ground = np.where(V > 0, -z / V, np.inf)
        expected = np.minimum(ground, MAX_RANGE)
        np.testing.assert_allclose(img, np.repeat(expected[:, None], W, 1), rtol=1e-6, atol=1e-5)
        # some rows actually see the ground (2 / 0.19 = 10.5 m in the bottom row)
        assert img[-1, 0] == pytest.approx(-z / V[-1], rel=1e-6) and img[-1, 0] < MAX_RANGE


def test_camera_inside_a_box_reads_zero():
    w = compile_world(WorldSpec("inside", houses=(House(0.0, 0.0, 10.0, 10.0, 10.0),)))
    img = render_depth(w, np.array([[1.0, -2.0, -4.0]]), np.array([0.3]))[0]
    assert np.all(img == 0.0)


# ---------------------------------------------------------------------------------------------
# 3. Cables are continuous lines
# ---------------------------------------------------------------------------------------------


def _cable_offsets():
    """Vertical offsets (NED down, metres, camera-relative) of the cable at forward distance D."""
    return {
        "camera_level_between_rows_9_10": lambda D: 0.0,
        "on_row_12": lambda D: D * V[12],
        "between_rows_3_4": lambda D: D * (V[3] + V[4]) / 2,
        "between_rows_15_16": lambda D: D * (V[15] + V[16]) / 2,
        "below_0.37": lambda D: 0.37,
        "above_0.61": lambda D: -0.61,
    }


@pytest.mark.parametrize("yaw_deg", [0.0, 37.0])
@pytest.mark.parametrize("dist", [5.0, 10.0, 18.0])
@pytest.mark.parametrize("offset", list(_cable_offsets()))
def test_horizontal_cable_is_a_continuous_line(yaw_deg, dist, offset):
    yaw = math.radians(yaw_deg)
    fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    right = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    o = np.array([3.0, -2.0, -8.0])  # high enough that the ground is beyond range in the band
    mid = o + dist * fwd + np.array([0.0, 0.0, _cable_offsets()[offset](dist)])
    a, b = mid - 4 * dist * right, mid + 4 * dist * right  # across the whole view
    w = compile_world(WorldSpec("cable", cables=(Cable((a[0], a[1], -a[2]), (b[0], b[1], -b[2]), 0.01),)))
    img = render_depth(w, o[None], np.array([yaw]))[0]
    # the widened cable's surface lies up to its radius (0.75 pixel footprint at its range: 0.21 m at
    # the centre, 0.30 m at the edges for 18 m) in front of its axis
    rng_c = dist * np.sqrt(1.0 + U ** 2)
    tol = np.maximum(0.2, 0.01 + WIDEN_PER_M * rng_c * 1.02)
    on = np.abs(img - dist) <= tol[None, :]
    per_col = on.sum(0)
    assert per_col.min() >= 1, f"columns without the cable: {np.nonzero(per_col == 0)[0].tolist()}"
    assert per_col.max() <= 2, f"columns with > 2 cable rows: {np.nonzero(per_col > 2)[0].tolist()}"
    # and nothing else shows
    assert np.all(on | (img == MAX_RANGE))


# ---------------------------------------------------------------------------------------------
# 4. Batching
# ---------------------------------------------------------------------------------------------


def test_batch_equals_one_at_a_time(world):
    rng = np.random.default_rng(3)
    pos, yaw = _random_poses(rng, 12)
    p2, y2 = _near_cable_poses(world, rng, per_cable=1)
    pos = np.concatenate([pos, p2[:6]])
    yaw = np.concatenate([yaw, y2[:6]])
    batch = render_depth(world, pos, yaw, CAM)
    assert np.count_nonzero(batch < MAX_RANGE) > 1000
    for n in range(pos.shape[0]):
        one = render_depth(world, pos[n:n + 1], yaw[n:n + 1], CAM)
        assert np.array_equal(one[0], batch[n]), f"camera {n} differs"
    # and into a caller's buffer
    buf = np.full((pos.shape[0], H, W), -1.0, dtype=np.float32)
    res = render_depth(world, pos, yaw, CAM, out=buf)
    assert res is buf and np.array_equal(buf, batch)


# ---------------------------------------------------------------------------------------------
# 5. Shapes
# ---------------------------------------------------------------------------------------------


def test_rejects_bad_shapes(world):
    with pytest.raises(ValueError):
        render_depth(world, np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError):
        render_depth(world, np.zeros(3), np.zeros(1))
    with pytest.raises(ValueError):
        render_depth(world, np.zeros((3, 3)), np.zeros(2))
    with pytest.raises(ValueError):
        render_depth(world, np.zeros((3, 3)), np.zeros((3, 1)))
    with pytest.raises(ValueError):
        render_depth(world, np.full((2, 3), -5.0), np.zeros(2), out=np.empty((2, H, W), dtype=np.float64))


# ---------------------------------------------------------------------------------------------
# 6. Noise
# ---------------------------------------------------------------------------------------------


def test_noise_is_reproducible_keyed_and_bounded(world):
    rng = np.random.default_rng(11)
    pos, yaw = _random_poses(rng, 6)
    key = np.arange(1, 7, dtype=np.uint64) * np.uint64(0x1234567)
    other = key + np.uint64(1)
    clean = render_depth(world, pos, yaw, CAM).astype(np.float64)
    a = render_depth(world, pos, yaw, CAM, noise_key=key, noise_frac=0.01)
    b = render_depth(world, pos, yaw, CAM, noise_key=key, noise_frac=0.01)
    c = render_depth(world, pos, yaw, CAM, noise_key=other, noise_frac=0.01)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.count_nonzero(a != c) > 0.5 * np.count_nonzero(clean > 0)
    assert np.count_nonzero(a != clean) > 0.5 * np.count_nonzero(clean > 0)
    for img in (a, c):
        assert img.min() >= 0.0 and img.max() <= MAX_RANGE
        # uniform noise of std 1 % of depth: within sqrt(3) % of it
        assert np.all(np.abs(img - clean) <= 0.01 * math.sqrt(3) * clean + 1e-4)
    # each camera's noise depends on its own key only
    single = render_depth(world, pos[2:3], yaw[2:3], CAM, noise_key=key[2:3], noise_frac=0.01)
    assert np.array_equal(single[0], a[2])


@pytest.mark.parametrize("yaw_deg", [17.0, -38.5, 63.0])
def test_a_turned_house_looks_as_the_house_unturned_from_a_camera_turned_back(yaw_deg):
    """Turning the world about the house's centre and the camera with it changes nothing the camera sees: an
    oriented box (a house of a grid off north) renders, culls and measures distance as the axis-aligned one."""
    centre = np.array([30.0, 10.0])
    straight = compile_world(WorldSpec("straight", houses=(House(centre[0], centre[1], 12.0, 7.0, 6.0, roof_m=2.0),)))
    turned = compile_world(WorldSpec("turned", houses=(House(centre[0], centre[1], 12.0, 7.0, 6.0, roof_m=2.0,
                                                             yaw_deg=yaw_deg),)))
    assert set(turned.kind) == {OBOX} and set(straight.kind) == {BOX}
    rng = np.random.default_rng(3)
    bearing, dist = rng.uniform(-math.pi, math.pi, 40), rng.uniform(8.0, 16.0, 40)
    pos = np.c_[centre[0] + dist * np.cos(bearing), centre[1] + dist * np.sin(bearing), rng.uniform(-9, -1, 40)]
    yaw = np.arctan2(centre[1] - pos[:, 1], centre[0] - pos[:, 0]) + rng.uniform(-0.6, 0.6, 40)
    psi = math.radians(yaw_deg)
    rot = np.array([[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]])  # unturned -> turned
    turned_pos = pos.copy()
    turned_pos[:, :2] = centre + (pos[:, :2] - centre) @ rot.T
    a = render_depth(straight, pos, yaw)
    b = render_depth(turned, turned_pos, yaw + psi)
    empty = render_depth(compile_world(WorldSpec("empty")), pos, yaw)
    assert (a < empty - 0.1).mean() > 0.2  # the house fills a good part of the views
    np.testing.assert_allclose(b, a, atol=1e-9)
    for p, q in zip(pos, turned_pos):
        d_straight = min(signed_distance(straight.kind[i], straight.params[i], *p) for i in range(straight.size))
        d_turned = min(signed_distance(turned.kind[i], turned.params[i], *q) for i in range(turned.size))
        assert d_turned == pytest.approx(d_straight, abs=1e-9)
    corners = footprint_corners_ne(centre, 6.0, 3.5, yaw_deg)  # the AABB of the turned box holds its corners
    assert (np.all(turned.aabb[0, :2] <= corners.min(axis=0) + 1e-9)
            and np.all(corners.max(axis=0) <= turned.aabb[0, 3:5] + 1e-9))
