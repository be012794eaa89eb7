"""The robustness table: the shipped networks on D1-D3 with exact sensors and with a street's, before and after
training with randomised sensors.

Conditions (sensor overlays, ``missions/sensors/``): ``exact`` (the ray-cast band, the exact position, a
still street), ``stereo`` (stereo depth, ``sim.stereo``), ``gnss`` (a GNSS error with outages, ``sim.gnss``),
``traffic`` (cars and people moving, ``sim.traffic``), ``street`` (all three). Each cell is ``agent.evaluate``'s
in-process evaluation (100 episodes by default, seed 0), written as it writes them
(``results/robustness/MODEL/eval_STEM_MISSION_CONDITION.json``); a cell whose JSON exists is read, not run
again (``--force`` runs it again), so a run cut short goes on where it stopped.

Run:  python bench/robustness.py                        (the ray-cast cells take a minute each, the stereo
                                                         ones about ten on 2 cores)
      python bench/robustness.py --episodes 20 --conditions exact,gnss   (a quick look)
Writes results/robustness/table.json and table.md (the table, with each cell's episodes); the last stdout
line is the JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numba

numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))

import torch  # noqa: E402
from machine import LoadMeter  # noqa: E402  (bench/machine.py, next to this script)
from record import write_record  # noqa: E402

from agent.checkpoint import load_model  # noqa: E402
from agent.evaluation import evaluate, write_outputs  # noqa: E402
from sim.mission import load_sensors, with_sensors  # noqa: E402
from sim.mission_loader import resolve_mission  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parent.parent
CONDITIONS = {"exact": None, "stereo": "missions/sensors/stereo.yaml", "gnss": "missions/sensors/gnss.yaml",
              "traffic": "missions/sensors/traffic.yaml", "street": "missions/sensors/street.yaml"}
MODELS = {"generalist": "models/generalist/last.pt", "generalist_sensors": "models/generalist_sensors/last.pt",
          "jnn3d": "models/jnn3d/best.pt"}
"""The networks: the generalist (trained with exact sensors), the same run with randomised sensors
(``randomise:``, ``sim.randomise``: the "after" rows), the D1 specialist. Each flies bare (no ``agent.shield``)."""


def cell_path(out: Path, model: str, mission: str, condition: str) -> Path:
    stem = Path(MODELS[model]).stem
    return out / model / f"eval_{stem}_{mission}{'' if condition == 'exact' else '_' + condition}.json"


def run_cell(out: Path, model: str, mission: str, condition: str, episodes: int, seed: int) -> dict:
    net, meta = load_model(REPO_ROOT / MODELS[model])
    overlay = CONDITIONS[condition]
    m = with_sensors(resolve_mission(mission), load_sensors(REPO_ROOT / overlay) if overlay else None)
    t0 = time.perf_counter()
    result = evaluate(net, meta, m, episodes, seed)
    wall = time.perf_counter() - t0
    write_outputs(result, Path(MODELS[model]), out / model, m, suffix="" if condition == "exact" else f"_{condition}")
    print(f"{model:10s} {mission} {condition:7s} success {100 * result['success_rate']:5.1f} % "
          f"({result['episodes']} episodes, {wall:.0f} s)", flush=True)
    return result


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", default="generalist,generalist_sensors,jnn3d")
    p.add_argument("--missions", default="D1,D2,D3")
    p.add_argument("--conditions", default="exact,stereo,gnss,traffic,street")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--force", action="store_true", help="run cells whose JSON exists again")
    p.add_argument("--table-only", action="store_true", help="run nothing: the table of the cells that exist")
    p.add_argument("--out", default=str(REPO_ROOT / "results" / "robustness"))
    args = p.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    meter = LoadMeter()
    cells = []
    for model in args.models.split(","):
        for mission in args.missions.split(","):
            for condition in args.conditions.split(","):
                path = cell_path(out, model, mission, condition)
                if args.table_only and not path.exists():
                    continue
                if args.force or not path.exists():
                    run_cell(out, model, mission, condition, args.episodes, args.seed)
                r = json.loads(path.read_text())
                o = r["outcomes"] if "outcomes" in r else {}
                cells.append({"model": model, "mission": mission, "condition": condition,
                              "success_rate": r["success_rate"], "episodes": r["episodes"], "seed": r.get("seed"),
                              "outcomes": o, "record": str(path.relative_to(REPO_ROOT))})
    conditions = args.conditions.split(",")
    lines = ["| network | mission | " + " | ".join(conditions) + " |",
             "|---|---|" + "---|" * len(conditions)]
    for model in args.models.split(","):
        for mission in args.missions.split(","):
            row = []
            for condition in conditions:
                c = next((c for c in cells
                          if (c["model"], c["mission"], c["condition"]) == (model, mission, condition)),
                         None)
                if c is None:
                    row.append("not run")
                    continue
                o = c["outcomes"]
                fails = ", ".join(f"{o[k]} {k}" for k in ("collision", "geofence", "timeout") if o.get(k))
                row.append(f"{100 * c['success_rate']:.0f} % of {c['episodes']}" + (f" ({fails})" if fails else ""))
            if any(r != "not run" for r in row):
                lines.append(f"| {model} | {mission} | " + " | ".join(row) + " |")
    table = "\n".join(lines)
    print(table)
    result = {"bench": "robustness", "cells": cells, "table_md": table}
    result["wall_s"] = round(meter.report(result), 1)
    write_record(out / "table.json", result, indent=1)
    (out / "table.md").write_text(table + "\n")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
