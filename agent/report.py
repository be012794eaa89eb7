"""Tabulate evaluation JSONs: ``python -m agent.report models`` prints a Markdown table of every
``<folder>/<net>/eval_<checkpoint>_<mission>.json`` (the numbers come from the files, not by hand)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

HEADER = ("| network | checkpoint | mission | success | mean return [max, min] | share of best possible "
          "| collision / geofence / timeout |\n|---|---|---|---:|---|---:|---|")


def eval_table(folder: str | Path) -> str:
    lines = [HEADER]
    for path in sorted(Path(folder).glob("*/eval_*_*.json")):
        r = json.loads(path.read_text())
        checkpoint = path.stem.split("_")[1] + (" over MAVLink" if r.get("over_mavlink") else "")
        o = r["outcomes"]
        lines.append(f"| {r['net']} | {checkpoint} | {r['mission']} | {100 * r['success_rate']:.0f} % "
                     f"| {r['mean_return']:.2f} [{r['max_return']:.2f}, {r['min_return']:.2f}] "
                     f"| {100 * r['mean_share_of_best']:.1f} % of {r['best_possible_return']:.0f} "
                     f"| {o['collision']} / {o['geofence']} / {o['timeout']} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(eval_table(sys.argv[1] if len(sys.argv) > 1 else "models"))
