"""The paper's whole protocol: ``python -m agent.reproduce [--out results/paper] [--quick] [--ray]``.

1. Train the three networks on D1 with each seed (the paper's 125,000-step schedule), one run folder
   each under ``OUT/runs/<net>_s<seed>/``; a folder with ``summary.yaml`` is done and skipped, one with
   ``resume.pt`` is resumed, so the command continues where it was stopped.
2. Evaluate ``best`` and ``last`` of every run on D1, D2 and D3 (100 greedy episodes, seed 0), the JSON
   next to the model; an existing JSON is kept.
3. Write ``OUT/RESULTS.md`` and its figures from those files only (``write_results``): our Tables 5
   and 6 beside the paper's, last vs best, the learning curves side by side, the first successful
   episode of each run and the wall time per run.

The runs are independent jobs. Without ``--ray`` they run one after another in this process (no Ray
needed). With ``--ray`` they go to Ray tasks (``pip install ray``): ``ray.init()`` on this machine, or
``--address`` to join a cluster, so a user with more machines runs the protocol in parallel unchanged.
``--quick`` runs a reduced protocol (one seed, a short schedule, a few episodes) that CI exercises.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

PAPER = {  # the paper's Tables 5 and 6 (SPEC's transcription): mean, [max, min], success %
    ("cnn", "last", "D1"): "27.62, 53 %",
    ("cnn", "best", "D1"): "136.13 [195, -39], 78 %",
    ("cnn", "best", "D2"): "133 [138, 124], 100 %",
    ("cnn", "best", "D3"): "191 [196, -16], 99 %",
    ("jnn2d", "best", "D1"): "195.39 [196.69, 193.74], 100 %",
    ("jnn2d", "best", "D2"): "136 [137, 128], 100 %",
    ("jnn2d", "best", "D3"): "43 [193, -186], 79 %",
    ("jnn3d", "best", "D1"): "202.88 [204.75, 200.56], 100 %",
    ("jnn3d", "best", "D3"): "0 % (26 collisions, 74 timeouts)",
}
PAPER_WALL_H = 40
NETS = ("cnn", "jnn2d", "jnn3d")
MISSIONS = ("D1", "D2", "D3")
CHECKPOINTS = ("best", "last")


@dataclass(frozen=True)
class Protocol:
    seeds: tuple[int, ...] = (0, 1, 2)
    total_steps: int = 125_000
    episodes: int = 100
    nets: tuple[str, ...] = NETS
    learning_starts: int = 1_000
    epsilon_anneal_steps: int = 50_000
    checkpoint_every: int = 25_000


QUICK = Protocol(seeds=(0,), total_steps=1_500, episodes=5, learning_starts=200, epsilon_anneal_steps=1_000,
                 checkpoint_every=1_000)


# ---------------------------------------------------------------------- the jobs (top-level: Ray pickles them)
def train_job(out: str, net: str, seed: int, protocol: Protocol, progress: bool = True) -> dict:
    """Train (or resume, or skip) one run; returns its summary."""
    from agent.train import TrainConfig, train
    run = Path(out) / "runs" / f"{net}_s{seed}"
    if (run / "summary.yaml").exists():
        return yaml.safe_load((run / "summary.yaml").read_text())
    cfg = TrainConfig(mission="missions/D1.yaml", net=net, seed=seed, total_steps=protocol.total_steps,
                      learning_starts=protocol.learning_starts, epsilon_anneal_steps=protocol.epsilon_anneal_steps,
                      checkpoint_every=protocol.checkpoint_every)
    return train(cfg, run, resume=(run / "config.yaml").exists(), progress=progress)


def eval_job(out: str, net: str, seed: int, checkpoint: str, mission: str, episodes: int) -> str:
    """Evaluate one checkpoint on one mission (skipped if its JSON exists); returns the JSON's path."""
    import torch

    from agent.checkpoint import load_model
    from agent.evaluate import evaluate, write_outputs
    from sim.env import resolve_mission
    run = Path(out) / "runs" / f"{net}_s{seed}"
    path = run / f"eval_{checkpoint}_{mission}.json"
    if path.exists():
        return str(path)
    torch.set_num_threads(1)
    net_, meta = load_model(run / f"{checkpoint}.pt")
    m = resolve_mission(mission)
    result = evaluate(net_, meta, m, episodes, seed=0)
    return str(write_outputs(result, run / f"{checkpoint}.pt", run, m))


def dispatch(fn, calls: list[tuple], ray_address: str | None, use_ray: bool, desc: str) -> list:
    """Run ``fn(*args)`` for every call: in this process one after another, or as Ray tasks."""
    from tqdm import tqdm
    if not use_ray:
        return [fn(*args) for args in tqdm(calls, desc=desc, unit="job")]
    try:
        import ray
    except ImportError:
        raise SystemExit("--ray needs Ray: pip install ray (or run without --ray, one job after another)") from None
    if not ray.is_initialized():
        ray.init(address=ray_address) if ray_address else ray.init()
    remote = ray.remote(num_cpus=1)(fn)
    pending = [remote.remote(*args) for args in calls]
    results = {}
    with tqdm(total=len(pending), desc=desc, unit="job") as bar:
        index = {ref: i for i, ref in enumerate(pending)}
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            results[index[done[0]]] = ray.get(done[0])
            bar.update(1)
    return [results[i] for i in range(len(calls))]


def reproduce(out: str | Path, protocol: Protocol = Protocol(), use_ray: bool = False,
              ray_address: str | None = None) -> Path:
    out = str(out)
    Path(out).mkdir(parents=True, exist_ok=True)
    atomic_yaml(Path(out) / "protocol.yaml", dataclasses.asdict(protocol))
    trainings = [(out, net, seed, protocol, not use_ray) for net in protocol.nets for seed in protocol.seeds]
    dispatch(train_job, trainings, ray_address, use_ray, "training runs")
    evals = [(out, net, seed, ck, mission, protocol.episodes) for net in protocol.nets for seed in protocol.seeds
             for ck in CHECKPOINTS for mission in MISSIONS]
    dispatch(eval_job, evals, ray_address, use_ray, "evaluations")
    return write_results(out, protocol)


def atomic_yaml(path: Path, data) -> None:
    from agent.checkpoint import atomic_write
    atomic_write(path, lambda tmp: Path(tmp).write_text(yaml.safe_dump(data, sort_keys=False)))


# ---------------------------------------------------------------------- the report
def _episodes(run: Path) -> list[dict]:
    with open(run / "episodes.csv") as f:
        return list(csv.DictReader(f))


def _first_success(episodes: list[dict]) -> int | None:
    return next((int(e["end_step"]) for e in episodes if e["outcome"] == "success"), None)


def _spread(values: list[float], fmt: str = "{:.2f}") -> str:
    if len(values) == 1:
        return fmt.format(values[0])
    return f"{fmt.format(np.mean(values))} ± {fmt.format(np.std(values))}"


def write_results(out: str | Path, protocol: Protocol) -> Path:
    """RESULTS.md and figures from the run folders' files (nothing typed in by hand)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.draw import save
    out = Path(out)
    runs = {(net, s): out / "runs" / f"{net}_s{s}" for net in protocol.nets for s in protocol.seeds}
    lines = ["# Results: the paper's protocol, reproduced", "",
             f"Made by `python -m agent.reproduce --out {out}` from the files under `{out}/runs/` "
             f"(protocol: {len(protocol.seeds)} seed(s) {list(protocol.seeds)}, {protocol.total_steps:,} training steps, "
             f"{protocol.episodes} test episodes per checkpoint and destination). Our cells: success % and "
             "mean return [max, min], each the mean ± standard deviation over the seeds; the paper's beside them.", "",
             "## Tables 5 and 6: best and last checkpoints on D1, D2, D3", "",
             "| network | checkpoint | mission | success | mean return [max, min] | paper |",
             "|---|---|---|---:|---|---|"]
    for net in protocol.nets:
        for ck in CHECKPOINTS:
            for mission in MISSIONS:
                rs = [json.loads((runs[(net, s)] / f"eval_{ck}_{mission}.json").read_text()) for s in protocol.seeds
                      if (runs[(net, s)] / f"eval_{ck}_{mission}.json").exists()]
                if not rs:
                    continue
                succ = _spread([100 * r["success_rate"] for r in rs], "{:.0f}")
                mean = _spread([r["mean_return"] for r in rs])
                mx, mn = max(r["max_return"] for r in rs), min(r["min_return"] for r in rs)
                lines.append(f"| {net} | {ck} | {mission} | {succ} % | {mean} [{mx:.2f}, {mn:.2f}] "
                             f"| {PAPER.get((net, ck, mission), '')} |")
    lines += ["", "## Training: first success, wall time", "",
              "| run | episodes | first successful episode at step | successes in the last 100 | wall time |",
              "|---|---:|---:|---:|---|"]
    for (net, s), run in runs.items():
        if not (run / "summary.yaml").exists():
            lines.append(f"| {net} seed {s} | (not finished) | | | |")
            continue
        summary = yaml.safe_load((run / "summary.yaml").read_text())
        eps = _episodes(run)
        first = _first_success(eps)
        lines.append(f"| {net} seed {s} | {summary['episodes']} | {first if first is not None else 'none'} "
                     f"| {summary.get('successes_last_100', '')} | {summary['wall_s'] / 60:.1f} min "
                     f"(paper: {PAPER_WALL_H} h) |")
    fig, axes = plt.subplots(1, len(protocol.nets), figsize=(5 * len(protocol.nets), 4), sharey=True)
    for ax, net in zip(np.atleast_1d(axes), protocol.nets):
        for s in protocol.seeds:
            run = runs[(net, s)]
            if not (run / "episodes.csv").exists():
                continue
            eps = _episodes(run)
            steps = np.array([float(e["end_step"]) for e in eps])
            ret = np.array([float(e["return"]) for e in eps])
            mean100 = np.array([ret[max(0, i - 99):i + 1].mean() for i in range(len(ret))])
            ax.plot(steps, mean100, lw=1.4, label=f"seed {s}")
        ax.axvline(protocol.epsilon_anneal_steps, color="k", ls=":", lw=1)
        ax.set_title(f"{net}: mean return of the last 100 episodes")
        ax.set_xlabel("training step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    np.atleast_1d(axes)[0].set_ylabel("return")
    fig.tight_layout()
    save(fig, out / "learning_curves.png")
    lines += ["", "## Learning curves", "", "![learning curves](learning_curves.png)", ""]
    path = out / "RESULTS.md"
    from agent.checkpoint import atomic_write
    atomic_write(path, lambda tmp: Path(tmp).write_text("\n".join(lines) + "\n"))
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agent.reproduce", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results/paper", help="folder for the runs and RESULTS.md (default %(default)s)")
    p.add_argument("--quick", action="store_true", help="the reduced protocol (one seed, 1,500 steps, 5 episodes)")
    p.add_argument("--seeds", type=int, nargs="+", help="override the seeds (default 0 1 2)")
    p.add_argument("--ray", action="store_true", help="dispatch the jobs as Ray tasks (pip install ray)")
    p.add_argument("--address", default=None, help="with --ray: join this Ray cluster instead of starting one")
    args = p.parse_args(argv)
    protocol = QUICK if args.quick else Protocol()
    if args.seeds:
        protocol = dataclasses.replace(protocol, seeds=tuple(args.seeds))
    path = reproduce(args.out, protocol, use_ray=args.ray, ray_address=args.address)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
