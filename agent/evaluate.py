"""The paper's test protocol: ``python -m agent.evaluate --model runs/NAME/best.pt --mission missions/D2.yaml --episodes 100 --seed 0``.

Greedy actions, ``--episodes`` test episodes run batched (vehicle i seeded ``seed + i``, one
episode each). Prints the paper's row -- success %, mean return, [max, min], outcome counts, mean
return as a share of the best possible return -- and writes into ``--out`` (default: next to the
model) ``eval_<model>_<mission>.json``, the per-episode scatter plot (green success, red failure,
yellow timeout) and the trajectories over the map.
"""  # noqa: E501 -- line 1 is the --help description (__doc__.splitlines()[0])

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agent.checkpoint import atomic_write
from agent.evaluation import evaluate, evaluate_over_mavlink, row, write_outputs
from agent.navigator import add_flag as add_navigation_flag
from agent.navigator import as_record as navigation_record
from agent.navigator import navigation_for
from agent.network_file import load_network
from agent.shield import add_flag, as_record, shield_for
from sim.config import ConfigError
from sim.mission import CAMERA_MODELS, load_sensors, with_camera, with_sensors
from sim.mission_loader import resolve_mission


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agent.evaluate", description=__doc__.splitlines()[0])
    parser.add_argument("--model", required=True, help="network file: a torch model (.pt) or its ONNX export "
                                                            "(.onnx, agent.export; run by ONNX Runtime)")
    parser.add_argument("--mission", default="missions/D1.yaml")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="output folder (default: the model's folder)")
    parser.add_argument("--over-mavlink", action="store_true",
                        help="fly the episodes through sitl_bridge over MAVLink (agent.fly's path) instead of "
                             "in-process")
    parser.add_argument("--batch", type=int, default=10, help="--over-mavlink: vehicles per bridge (default 10)")
    parser.add_argument("--camera", choices=("stream", "virtual"), default="stream",
                        help="--over-mavlink: the bridge's depth stream, or each agent's own rendering from the "
                             "mission's world at the pose its autopilot reports (as against a real PX4)")
    parser.add_argument("--camera-model", choices=CAMERA_MODELS, default=None,
                        help="override the missions' depth camera: raycast (exact) or stereo (a rendered pair matched "
                             "by StereoSGBM, sim.stereo); results get a _stereo suffix")
    parser.add_argument("--sensors", metavar="FILE", default=None,
                        help="a YAML overlay with camera: and/or gnss: blocks (as in a mission) to fly every mission "
                             "with, e.g. stereo depth and a GNSS error; results get the file's name as a suffix")
    parser.add_argument("--suite", metavar="FAMILY:A-B",
                        help="the held-out suite instead of --mission: generated worlds A to B of FAMILY procedural "
                             "(one street plan) or town (plans drawn too), or real places (osm:EXTRACT or "
                             "osm:FOLDER, sim.osm), none in the model's training pool; "
                             "--addresses-per-world each, drawn with --seed; writes "
                             "OUT/suite.json and a map per world (agent.suite). --mission then gives the rules alone")
    parser.add_argument("--first", type=int, default=None, metavar="N",
                        help="--suite: fly only its first N episodes (the same tasks and seeds as in the whole suite: "
                             "e.g. the first 20 over MAVLink beside the in-process run)")
    add_flag(parser)
    add_navigation_flag(parser)
    parser.add_argument("--addresses-per-world", type=int, default=4, metavar="K")
    parser.add_argument("--distance", type=float, nargs=2, metavar=("MIN_M", "MAX_M"),
                        help="--suite: start-to-address distances (default: the task pool's, 20 150)")
    args = parser.parse_args(argv)
    if args.suite:
        return suite_main(args)
    try:
        net, meta = load_network(args.model)
        mission = with_camera(with_sensors(resolve_mission(args.mission), sensors_of(args)), args.camera_model)
        shield = shield_for(meta.task, args.collision_prevention)
        navigation = navigation_for(meta.task, args.navigation, mission.camera.model)
        if args.over_mavlink:
            result = evaluate_over_mavlink(net, meta, mission, args.episodes, args.seed, args.batch,
                                           virtual_camera=args.camera == "virtual", prevention=shield,
                                           navigation=navigation)
        else:
            result = evaluate(net, meta, mission, args.episodes, args.seed, prevention=shield, navigation=navigation)
        path = write_outputs(result, Path(args.model), Path(args.out or Path(args.model).parent), mission,
                             suffix=("_mavlink" if args.over_mavlink else "") + camera_suffix(args))
    except (ConfigError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(row(result, f"{meta.task.state} {Path(args.model).stem}{' MAVLink' if args.over_mavlink else ''}"))
    print(f"wrote {path}")
    return 0


def camera_suffix(args) -> str:
    """The results' name suffix of a sensor overlay (``_FILESTEM``), of a camera other than the ray-cast one
    (``_stereo``) and of an ONNX export (``_onnx``: beside the torch model's own results, not over them)."""
    overlay = f"_{Path(args.sensors).stem}" if args.sensors else ""
    onnx = "_onnx" if Path(args.model).suffix.lower() == ".onnx" else ""
    return overlay + (f"_{args.camera_model}" if args.camera_model not in (None, "raycast") else "") + onnx


def sensors_of(args):
    """``--sensors`` loaded (``sim.mission.load_sensors``), or None."""
    return load_sensors(args.sensors) if args.sensors else None


def suite_main(args) -> int:
    """``--suite``: the held-out suite's episodes, its record and its maps."""
    from agent import suite
    try:
        net, meta = load_network(args.model)
        worlds = suite.parse_worlds(args.suite, "suite")
        suite.check_held_out(worlds, meta, args.model)
        base = with_camera(with_sensors(resolve_mission(args.mission), sensors_of(args)), args.camera_model)
        tasks = suite.suite_tasks(base, worlds, args.addresses_per_world, args.seed,
                                  tuple(args.distance) if args.distance else suite.DEFAULT_DISTANCE_M)
        if args.first is not None:
            if args.first < 1:
                raise ConfigError("first", f"must be >= 1 (got {args.first})")
            tasks = tasks[:args.first]
        shield = shield_for(meta.task, args.collision_prevention)
        navigation = navigation_for(meta.task, args.navigation, base.camera.model)
        result, paths = suite.run_suite(net, meta, tasks, args.seed, args.over_mavlink, args.camera == "virtual",
                                        prevention=shield, navigation=navigation)
        record = {"model": str(args.model), "suite": args.suite, "addresses_per_world": args.addresses_per_world,
                  "first": args.first,
                  "seed": args.seed, "rules": base.name, "over_mavlink": args.over_mavlink,
                  "camera": base.camera.model, "collision_prevention": as_record(shield),
                  "navigation": navigation_record(navigation),
                  **suite.suite_result(tasks, result, paths, args.seed)}
        if args.over_mavlink:
            for row_, reason in zip(record["rows"], result["reasons"]):
                row_["reason"] = reason
        name = args.suite.replace(":", "_").replace("/", "_").replace(",", "+")
        out = Path(args.out or Path(args.model).parent / f"suite_{name}{camera_suffix(args)}")
        out.mkdir(parents=True, exist_ok=True)
        path = atomic_write(out / "suite.json", lambda tmp: Path(tmp).write_text(json.dumps(record, indent=1)))
        suite.world_plots(tasks, paths, result["outcome_per_episode"], out,
                          f"{meta.task.state} {Path(args.model).stem}")
    except (ConfigError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    o = record["outcomes"]
    print(f"{meta.task.state} {Path(args.model).stem} on {args.suite} x {args.addresses_per_world} addresses"
          f"{' over MAVLink' if args.over_mavlink else ''}: success {100 * record['success_rate']:.1f} % "
          f"({record['episodes']} episodes), SPL {record['spl']:.3f}, mean return {record['mean_return']:.2f}; "
          f"success {o['success']} collision {o['collision']} geofence {o['geofence']} timeout {o['timeout']}")
    print(f"wrote {path} and {len(record['worlds'])} maps")
    return 0


if __name__ == "__main__":
    sys.exit(main())
