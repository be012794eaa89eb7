"""The navigator's settings on the validation places (``bench/places/validation``), never on the held-out ones.

    python bench/places_validation.py --seed 1 [--set map_turn_deg=45 --set use_map=false]

Flies the shipped generalist (shield and navigator on, D1's rules, exact depth) to the addresses of each validation
place (``PLACES``: how many each, a start 20-150 m away, drawn with ``--seed`` as ``agent.evaluate --suite`` draws
them) with ``agent.navigator.Navigation`` changed by each ``--set FIELD=VALUE``; prints each place's outcomes and
SPL, then the total, and (last line) one JSON object. How docs/RESULTS.md "Real places" chose ``use_map`` and
``map_turn_deg``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from machine import LoadMeter  # bench/machine.py, next to this script

from agent import suite
from agent.checkpoint import load_model
from agent.navigator import Navigation
from agent.shield import CollisionPrevention
from sim.mission_loader import resolve_mission

REPO = Path(__file__).resolve().parent.parent
PLACES = {"krems-ost": 30, "monaco-condamine": 8, "map-bug432": 4, "moscow-south": 20, "bayreuth-west": 25}
"""Validation places and the addresses flown in each (all the smaller ones have)."""


def settings(pairs: list[str], nav: Navigation | None = None) -> Navigation:
    """``nav`` (default ``Navigation()``) with each ``FIELD=VALUE`` of ``pairs`` set (booleans as true/false)."""
    nav = Navigation() if nav is None else nav
    for pair in pairs:
        name, _, text = pair.partition("=")
        if name not in {f.name for f in dataclasses.fields(Navigation)}:
            raise SystemExit(f"--set: no Navigation field {name!r}")
        kind = type(getattr(nav, name))
        value = text.lower() in ("1", "true", "yes") if kind is bool else kind(text)
        nav = dataclasses.replace(nav, **{name: value})
    return nav


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--model", default=str(REPO / "models/generalist/last.pt"))
    args = p.parse_args()
    net, meta = load_model(args.model)
    base, shield, nav = resolve_mission("D1"), CollisionPrevention(), settings(args.set)
    load, t0 = LoadMeter(), time.perf_counter()
    record = {"seed": args.seed, "navigation": dataclasses.asdict(nav), "places": {}}
    success = episodes = 0
    spl_sum = 0.0
    for place, k in PLACES.items():
        ref = f"osm:{REPO / 'bench/places/validation' / place}.osm.gz"
        tasks = suite.suite_tasks(base, suite.parse_worlds(ref), k, args.seed)
        result, paths = suite.run_suite(net, meta, tasks, args.seed, prevention=shield, navigation=nav, progress=False)
        r = suite.suite_result(tasks, result, paths, args.seed)
        record["places"][place] = {"outcomes": r["outcomes"], "spl": round(r["spl"], 4), "episodes": r["episodes"]}
        success += r["outcomes"]["success"]
        episodes += r["episodes"]
        spl_sum += r["spl"] * r["episodes"]
        print(f"{place:<18s} {r['outcomes']}  SPL {r['spl']:.3f}", flush=True)
    record.update(success_rate=success / episodes, spl=spl_sum / episodes, episodes=episodes,
                  wall_s=round(time.perf_counter() - t0, 1))
    print(f"total: {100 * success / episodes:.1f} % of {episodes} delivered, SPL {spl_sum / episodes:.3f} "
          f"(seed {args.seed}, {', '.join(args.set) or 'the shipped settings'}; {record['wall_s']} s)")
    load.report(record)
    print(json.dumps(record))


if __name__ == "__main__":
    main()
