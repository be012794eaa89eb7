"""Simulator benchmark: depth-camera frames/s, environment steps/s, and pybullet as a peer.

What it measures (on the built-in ``neighborhood`` world but for 4, numba limited to 2 threads):

1. ``render_depth`` frames/s (20 x 100 planar depth) at batch 1, 16, 64 and 256, from random
   camera poses in the D1 geofence box (north [-10, 150] m, east [-60, 10] m, altitude 1..12 m)
   with random yaw. Poses inside an obstacle are redrawn (a camera inside a house sees 0 m
   everywhere, and pybullet rays that start inside a convex shape report no hit, so such poses
   would only measure that corner case). One warm-up call first (numba compilation excluded);
   each figure is the best of 3 repeats of at least ~1 s.
2. ``DeliveryVecEnv`` steps/s (vehicle steps: N x vector steps; one step = 1 s of flight, 50
   physics sub-steps with collision checks, plus the observation) for state ``jnn3d`` at N = 1
   and N = 64 (Discrete(6) actions) and state ``cnn`` at N = 64 (Discrete(3)), random actions
   from a seeded numpy Generator, after a warm-up; autoresets are part of the timing.
3. pybullet's ``rayTestBatch`` on the same scene in the same run (DIRECT mode, ``numThreads=2``):
   the 128,000 rays of 64 cameras, in chunks of ``MAX_RAY_INTERSECTION_BATCH_SIZE``. Two figures:
   end to end (poses in, depth array out, as ``render_depth``) and the cast alone (ray arrays
   prebuilt, results not parsed). The chunk is one ray below that constant: pybullet 3.2.7 silently
   drops the last ray of a batch of exactly that size. Ellipsoids (tree canopies) are approximated by spheres of
   the mean radius, and our cables are widened to 0.75 pixel footprints while pybullet's are
   their true 1 cm, so agreement is also reported on the pixels where neither side's nearest hit
   is an ellipsoid or a capsule ("exact primitives": ground, boxes, cylinders).
4. ``render_depth`` frames/s at batch 64 in a world of ``BUILDINGS`` non-convex buildings (L- and U-shaped
   footprints, turned, drawn from ``--seed``: ``buildings_world``), each a set of triangular prisms, from random
   poses in the same box, beside the built-in world's figure at batch 64, and their ratio.
5. Self-checks of our renderer: ``render_depth`` against a brute-force caster that tests every
   pixel against every primitive with the same ``ray_hit`` (catches culling errors), and cable
   pixels whose hit point lies far outside the widened cable (catches phantom cables).
6. ``render_depth`` frames/s at batch 64 in a real place (``--osm``, an OpenStreetMap extract, ``sim.osm``), from
   random poses over its bounds, beside the built-in world's, and their ratio.

Timings are wall-clock; the CPU time that other processes took during the run is printed, since
a busy machine (2 threads here) lowers every figure, batch 1 most.

Run:  python bench/sim_bench.py          (about 30 s on 2 free cores)
      python bench/sim_bench.py --quick  (smoke run, about 10 s after compilation)
pybullet is optional: pip install -e '.[bench]'. The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import platform
from pathlib import Path

import numba

numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))

import numpy as np  # noqa: E402
from machine import LoadMeter, best_rate  # noqa: E402  (bench/machine.py, next to this script)

from sim.camera import CABLE_WIDEN_PX, CameraModel, render_depth  # noqa: E402
from sim.env import DeliveryVecEnv  # noqa: E402
from sim.geometry import nearest_obstacle, ray_hit  # noqa: E402
from sim.tasks import world_bounds  # noqa: E402
from sim.world import (  # noqa: E402
    BOX,
    CAPSULE,
    CYLINDER,
    ELLIPSOID,
    KIND_NAMES,
    OBOX,
    Building,
    World,
    WorldSpec,
    compile_world,
)
from sim.world_loader import load_world  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parent.parent

MISSION = "missions/D1.yaml"
NORTH_RANGE_M = (-10.0, 150.0)
EAST_RANGE_M = (-60.0, 10.0)
Z_RANGE_NED_M = (-12.0, -1.0)  # altitude 1..12 m
DEPTH_BATCHES = (1, 16, 64, 256)
PEER_BATCH = 64
AGREE_TOL_M = 0.05
GROUND_HALF_SIZE_M = 1000.0
POSE_POOL = 1024
BUILDINGS = 40
"""Buildings in ``buildings_world``: a grid of 8 x 5 lots over the pose box."""
GROUND_ID, NO_HIT_ID = -1, -2


# ---------------------------------------------------------------------------------------------
# Poses and timing helpers
# ---------------------------------------------------------------------------------------------


def random_poses(world: World, n: int, rng: np.random.Generator, box_ne=None) -> tuple[np.ndarray, np.ndarray]:
    """n camera poses in the geofence box (or ``box_ne``, (north_min, east_min, north_max, east_max)), outside every
    primitive: (pos_ned (n, 3), yaw_rad (n,))."""
    north, east = (NORTH_RANGE_M, EAST_RANGE_M) if box_ne is None else (box_ne[0::2], box_ne[1::2])
    pos_ned = np.empty((n, 3))
    filled = 0
    while filled < n:
        cand = np.column_stack([rng.uniform(*north, size=n), rng.uniform(*east, size=n),
                                rng.uniform(*Z_RANGE_NED_M, size=n)])
        for p in cand:
            if nearest_obstacle(world.kind, world.params, p[0], p[1], p[2])[0] > 0.0:
                pos_ned[filled] = p
                filled += 1
                if filled == n:
                    break
    yaw_rad = rng.uniform(-math.pi, math.pi, size=n)
    return pos_ned, yaw_rad


# ---------------------------------------------------------------------------------------------
# 1. Our depth camera
# ---------------------------------------------------------------------------------------------


def bench_depth(world: World, camera: CameraModel, batch: int, pose_pool: tuple[np.ndarray, np.ndarray],
                min_s: float, repeats: int) -> float:
    """render_depth frames/s at one batch size, cycling through a pool of random poses."""
    pos_pool, yaw_pool = pose_pool
    n_sets = max(len(yaw_pool) // batch, 1)
    out = np.empty((batch, camera.band_rows, camera.width), dtype=np.float32)

    def run_once(i: int) -> None:
        j = (i % n_sets) * batch
        render_depth(world, pos_pool[j:j + batch], yaw_pool[j:j + batch], camera, out=out)

    run_once(0)  # warm-up (compilation, caches)
    return best_rate(run_once, batch, min_s, repeats)


def _l_or_u(k: int, rng: np.random.Generator) -> list[tuple[float, float]]:
    """An L- (k even) or U-shaped outline in its own frame, centred on the origin, metres."""
    w, d = rng.uniform(7.0, 11.0), rng.uniform(6.0, 8.0)
    if k % 2 == 0:
        b, a = rng.uniform(0.35, 0.65) * w, rng.uniform(0.35, 0.65) * d
        pts = [(0, 0), (w, 0), (w, a), (b, a), (b, d), (0, d)]
    else:
        t, c = rng.uniform(0.2, 0.3) * w, rng.uniform(0.3, 0.5) * d
        pts = [(0, 0), (w, 0), (w, d), (w - t, d), (w - t, c), (t, c), (t, d), (0, d)]
    return [(x - w / 2, y - d / 2) for x, y in pts]


def buildings_world(count: int = BUILDINGS, seed: int = 0) -> World:
    """``count`` L- and U-shaped buildings 4-14 m tall on a grid of 20 x 14 m lots over the pose box (north
    ``NORTH_RANGE_M``, east ``EAST_RANGE_M``), each turned by a random yaw and drawn either winding, from ``seed``."""
    rng = np.random.default_rng(seed)
    rows, cols = 8, 5
    lot_n, lot_e = np.diff(NORTH_RANGE_M)[0] / rows, np.diff(EAST_RANGE_M)[0] / cols
    buildings = []
    for k in range(count):
        i, j = divmod(k % (rows * cols), cols)
        centre = (NORTH_RANGE_M[0] + (i + 0.5) * lot_n, EAST_RANGE_M[0] + (j + 0.5) * lot_e)
        yaw = rng.uniform(-math.pi, math.pi)
        c, s = math.cos(yaw), math.sin(yaw)
        outline = [(round(centre[0] + c * x - s * y, 3), round(centre[1] + s * x + c * y, 3))
                   for x, y in _l_or_u(k, rng)]
        buildings.append(Building(tuple(outline[::-1] if rng.random() < 0.5 else outline),
                                  height_m=float(rng.uniform(4.0, 14.0))))
    return compile_world(WorldSpec(f"buildings:{count}", buildings=tuple(buildings)))


# ---------------------------------------------------------------------------------------------
# 2. The environment
# ---------------------------------------------------------------------------------------------


def bench_env(num_envs: int, state: str, min_s: float, repeats: int, warmup_steps: int = 5, seed: int = 0) -> float:
    """DeliveryVecEnv vehicle steps/s (num_envs x vector steps per second), random actions; best of repeats."""
    env = DeliveryVecEnv(num_envs=num_envs, mission=str(REPO_ROOT / MISSION), state=state)
    n_actions = int(env.single_action_space.n)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    for _ in range(warmup_steps):
        env.step(rng.integers(0, n_actions, size=num_envs))
    sps = best_rate(lambda _: env.step(rng.integers(0, n_actions, size=num_envs)), num_envs, min_s, repeats)
    env.close()
    return sps


# ---------------------------------------------------------------------------------------------
# 3. Brute-force reference (our ray_hit, no culling) for the culling self-check and hit labels
# ---------------------------------------------------------------------------------------------


def _make_brute_force():
    """The brute-force caster, for either ``ray_hit`` signature: (..., widen_per_m) or, in later
    versions, (..., widen_per_m, max_t) with max_t the ray's extent (the clip range)."""
    if len(inspect.signature(ray_hit.py_func).parameters) >= 10:
        @numba.njit
        def hit(k, p, ox, oy, oz, dx, dy, dz, widen_per_m, max_t):
            return ray_hit(k, p, ox, oy, oz, dx, dy, dz, widen_per_m, max_t)
    else:
        @numba.njit
        def hit(k, p, ox, oy, oz, dx, dy, dz, widen_per_m, max_t):
            return ray_hit(k, p, ox, oy, oz, dx, dy, dz, widen_per_m)

    @numba.njit(parallel=True)
    def brute_force(pos, yaw, kind, params, u, v, max_range, widen_per_m, depth_out, index_out):
        for n in numba.prange(pos.shape[0]):
            ox, oy, oz = pos[n, 0], pos[n, 1], pos[n, 2]
            cs, sn = math.cos(yaw[n]), math.sin(yaw[n])
            for r in range(v.shape[0]):
                for c in range(u.shape[0]):
                    dx = cs - u[c] * sn
                    dy = sn + u[c] * cs
                    best = max_range
                    idx = NO_HIT_ID
                    if oz >= 0.0:
                        best = 0.0
                        idx = GROUND_ID
                    elif v[r] > 0.0 and -oz / v[r] < best:
                        best = -oz / v[r]
                        idx = GROUND_ID
                    for i in range(kind.shape[0]):
                        t = hit(kind[i], params[i], ox, oy, oz, dx, dy, v[r], widen_per_m, max_range)
                        if t < best:
                            best = t
                            idx = i
                    depth_out[n, r, c] = best
                    index_out[n, r, c] = idx

    return brute_force


def brute_force_depth(world: World, pos_ned: np.ndarray, yaw_rad: np.ndarray,
                      camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """(depth (N, H, W) float64, nearest primitive index (N, H, W): >= 0, -1 ground, -2 nothing)."""
    u, v = camera.ray_offsets()
    shape = (pos_ned.shape[0], camera.band_rows, camera.width)
    depth_m = np.empty(shape)
    index = np.empty(shape, dtype=np.int64)
    _make_brute_force()(np.ascontiguousarray(pos_ned, dtype=np.float64),
                 np.ascontiguousarray(yaw_rad, dtype=np.float64),
                 world.kind, world.params, u, v, float(camera.max_range_m), CABLE_WIDEN_PX * camera.pixel_angle_rad,
                 depth_m, index)
    return depth_m, index


# ---------------------------------------------------------------------------------------------
# 4. The peer: pybullet rayTestBatch on the same scene
# ---------------------------------------------------------------------------------------------


def _quat_z_to(direction: np.ndarray) -> list[float]:
    """Quaternion (x, y, z, w) rotating the local z axis onto ``direction``."""
    d = direction / np.linalg.norm(direction)
    axis = np.cross([0.0, 0.0, 1.0], d)
    s = np.linalg.norm(axis)
    cos_a = float(d[2])
    if s < 1e-12:
        return [0.0, 0.0, 0.0, 1.0] if cos_a > 0 else [1.0, 0.0, 0.0, 0.0]
    angle = math.atan2(s, cos_a)
    axis = axis / s * math.sin(angle / 2)
    return [float(axis[0]), float(axis[1]), float(axis[2]), math.cos(angle / 2)]


def build_pybullet_scene(pb, client: int, world: World) -> np.ndarray:
    """World primitives as static pybullet bodies in NED coordinates (a right-handed frame, used as is),
    plus a ground box below z = 0. Returns body id -> primitive index (ground -1)."""
    body_to_prim: dict[int, int] = {}

    def add(shape: int, position, orientation=(0.0, 0.0, 0.0, 1.0)) -> int:
        return pb.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape, basePosition=list(map(float, position)),
                                  baseOrientation=list(orientation), physicsClientId=client)

    for i, (k, p) in enumerate(zip(world.kind, world.params)):
        if k == BOX:
            half = (p[3:6] - p[0:3]) / 2
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half.tolist(), physicsClientId=client)
            body = add(shape, (p[0:3] + p[3:6]) / 2)
        elif k == OBOX:
            half = (p[3], p[4], (p[5] - p[2]) / 2)
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=list(map(float, half)), physicsClientId=client)
            body = add(shape, (p[0], p[1], (p[2] + p[5]) / 2), (0.0, 0.0, math.sin(p[6] / 2), math.cos(p[6] / 2)))
        elif k == CYLINDER:
            shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=float(p[2]), height=float(p[4] - p[3]),
                                            physicsClientId=client)
            body = add(shape, (p[0], p[1], (p[3] + p[4]) / 2))
        elif k == ELLIPSOID:
            shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=float(np.mean(p[3:6])), physicsClientId=client)
            body = add(shape, p[0:3])
        elif k == CAPSULE:
            a, b = p[0:3], p[3:6]
            shape = pb.createCollisionShape(pb.GEOM_CAPSULE, radius=float(p[6]), height=float(np.linalg.norm(b - a)),
                                            physicsClientId=client)
            body = add(shape, (a + b) / 2, _quat_z_to(b - a))
        else:
            raise ValueError(f"unknown primitive kind {k}")
        body_to_prim[body] = i
    ground = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[GROUND_HALF_SIZE_M, GROUND_HALF_SIZE_M, 0.5],
                                     physicsClientId=client)
    body_to_prim[add(ground, (70.0, -25.0, 0.5))] = GROUND_ID
    lut = np.full(max(body_to_prim) + 2, NO_HIT_ID, dtype=np.int64)  # index -1 (no hit) -> NO_HIT_ID
    for body, prim in body_to_prim.items():
        lut[body] = prim
    return lut


def camera_rays(pos_ned: np.ndarray, yaw_rad: np.ndarray, camera: CameraModel) -> tuple[np.ndarray, np.ndarray]:
    """Ray starts and ends (N*H*W, 3), order (camera, row, column); end = start + max_range * direction,
    the direction having forward component 1, so hit fraction * max_range is the planar depth."""
    u, v = camera.ray_offsets()
    cs, sn = np.cos(yaw_rad)[:, None, None], np.sin(yaw_rad)[:, None, None]
    uu = u[None, None, :]
    vv = np.broadcast_to(v[None, :, None], (len(yaw_rad), len(v), len(u)))
    direction = np.stack(np.broadcast_arrays(cs - uu * sn, sn + uu * cs, vv), axis=-1)  # (N, H, W, 3)
    start = np.broadcast_to(pos_ned[:, None, None, :], direction.shape)
    end = start + camera.max_range_m * direction
    return start.reshape(-1, 3), end.reshape(-1, 3)


def pybullet_depth(pb, client: int, lut: np.ndarray, pos_ned: np.ndarray, yaw_rad: np.ndarray, camera: CameraModel,
                   chunk: int, threads: int) -> tuple[np.ndarray, np.ndarray]:
    """End to end: poses -> (planar depth (N, H, W) float32, nearest primitive index (N, H, W)).
    Rays go in as numpy arrays (pybullet reads them as sequences; faster than .tolist())."""
    start, end = camera_rays(pos_ned, yaw_rad, camera)
    ids, fractions = [], []
    for k in range(0, len(start), chunk):
        hits = pb.rayTestBatch(start[k:k + chunk], end[k:k + chunk], numThreads=threads, physicsClientId=client)
        if len(hits) != min(chunk, len(start) - k):
            raise RuntimeError(f"rayTestBatch returned {len(hits)} results for {min(chunk, len(start) - k)} rays")
        body, _, frac, _, _ = zip(*hits)
        ids.extend(body)
        fractions.extend(frac)
    shape = (len(yaw_rad), camera.band_rows, camera.width)
    depth_m = (np.asarray(fractions) * camera.max_range_m).astype(np.float32).reshape(shape)
    return depth_m, lut[np.asarray(ids)].reshape(shape)


def _hit_name(world: World, idx: int) -> str:
    if idx == GROUND_ID:
        return "ground"
    if idx == NO_HIT_ID:
        return "nothing"
    return f"{KIND_NAMES[world.kind[idx]]}#{idx}"


def _pixel_record(world: World, pos_ned, yaw_rad, n, r, c, **depths_and_hits) -> dict:
    rec = dict(camera=int(n), pos_ned=[round(float(x), 4) for x in pos_ned[n]], yaw_rad=round(float(yaw_rad[n]), 5),
               row=int(r), col=int(c))
    for key, val in depths_and_hits.items():
        rec[key] = _hit_name(world, int(val[n, r, c])) if key.endswith("_hit") else round(float(val[n, r, c]), 4)
    return rec


def _worst(mask: np.ndarray, diff_m: np.ndarray, n_worst: int) -> list[tuple[int, int, int]]:
    flat = np.flatnonzero(mask.ravel())
    return [np.unravel_index(f, diff_m.shape) for f in flat[np.argsort(-diff_m.ravel()[flat], kind="stable")][:n_worst]]


def phantom_cable_pixels(world: World, camera: CameraModel, pos_ned: np.ndarray, yaw_rad: np.ndarray,
                         depth_m: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Mask of pixels whose nearest hit is a capsule but whose hit point lies farther from the cable's
    segment than twice the widened radius (max(r, 0.75 px footprint at the hit's range)) plus 5 cm."""
    u, v = camera.ray_offsets()
    n, r, c = np.nonzero((index >= 0) & (world.kind[np.maximum(index, 0)] == CAPSULE))
    mask = np.zeros(depth_m.shape, dtype=bool)
    if n.size == 0:
        return mask
    cs, sn = np.cos(yaw_rad[n]), np.sin(yaw_rad[n])
    direction = np.column_stack([cs - u[c] * sn, sn + u[c] * cs, v[r]])
    t = depth_m[n, r, c].astype(np.float64)
    point = pos_ned[n] + t[:, None] * direction
    p = world.params[index[n, r, c]]
    a, ab = p[:, 0:3], p[:, 3:6] - p[:, 0:3]
    h = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    dist_m = np.linalg.norm(point - a - h[:, None] * ab, axis=1)
    widened_m = np.maximum(p[:, 6], CABLE_WIDEN_PX * camera.pixel_angle_rad * t * np.linalg.norm(direction, axis=1))
    mask[n, r, c] = dist_m > 2.0 * widened_m + 0.05
    return mask


def agreement(world: World, camera: CameraModel, ours_m: np.ndarray, brute_m: np.ndarray, brute_idx: np.ndarray,
              peer_m: np.ndarray, peer_idx: np.ndarray, pos_ned: np.ndarray, yaw_rad: np.ndarray, n_worst: int) -> dict:
    """Agreement of our depth (render_depth) with pybullet's, and where the differences come from:
    'culling' (render_depth differs from the brute-force cast with the same ray_hit) or 'geometry'
    (the brute-force cast differs from pybullet)."""
    ours_m, brute_m, peer_m = (x.astype(np.float64) for x in (ours_m, brute_m, peer_m))
    diff_m = np.abs(ours_m - peer_m)
    culling_m = np.abs(ours_m - brute_m)
    geometry_m = np.abs(brute_m - peer_m)

    def is_approx(idx: np.ndarray) -> np.ndarray:
        return (idx >= 0) & np.isin(world.kind[np.maximum(idx, 0)], (ELLIPSOID, CAPSULE))

    exact = ~is_approx(brute_idx) & ~is_approx(peer_idx)
    off = exact & (diff_m >= AGREE_TOL_M)
    off_culling = off & (culling_m >= AGREE_TOL_M)
    off_geometry = off & ~off_culling
    depths = dict(ours_m=ours_m, brute_m=brute_m, brute_hit=brute_idx, pybullet_m=peer_m, pybullet_hit=peer_idx)
    by_hit = {}
    for name, mask in [(KIND_NAMES[k], (brute_idx >= 0) & (world.kind[np.maximum(brute_idx, 0)] == k))
                       for k in range(len(KIND_NAMES))] + [("ground", brute_idx == GROUND_ID),
                                                           ("nothing", brute_idx == NO_HIT_ID)]:
        if mask.any():
            by_hit[name] = dict(pixels=int(mask.sum()), within_5cm=float(np.mean(diff_m[mask] < AGREE_TOL_M)))
    ours_idx = np.where(culling_m < 1e-4, brute_idx, NO_HIT_ID)  # brute-force label where render_depth agrees
    phantom = phantom_cable_pixels(world, camera, pos_ned, yaw_rad, ours_m, ours_idx)

    def records(mask: np.ndarray, order_m: np.ndarray) -> list[dict]:
        return [_pixel_record(world, pos_ned, yaw_rad, *p, **depths) for p in _worst(mask, order_m, n_worst)]

    return dict(
        median_abs_diff_m=float(np.median(diff_m)), within_5cm=float(np.mean(diff_m < AGREE_TOL_M)),
        exact_pixels=int(exact.sum()), exact_within_5cm=float(np.mean(diff_m[exact] < AGREE_TOL_M)),
        exact_median_abs_diff_m=float(np.median(diff_m[exact])), exact_outside_5cm=int(off.sum()),
        exact_outside_5cm_culling=int(off_culling.sum()), exact_outside_5cm_geometry=int(off_geometry.sum()),
        brute_exact_within_5cm=float(np.mean(geometry_m[exact] < AGREE_TOL_M)),
        culling_max_abs_diff_m=float(culling_m.max()), culling_pixels_over_5cm=int((culling_m >= AGREE_TOL_M).sum()),
        culling_frames=int(np.any(culling_m >= AGREE_TOL_M, axis=(1, 2)).sum()),
        phantom_cable_pixels=int(phantom.sum()), phantom_cable_frames=int(np.any(phantom, axis=(1, 2)).sum()),
        by_our_hit=by_hit,
        worst_culling=records(off_culling, culling_m), worst_geometry=records(off_geometry, geometry_m),
        phantom_cables=records(phantom, -ours_m))  # nearest phantoms first


def bench_pybullet(world: World, camera: CameraModel, pose_pool: tuple[np.ndarray, np.ndarray], min_s: float,
                   repeats: int, threads: int, n_worst: int) -> dict | None:
    """pybullet frames/s at batch 64 (end to end and cast only) and agreement with ours; None without pybullet."""
    try:
        import pybullet as pb
    except ImportError:
        print("pybullet is not installed: pip install -e '.[bench]'  (pybullet figures reported as null)")
        return None
    client = pb.connect(pb.DIRECT)
    try:
        lut = build_pybullet_scene(pb, client, world)
        # pybullet 3.2.7 silently drops the last ray of a batch of exactly MAX_RAY_INTERSECTION_BATCH_SIZE
        # (16,384 in, 16,383 out) and raises above it, so stay one below.
        chunk = int(getattr(pb, "MAX_RAY_INTERSECTION_BATCH_SIZE", 16384)) - 1
        pos_pool, yaw_pool = pose_pool
        n_sets = max(len(yaw_pool) // PEER_BATCH, 1)

        def run_once(i: int) -> None:
            j = (i % n_sets) * PEER_BATCH
            pybullet_depth(pb, client, lut, pos_pool[j:j + PEER_BATCH], yaw_pool[j:j + PEER_BATCH], camera, chunk,
                           threads)

        run_once(0)
        fps_end_to_end = best_rate(run_once, PEER_BATCH, min_s, repeats)

        pos, yaw = pos_pool[:PEER_BATCH], yaw_pool[:PEER_BATCH]
        start, end = camera_rays(pos, yaw, camera)
        chunks = [(start[k:k + chunk], end[k:k + chunk]) for k in range(0, len(start), chunk)]

        def cast_once(_: int) -> None:
            for s, e in chunks:
                pb.rayTestBatch(s, e, numThreads=threads, physicsClientId=client)

        fps_cast_only = best_rate(cast_once, PEER_BATCH, min_s, repeats)

        peer_m, peer_idx = pybullet_depth(pb, client, lut, pos, yaw, camera, chunk, threads)
        ours_m = render_depth(world, pos, yaw, camera)  # no noise
        brute_m, brute_idx = brute_force_depth(world, pos, yaw, camera)
        agree = agreement(world, camera, ours_m, brute_m, brute_idx, peer_m, peer_idx, pos, yaw, n_worst)
        return dict(fps=fps_end_to_end, fps_cast_only=fps_cast_only, chunk=chunk, rays=int(start.shape[0]),
                    version=pb.getAPIVersion(physicsClientId=client), **agree)
    finally:
        pb.disconnect(physicsClientId=client)


# ---------------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------------


def _fmt_rate(x: float) -> str:
    return f"{x:12,.0f}"


def _print_pixel(tag: str, rec: dict) -> None:
    print(f"{tag:<14s} cam {rec['camera']:2d} pos_ned {rec['pos_ned']} yaw {rec['yaw_rad']:+.5f} rad pixel "
          f"(r={rec['row']}, c={rec['col']}): render_depth {rec['ours_m']:.4f} m, brute force {rec['brute_m']:.4f} m "
          f"({rec['brute_hit']}), pybullet {rec['pybullet_m']:.4f} m ({rec['pybullet_hit']})")


def print_peer(peer: dict, threads: int) -> None:
    print(f"pybullet fps   b={PEER_BATCH:<4d} {_fmt_rate(peer['fps'])} frames/s  (end to end: rays built, "
          f"{peer['rays']:,} rays in chunks of {peer['chunk']:,}, numThreads={threads}, depth parsed)")
    print(f"pybullet fps   b={PEER_BATCH:<4d} {_fmt_rate(peer['fps_cast_only'])} frames/s  (rayTestBatch calls only)")
    print(f"agreement      all pixels: median |ours - pybullet| {peer['median_abs_diff_m']:.4f} m, "
          f"{100 * peer['within_5cm']:.2f} % within 5 cm (ground included; pybullet ellipsoids are spheres of the "
          f"mean radius; our cables are widened to {CABLE_WIDEN_PX} px, pybullet's are not)")
    print(f"agreement      exact primitives (no ellipsoid/capsule hit on either side): {peer['exact_pixels']:,} px, "
          f"median {peer['exact_median_abs_diff_m']:.5f} m, {100 * peer['exact_within_5cm']:.3f} % within 5 cm; "
          f"{peer['exact_outside_5cm']} outside = {peer['exact_outside_5cm_culling']} from render_depth's culling + "
          f"{peer['exact_outside_5cm_geometry']} from the geometry (brute force vs pybullet: "
          f"{100 * peer['brute_exact_within_5cm']:.3f} % within 5 cm)")
    for name, s in peer["by_our_hit"].items():
        print(f"agreement      nearest hit {name:<9s} {s['pixels']:7,d} px, {100 * s['within_5cm']:6.2f} % within 5 cm")
    print(f"culling check  render_depth vs brute force (same ray_hit, every primitive, every pixel): "
          f"{peer['culling_pixels_over_5cm']} px over 5 cm in {peer['culling_frames']} of {PEER_BATCH} frames, "
          f"max {peer['culling_max_abs_diff_m']:.3f} m")
    for rec in peer["worst_culling"]:
        _print_pixel("  culled", rec)
    for rec in peer["worst_geometry"]:
        _print_pixel("  geometry", rec)
    print(f"cable check    render_depth pixels hit by a capsule farther than 2x its widened radius + 5 cm from "
          f"the cable: {peer['phantom_cable_pixels']} px in {peer['phantom_cable_frames']} of {PEER_BATCH} frames")
    for rec in peer["phantom_cables"]:
        _print_pixel("  phantom", rec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="short timings for a smoke run (~10 s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the camera poses and the actions")
    parser.add_argument("--worst", type=int, default=4, help="how many pixels of each kind of disagreement to list")
    parser.add_argument("--osm", type=Path, default=REPO_ROOT / "bench/places/validation/krems-ost.osm.gz",
                        help="the real place of figure 6 (an OpenStreetMap extract; default %(default)s)")
    args = parser.parse_args()
    min_s, repeats = (0.15, 2) if args.quick else (1.0, 3)
    threads = numba.get_num_threads()

    load = LoadMeter()
    world = load_world("neighborhood")
    camera = CameraModel()
    pose_pool = random_poses(world, POSE_POOL, np.random.default_rng(args.seed))
    print(f"world {world.name}: {world.size} primitives "
          f"({', '.join(f'{np.sum(world.kind == k)} {n}' for k, n in enumerate(KIND_NAMES))}); "
          f"camera {camera.band_rows}x{camera.width}, range {camera.max_range_m:g} m; numba threads {threads}; "
          f"{'quick' if args.quick else 'full'} run (best of {repeats} x >= {min_s:g} s)")

    result: dict = {"threads": threads, "quick": bool(args.quick)}
    for batch in DEPTH_BATCHES:
        fps = bench_depth(world, camera, batch, pose_pool, min_s, repeats)
        result[f"depth_fps_b{batch}"] = fps
        print(f"depth fps      b={batch:<4d} {_fmt_rate(fps)} frames/s")

    built_up = buildings_world(BUILDINGS, args.seed)
    fps = bench_depth(built_up, camera, 64, random_poses(built_up, POSE_POOL, np.random.default_rng(args.seed)),
                      min_s, repeats)
    result.update(depth_fps_b64_buildings=fps, buildings=BUILDINGS, buildings_primitives=built_up.size,
                  depth_fps_b64_buildings_vs_builtin=fps / result["depth_fps_b64"])
    print(f"depth fps      b=64   {_fmt_rate(fps)} frames/s  ({BUILDINGS} L/U-shaped buildings, {built_up.size} "
          f"triangular prisms; {fps / result['depth_fps_b64']:.2f} x the built-in world's)")

    place = load_world(f"osm:{args.osm}")
    fps = bench_depth(place, camera, 64, random_poses(place, POSE_POOL, np.random.default_rng(args.seed),
                                                      world_bounds(place)), min_s, repeats)
    result.update(depth_fps_b64_osm=fps, osm=str(args.osm), osm_primitives=place.size,
                  depth_fps_b64_osm_vs_builtin=fps / result["depth_fps_b64"])
    print(f"depth fps      b=64   {_fmt_rate(fps)} frames/s  (real place {Path(args.osm).name}: "
          f"{len(place.spec.buildings)} buildings, {place.size} primitives; {fps / result['depth_fps_b64']:.2f} x "
          "the built-in world's)")

    for key, n, state in (("env_sps_b1", 1, "jnn3d"), ("env_sps_b64", 64, "jnn3d"), ("env_sps_b64_cnn", 64, "cnn")):
        sps = bench_env(n, state, min_s, repeats, seed=args.seed)
        result[key] = sps
        print(f"env steps/s    N={n:<4d} {_fmt_rate(sps)} vehicle steps/s  ({state}; {sps / n:,.1f} vector steps/s)")

    peer = bench_pybullet(world, camera, pose_pool, min_s, repeats, threads, args.worst)
    keys = ("pybullet_depth_fps", "pybullet_cast_only_fps", "ratio_vs_pybullet", "ratio_vs_pybullet_cast_only",
            "pybullet_within_5cm", "pybullet_median_abs_diff_m", "pybullet_exact_within_5cm",
            "pybullet_exact_outside_5cm", "culling_pixels_over_5cm", "phantom_cable_pixels", "pybullet_api_version")
    result.update(dict.fromkeys(keys))
    if peer is not None:
        print_peer(peer, threads)
        ours_fps = result[f"depth_fps_b{PEER_BATCH}"]
        result.update(pybullet_depth_fps=peer["fps"], pybullet_cast_only_fps=peer["fps_cast_only"],
                      ratio_vs_pybullet=ours_fps / peer["fps"],
                      ratio_vs_pybullet_cast_only=ours_fps / peer["fps_cast_only"],
                      pybullet_within_5cm=peer["within_5cm"], pybullet_median_abs_diff_m=peer["median_abs_diff_m"],
                      pybullet_exact_within_5cm=peer["exact_within_5cm"],
                      pybullet_exact_outside_5cm=peer["exact_outside_5cm"],
                      culling_pixels_over_5cm=peer["culling_pixels_over_5cm"],
                      phantom_cable_pixels=peer["phantom_cable_pixels"], pybullet_api_version=peer["version"],
                      pybullet_note="ellipsoids approximated by spheres of mean radius; cables not widened")
    ratios = [(f"ours/pybullet depth fps b={PEER_BATCH}, end to end", result["ratio_vs_pybullet"]),
              (f"ours/pybullet depth fps b={PEER_BATCH}, cast only", result["ratio_vs_pybullet_cast_only"]),
              ("depth fps b=256 / b=1", result["depth_fps_b256"] / result["depth_fps_b1"]),
              (f"depth fps b=64, {BUILDINGS} buildings / built-in world", result["depth_fps_b64_buildings_vs_builtin"]),
              ("depth fps b=64, real place / built-in world", result["depth_fps_b64_osm_vs_builtin"]),
              ("env steps/s N=64 / N=1 (jnn3d)", result["env_sps_b64"] / result["env_sps_b1"]),
              ("env steps/s jnn3d / cnn (N=64)", result["env_sps_b64"] / result["env_sps_b64_cnn"])]
    for name, ratio in ratios:
        if ratio is not None:
            print(f"ratio          {name:<42s} {ratio:9.1f} x")
    wall_s = load.report(result)
    result.update(wall_s=round(wall_s, 1), numba_version=numba.__version__, numpy_version=np.__version__,
                  python=platform.python_version())
    print(json.dumps(result))


if __name__ == "__main__":
    main()
