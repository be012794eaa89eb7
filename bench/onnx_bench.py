"""ONNX bench: the exported generalist against its torch network -- parity, decision time and memory, in one run.

1. **Parity** on observations recorded from held-out suite episodes (the procedural suite, procedural:10000-10049 x
   4 addresses, draw 0, exact camera, shield and navigator: every observation the network was shown), each
   evaluated at batch 1 (as a flight decides) by torch and by ONNX Runtime: the largest |dQ|, the largest |dQ|
   over the observation's largest |Q| (normwise), the same greedy action, the smallest gap between an
   observation's two best Q-values; beside them each runtime's distance from a float64 evaluation of the same
   weights (what float32 itself costs), and torch's own batch-1 against batch-N difference. Then the same suite
   flown again with the ONNX network: the episodes that end otherwise (outcome, steps, return).
2. **Decision time** (timed first, before the parity section's large batches) after a frame, one thread, batch
   1, on validation worlds (procedural:5000 on), torch and ONNX Runtime interleaved episode by episode, the
   vehicles flying the same episodes: the network alone, and the whole ``agent.flight.pilot.Pilot.decide``
   (observation, navigator, network, shield, setpoint): p50, p99, mean.
3. **Memory**: a fresh process per runtime (the ONNX one with torch made unimportable) loads the network and flies
   the Pilot through one episode; its resident set after loading and after the flight, and its peak (``VmHWM``;
   ``ru_maxrss`` would carry the bench's own peak across the child's exec).

Run:  python bench/onnx_bench.py            (about two minutes on 2 free cores)
      python bench/onnx_bench.py --quick    (a smoke run: 8 suite episodes, 4 validation episodes)
Writes results/onnx/bench.json (atomically). The last stdout line is the JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import LoadMeter  # bench/machine.py, next to this script
from record import write_record

REPO_ROOT = Path(__file__).resolve().parent.parent
TORCH_MODEL = REPO_ROOT / "models" / "generalist" / "last.pt"
ONNX_MODEL = REPO_ROOT / "models" / "generalist" / "last.onnx"
HELD_OUT, VALIDATION = "procedural:10000-10049", "procedural:5000-5049"


def suite_tasks(worlds: str, episodes: int):
    from agent import suite
    from sim.mission_loader import resolve_mission
    tasks = suite.suite_tasks(resolve_mission("missions/D1.yaml"), suite.parse_worlds(worlds, "bench"), 4, 0,
                              suite.DEFAULT_DISTANCE_M)
    return tasks[:episodes]


def one_by_one(net, obs: dict[str, np.ndarray]) -> np.ndarray:
    return np.concatenate([net.q_values({k: v[i:i + 1] for k, v in obs.items()}) for i in range(len(obs["image"]))])


def float64_q(torch_net, obs: dict[str, np.ndarray]) -> np.ndarray:
    """Q of the same weights in float64 (the image through the same uint8 quantisation)."""
    import copy

    import torch

    from agent.networks import obs_to_tensors
    net64 = copy.deepcopy(torch_net).double()
    q = []
    for i in range(0, len(obs["image"]), 500):  # in chunks: the whole suite's float64 activations would take GBs
        image, scalars = obs_to_tensors({k: v[i:i + 500] for k, v in obs.items()})
        with torch.no_grad():
            q.append(net64(image.double(), None if scalars is None else scalars.double()).numpy())
    return np.concatenate(q)


def parity(torch_net, onnx_net, meta, episodes: int) -> dict:
    """Section 1 of the module docstring."""
    from agent.evaluation import evaluate
    from agent.navigator import Navigation
    from agent.onnx_model import scaled_difference
    from agent.shield import CollisionPrevention
    from agent.testing.recorded import RecordedNetwork
    tasks = suite_tasks(HELD_OUT, episodes)
    recorder = RecordedNetwork(torch_net)
    flown = {"torch": evaluate(recorder, meta, tasks, seed=0, prevention=CollisionPrevention(),
                               navigation=Navigation())}
    flown["onnx"] = evaluate(onnx_net, meta, tasks, seed=0, prevention=CollisionPrevention(), navigation=Navigation())
    obs = recorder.batch()
    q_t, q_o, q_64 = one_by_one(torch_net, obs), one_by_one(onnx_net, obs), float64_q(torch_net, obs)
    top2 = np.sort(q_t, axis=1)[:, -2:]
    keys = ("outcome_per_episode", "steps_per_episode", "returns")
    differ = [i for i in range(len(tasks)) if any(flown["torch"][k][i] != flown["onnx"][k][i] for k in keys)]
    return {"observations": int(q_t.shape[0]), "episodes": len(tasks), "suite": f"{HELD_OUT} x 4, draw 0",
            "max_abs_dq": float(np.abs(q_o - q_t).max()), "max_normwise_dq": float(scaled_difference(q_o, q_t).max()),
            "max_abs_q": float(np.abs(q_t).max()), "same_greedy": int((q_o.argmax(1) == q_t.argmax(1)).sum()),
            "min_top2_gap": float((top2[:, 1] - top2[:, 0]).min()),
            "torch_vs_float64": float(np.abs(q_t - q_64).max()), "onnx_vs_float64": float(np.abs(q_o - q_64).max()),
            "torch_batch1_vs_batch": float(np.abs(q_t - torch_net.q_values(obs)).max()),
            "success_torch": flown["torch"]["success_rate"], "success_onnx": flown["onnx"]["success_rate"],
            "episodes_ending_otherwise": differ}


class Timed:
    """A network whose every ``q_values`` call is timed into ``ms``."""

    def __init__(self, net):
        self.net, self.ms = net, []

    def q_values(self, obs):
        t0 = time.perf_counter()
        q = self.net.q_values(obs)
        self.ms.append((time.perf_counter() - t0) * 1e3)
        return q


def fly_pilot(net, meta, task, seed: int) -> tuple[list[float], list[int]]:
    """One episode of ``task`` in the one-vehicle environment, decided by a Pilot with shield and navigator
    (``agent.fly``'s) from the environment's frames: (each ``decide``'s ms, the actions)."""
    from agent.flight.pilot import Pilot
    from agent.navigator import Navigation
    from agent.shield import CollisionPrevention
    from sim.camera import render_depth
    from sim.env import DeliveryVecEnv
    env = DeliveryVecEnv(num_envs=1, mission=task, task=meta.task)
    pilot = Pilot(task, net, meta.task, prevention=CollisionPrevention(), navigation=Navigation())
    _, info = env.reset(seed=seed)
    pilot.engage(float(info["yaw_rad"][0]))
    ms, actions = [], []
    while True:
        pos, yaw = info["pos_ned"][0], float(info["yaw_rad"][0])
        pilot.step_ended(pos)
        depth = render_depth(env.world, pos[None], np.array([yaw]), env.camera)[0]
        t0 = time.perf_counter()
        action, _ = pilot.decide(depth, pos, yaw)
        ms.append((time.perf_counter() - t0) * 1e3)
        actions.append(action)
        _, _, term, trunc, info = env.step(np.array([action]))
        if term[0] or trunc[0]:
            return ms, actions


def stats(ms: list[float]) -> dict:
    x = np.asarray(ms)
    return {"p50": round(float(np.median(x)), 4), "p99": round(float(np.percentile(x, 99)), 4),
            "mean": round(float(x.mean()), 4), "n": int(x.size)}


def decision_times(nets: dict, meta, episodes: int) -> dict:
    """Section 2 of the module docstring."""
    tasks = suite_tasks(VALIDATION, episodes)
    timed = {name: Timed(net) for name, net in nets.items()}
    for name in timed:  # compile the numba kernels and warm both runtimes outside the figures
        fly_pilot(timed[name], meta, tasks[0], 0)
        timed[name].ms.clear()
    decide = {name: [] for name in nets}
    same = True
    for i, task in enumerate(tasks):
        flown = {}
        for name in nets:
            ms, flown[name] = fly_pilot(timed[name], meta, task, i)
            decide[name] += ms
        same &= len({tuple(a) for a in flown.values()}) == 1
    return {"episodes": len(tasks), "worlds": VALIDATION, "same_actions": bool(same),
            **{name: {"network_ms": stats(timed[name].ms), "decide_ms": stats(decide[name])} for name in nets}}


MEMORY_PROBE = """
import sys, json
sys.path.insert(0, {bench!r})
import onnx_bench
from agent.network_file import load_network
def status_kib(field):
    return int(next(l for l in open('/proc/self/status') if l.startswith(field + ':')).split()[1])
net, meta = load_network({model!r})
loaded = status_kib('VmRSS')
onnx_bench.fly_pilot(net, meta, onnx_bench.suite_tasks({worlds!r}, 1)[0], 0)
print(json.dumps({{"rss_after_load_mib": loaded / 1024, "rss_after_flight_mib": status_kib('VmRSS') / 1024,
                  "peak_rss_mib": status_kib('VmHWM') / 1024, "torch_imported": "torch" in sys.modules}}))
"""


def memory(model: Path, block_torch: bool) -> dict:
    """Section 3: a fresh process loads ``model`` and flies one validation episode."""
    from agent.testing.no_torch import environ_without_torch
    with tempfile.TemporaryDirectory() as blocker:
        env = environ_without_torch(blocker) if block_torch else dict(os.environ)
        code = MEMORY_PROBE.format(bench=str(Path(__file__).parent), model=str(model), worlds=VALIDATION)
        out = subprocess.run([sys.executable, "-c", code], env=env, cwd=REPO_ROOT, capture_output=True, text=True,
                             check=True)
    return {k: round(v, 1) if isinstance(v, float) else v for k, v in json.loads(out.stdout.splitlines()[-1]).items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=str(REPO_ROOT / "results" / "onnx" / "bench.json"))
    args = parser.parse_args(argv)
    import onnxruntime
    import torch

    from agent.network_file import load_network
    meter = LoadMeter()
    torch_net, meta = load_network(TORCH_MODEL)
    onnx_net, _ = load_network(ONNX_MODEL)
    result = {}
    result["decision"] = d = decision_times({"torch": torch_net, "onnx": onnx_net}, meta, 4 if args.quick else 40)
    for name in ("torch", "onnx"):
        for part in ("network_ms", "decide_ms"):
            s = d[name][part]
            print(f"decision   {name:<6} {part[:-3]:<8} p50 {s['p50']:.3f} ms  p99 {s['p99']:.3f}  mean {s['mean']:.3f}"
                  f"  ({s['n']} decisions)")
    for part in ("network_ms", "decide_ms"):
        ratio = d["torch"][part]["p50"] / d["onnx"][part]["p50"]
        d[f"{part[:-3]}_p50_ratio_torch_over_onnx"] = round(ratio, 2)
        print(f"decision   {part[:-3]} p50: torch / ONNX Runtime = {ratio:.2f} x; same actions: {d['same_actions']}")
    result["parity"] = parity(torch_net, onnx_net, meta, 8 if args.quick else 200)
    p = result["parity"]
    print(f"parity     {p['observations']} observations of {p['episodes']} held-out episodes ({p['suite']}): "
          f"|dQ| <= {p['max_abs_dq']:.2e} (|Q| up to {p['max_abs_q']:.1f}; normwise {p['max_normwise_dq']:.1e}), "
          f"same greedy action {p['same_greedy']}/{p['observations']}, smallest top-2 gap {p['min_top2_gap']:.2e}")
    print(f"           float32 itself: torch {p['torch_vs_float64']:.2e}, ONNX Runtime {p['onnx_vs_float64']:.2e} from "
          f"float64; torch batch 1 vs batch {p['torch_batch1_vs_batch']:.2e}")
    print(f"           the suite flown by each: {100 * p['success_torch']:.1f} / {100 * p['success_onnx']:.1f} %, "
          f"{len(p['episodes_ending_otherwise'])} episodes ending otherwise")
    meter.report(result)  # over the timed sections (the memory probes below are child processes)
    result["memory"] = {"torch": memory(TORCH_MODEL, False), "onnx": memory(ONNX_MODEL, True)}
    for name, m in result["memory"].items():
        print(f"memory     {name:<6} resident after loading {m['rss_after_load_mib']:.0f} MiB, after the flight "
              f"{m['rss_after_flight_mib']:.0f} MiB, peak {m['peak_rss_mib']:.0f} MiB (torch imported: "
              f"{m['torch_imported']})")
    result["machine"] = {"python": platform.python_version(), "torch": torch.__version__,
                         "onnxruntime": onnxruntime.__version__, "cpus": os.cpu_count(), "threads": 1}
    if not args.quick:
        write_record(args.out, result, indent=1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
