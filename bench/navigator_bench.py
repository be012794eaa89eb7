"""Navigator benchmark: what the map and the plan (``agent.navigator``) cost per decision, beside the network.

Flies ``--episodes`` episodes of the validation worlds (procedural:5000 on, 4 addresses each, seed 0) in-process
with the shipped generalist, collision prevention and the navigator, timing every ``Navigator.update`` (marking
the newest frame, and once the navigator has taken over, the A* plan), and in the same process:

- the network's decision for one observation (batch 1, as ``agent.flight.pilot.Pilot`` makes it), best of repeats;
- the same episodes without the navigator (wall time of the whole evaluation, and the ratio).

Run:  python bench/navigator_bench.py            (about a minute on 2 free cores)
      python bench/navigator_bench.py --quick    (a smoke run: 20 episodes)
Writes results/navigator/bench.json (atomically). The last stdout line is the JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch
from machine import LoadMeter, best_rate  # bench/machine.py, next to this script
from record import write_record

from agent import suite
from agent.checkpoint import load_model
from agent.evaluation import evaluate
from agent.navigator import Navigation, Navigator
from agent.policy import greedy_actions
from agent.shield import CollisionPrevention
from sim.env import DeliveryVecEnv
from sim.mission_loader import resolve_mission

REPO_ROOT = Path(__file__).resolve().parent.parent
MODEL = REPO_ROOT / "models" / "generalist" / "last.pt"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=str(REPO_ROOT / "results" / "navigator" / "bench.json"))
    args = parser.parse_args(argv)
    episodes = 20 if args.quick else args.episodes
    torch.set_num_threads(1)
    meter = LoadMeter()
    net, meta = load_model(MODEL)
    worlds = suite.parse_worlds(f"procedural:5000-{5000 + (episodes + 3) // 4 - 1}", "bench")
    tasks = suite.suite_tasks(resolve_mission("missions/D1.yaml"), worlds, 4, 0, suite.DEFAULT_DISTANCE_M)[:episodes]
    shield = CollisionPrevention()
    evaluate(net, meta, tasks[:4], seed=0, prevention=shield, navigation=Navigation())  # compile, warm caches

    timings: list[tuple[float, bool]] = []  # (seconds, planned)
    update = Navigator.update

    def timed(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = update(self, *args, **kwargs)
        timings.append((time.perf_counter() - t0, self.engaged))
        return out

    Navigator.update = timed
    t0 = time.perf_counter()
    guided = evaluate(net, meta, tasks, seed=0, prevention=shield, navigation=Navigation())
    guided_s = time.perf_counter() - t0
    Navigator.update = update
    t0 = time.perf_counter()
    bare = evaluate(net, meta, tasks, seed=0, prevention=shield)
    bare_s = time.perf_counter() - t0

    env = DeliveryVecEnv(num_envs=1, mission=tasks[0], task=meta.task)
    obs, _ = env.reset(seed=0)
    net_per_s = best_rate(lambda i: greedy_actions(net, obs), 1, 0.5, 3)

    ms = np.array([t for t, _ in timings]) * 1e3
    planned = np.array([p for _, p in timings])
    figures = {"all": ms, "before it takes over (marking)": ms[~planned], "after (marking and planning)": ms[planned]}
    result = {"episodes": episodes, "decisions": int(ms.size), "share_planned": round(float(planned.mean()), 3),
              "network_decision_ms": round(1e3 / net_per_s, 3)}
    print(f"navigator bench: {episodes} validation episodes, {ms.size} navigator updates "
          f"({100 * planned.mean():.0f} % after it took over)")
    for name, x in figures.items():
        if x.size:
            key = name.split(" ")[0]
            result[f"update_ms_{key}"] = {"mean": round(float(x.mean()), 3), "p50": round(float(np.median(x)), 3),
                                          "p99": round(float(np.percentile(x, 99)), 3)}
            print(f"update         {name:<32} mean {x.mean():6.3f} ms  p50 {np.median(x):6.3f}  "
                  f"p99 {np.percentile(x, 99):6.3f}  ({x.mean() * net_per_s / 1e3:.2f} x the network's decision)")
    print(f"network        one decision (batch 1) {1e3 / net_per_s:.3f} ms")
    result.update(success_guided=guided["success_rate"], success_bare=bare["success_rate"],
                  wall_s_guided=round(guided_s, 2), wall_s_bare=round(bare_s, 2),
                  wall_ratio=round(guided_s / bare_s, 3))
    print(f"evaluation     with the navigator {guided_s:.1f} s ({100 * guided['success_rate']:.1f} % success), "
          f"without {bare_s:.1f} s ({100 * bare['success_rate']:.1f} %): {guided_s / bare_s:.2f} x")
    meter.report(result)
    result["machine"] = {"python": platform.python_version(), "torch": torch.__version__,
                         "cpus": __import__("os").cpu_count()}
    if not args.quick:
        write_record(args.out, result, indent=1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
