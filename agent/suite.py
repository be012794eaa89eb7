"""The held-out suite: a model's deliveries in generated worlds it never trained in, with SPL.

``python -m agent.evaluate --model M --suite FAMILY:A-B --addresses-per-world K --seed S --out DIR``, FAMILY
``procedural`` (one street plan) or ``town`` (plans drawn from the seed too, ``sim.towngen``).
For each world seed w of A..B, a generator seeded (S, w) draws K distinct addresses of the world, each
with a start on its streets (clear at the cruise altitude, ``sim.tasks``) between ``distance_m`` of it,
and a heading: so a world's episodes do not depend on which other worlds the suite holds, and a user
picks the worlds and the addresses by A, B, K and S. The rules (step, cruise altitude, goal radius,
time limit, noise) are the base mission's, D1's by default. A world seed in the model's training pool
(its config's ``tasks.worlds``, of the same family) or among those its checkpoint was chosen on
(``validation.worlds``) is refused, named.

Episode j (worlds in order, then addresses) is seeded ``S + j`` and flown greedily, in-process or
over MAVLink. Its SPL term (Anderson et al. 2018) is ``S_j * l_j / max(p_j, l_j)``: ``S_j`` success,
``p_j`` the horizontal length flown, ``l_j`` the shortest collision-free path at the cruise altitude
(``sim.planner``: A* on a 0.5 m grid, obstacles inflated by the drone's radius, pulled taut) from the
start to the destination, less the goal radius (the episode succeeds on entering it).
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from agent.checkpoint import ModelMeta
from agent.evaluation import evaluate, summarize
from sim.config import ConfigError
from sim.mission import Mission
from sim.planner import occupancy, shortest_path
from sim.task import DRONE_RADIUS_M, OUTCOMES
from sim.tasks import (
    TaskPool,
    WorldRange,
    WorldSet,
    pairs_within,
    parse_worlds,
    place_name,
    pool_world,
    task_mission,
    world_key,
)
from sim.world_loader import osm_ref

DEFAULT_DISTANCE_M = TaskPool().distance_m


def tuned_on(meta: ModelMeta) -> list[tuple[str, WorldSet]]:
    """The worlds a model was trained or chosen on: ("training pool", its ``tasks.worlds``) and ("validation
    worlds", its ``validation.worlds``), those it has."""
    config = meta.config if isinstance(meta.config, dict) else {}
    found = []
    for what, key in (("training pool", "tasks"), ("validation worlds", "validation")):
        if config.get(key):
            found.append((what, parse_worlds(config[key]["worlds"], f"{key}.worlds")))
    return found


def check_held_out(worlds: WorldSet, meta: ModelMeta, model: str = "the model") -> None:
    """ConfigError (field ``suite``) if a world of the suite is in the model's training pool or among the worlds
    its checkpoint was chosen on."""
    for what, pool in tuned_on(meta):
        seen = worlds.overlap(pool)
        if seen:
            family = seen[0].split(":")[0]
            last = pool.last_seed(family)
            after = "other extracts" if last is None else WorldRange(family, last + 1, last + len(worlds))
            raise ConfigError("suite", f"world {seen[0]} is in {model}'s {what} {pool} ({len(seen)} of the suite's "
                                       f"{len(worlds)} worlds are): a held-out suite takes worlds outside it, "
                                       f"e.g. {after}")


def suite_tasks(base: Mission, worlds: WorldSet | WorldRange, addresses_per_world: int, seed: int,
                distance_m: tuple[float, float] = DEFAULT_DISTANCE_M, fence_margin_m: float = TaskPool().fence_margin_m
                ) -> list[Mission]:
    """The suite's missions, worlds in order, ``addresses_per_world`` each (module docstring)."""
    if addresses_per_world < 1:
        raise ConfigError("addresses_per_world", f"must be >= 1 (got {addresses_per_world})")
    lo, hi = distance_m
    tasks = []
    for ref in worlds.refs:
        rng = np.random.default_rng([seed, world_key(ref)])
        pw = pool_world(ref, base.cruise_alt_m)
        ok = pairs_within(pw, base, distance_m)
        reachable = np.flatnonzero(ok.any(axis=0))
        if len(reachable) < addresses_per_world:
            raise ConfigError("addresses_per_world", f"world {ref} has {len(reachable)} addresses with a start "
                                                     f"{lo:g}-{hi:g} m away, fewer than {addresses_per_world}")
        for k in rng.choice(reachable, size=addresses_per_world, replace=False):
            starts = np.flatnonzero(ok[:, k])
            s = starts[int(rng.integers(len(starts)))]
            yaw_deg = float(rng.uniform(-180.0, 180.0))
            tasks.append(task_mission(base, ref, pw, pw.starts_ne[s], yaw_deg, pw.addresses[int(k)], fence_margin_m))
    return tasks


def shortest_path_m(task: Mission) -> float:
    """``l``: the shortest collision-free path at the cruise altitude from the task's start to within its goal
    radius of the destination, metres (``sim.planner``)."""
    f = task.geofence
    grid = occupancy(pool_world(task.world, task.cruise_alt_m).world, task.cruise_alt_m,
                     (f.north_min_m, f.east_min_m, f.north_max_m, f.east_max_m), DRONE_RADIUS_M)
    path = shortest_path(grid, (task.start.north_m, task.start.east_m),
                         (task.destination.north_m, task.destination.east_m))
    return max(path.length_m - task.goal_radius_m, 0.0)


def path_length_m(path_ned: np.ndarray) -> float:
    """``p``: the horizontal length of a flown path (K, 3) NED, metres."""
    p = np.asarray(path_ned, float).reshape(-1, 3)
    return float(np.sum(np.hypot(*np.diff(p[:, :2], axis=0).T))) if len(p) > 1 else 0.0


def spl(success, shortest_m, flown_m) -> float:
    """Success weighted by path length: mean of S_i * l_i / max(p_i, l_i) (an episode with l_i = 0 and a
    success counts 1)."""
    s, short, p = (np.asarray(x, float) for x in (success, shortest_m, flown_m))
    if not (s.shape == short.shape == p.shape) or s.size == 0:
        raise ValueError("spl needs one success, shortest and flown length per episode")
    longer = np.maximum(p, short)
    ratio = np.divide(short, longer, out=np.ones_like(short), where=longer > 0.0)
    return float(np.mean(s * ratio))


def suite_result(tasks: list[Mission], result: dict, paths, seed: int) -> dict:
    """The suite's record from an evaluation of its tasks (``agent.evaluation.evaluate`` or ``..._over_mavlink``)
    and the paths flown, episode by episode."""
    outcomes = result["outcome_per_episode"]
    flown = [path_length_m(p) for p in paths]
    shortest = [shortest_path_m(t) for t in tasks]
    success = [o == "success" for o in outcomes]
    rows = [{"episode": j, "seed": seed + j, "world": t.world, "address": t.destination.address,
             "start": {"north_m": t.start.north_m, "east_m": t.start.east_m, "yaw_deg": t.start.yaw_deg},
             "destination": {"north_m": t.destination.north_m, "east_m": t.destination.east_m},
             "outcome": o, "return": round(float(r), 4), "steps": int(n), "path_length_m": round(p, 3),
             "shortest_path_m": round(lg, 3)}
            for j, (t, o, r, n, p, lg) in enumerate(zip(tasks, outcomes, result["returns"], result["steps_per_episode"],
                                                         flown, shortest))]
    for row, hit in zip(rows, result.get("collided_with", ())):
        if hit:
            row["collided_with"] = hit  # what it hit (sim.world.LABELS), in-process
    counts = Counter(outcomes)
    finite = [lg for lg in shortest if math.isfinite(lg)]
    return {"success_rate": counts["success"] / len(tasks),
            "outcomes": {**{k: counts.get(k, 0) for k in OUTCOMES},
                         **{k: v for k, v in counts.items() if k not in OUTCOMES}},
            "collisions_by_what": dict(Counter(r["collided_with"] for r in rows if "collided_with" in r)),
            "mean_return": float(np.mean(result["returns"])),
            "spl": spl(success, shortest, flown), "episodes": len(tasks),
            "worlds": list(dict.fromkeys(t.world for t in tasks)),
            "mean_shortest_path_m": float(np.mean(finite)) if finite else None,
            "rows": rows}


def run_suite(net, meta: ModelMeta, tasks: list[Mission], seed: int, over_mavlink: bool = False,
              virtual_camera: bool = False, progress: bool = True, prevention=None,
              navigation=None) -> tuple[dict, list[np.ndarray]]:
    """Fly the suite's tasks greedily, episode j seeded ``seed + j``: in-process (batched) or over MAVLink
    (one embedded bridge per task, as ``agent.fly`` flies). Returns (the evaluation's result, each episode's
    positions at every agent step and at its end, (K, 3) NED). ``prevention``: the shield over the network
    (``agent.shield.CollisionPrevention``), or None; ``navigation``: the waypoints shown to it
    (``agent.navigator.Navigation``), or None."""
    if not over_mavlink:
        result = evaluate(net, meta, tasks, seed=seed, prevention=prevention, navigation=navigation)
        return result, result["_paths"]
    from tqdm import tqdm

    from agent.flight.embedded import fly_many
    flights = []
    for j, task in enumerate(tqdm(tasks, unit="episode", desc="suite over MAVLink", disable=not progress)):
        flights += fly_many(task, net, meta, seed + j, 1, virtual_camera=virtual_camera, prevention=prevention,
                            navigation=navigation)
    paths = [np.array([d["pos_ned"] for d in f.decisions] + f.path_ned[-1:]).reshape(-1, 3) for f in flights]
    result = summarize(meta, tasks, seed, [f.episode_return for f in flights], [f.outcome for f in flights],
                       [f.steps for f in flights], paths, None)
    result["reasons"] = [f.reason for f in flights]
    return result, paths


def file_name(ref: str) -> str:
    """A world's name as a file name: ``procedural_12``, ``osm_krems`` (a real place by its extract's name)."""
    return f"osm_{place_name(ref)}" if osm_ref(ref) is not None else ref.replace(":", "_")


def world_plots(tasks: list[Mission], paths, outcomes, out_dir: Path, title: str) -> list[Path]:
    """One map per world: its addresses, each episode's start, destination and path, coloured by outcome."""
    from sim.draw import map_figure, save
    from sim.world_loader import load_mission_world
    written = []
    for world in dict.fromkeys(t.world for t in tasks):
        idx = [j for j, t in enumerate(tasks) if t.world == world]
        first = tasks[idx[0]]
        points = {}
        for j in idx:
            t = tasks[j]
            points[f"{j} start"] = (t.start.north_m, t.start.east_m)
            points[f"{j} {t.destination.address}"] = (t.destination.north_m, t.destination.east_m)
        ok = sum(outcomes[j] == "success" for j in idx)
        fig = map_figure(load_mission_world(first), first, points, paths=[paths[j] for j in idx],
                         outcomes=[outcomes[j] for j in idx], title=f"{title}: {world}, {ok}/{len(idx)} delivered")
        written.append(save(fig, out_dir / f"{file_name(world)}.png"))
    return written
