"""The paper's whole protocol: ``python -m agent.reproduce [--out results/paper] [--quick] [--ray]``.

1. Train the three networks on D1 with each seed (the paper's 125,000-step schedule; JNN-3D with the
   settings of ``BEYOND_PAPER``, the only ones not the paper's), one run folder
   each under ``OUT/runs/<net>_s<seed>/``; a folder with ``summary.yaml`` is done and skipped, one with
   ``resume.pt`` is resumed, so the command continues where it was stopped. A folder made with another
   configuration is refused, naming the field that differs.
2. Evaluate ``best`` and ``last`` of every run on D1, D2 and D3 (100 greedy episodes, seed 0), the JSON
   next to the model; an existing JSON is kept.
3. Write the report and its figures from those files only (``write_results``): our Tables 5 and 6
   beside the paper's, last vs best, the learning curves side by side, the first successful episode
   and the time to learn of each run, and the wall time per run. The full protocol in
   ``results/paper`` writes ``docs/RESULTS.md``; anything else writes ``OUT/RESULTS.md`` (``--report``
   chooses). A report's hand-written discussion, from its ``## Discussion`` heading on, is kept.

The runs are independent jobs. Without ``--ray`` they run one after another in this process (no Ray
needed). With ``--ray`` they go to Ray tasks (``pip install ray``): ``ray.init()`` on this machine, or
``--address`` to join a cluster, so a user with more machines runs the protocol in parallel unchanged.
``--quick`` runs a reduced protocol (one seed, a short schedule, a few episodes) that CI exercises;
``--nets`` and ``--seeds`` choose a part of the protocol.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import sys
from dataclasses import dataclass, field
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


BEYOND_PAPER = {"jnn3d": {"observe_setpoint": True, "observe_bearing": True, "n_step": 3}}
"""The protocol's settings beyond the paper, per network (docs/RESULTS.md has the runs without each). With the
vertical actions the setpoint is the integral of past actions: without it the state is not Markov. The
goal's bearing gives its direction at any range (dx, dy / 100 m are hundredths near the goal). n-step returns
carry the effect of a velocity change, which lasts, back to the action."""
BEYOND_PAPER_WORDS = {"observe_setpoint": lambda v: "the body velocity setpoint in the state (3 scalars)" if v else "",
                      "observe_bearing": lambda v: "the goal's bearing in the state (cos, sin)" if v else "",
                      "n_step": lambda v: f"{v}-step returns" if v > 1 else "",
                      "dueling": lambda v: "a dueling head" if v else ""}


@dataclass(frozen=True)
class Protocol:
    seeds: tuple[int, ...] = (0, 1, 2)
    total_steps: int = 125_000
    episodes: int = 100
    nets: tuple[str, ...] = NETS
    learning_starts: int = 1_000
    epsilon_anneal_steps: int = 50_000
    checkpoint_every: int = 25_000
    seeding: int = 1
    """``TrainConfig.seeding``: the protocol's runs were made with the first (one stream from the seed)."""
    beyond_paper: dict[str, dict] = field(
        default_factory=lambda: {net: dict(settings) for net, settings in BEYOND_PAPER.items()})
    """Per network, the ``TrainConfig`` settings that are not the paper's (docs/RESULTS.md says why)."""


QUICK = Protocol(seeds=(0,), total_steps=1_500, episodes=5, learning_starts=200, epsilon_anneal_steps=1_000,
                 checkpoint_every=1_000)
REPORT = "docs/RESULTS.md"
"""Where the full protocol's report goes (``--quick`` and other ``--out`` folders: ``OUT/RESULTS.md``)."""
DISCUSSION = "\n## Discussion"
"""A report's hand-written part starts at this heading; rewriting the report keeps it."""


def run_config(net: str, seed: int, protocol: Protocol):
    """The ``TrainConfig`` of one run of the protocol."""
    from agent.train import TrainConfig
    from sim.task import TaskSpec
    settings = protocol.beyond_paper.get(net, {})
    task_fields = {f.name for f in dataclasses.fields(TaskSpec)}
    task = TaskSpec(state=net, **{k: v for k, v in settings.items() if k in task_fields})
    return TrainConfig(mission="missions/D1.yaml", task=task, seed=seed, total_steps=protocol.total_steps,
                       learning_starts=protocol.learning_starts, epsilon_anneal_steps=protocol.epsilon_anneal_steps,
                       checkpoint_every=protocol.checkpoint_every, seeding=protocol.seeding,
                       **{k: v for k, v in settings.items() if k not in task_fields})


# ---------------------------------------------------------------------- the jobs (top-level: Ray pickles them)
def train_job(out: str, net: str, seed: int, protocol: Protocol, progress: bool = True) -> dict:
    """Train (or resume, or skip) one run; returns its summary."""
    from agent.train import config_differences, flat_config, train
    from sim.config import ConfigError
    run = Path(out) / "runs" / f"{net}_s{seed}"
    cfg = run_config(net, seed, protocol)
    if (run / "config.yaml").exists():  # a run of another protocol must not be taken for this one's
        held = yaml.safe_load((run / "config.yaml").read_text()) or {}
        wanted = flat_config(cfg)
        differ = config_differences(held, cfg, str(run / "config.yaml"))
        if differ:
            first = next(iter(differ))
            raise ConfigError(first, f"this run was made with {differ[first]!r}, the protocol asks for "
                              f"{wanted[first]!r} (differing: {', '.join(differ)}); move the run away or use "
                              "another --out", str(run / "config.yaml"))
    if (run / "summary.yaml").exists():
        return yaml.safe_load((run / "summary.yaml").read_text())
    return train(cfg, run, resume=(run / "config.yaml").exists(), progress=progress)


def eval_job(out: str, net: str, seed: int, checkpoint: str, mission: str, episodes: int) -> str:
    """Evaluate one checkpoint on one mission (skipped if its JSON exists); returns the JSON's path."""
    import torch

    from agent.checkpoint import load_model
    from agent.evaluation import evaluate, write_outputs
    from sim.mission_loader import resolve_mission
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
              ray_address: str | None = None, report: str | Path | None = None) -> Path:
    """Train, evaluate, then write the report (``report``, default ``OUT/RESULTS.md``); returns its path."""
    out = str(out)
    Path(out).mkdir(parents=True, exist_ok=True)
    atomic_yaml(Path(out) / "protocol.yaml", dataclasses.asdict(protocol))
    trainings = [(out, net, seed, protocol, not use_ray) for net in protocol.nets for seed in protocol.seeds]
    dispatch(train_job, trainings, ray_address, use_ray, "training runs")
    evals = [(out, net, seed, ck, mission, protocol.episodes) for net in protocol.nets for seed in protocol.seeds
             for ck in CHECKPOINTS for mission in MISSIONS]
    dispatch(eval_job, evals, ray_address, use_ray, "evaluations")
    return write_results(out, protocol, report)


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


LEARNED_RETURN = 150.0
"""A run has learned D1 once the mean return of 100 consecutive training episodes reaches this."""


def _mean100(episodes: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    steps = np.array([float(e["end_step"]) for e in episodes])
    ret = np.array([float(e["return"]) for e in episodes])
    csum = np.concatenate([[0.0], np.cumsum(ret)])
    lo = np.maximum(0, np.arange(len(ret)) - 99)
    return steps, (csum[1:] - csum[lo]) / (np.arange(len(ret)) + 1 - lo)


def _results_table(runs: dict, nets, seeds) -> list[str]:
    lines = ["| network | checkpoint | mission | success | mean return [max, min] | share of best possible | paper |",
             "|---|---|---|---:|---|---:|---|"]
    for net in nets:
        for ck in CHECKPOINTS:
            for mission in MISSIONS:
                files = [runs[(net, s)] / f"eval_{ck}_{mission}.json" for s in seeds]
                rs = [json.loads(f.read_text()) for f in files if f.exists()]
                if not rs:
                    continue
                succ = _spread([100 * r["success_rate"] for r in rs], "{:.0f}")
                mean = _spread([r["mean_return"] for r in rs])
                share = _spread([100 * r["mean_share_of_best"] for r in rs], "{:.1f}")
                mx, mn = max(r["max_return"] for r in rs), min(r["min_return"] for r in rs)
                lines.append(f"| {net} | {ck} | {mission} | {succ} % | {mean} [{mx:.2f}, {mn:.2f}] | {share} % "
                             f"of {rs[0]['best_possible_return']:.0f} | {PAPER.get((net, ck, mission), '')} |")
    return lines


def _eval_cell(run: Path, checkpoint: str, mission: str) -> str:
    path = run / f"eval_{checkpoint}_{mission}.json"
    if not path.exists():
        return "-"
    result = json.loads(path.read_text())
    return f"{100 * result['success_rate']:.0f} % ({result['mean_return']:.1f})"


def _link(path: Path, report: Path) -> str:
    return os.path.relpath(path, report.parent).replace(os.sep, "/")


def write_results(out: str | Path, protocol: Protocol, report: str | Path | None = None) -> Path:
    """The report and its figures from the run folders' files (nothing typed in by hand).

    A report that exists already keeps its hand-written part, from the ``## Discussion`` heading on.
    Runs under ``OUT/ablations/<name>_s<seed>/`` (other configurations, e.g. the paper's JNN-3D state) get
    a table of their own.
    """
    from agent.checkpoint import atomic_write
    out = Path(out)
    report = Path(report) if report is not None else out / "RESULTS.md"
    runs = {(net, s): out / "runs" / f"{net}_s{s}" for net in protocol.nets for s in protocol.seeds}
    lines = _report_head(out, protocol)
    lines += ["## Tables 5 and 6: best and last checkpoints on D1, D2, D3", ""]
    lines += _results_table(runs, protocol.nets, protocol.seeds)
    lines += _training_table(runs)
    lines += _curves_section(out, runs, protocol, report)
    first_seed = protocol.seeds[0]
    pictures = [(net, runs[(net, first_seed)] / "eval_best_D1_trajectories.png") for net in protocol.nets]
    pictures = [(net, pic) for net, pic in pictures if pic.exists()]
    if pictures:
        lines += [f"## Test flights on D1, `best` of seed {first_seed}", "",
                  " ".join(f"![{net}]({_link(pic, report)})" for net, pic in pictures), ""]
    lines += _ablations_table(out, protocol)
    old = report.read_text() if report.exists() else ""
    discussion = old[old.index(DISCUSSION):] if DISCUSSION in old else ""
    report.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(report, lambda tmp: Path(tmp).write_text("\n".join(lines) + "\n" + discussion))
    return report


def _report_head(out: Path, protocol: Protocol) -> list[str]:
    lines = ["# Results: the paper's protocol, reproduced", "",
             f"Made by `python -m agent.reproduce --out {out}` from the files under `{out}/runs/` "
             f"(protocol: {len(protocol.seeds)} seed(s) {list(protocol.seeds)}, {protocol.total_steps:,} training "
             f"steps on D1, {protocol.episodes} test episodes per checkpoint and destination, test seeds "
             f"0-{protocol.episodes - 1}). "
             "Our cells: success % and mean return [max, min]; success, mean and share are the mean ± standard "
             "deviation over the seeds, max and min over all their episodes. The paper's cells beside them.", ""]
    for net, settings in protocol.beyond_paper.items():
        words = [BEYOND_PAPER_WORDS[k](v) for k, v in settings.items()]
        lines += [f"Not in the paper: {net} learns with {', '.join(w for w in words if w)}; see the discussion.", ""]
    return lines


def _training_table(runs: dict) -> list[str]:
    lines = ["", "## Training: time to the first successes, time to learn, wall time", "",
             f"'Learned at' is the step at which the mean return of 100 consecutive training episodes first reached "
             f"{LEARNED_RETURN:.0f}.", "",
             "| run | episodes | first success at step | learned at step | successes in the last 100 | steps/s "
             "| wall time |",
             "|---|---:|---:|---:|---:|---:|---|"]
    total_s = 0.0
    for (net, s), run in runs.items():
        if not (run / "summary.yaml").exists():
            lines.append(f"| {net} seed {s} | (not finished) | | | | | |")
            continue
        summary = yaml.safe_load((run / "summary.yaml").read_text())
        eps = _episodes(run)
        first = _first_success(eps)
        steps, mean100 = _mean100(eps)
        learned = steps[np.argmax(mean100 >= LEARNED_RETURN)] if (mean100 >= LEARNED_RETURN).any() else None
        total_s += summary["wall_s"]
        lines.append(f"| {net} seed {s} | {summary['episodes']} | {first if first is not None else 'none'} "
                     f"| {f'{learned:.0f}' if learned is not None else 'never'} "
                     f"| {summary.get('successes_last_100', '')} | {summary['steps_per_s']:.1f} "
                     f"| {summary['wall_s'] / 60:.1f} min "
                     f"(paper: {PAPER_WALL_H} h) |")
    lines += ["", f"The runs' wall times add up to {total_s / 3600:.2f} h (the paper: 40 h per run). A run's wall time "
              "and steps/s depend on how many runs shared the machine's cores with it; see the discussion."]
    return lines


def _curves_section(out: Path, runs: dict, protocol: Protocol, report: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sim.draw import save
    fig, axes = plt.subplots(1, len(protocol.nets), figsize=(5 * len(protocol.nets), 4), sharey=True)
    for ax, net in zip(np.atleast_1d(axes), protocol.nets):
        for s in protocol.seeds:
            run = runs[(net, s)]
            if not (run / "episodes.csv").exists():
                continue
            steps, mean100 = _mean100(_episodes(run))
            ax.plot(steps, mean100, lw=1.4, label=f"seed {s}")
        ax.axvline(protocol.epsilon_anneal_steps, color="k", ls=":", lw=1)
        ax.axhline(LEARNED_RETURN, color="0.5", ls="--", lw=0.8)
        ax.set_title(f"{net}: mean return of the last 100 episodes")
        ax.set_xlabel("training step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    np.atleast_1d(axes)[0].set_ylabel("return")
    fig.tight_layout()
    curves = save(fig, out / "learning_curves.png")
    return ["", "## Learning curves", "",
            "The mean return of the last 100 training episodes per seed; the dotted line ends epsilon's annealing, "
            f"the dashed one is {LEARNED_RETURN:.0f}. Each run's own curve (every episode and the mean, in the "
            "paper's style) is its `learning_curve.png`.", "", f"![learning curves]({_link(curves, report)})", ""]


def _ablations_table(out: Path, protocol: Protocol) -> list[str]:
    from agent.train import config_differences, train_config
    ablations = sorted((out / "ablations").glob("*_s*")) if (out / "ablations").is_dir() else []
    if not ablations:
        return []
    lines = ["## Other configurations", "",
             "Runs beside the protocol, each folder with its `config.yaml`, episodes and evaluations. Cells: "
             "success % (mean return) over the 100 test episodes.", "",
             "| run | network, seed | differs from the protocol's run in | D1 best | D1 last | D2 best | D3 best "
             "| episodes | steps/s | wall time |", "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for run in ablations:
        held = yaml.safe_load((run / "config.yaml").read_text())
        cfg = train_config(held, str(run / "config.yaml"), record=True)
        summary = yaml.safe_load((run / "summary.yaml").read_text())
        differ = ", ".join(f"{k} {v}" for k, v in
                           config_differences(held, run_config(cfg.net, cfg.seed, protocol)).items())
        cells = [_eval_cell(run, ck, mission) for ck, mission in (("best", "D1"), ("last", "D1"), ("best", "D2"),
                                                                  ("best", "D3"))]
        lines.append(f"| `{run.relative_to(out)}` | {cfg.net}, seed {cfg.seed} | {differ or 'nothing'} | "
                     f"{' | '.join(cells)} | {summary['episodes']} | {summary['steps_per_s']:.1f} | "
                     f"{summary['wall_s'] / 60:.1f} min |")
    lines.append("")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agent.reproduce", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="results/paper", help="folder for the runs and RESULTS.md (default %(default)s)")
    p.add_argument("--quick", action="store_true", help="the reduced protocol (one seed, 1,500 steps, 5 episodes)")
    p.add_argument("--seeds", type=int, nargs="+", help="override the seeds (default 0 1 2)")
    p.add_argument("--nets", nargs="+", choices=NETS, help="only these networks (default all three)")
    p.add_argument("--report", default=None,
                   help=f"the report's path (default {REPORT} for the full protocol in results/paper, else "
                        "OUT/RESULTS.md)")
    p.add_argument("--ray", action="store_true", help="dispatch the jobs as Ray tasks (pip install ray)")
    p.add_argument("--address", default=None, help="with --ray: join this Ray cluster instead of starting one")
    args = p.parse_args(argv)
    protocol = QUICK if args.quick else Protocol()
    if args.seeds:
        protocol = dataclasses.replace(protocol, seeds=tuple(args.seeds))
    if args.nets:
        protocol = dataclasses.replace(protocol, nets=tuple(args.nets))
    report = args.report
    if report is None and not args.quick and Path(args.out) == Path("results/paper"):
        report = REPORT
    path = reproduce(args.out, protocol, use_ray=args.ray, ray_address=args.address, report=report)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
