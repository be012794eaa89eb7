"""What a suite's failed episodes did (issue 31): how near each came, how it spent its decisions.

    python bench/failures.py --suite procedural:5000-5049 --sensors missions/sensors/street.yaml
    python bench/failures.py --suite town:5000-5049 --sensors missions/sensors/street.yaml --commit-turns \\
        --out results/stereo/failures_town_commit.json

The suite's tasks and seeds as ``agent.evaluate --suite`` flies them (in-process, the shipped generalist, its shield
and its navigator for the sensors' camera). For every episode that did not deliver: its outcome and what it hit, its
distance to the goal at the end and the closest it came (true positions, m), the decision at which the navigator
engaged (-1: never), how many of its decisions were forward steps, how many the shield refused the forward step,
and the largest and mean GNSS error of the position it knew (m). Validation worlds: this looks into failures.

``--commit-turns`` tries a rule that was not kept (docs/RESULTS.md): where the shield refuses the forward step after a
turn, the opposite turn is not allowed either, so that the drone goes on turning the way it turned.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

import numpy as np
from record import write_record  # bench/record.py, next to this script
from suite_batch import add_suite_flags, suite_batch

from agent.evaluation import guided
from agent.navigator import steered
from agent.policy import greedy_actions
from agent.shield import FORWARD, CollisionPrevention, allowed_actions


def committed(allowed: np.ndarray, last: np.ndarray) -> np.ndarray:
    """``allowed`` (N, 3) without the turn opposite to the last action where that was a turn, it is still allowed and
    the forward step is not (``--commit-turns``)."""
    turned = (last >= 0) & (last != FORWARD)
    keep = turned & ~allowed[:, FORWARD] & allowed[np.arange(len(last)), np.where(turned, last, 0)]
    out = allowed.copy()
    rows = np.flatnonzero(keep)
    out[rows, 2 - last[rows]] = False
    return out


def fly(args) -> dict:
    b = suite_batch(args)
    net, meta, tasks, env, obs, info, guides = b.net, b.meta, b.tasks, b.env, b.obs, b.info, b.guides
    n, shield = len(tasks), CollisionPrevention()
    done, last = np.zeros(n, dtype=bool), np.full(n, -1)
    closest, engaged = np.full(n, np.inf), np.full(n, -1)
    refused, forward, decisions = np.zeros(n, dtype=int), np.zeros(n, dtype=int), 0
    gnss_max, gnss_sum = np.zeros(n), np.zeros(n)
    rows = [None] * n
    while not done.all():
        allowed = allowed_actions(obs, meta.task, env.camera, env.mission.goal_radius_m, shield)
        refused += ~allowed[:, FORWARD] & ~done
        shown, steer = guided(obs, meta.task, env, guides, info["yaw_rad"], done)
        allowed = steered(allowed, steer)
        if args.commit_turns:
            allowed = committed(allowed, last)
        last = greedy_actions(net, shown, allowed)
        forward += (last == FORWARD) & ~done
        away = np.hypot(*(env.vehicle.pos_ned[:, :2] - env.judge.goal_ned[:, :2]).T)
        closest = np.where(done, closest, np.minimum(closest, away))
        err = np.hypot(*(env.known_pos_ned[:, :2] - env.vehicle.pos_ned[:, :2]).T)
        gnss_max, gnss_sum = np.where(done, gnss_max, np.maximum(gnss_max, err)), gnss_sum + np.where(done, 0.0, err)
        engaged = np.where((engaged < 0) & ~done & np.array([g.engaged for g in guides]), decisions, engaged)
        obs, _, term, trunc, info = env.step(last)
        decisions += 1
        for i in np.flatnonzero(~done & (term | trunc)):
            steps = int(info["episode_steps"][i])
            end_m = float(np.hypot(*(env.vehicle.pos_ned[i, :2] - env.judge.goal_ned[i, :2])))
            rows[i] = {"episode": int(i), "world": tasks[i].world, "outcome": info["outcome"][i],
                       "hit": info["collided_with"][i], "steps": steps, "end_m": round(end_m, 1),
                       "closest_m": round(float(min(closest[i], end_m)), 1), "navigator_from": int(engaged[i]),
                       "forward": int(forward[i]), "refused": int(refused[i]),
                       "gnss_max_m": round(float(gnss_max[i]), 1),
                       "gnss_mean_m": round(float(gnss_sum[i] / max(steps, 1)), 2)}
        done |= term | trunc
        env.retire(done)
    counts = Counter(r["outcome"] for r in rows)
    return {"suite": args.suite, "addresses_per_world": args.addresses_per_world, "seed": args.seed,
            "sensors": args.sensors, "model": args.model, "commit_turns": args.commit_turns, "episodes": n,
            "success_rate": counts["success"] / n, "outcomes": dict(counts),
            "failures": [r for r in rows if r["outcome"] != "success"]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_suite_flags(p, sensors=None)
    p.add_argument("--commit-turns", action="store_true", help="the rule tried and not kept (module docstring)")
    p.add_argument("--out", default=None, help="JSON record")
    args = p.parse_args()
    record = fly(args)
    for row in record["failures"]:
        print(row)
    print(f"{args.suite} x {args.addresses_per_world}: {100 * record['success_rate']:.1f} % delivered, "
          f"outcomes {record['outcomes']}")
    if args.out:
        write_record(args.out, record, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
