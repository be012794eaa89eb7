"""Draw a mission: ``python -m sim.show --mission missions/D1.yaml --out map.png``.

The top view of the world (obstacles, geofence, its addresses by number, start, the paper's
destinations D1-D3 and the mission's own), optionally a trajectory (CSV with ``north_m,east_m``
columns, e.g. a flight log), and the depth band the camera sees at the start pose.
``--addresses`` lists the world's addresses instead (the names a mission's ``destination: {address:}``
takes). ``--world`` draws (or lists) another world with the mission's rules: a generated one
(``town:SEED``, ``procedural:SEED``) framed by its bounds plus 5 m, the fence a task there would have; a
real place (``osm:FILE``, ``sim.osm``) so too, from its home pad, its map credited to OpenStreetMap.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from sim.addresses import addresses_of
from sim.camera import CameraModel
from sim.config import ConfigError
from sim.depth import sense_depth
from sim.draw import map_figure, save
from sim.mission_loader import resolve_mission
from sim.world_loader import load_mission_world, load_world

PAPER_DESTINATIONS = {"D1": (137.0, -48.0), "D2": (60.0, -15.0), "D3": (137.0, -5.0)}


def read_trajectory(path: str | Path) -> np.ndarray:
    """(T, 2) north, east from a CSV with ``north_m`` and ``east_m`` columns."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or not {"north_m", "east_m"} <= set(rows[0]):
        raise ConfigError("", "expected a CSV with north_m and east_m columns", str(path))
    try:
        return np.array([[float(r["north_m"]), float(r["east_m"])] for r in rows])
    except (TypeError, ValueError) as err:
        raise ConfigError("", f"north_m and east_m must be numbers ({err})", str(path)) from None


def show(mission_path: str, out: str, trajectories: list[str] = (), world_ref: str | None = None) -> Path:
    """Draw the mission map with the start-pose depth image (in ``world_ref`` instead of the mission's world if
    given); returns the written path."""
    mission = resolve_mission(mission_path)
    if world_ref is not None:
        mission = in_world(mission, world_ref)
    world = load_mission_world(mission)
    start_ned = np.array([[mission.start.north_m, mission.start.east_m, -mission.cruise_alt_m]])
    depth = sense_depth(world, start_ned, np.array([math.radians(mission.start.yaw_deg)]),
                        CameraModel(max_range_m=mission.depth_max_m), mission.camera)[0]
    points = {"start": (mission.start.north_m, mission.start.east_m)}
    if world.name == "neighborhood":
        points.update(PAPER_DESTINATIONS)
    if world_ref is None:
        points[mission.name] = (mission.destination.north_m, mission.destination.east_m)
    paths = [read_trajectory(p) for p in trajectories]
    fig = map_figure(world, mission, points, paths=paths, depth=depth, addresses=addresses_of(world))
    return save(fig, out)


def in_world(mission, world_ref: str):
    """``mission``'s rules and start in another world; a generated world's fence is its bounds plus the task pool's
    margin (``sim.tasks``), a file's or the built-in one's is the mission's own."""
    import dataclasses

    from sim.mission import Geofence
    from sim.tasks import TaskPool, based_in, world_bounds
    from sim.world_loader import generated_ref, osm_ref
    if osm_ref(world_ref) is not None:
        return based_in(mission, world_ref)
    mission = dataclasses.replace(mission, world=world_ref)
    if generated_ref(world_ref) is not None:
        n0, e0, n1, e1 = world_bounds(load_world(world_ref))
        m, f = TaskPool().fence_margin_m, mission.geofence
        mission = dataclasses.replace(mission,
                                      geofence=Geofence(n0 - m, n1 + m, e0 - m, e1 + m, f.alt_min_m, f.alt_max_m))
    return mission


def address_lines(mission_path: str, world_ref: str | None = None) -> list[str]:
    """One line per address of the mission's world (or of ``world_ref``): name, north, east."""
    mission = resolve_mission(mission_path)
    world = load_world(world_ref or mission.world)
    lines = [f"{a.name:<24} north {a.north_m:8.2f}  east {a.east_m:8.2f}" for a in addresses_of(world)]
    houses = sum(1 for a in addresses_of(world) if a.house >= 0)
    missing = len(world.spec.houses) - houses
    buildings = len(world.spec.buildings) - (len(addresses_of(world)) - houses)
    return lines + [f"{world.name}: {len(addresses_of(world))} addresses"
                    + (f" ({missing} houses without a clear approach)" if missing else "")
                    + (f" ({buildings} of {len(world.spec.buildings)} buildings without an address or a clear "
                       "approach)" if world.spec.buildings else "")
                    + (f"; map {world.spec.source}" if world.spec.source else "")]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.show", description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="missions/D1.yaml", help="mission YAML (default: %(default)s)")
    parser.add_argument("--out", default="map.png", help="output PNG (default: %(default)s)")
    parser.add_argument("--trajectory", action="append", default=[],
                        help="CSV with north_m,east_m columns (repeatable)")
    parser.add_argument("--addresses", action="store_true", help="list the world's addresses instead of drawing")
    parser.add_argument("--world", default=None,
                        help="another world than the mission's (neighborhood, procedural:SEED, town:SEED, "
                             "osm:EXTRACT, a file)")
    args = parser.parse_args(argv)
    try:
        if args.addresses:
            print("\n".join(address_lines(args.mission, args.world)))
            return 0
        path = show(args.mission, args.out, args.trajectory, args.world)
    except (ConfigError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
