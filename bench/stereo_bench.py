"""Stereo depth benchmark: accuracy against the ray-cast truth, and speed beside the ray-cast camera.

What it measures (``sim.stereo``: a rendered rectified pair matched by OpenCV's StereoSGBM, pooled to the
agent's 100 x 20 band; numba limited to 2 threads, OpenCV to 2):

1. Accuracy, from ``--views`` street points of the built-in neighbourhood and of procedural worlds
   above the generalist's training pool (seeds 10000 on), at the cruise altitude, headings drawn with
   ``--seed``: per range bin of the ray-cast band (the truth), the median and 90th-percentile relative
   error of the stereo band, and the fraction of its pixels that read the camera's range though the truth
   is nearer (holes, or a match beyond the range); the same for the full-resolution pair (its holes are
   NaN); and of the pixels whose truth holds nothing within range, the share that read something (phantoms).
   Also for the 5 cm baseline beside the default 9.5 cm, as the choice of baseline rests on it, without the
   texture check (``StereoModel.texture_threshold`` 0), and for ``sim.stereo_fit`` (the training camera
   fitted to these figures) on the same views.
2. Speed: frames/s of ``render_stereo_depth`` (pair rendering, matching, pooling, each timed) and of
   ``render_depth`` at batch 1 and 64 in the same run, and their ratio; ``stereo_fit``'s beside them.

Run:  python bench/stereo_bench.py           (about a minute on 2 free cores)
      python bench/stereo_bench.py --quick   (a smoke run)
Writes results/stereo/bench.json (atomically) and a picture of a stereo band beside the exact one
(results/stereo/band.png). The last stdout line is the JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
from dataclasses import asdict, replace
from pathlib import Path

import numba

numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from machine import LoadMeter, best_rate  # noqa: E402  (bench/machine.py, next to this script)
from record import write_record  # noqa: E402

from sim.camera import CameraModel, frame_keys, render_depth  # noqa: E402
from sim.depth import sense_depth  # noqa: E402
from sim.mission import Camera  # noqa: E402
from sim.mission_loader import resolve_mission  # noqa: E402
from sim.stereo import StereoModel, band_from_pair_depth, match_depth, render_pair  # noqa: E402
from sim.tasks import based_in, street_starts, world_bounds  # noqa: E402
from sim.world_loader import load_mission_world  # noqa: E402

cv2.setNumThreads(2)
REPO_ROOT = Path(__file__).resolve().parent.parent
REPEATS = 3
"""Each speed is the best of this many timings."""
BINS_M = ((0.0, 2.0), (2.0, 5.0), (5.0, 10.0), (10.0, 15.0), (15.0, 20.0))


def views(worlds: list[str], per_world: int, seed: int):
    """[(world, pos (K, 3), yaw (K,))]: street points clear at the cruise altitude, headings uniform."""
    base = resolve_mission("missions/D1.yaml")
    rng = np.random.default_rng(seed)
    out = []
    for ref in worlds:
        mission = base if ref == "neighborhood" else based_in(base, ref)
        world = load_mission_world(mission)
        starts = street_starts(world, mission.cruise_alt_m, world_bounds(world))
        pick = rng.choice(len(starts), min(per_world, len(starts)), replace=False)
        pos = np.c_[starts[pick], np.full(len(pick), -mission.cruise_alt_m)]
        out.append((ref, world, pos, rng.uniform(-np.pi, np.pi, len(pick))))
    return out


def errors_by_bin(measured: np.ndarray, truth: np.ndarray, far_m: float) -> list[dict]:
    rows = []
    for lo, hi in BINS_M:
        sel = (truth >= lo) & (truth < hi) & (truth > 0.0)
        if not sel.any():
            continue
        m, t = measured[sel], truth[sel]
        seen = np.isfinite(m) & (m < far_m)
        err = np.abs(m[seen] - t[seen]) / t[seen]
        rows.append({"range_m": [lo, hi], "pixels": int(sel.sum()), "hole_fraction": round(1.0 - seen.mean(), 4),
                     "median_rel_error": round(float(np.median(err)), 4) if err.size else None,
                     "p90_rel_error": round(float(np.percentile(err, 90)), 4) if err.size else None})
    return rows


def within_10m(band: np.ndarray, truth: np.ndarray) -> dict:
    """Median and 90th-percentile relative error of ``band`` where the truth lies within 10 m."""
    within = (truth < 10.0) & (truth > 0.0)
    err = np.abs(band[within] - truth[within]) / truth[within]
    return {"median_rel_error": round(float(np.median(err)), 4),
            "p90_rel_error": round(float(np.percentile(err, 90)), 4),
            "pixels": int(within.sum())}


def phantoms(band: np.ndarray, truth: np.ndarray, far_m: float) -> dict:
    """Of the band's pixels that see nothing within range (the truth reads ``far_m``), the share that read
    something, and something nearer than 10 m: returns that are not there."""
    empty = truth >= far_m
    return {"pixels": int(empty.sum()), "read_near": round(float((band[empty] < far_m).mean()), 4),
            "read_within_10m": round(float((band[empty] < 10.0).mean()), 4)}


def accuracy(scenes, camera: CameraModel, stereo: StereoModel) -> dict:
    bands, truths, pair_depths, pair_truths = [], [], [], []
    for _, world, pos, yaw in scenes:
        left, right, pair_truth = render_pair(world, pos, yaw, camera, stereo)
        depth = match_depth(left, right, stereo.focal_px(camera), stereo)
        bands.append(band_from_pair_depth(depth, stereo.upsample, stereo.num_disparities, camera.max_range_m))
        truths.append(render_depth(world, pos, yaw, camera))
        m = stereo.num_disparities
        pair_depths.append(depth[:, :, m:-m])
        pair_truths.append(pair_truth[:, :, m:-m])
    band, truth = np.concatenate(bands), np.concatenate(truths)
    return {"stereo": asdict(stereo), "band": errors_by_bin(band, truth, camera.max_range_m),
            "band_within_10m": within_10m(band, truth), "phantoms": phantoms(band, truth, camera.max_range_m),
            "pair": errors_by_bin(np.concatenate(pair_depths), np.concatenate(pair_truths), camera.max_range_m)}


def accuracy_fit(scenes, camera: CameraModel, stereo: StereoModel, seed: int) -> dict:
    """The same figures for ``sim.stereo_fit`` (the training camera fitted to SGBM's band) on the same views."""
    bands, truths = [], []
    for k, (_, world, pos, yaw) in enumerate(scenes):
        truth = render_depth(world, pos, yaw, camera)
        keys = frame_keys(np.full(len(pos), seed, dtype=np.uint64), np.arange(len(pos), dtype=np.uint64) + 1000 * k)
        bands.append(sense_depth(world, pos, yaw, camera, Camera("stereo_fit", stereo.baseline_m), keys))
        truths.append(truth)
    band, truth = np.concatenate(bands), np.concatenate(truths)
    return {"stereo": {"model": "stereo_fit", "baseline_m": stereo.baseline_m},
            "band": errors_by_bin(band, truth, camera.max_range_m), "band_within_10m": within_10m(band, truth)}


def speed(world, camera: CameraModel, stereo: StereoModel, batch: int, min_s: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    pos = np.c_[rng.uniform(0, 150, batch), rng.uniform(-60, 10, batch), np.full(batch, -5.0)]
    yaw = rng.uniform(-np.pi, np.pi, batch)
    left, right, _ = render_pair(world, pos, yaw, camera, stereo)
    depth = match_depth(left, right, stereo.focal_px(camera), stereo)
    ray = best_rate(lambda _: render_depth(world, pos, yaw, camera), batch, min_s, REPEATS)
    keys = np.arange(batch, dtype=np.uint64)
    fit = best_rate(lambda _: sense_depth(world, pos, yaw, camera, Camera("stereo_fit", stereo.baseline_m), keys),
                    batch, min_s, REPEATS)
    pair = best_rate(lambda _: render_pair(world, pos, yaw, camera, stereo), batch, min_s, REPEATS)
    match = best_rate(lambda _: match_depth(left, right, stereo.focal_px(camera), stereo), batch, min_s, REPEATS)
    pool = best_rate(lambda _: band_from_pair_depth(depth, stereo.upsample, stereo.num_disparities,
                                                    camera.max_range_m), batch, min_s, REPEATS)
    total = 1.0 / (1.0 / pair + 1.0 / match + 1.0 / pool)
    print(f"speed batch {batch:3d}  ray-cast {ray:8.0f} frames/s   stereo {total:6.1f} frames/s (pair {pair:.1f}, "
          f"match {match:.1f}, pool {pool:.0f})   ray-cast / stereo {ray / total:.0f}x   "
          f"stereo_fit {fit:8.0f} frames/s")
    return {"batch": batch, "raycast_fps": round(ray, 1), "stereo_fps": round(total, 2),
            "pair_render_fps": round(pair, 2),
            "match_fps": round(match, 2), "pool_fps": round(pool, 1), "raycast_over_stereo": round(ray / total, 1),
            "stereo_fit_fps": round(fit, 1)}


def picture(world, camera: CameraModel, stereo: StereoModel, path: Path) -> None:
    """The exact band above the stereo band (and the left image of the pair), one street view of D1."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    mission = resolve_mission("missions/D1.yaml")
    pos, yaw = np.array([[20.0, -15.0, -mission.cruise_alt_m]]), np.array([0.0])
    left, right, _ = render_pair(world, pos, yaw, camera, stereo)
    depth = match_depth(left, right, stereo.focal_px(camera), stereo)
    band = band_from_pair_depth(depth, stereo.upsample, stereo.num_disparities, camera.max_range_m)
    truth = render_depth(world, pos, yaw, camera)
    fig, axes = plt.subplots(3, 1, figsize=(8, 5.5))
    m = stereo.num_disparities
    axes[0].imshow(left[0][:, m:-m], cmap="gray")
    axes[0].set_title("left image of the pair (600 x 120, textured)")
    for ax, img, title in ((axes[1], truth[0], "ray-cast depth band (exact), m"),
                           (axes[2], band[0], "stereo depth band (SGBM, pooled), m")):
        im = ax.imshow(img, cmap="viridis", vmin=0, vmax=camera.max_range_m, aspect="auto")
        ax.set_title(title)
        fig.colorbar(im, ax=ax, fraction=0.03)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--views", type=int, default=48, help="street views per world (default %(default)s)")
    p.add_argument("--worlds", default="neighborhood,procedural:10000,procedural:10001,town:10000",
                   help="comma-separated worlds (default %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="a smoke run: few views, short timings")
    p.add_argument("--out", default=str(REPO_ROOT / "results" / "stereo"))
    args = p.parse_args()
    meter = LoadMeter()
    camera, stereo = CameraModel(), StereoModel()
    per_world = 6 if args.quick else args.views
    scenes = views(args.worlds.split(","), per_world, args.seed)
    result = {"bench": "stereo", "platform": platform.platform(), "opencv": cv2.__version__,
              "worlds": args.worlds.split(","), "views_per_world": per_world, "seed": args.seed}
    result["accuracy"] = accuracy(scenes, camera, stereo)
    result["accuracy_5cm_baseline"] = accuracy(scenes, camera, replace(stereo, baseline_m=0.05))
    result["accuracy_no_texture_check"] = accuracy(scenes, camera, replace(stereo, texture_threshold=0.0))
    result["accuracy_stereo_fit"] = accuracy_fit(scenes, camera, stereo, args.seed)
    for name in ("accuracy", "accuracy_5cm_baseline", "accuracy_no_texture_check", "accuracy_stereo_fit"):
        a = result[name]
        ghosts = (f"; of what sees nothing {100 * a['phantoms']['read_near']:.1f} % reads something, "
                  f"{100 * a['phantoms']['read_within_10m']:.1f} % within 10 m" if "phantoms" in a else "")
        print(f"{name:26s} baseline {a['stereo']['baseline_m']:.3f} m: within 10 m median "
              f"{a['band_within_10m']['median_rel_error']:.3f}, "
              f"p90 {a['band_within_10m']['p90_rel_error']:.3f}{ghosts}")
        for row in a["band"]:
            print(f"   band {row['range_m'][0]:4.0f}-{row['range_m'][1]:<4.0f} m  median {row['median_rel_error']}  "
                  f"p90 {row['p90_rel_error']}  holes {row['hole_fraction']:.3f}  ({row['pixels']} px)")
    world = scenes[0][1]
    min_s = 0.2 if args.quick else 1.0
    result["speed"] = [speed(world, camera, stereo, batch, min_s, args.seed) for batch in (1, 64)]
    out = Path(args.out)
    picture(world, camera, stereo, out / "band.png")
    result["wall_s"] = round(meter.report(result), 1)
    write_record(out / ("bench_quick.json" if args.quick else "bench.json"), result, indent=1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
