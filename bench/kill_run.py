"""A long training run killed with SIGKILL again and again, against the same run never killed (issue 15,
item 4: the suite's ten-kill test is kept short; this is the long one).

Two ``python -m agent.train`` runs of one configuration and seed side by side: the reference, never
touched, and the killed one, which is killed ``--kills`` times at random moments -- each time once it
has written a checkpoint since it was (re)started, then a random part of a checkpoint interval later,
so that the kills fall mid-step, mid-episode and mid-write -- and started again with ``--resume``.
At the end: whether the two episode logs are equal (but their wall times), and whether the two runs'
``last.pt`` and ``best.pt`` networks are equal, tensor for tensor.

    python bench/kill_run.py --config results/generalist/gen2/config.yaml --total-steps 20000 \\
        --checkpoint-every 2000 --kills 10 --out /tmp/kill_run

Prints a line per kill (the step of the checkpoint it resumes from, rate) and the verdict; the last
stdout line is the JSON (``--out``/summary.json too).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from machine import LoadMeter  # bench/machine.py, next to this script
from record import write_record

ROOT = Path(__file__).resolve().parents[1]


def train_cmd(out: Path, args) -> list[str]:
    return [sys.executable, "-m", "agent.train", "--out", str(out), "--resume", "--config", args.config,
            "--total-steps", str(args.total_steps), "--checkpoint-every", str(args.checkpoint_every),
            "--seed", str(args.seed), "--no-progress"]


def checkpoint_mtime(out: Path) -> int:
    p = out / "resume.pt"
    return p.stat().st_mtime_ns if p.exists() else 0


def episodes(path: Path) -> list[dict]:
    with open(path) as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def same_networks(a: Path, b: Path) -> bool:
    import torch

    sa, sb = (torch.load(p, weights_only=False, map_location="cpu") for p in (a, b))
    na, nb = sa.get("state_dict", sa), sb.get("state_dict", sb)
    return na.keys() == nb.keys() and all(torch.equal(na[k], nb[k]) for k in na)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", required=True, help="TrainConfig YAML (agent.train --config)")
    p.add_argument("--total-steps", type=int, default=20_000)
    p.add_argument("--checkpoint-every", type=int, default=2_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kills", type=int, default=10)
    p.add_argument("--out", required=True, help="folder for the two runs and summary.json")
    p.add_argument("--kill-seed", type=int, default=15, help="seed of the kill moments")
    args = p.parse_args(argv)
    out = Path(args.out)
    reference, killed = out / "reference", out / "killed"
    for d in (reference, killed):
        d.mkdir(parents=True, exist_ok=True)
    meter = LoadMeter()
    t0 = time.monotonic()
    log = open(out / "train_output.log", "a")
    ref = subprocess.Popen(train_cmd(reference, args), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    rng = random.Random(args.kill_seed)
    interval_s, kills, resumed_from = None, [], []
    while len(kills) < args.kills:
        before = checkpoint_mtime(killed)
        started = time.monotonic()
        proc = subprocess.Popen(train_cmd(killed, args), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        while proc.poll() is None and checkpoint_mtime(killed) == before:
            time.sleep(0.05)
        if proc.poll() is not None:
            break  # it finished before this kill
        if interval_s is None:
            interval_s = time.monotonic() - started  # a first estimate of the wall time between checkpoints
        time.sleep(rng.uniform(0.0, interval_s))
        if proc.poll() is not None:
            break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        import torch

        step = torch.load(killed / "resume.pt", weights_only=False, map_location="cpu")["step"]
        kills.append(round(time.monotonic() - t0, 1))
        resumed_from.append(step)
        print(f"kill {len(kills)}/{args.kills} at {kills[-1]:.0f} s: resumes from step {step} "
              f"({step / max(time.monotonic() - t0, 1e-9):.1f} steps/s so far)", flush=True)
    final = subprocess.Popen(train_cmd(killed, args), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    final.wait()
    ref.wait()
    summary = {"config": args.config, "total_steps": args.total_steps, "checkpoint_every": args.checkpoint_every,
               "seed": args.seed, "kills": len(kills), "kill_wall_s": kills, "resumed_from_steps": resumed_from,
               "exit_codes": {"reference": ref.returncode, "killed": final.returncode}}
    ok = ref.returncode == 0 and final.returncode == 0
    if ok:
        a, b = episodes(reference / "episodes.csv"), episodes(killed / "episodes.csv")
        summary["episodes"] = [len(a), len(b)]
        summary["episode_logs_equal"] = a == b
        ends = [int(r["end_step"]) for r in b]
        summary["episode_log_in_order_without_gaps"] = (ends == sorted(ends)
                                                        and len(set(r["episode"] for r in b)) == len(b))
        for name in ("last.pt", "best.pt"):
            summary[f"{name}_equal"] = same_networks(reference / name, killed / name)
        ok = all(summary[k] for k in ("episode_logs_equal", "episode_log_in_order_without_gaps", "last.pt_equal",
                                      "best.pt_equal"))
    summary["ok"] = ok
    summary["wall_s"] = round(time.monotonic() - t0, 1)
    meter.report(summary)
    print(f"verdict        {len(kills)} kills; episode logs equal {summary.get('episode_logs_equal')}, "
          f"last.pt equal {summary.get('last.pt_equal')}, best.pt equal {summary.get('best.pt_equal')}")
    text = json.dumps(summary)
    write_record(out / "summary.json", summary)
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
