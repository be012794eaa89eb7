"""How the collisions with other drones come about (issue 32): a suite flown in-process among drones, and for each
drone collision where the drone was over the agent's last decisions.

    python bench/drone_encounters.py --suite procedural:5000-5049 --addresses-per-world 2 --no-navigation
    python bench/drone_encounters.py --suite procedural:5000-5049 --addresses-per-world 2 --no-navigation \\
        --closing-m 1.0 --out results/drones/encounters_closing.json

The suite's tasks and seeds as ``agent.evaluate --suite`` flies them (``agent.suite``), the shield over the network
and, unless ``--no-navigation``, its navigator; ``--sensors`` the overlay (default ``missions/sensors/drones.yaml``).
For each of the last three decisions before a drone collision: the nearest drone's distance (m, centre to centre),
its bearing off the agent's heading (degrees, + right; the camera sees within 45 of it), the drone's own heading
off the agent's, both speeds, the action taken and whether the shield allowed the forward step.

``--closing-m M`` tries a test that was not kept: after a forward step, the forward step is refused as well when
something in a corridor ``--closing-half-width-m`` wide came nearer between the two newest frames by more than M
beyond what the rest of the band came nearer by (the vehicle's own travel, read from the static scene): a drone
closing head-on. The record says how many steps it refused.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter

import numpy as np
from record import write_record  # bench/record.py, next to this script
from suite_batch import add_suite_flags, suite_batch

from agent.evaluation import guided
from agent.navigator import steered
from agent.policy import greedy_actions
from agent.shield import FORWARD, CollisionPrevention, allowed_actions
from sim.env import DeliveryVecEnv
from sim.traffic import DRONE, traffic_positions


def closing_excess_m(obs: dict, camera, half_width_m: float, half_height_m: float) -> np.ndarray:
    """(N,) metres: how much more the nearest return of a column within ``half_width_m`` of the path came nearer
    between the two newest frames than the band's median column did (-inf where no column reads both)."""
    rows, far = camera.band_rows, camera.max_range_m
    u, v = (np.asarray(a) for a in camera.ray_offsets())

    def nearest_per_column(frame):
        depth = obs["image"][:, frame, :rows].astype(np.float64) * far
        inside = (np.abs(depth * v[None, :, None]) < half_height_m) & (depth < far - 0.5)
        return np.where(inside, depth, np.inf).min(axis=1)

    new, old = nearest_per_column(-1), nearest_per_column(-2)
    both = np.isfinite(new) & np.isfinite(old)
    came = np.where(both, old - new, np.nan)
    ego = np.array([np.median(c[b]) if b.any() else np.nan for c, b in zip(came, both)])
    near = both & (np.abs(new * u[None, :]) < half_width_m)
    excess = np.where(near, came - ego[:, None], -np.inf)
    return np.nan_to_num(excess, nan=-np.inf).max(axis=1)


def nearest_drone(env: DeliveryVecEnv, i: int) -> dict | None:
    """Vehicle ``i``'s nearest drone now, in its heading frame."""
    plan = env.traffic[i]
    if plan is None or not (plan.mover == DRONE).any():
        return None
    t_s, drone = env.judge.steps[i] * env.step_s, plan.mover == DRONE
    ne = traffic_positions(plan, t_s)[drone]
    vel = traffic_positions(plan, t_s + env.step_s)[drone] - ne  # over a step, as the drone flies it
    rel = ne - env.vehicle.pos_ned[i, :2]
    j = int(np.argmin(np.hypot(rel[:, 0], rel[:, 1])))
    yaw = float(env.vehicle.yaw_rad[i])

    def off_heading(vec):
        return round((math.degrees(math.atan2(vec[1], vec[0]) - yaw) + 180.0) % 360.0 - 180.0)

    return {"distance_m": round(float(np.hypot(*rel[j])), 2), "bearing_deg": off_heading(rel[j]),
            "drone_heading_deg": off_heading(vel[j]), "drone_speed_mps": round(float(np.hypot(*vel[j])), 2),
            "own_speed_mps": round(float(np.hypot(*env.vehicle.vel_ned[i, :2])), 2)}


def fly(args) -> dict:
    b = suite_batch(args, navigate=not args.no_navigation)
    net, meta, tasks, env, obs, info, guides = b.net, b.meta, b.tasks, b.env, b.obs, b.info, b.guides
    n, shield = len(tasks), CollisionPrevention()
    done, last = np.zeros(n, dtype=bool), np.full(n, -1)
    history: list[list[dict]] = [[] for _ in range(n)]
    outcomes, hits, refused = [None] * n, [], 0
    while not done.all():
        allowed = allowed_actions(obs, meta.task, env.camera, env.mission.goal_radius_m, shield)
        if args.closing_m is not None:
            closing = (last == FORWARD) & (closing_excess_m(obs, env.camera, args.closing_half_width_m,
                                                             shield.half_height_m) > args.closing_m)
            refused += int((closing & allowed[:, FORWARD] & ~done).sum())
            allowed[closing, FORWARD] = False
        shown = obs
        if guides is not None:
            shown, steer = guided(obs, meta.task, env, guides, info["yaw_rad"], done)
            allowed = steered(allowed, steer)
        last = greedy_actions(net, shown, allowed)
        for i in np.flatnonzero(~done):
            seen = nearest_drone(env, i)
            if seen is not None:
                history[i] = history[i][-2:] + [{**seen, "action": int(last[i]),
                                                 "forward_allowed": bool(allowed[i, FORWARD])}]
        obs, _, term, trunc, info = env.step(last)
        for i in np.flatnonzero(~done & (term | trunc)):
            outcomes[i] = info["outcome"][i]
            if info["collided_with"][i] == "drone":
                hits.append({"episode": int(i), "world": tasks[i].world, "step": int(info["episode_steps"][i]),
                             "last_decisions": history[i]})
                print(hits[-1], flush=True)
        done |= term | trunc
        env.retire(done)
    counts = Counter(outcomes)
    return {"model": args.model, "suite": args.suite, "addresses_per_world": args.addresses_per_world,
            "seed": args.seed, "sensors": args.sensors, "navigation": guides is not None,
            "closing_m": args.closing_m, "closing_half_width_m": args.closing_half_width_m,
            "episodes": n, "success_rate": counts["success"] / n, "outcomes": dict(counts),
            "drone_collisions": len(hits), "closing_refusals": refused, "collisions": hits}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_suite_flags(p, sensors="missions/sensors/drones.yaml")
    p.add_argument("--no-navigation", action="store_true", help="the network and its shield alone")
    p.add_argument("--closing-m", type=float, default=None, help="the closing test (module docstring), metres")
    p.add_argument("--closing-half-width-m", type=float, default=1.5)
    p.add_argument("--out", default=None, help="JSON record")
    args = p.parse_args()
    record = fly(args)
    print(f"{record['suite']} x {args.addresses_per_world}: {100 * record['success_rate']:.1f} % delivered, "
          f"outcomes {record['outcomes']}, drone collisions {record['drone_collisions']}, closing refusals "
          f"{record['closing_refusals']}")
    if args.out:
        write_record(args.out, record, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
