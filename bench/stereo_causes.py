"""Which part of the agent stereo depth fails: the network, the shield or the navigator, on validation worlds.

    python bench/stereo_causes.py --suite procedural:5000-5009 --seed 0 [--sensors missions/sensors/stereo.yaml]

The agent has three readers of its depth frames: the network (``agent.policy``), the shield
(``agent.shield``) and the navigator's map (``agent.navigator``). Each episode is flown by two environments in
lockstep, the same tasks, seeds and actions: one through the sensors' camera (``--sensors``, SGBM stereo by
default), one through the exact ray-cast camera with the same GNSS and traffic; the vehicles fly the same
way in both (the dynamics do not read the camera; checked every step). Each reader is given the frames of
one of them, by ``--readers`` (network, shield, navigator; ``s`` the sensors', ``e`` the exact):
``sss`` is the agent as it flies with the sensors, ``eee`` as with the exact camera, and ``ess`` / ``ses`` /
``sse`` give the exact frames to one reader alone -- what the sensors cost through that one. Per episode the
outcome, the steps, the share of decisions where the shield refused forward, and where a timeout stalled
(its distance to the goal at the end). The last stdout line is the JSON; ``--out`` writes it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np
from machine import LoadMeter  # bench/machine.py, next to this script
from places_validation import settings
from record import write_record

from agent import suite
from agent.checkpoint import load_model
from agent.navigator import Navigator, guide, navigation_for, steered
from agent.policy import greedy_actions
from agent.shield import FORWARD, CollisionPrevention, allowed_actions
from sim.mission import load_sensors, with_camera, with_sensors
from sim.mission_loader import resolve_mission

REPO = Path(__file__).resolve().parent.parent


def fly(net, meta, tasks, seed: int, readers: str, navigation, batch: int = 100) -> list[dict]:
    """Each task's episode with the readers' frames as ``readers`` says (module docstring) and the navigator's
    settings ``navigation``: a row per episode."""
    from sim.env import DeliveryVecEnv
    rows = []
    shield = CollisionPrevention()
    for first in range(0, len(tasks), batch):
        chunk = tasks[first:first + batch]
        n = len(chunk)
        envs = {"s": DeliveryVecEnv(num_envs=n, mission=chunk, task=meta.task),
                "e": DeliveryVecEnv(num_envs=n, mission=[with_camera(t, "raycast") for t in chunk], task=meta.task)}
        seen = {k: env.reset(seed=seed + first) for k, env in envs.items()}
        obs = {k: v[0] for k, v in seen.items()}
        info = seen["s"][1]
        s_env = envs["s"]
        guides = [Navigator(s_env.observer.fence_ned[i], s_env.judge.goal_ned[i], s_env.camera, navigation,
                            s_env.missions[i].world) for i in range(n)]
        done = np.zeros(n, dtype=bool)
        refused = np.zeros(n)
        decisions = np.zeros(n)
        out = [None] * n
        while not done.all():
            net_obs, shield_obs, nav_obs = (obs[r] for r in readers)
            allowed = allowed_actions(shield_obs, meta.task, s_env.camera, s_env.mission.goal_radius_m, shield)
            refused += ~allowed[:, FORWARD] & ~done
            decisions += ~done
            shown, steer = guide(nav_obs, meta.task, s_env.camera, guides, s_env.known_pos_ned, info["yaw_rad"],
                                 s_env.observer.fence_ned, s_env.known_fix, running=~done)
            actions = greedy_actions(net, {**shown, "image": net_obs["image"]}, steered(allowed, steer))
            step = {k: env.step(actions) for k, env in envs.items()}
            np.testing.assert_allclose(envs["s"].vehicle.pos_ned[~done], envs["e"].vehicle.pos_ned[~done])
            obs = {k: v[0] for k, v in step.items()}
            _, _, term, trunc, info = step["s"]
            for i in np.flatnonzero(~done & (term | trunc)):
                goal = s_env.judge.goal_ned[i, :2]
                out[i] = {"episode": int(first + i), "world": chunk[i].world, "outcome": info["outcome"][i],
                          "steps": int(info["episode_steps"][i]), "refused_share": round(refused[i] / decisions[i], 3),
                          "end_to_goal_m": round(float(np.hypot(*(info["pos_ned"][i, :2] - goal))), 1)}
                if info["collided_with"][i]:
                    out[i]["hit"] = info["collided_with"][i]
            done |= term | trunc
            for env in envs.values():
                env.retire(done)
        rows += out
    return rows


def summary(rows: list[dict]) -> dict:
    outcomes = [r["outcome"] for r in rows]
    timeouts = [r for r in rows if r["outcome"] == "timeout"]
    return {"episodes": len(rows), "success_rate": round(outcomes.count("success") / len(rows), 4),
            "outcomes": {k: outcomes.count(k) for k in sorted(set(outcomes))},
            "refused_share_mean": round(float(np.mean([r["refused_share"] for r in rows])), 3),
            "timeouts_within_10m_of_goal": sum(r["end_to_goal_m"] < 10.0 for r in timeouts),
            "collisions_by_what": dict(Counter(r["hit"] for r in rows if "hit" in r))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="procedural:5000-5009", help="validation worlds (never held-out ones)")
    p.add_argument("--addresses-per-world", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sensors", default=str(REPO / "missions/sensors/stereo.yaml"))
    p.add_argument("--readers", nargs="+", default=["sss", "ess", "ses", "sse", "eee"])
    p.add_argument("--model", default=str(REPO / "models/generalist/last.pt"))
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a navigator setting changed from the camera's (agent.navigator.navigation_for)")
    p.add_argument("--out", help="write the JSON here too (atomically)")
    args = p.parse_args()
    for r in args.readers:
        if len(r) != 3 or set(r) - {"s", "e"}:
            raise SystemExit(f"--readers: three letters of s and e (network, shield, navigator), not {r!r}")
    net, meta = load_model(args.model)
    base = with_sensors(resolve_mission("D1"), load_sensors(args.sensors))
    worlds = suite.parse_worlds(args.suite, "suite")
    suite.check_held_out(worlds, meta, args.model)
    tasks = suite.suite_tasks(base, worlds, args.addresses_per_world, args.seed)
    navigation = settings(args.set, navigation_for(meta.task, None, base.camera.model))
    load = LoadMeter()
    record = {"suite": args.suite, "seed": args.seed, "sensors": args.sensors, "model": args.model,
              "navigation": dataclasses.asdict(navigation), "readers": {}}
    for readers in args.readers:
        t0 = time.perf_counter()
        rows = fly(net, meta, tasks, args.seed, readers, navigation)
        s = summary(rows)
        record["readers"][readers] = {**s, "wall_s": round(time.perf_counter() - t0, 1), "rows": rows}
        print(f"readers {readers} (network, shield, navigator): success {100 * s['success_rate']:.1f} % "
              f"{s['outcomes']}, shield refused forward in {100 * s['refused_share_mean']:.1f} % of decisions, "
              f"{s['timeouts_within_10m_of_goal']} timeouts within 10 m of the goal, collisions "
              f"{s['collisions_by_what']}  "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    load.report(record)
    if args.out:
        write_record(Path(args.out), record)
    print(json.dumps({k: v for k, v in record.items() if k != "readers"} |
                     {"readers": {k: {kk: vv for kk, vv in v.items() if kk != "rows"}
                                  for k, v in record["readers"].items()}}))


if __name__ == "__main__":
    main()
