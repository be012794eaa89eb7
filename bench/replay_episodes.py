"""Fly again, in-process, chosen episodes of a suite: their outcomes, steps and what a collision hit.

    python bench/replay_episodes.py --suite procedural:10000-10049 --seed 0 --sensors missions/sensors/street.yaml \
        --episodes 12 57 130

Episode j of ``agent.evaluate --suite`` is its task j flown by a vehicle seeded ``seed + j``, whatever else flies
in its batch, so one episode flown alone ends as it did in the suite (the first columns say whether it did, from
``--record``, the suite's ``suite.json``). For looking into a suite's failures without flying it all again; the
shipped generalist with its shield and the navigator for the mission's camera, as ``agent.evaluate`` flies it.
The last stdout line is the JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from agent import suite
from agent.checkpoint import load_model
from agent.evaluation import evaluate
from agent.navigator import navigation_for
from agent.shield import shield_for
from sim.mission import load_sensors, with_sensors
from sim.mission_loader import resolve_mission

REPO = Path(__file__).resolve().parent.parent


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--suite", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--addresses-per-world", type=int, default=4)
    p.add_argument("--sensors", default=None)
    p.add_argument("--episodes", type=int, nargs="+", required=True)
    p.add_argument("--record", help="the suite's suite.json, to compare each outcome with")
    p.add_argument("--model", default=str(REPO / "models/generalist/last.pt"))
    args = p.parse_args()
    net, meta = load_model(args.model)
    base = with_sensors(resolve_mission("D1"), load_sensors(args.sensors) if args.sensors else None)
    tasks = suite.suite_tasks(base, suite.parse_worlds(args.suite, "suite"), args.addresses_per_world, args.seed)
    before = json.loads(Path(args.record).read_text())["rows"] if args.record else None
    rows = []
    for j in args.episodes:
        result = evaluate(net, meta, [tasks[j]], seed=args.seed + j, prevention=shield_for(meta.task, None),
                          navigation=navigation_for(meta.task, None, base.camera.model))
        row = {"episode": j, "world": tasks[j].world, "outcome": result["outcome_per_episode"][0],
               "steps": result["steps_per_episode"][0], "collided_with": result["collided_with"][0]}
        if before is not None:
            row["as_in_the_suite"] = (before[j]["outcome"], before[j]["steps"]) == (row["outcome"], row["steps"])
        rows.append(row)
        print(row, flush=True)
    print(json.dumps({"suite": args.suite, "seed": args.seed, "sensors": args.sensors, "rows": rows}))


if __name__ == "__main__":
    main()
