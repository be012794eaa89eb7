"""The paper's test protocol: greedy episodes of a network on a mission (in-process, batched, or over MAVLink through
the bridge), the paper's row from them, and their record (JSON, the episode scatter, the trajectories over the map).
``python -m agent.evaluate`` is its command line."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from agent.checkpoint import ModelMeta, atomic_write
from agent.navigator import Navigation, Navigator, guide, steered
from agent.navigator import as_record as navigation_record
from agent.policy import greedy_actions
from agent.shield import CollisionPrevention, allowed_actions, as_record
from sim.config import to_dict
from sim.dynamics import VelocityLoop
from sim.env import DeliveryVecEnv
from sim.mission_loader import resolve_mission
from sim.task import OUTCOMES, mission_best_return
from sim.world_loader import load_mission_world


def evaluate_over_mavlink(net, meta: ModelMeta, mission, episodes: int = 100, seed: int = 0, batch: int = 10,
                          speed: float = float("inf"), progress: bool = True, virtual_camera: bool = False,
                          prevention: CollisionPrevention | None = None, navigation: Navigation | None = None) -> dict:
    """The same protocol flown through the bridge over MAVLink: ``batch`` vehicles per bridge, episode
    e flown by a vehicle seeded ``seed + e``, each agent as ``agent.fly`` flies (ending at the outcome);
    with ``virtual_camera`` each agent renders its own depth (``agent.fly --camera virtual``); with
    ``prevention`` its shield (``agent.shield``) over the network, with ``navigation`` its navigator
    (``agent.navigator``)."""
    from tqdm import tqdm

    from agent.flight.embedded import fly_many
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1 (got {episodes})")
    flights = []
    bar = tqdm(total=episodes, unit="episode", desc=f"{meta.task.state} on {mission.name} over MAVLink",
               disable=not progress)
    for first in range(0, episodes, batch):
        n = min(batch, episodes - first)
        flights += fly_many(mission, net, meta, seed + first, n, speed, virtual_camera=virtual_camera,
                            prevention=prevention, navigation=navigation)
        bar.update(n)
    bar.close()
    paths = [np.asarray(f.path_ned)[::10] if f.path_ned else np.zeros((1, 3)) for f in flights]
    result = summarize(meta, mission, seed, [f.episode_return for f in flights], [f.outcome for f in flights],
                       [f.steps for f in flights], paths,
                       mission_best_return(mission, meta.task.actions, VelocityLoop()))
    result["over_mavlink"] = True
    result["reasons"] = [f.reason for f in flights]
    result["collision_prevention"] = as_record(prevention)
    result["navigation"] = navigation_record(navigation)
    result["navigated"] = [f.navigated for f in flights]
    return result


def evaluate(net, meta: ModelMeta, mission, episodes: int = 100, seed: int = 0, batch: int = 100,
             prevention: CollisionPrevention | None = None, navigation: Navigation | None = None) -> dict:
    """Run ``episodes`` greedy episodes; returns the result dict (with per-episode lists and paths). ``mission``
    may be a list of missions sharing their rules (``sim.tasks.mission_rules``), one episode each
    (``episodes`` is then their number). ``prevention``: the shield over the network (``agent.shield``), or
    None (the network's greedy action always); ``navigation``: waypoints round what each drone has seen
    (``agent.navigator``), or None (the network sees the goal)."""
    several = isinstance(mission, (list, tuple))
    if several:
        episodes = len(mission)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1 (got {episodes})")
    returns, outcomes, lengths, paths, hits = [], [], [], [], []
    best_possible = None
    for first in range(0, episodes, batch):
        n = min(batch, episodes - first)
        env = DeliveryVecEnv(num_envs=n, mission=list(mission[first:first + n]) if several else mission, task=meta.task)
        best_possible = env.best_possible_return
        obs, info = env.reset(seed=seed + first)
        track = [[p.copy()] for p in info["pos_ned"]]
        done = np.zeros(n, dtype=bool)
        result = [None] * n
        guides = None if navigation is None else [
            Navigator(env.observer.fence_ned[i], env.judge.goal_ned[i], env.camera, navigation, env.missions[i].world)
            for i in range(n)]
        while not done.all():
            allowed = (None if prevention is None else
                       allowed_actions(obs, meta.task, env.camera, env.mission.goal_radius_m, prevention))
            shown = obs
            if guides is not None:
                shown, steer = guided(obs, meta.task, env, guides, info["yaw_rad"], done)
                allowed = steered(allowed, steer)
            obs, _, term, trunc, info = env.step(greedy_actions(net, shown, allowed))
            for i in np.flatnonzero(~done):
                track[i].append(info["pos_ned"][i].copy())
                if term[i] or trunc[i]:
                    result[i] = (float(info["episode_return"][i]), info["outcome"][i], int(info["episode_steps"][i]),
                                 info["collided_with"][i])
            done |= term | trunc
            env.retire(done)  # an ended episode's vehicle is not rendered again
        for i in range(n):
            returns.append(result[i][0])
            outcomes.append(result[i][1])
            lengths.append(result[i][2])
            hits.append(result[i][3])
            paths.append(np.array(track[i]))
    result = summarize(meta, mission, seed, returns, outcomes, lengths, paths, best_possible)
    result["collided_with"] = hits
    result["collisions_by_what"] = dict(Counter(h for h in hits if h))
    result["collision_prevention"] = as_record(prevention)
    result["navigation"] = navigation_record(navigation)
    return result


def guided(obs, task, env, guides, yaw_rad, done):
    """Each running drone's navigator updated (``agent.navigator.guide``, from the environment's known positions and
    fixes): (the observation with its goal replaced by the navigator's waypoint, (N, 3) bool the actions allowed)."""
    return guide(obs, task, env.camera, guides, env.known_pos_ned, yaw_rad, env.observer.fence_ned, env.known_fix,
                 running=~done)


def summarize(meta: ModelMeta, mission, seed: int, returns, outcomes, lengths, paths, best_possible) -> dict:
    """The paper's row and the per-episode record from one list per episode."""
    episodes = len(returns)
    counts = Counter(outcomes)
    mean = float(np.mean(returns))
    return {
        "mission": (f"{len(mission)} missions" if isinstance(mission, (list, tuple)) else
                    mission.name if hasattr(mission, "name") else str(mission)), "net": meta.task.state,
        "actions": meta.task.actions, "episodes": episodes, "seed": seed,
        "success_rate": counts["success"] / episodes, "mean_return": mean,
        "max_return": float(np.max(returns)), "min_return": float(np.min(returns)),
        "outcomes": {**{k: counts.get(k, 0) for k in OUTCOMES},
                     **{k: v for k, v in counts.items() if k not in OUTCOMES}},
        "best_possible_return": best_possible, "mean_share_of_best": mean / best_possible if best_possible else None,
        "mean_steps": float(np.mean(lengths)), "returns": returns, "outcome_per_episode": outcomes,
        "steps_per_episode": list(lengths),
        "_paths": paths,
    }


def row(result: dict, label: str = "") -> str:
    o = result["outcomes"]
    return (f"{label:<24} {result['mission']:<4} success {100 * result['success_rate']:5.1f} %  "
            f"mean {result['mean_return']:8.2f} [{result['max_return']:.2f}, {result['min_return']:.2f}]  "
            f"{result['mean_share_of_best'] * 100:5.1f} % of best {result['best_possible_return']:.1f}  "
            f"success {o['success']} collision {o['collision']} geofence {o['geofence']} timeout {o['timeout']}")


def write_outputs(result: dict, model_path: Path, out_dir: Path, mission, suffix: str = "") -> Path:
    from agent.plots import episode_scatter
    from sim.draw import map_figure, save

    stem = f"eval_{model_path.stem}_{result['mission']}{suffix}"
    public = {k: v for k, v in result.items() if not k.startswith("_")}
    m = resolve_mission(mission)
    public["sensors"] = {"camera": to_dict(m.camera), "gnss": to_dict(m.gnss)}  # what the drone sensed with
    path = atomic_write(out_dir / f"{stem}.json", lambda tmp: Path(tmp).write_text(json.dumps(public, indent=1)))
    title = f"{result['net']} {model_path.stem} on {result['mission']}: {100 * result['success_rate']:.0f} % success"
    episode_scatter(result["returns"], result["outcome_per_episode"], out_dir / f"{stem}_episodes.png", title)
    fig = map_figure(load_mission_world(m), m, {"start": (m.start.north_m, m.start.east_m),
                                    m.name: (m.destination.north_m, m.destination.east_m)},
                     paths=result["_paths"], outcomes=result["outcome_per_episode"], title=title)
    save(fig, out_dir / f"{stem}_trajectories.png")
    return path
