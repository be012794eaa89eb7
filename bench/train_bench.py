"""Training benchmark: Double DQN updates/s per network, a textbook baseline, and a real training loop.

What it measures (CPU, torch limited to 1 intra-op thread, as ``agent.train`` runs), each network
configured as ``agent.reproduce`` trains it (JNN-3D with the setpoint and the goal's bearing in its state
and 3-step returns):

1. Learner updates/s at batch 32 for each network (cnn, jnn2d, jnn3d): the project's
   ``agent.dqn.ddqn_update`` (fused Adam from ``make_optimizer``, soft update with
   ``torch._foreach_lerp_``). One timed update = ``memory.sample(32)`` -> ``to_tensors`` ->
   ``ddqn_update``, i.e. a learning step exactly as the training loop does it. The ``ReplayMemory``
   is filled with real ``DeliveryVecEnv`` observations (random actions, images quantised to uint8).
2. The textbook baseline in the same run, on the same memory: the same network (same initial
   weights) and the same Double DQN target and Huber loss, but default ``torch.optim.Adam(params, lr)``
   (not fused) and a copy-based soft update (``baseline_update`` below, the reference, not project
   code). Ours and the baseline alternate repeat by repeat, so a busy machine slows both alike;
   the ratio ours/baseline is reported per network.
3. Env steps/s of the real training loop: ``agent.train.train()`` for jnn3d and jnn2d (a short
   schedule into a temporary directory, no resume checkpoint), read from ``summary["steps_per_s"]``.
   Against the learner-only rate of item 1 this gives the env + acting share of a training step,
   ``env_overhead = 1 - train_sps / updates_per_s``, and the projected wall time of the paper's
   125,000-step schedule, ``125000 / train_sps``. The first ``learning_starts`` steps learn
   nothing, which biases both: the share is understated (it can come out negative on a short
   schedule) and the projection is optimistic. ``env_overhead_corrected`` counts only the steps
   that learned: ``1 - (steps - learning_starts) / updates_per_s / wall_s``, i.e. the fraction of
   the loop's wall time not spent in learning steps.

4. The generalist (issue 13): the same training loop over a task pool (``GENERALIST``: JNN-3D with the
   horizontal actions, the goal's bearing, a stack of 4 frames, 3-step returns, 8 vehicles,
   ``procedural:0-999``: the shipped ``models/generalist``), its env
   steps/s and learner updates/s, and the projected wall time of its ``total_steps``; and the
   environment alone, random actions, 8 vehicles, stepping D1 and stepping the pool (each episode a
   new task: a world drawn, its columns cleared, the stack rebuilt), with their ratio. The same loop under
   collision prevention and with randomised sensors (``VARIANTS``), with their ratios to it.

Each update rate is the best of 3 repeats of >= 1 s (``--quick``: best of 2, >= 0.3 s), after a
warm-up. Timings are wall-clock; the CPU time other processes took during the run is printed,
since a busy machine lowers every figure.

Run:  python bench/train_bench.py          (about 2 minutes on 2 free cores)
      python bench/train_bench.py --quick  (smoke run)
The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from machine import LoadMeter  # bench/machine.py, next to this script
from torch import nn

from agent.dqn import ddqn_update, make_optimizer, to_tensors
from agent.networks import QNetwork, count_parameters
from agent.replay import ReplayMemory, quantize
from agent.reproduce import Protocol, run_config
from agent.train import TrainConfig, train
from sim.env import DeliveryVecEnv
from sim.randomise import SensorRandomisation
from sim.task import TaskSpec
from sim.tasks import TaskPool

REPO_ROOT = Path(__file__).resolve().parent.parent

MISSION = str(REPO_ROOT / "missions/D1.yaml")
NETS = ("cnn", "jnn2d", "jnn3d")
TRAIN_NETS = ("jnn3d", "jnn2d")
BATCH_SIZE = 32
GAMMA, TAU, LEARNING_RATE = 0.99, 0.01, 0.00025  # the paper's (TrainConfig defaults)
PAPER_STEPS = 125_000
FILL_ENVS = 16  # vehicles stepped together to fill the replay memory quickly
WARMUP_UPDATES = 5
THREADS = 1


# ---------------------------------------------------------------------------------------------
# The textbook baseline (the reference, not project code)
# ---------------------------------------------------------------------------------------------


def baseline_update(online: nn.Module, target: nn.Module, optimizer: torch.optim.Optimizer,
                    batch: dict[str, torch.Tensor], gamma: float, tau: float) -> float:
    """One textbook Double DQN step: default Adam, soft update by copying a new tensor per parameter."""
    with torch.no_grad():
        best_next = online(batch["next_image"], batch["next_scalars"]).argmax(dim=1, keepdim=True)
        next_value = target(batch["next_image"], batch["next_scalars"]).gather(1, best_next).squeeze(1)
        discount = gamma ** batch["steps"].float()  # n-step returns bootstrap with gamma ** n
        y = batch["reward"] + discount * (1.0 - batch["terminated"].float()) * next_value
    q = online(batch["image"], batch["scalars"]).gather(1, batch["action"].unsqueeze(1)).squeeze(1)
    loss = F.smooth_l1_loss(q, y)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    for tp, p in zip(target.parameters(), online.parameters()):
        tp.data.copy_(tau * p.data + (1 - tau) * tp.data)
    return loss.item()


# ---------------------------------------------------------------------------------------------
# Replay memory with real observations
# ---------------------------------------------------------------------------------------------


def filled_memory(net: str, transitions: int, seed: int, task: TaskSpec | None = None
                  ) -> tuple[ReplayMemory, DeliveryVecEnv]:
    """A ReplayMemory holding about ``transitions`` real transitions of ``net``'s state as the protocol trains
    it, or of ``task`` (random actions on D1)."""
    env = DeliveryVecEnv(num_envs=FILL_ENVS, mission=MISSION, task=task or protocol_config(net, seed).task)
    space = env.single_observation_space
    n_scalars = space["scalars"].shape[0] if "scalars" in space.spaces else 0
    memory = ReplayMemory(transitions + 2 * FILL_ENVS, FILL_ENVS, space["image"].shape, n_scalars, seed=seed)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    memory.add_observation(quantize(obs["image"]), obs.get("scalars"))
    resetting = np.zeros(FILL_ENVS, dtype=bool)
    n_actions = int(env.single_action_space.n)
    for _ in range(-(-transitions // FILL_ENVS)):
        actions = rng.integers(0, n_actions, size=FILL_ENVS)
        obs, reward, terminated, truncated, _ = env.step(actions)
        memory.add_step(actions, reward, terminated, ~resetting)
        memory.add_observation(quantize(obs["image"]), obs.get("scalars"))
        resetting = terminated | truncated
    return memory, env


# ---------------------------------------------------------------------------------------------
# Timing
# ---------------------------------------------------------------------------------------------


def rate_per_s(step, min_s: float) -> float:
    """Calls of ``step()`` per second over one stretch of >= min_s."""
    calls = 0
    t0 = time.perf_counter()
    while True:
        step()
        calls += 1
        elapsed_s = time.perf_counter() - t0
        if elapsed_s >= min_s:
            return calls / elapsed_s


def best_rates_interleaved(steps: dict, min_s: float, repeats: int) -> dict[str, float]:
    """Best-of-``repeats`` rate per named step; the contenders alternate within each repeat."""
    best_per_s = dict.fromkeys(steps, 0.0)
    for _ in range(repeats):
        for name, step in steps.items():
            best_per_s[name] = max(best_per_s[name], rate_per_s(step, min_s))
    return best_per_s


def bench_updates(net: str, memory: ReplayMemory, env: DeliveryVecEnv, min_s: float, repeats: int,
                  seed: int) -> dict[str, float]:
    """updates/s of ddqn_update (ours) and baseline_update, plus sample + to_tensors alone, for one network."""
    cfg = protocol_config(net, seed)
    n_step = cfg.n_step
    torch.manual_seed(seed)
    initial = QNetwork(env.single_observation_space, int(env.single_action_space.n), dueling=cfg.dueling)

    def learner(update, make_opt):
        online = copy.deepcopy(initial)
        target = copy.deepcopy(initial)
        optimizer = make_opt(online)

        def step() -> None:
            update(online, target, optimizer, to_tensors(memory.sample(BATCH_SIZE, n_step, GAMMA)), GAMMA, TAU)

        for _ in range(WARMUP_UPDATES):
            step()
        return step

    steps = {
        "ours": learner(ddqn_update, lambda net_: make_optimizer(net_, LEARNING_RATE)),
        "baseline": learner(baseline_update, lambda net_: torch.optim.Adam(net_.parameters(), LEARNING_RATE)),
        "sample": lambda: to_tensors(memory.sample(BATCH_SIZE, n_step, GAMMA)),
    }
    rates = best_rates_interleaved(steps, min_s, repeats)
    rates["parameters"] = count_parameters(initial)
    return rates


def protocol_config(net: str, seed: int) -> TrainConfig:
    """``net`` as ``agent.reproduce`` trains it (JNN-3D: ``agent.reproduce.BEYOND_PAPER``)."""
    return dataclasses.replace(run_config(net, seed, Protocol()), mission=MISSION, torch_threads=THREADS)


def bench_train(net: str, total_steps: int, learning_starts: int, seed: int) -> dict:
    """agent.train.train() on a short schedule in a temporary directory; its summary."""
    cfg = dataclasses.replace(protocol_config(net, seed), total_steps=total_steps, learning_starts=learning_starts,
                              replay_size=10_000, checkpoint_every=total_steps + 1)
    with tempfile.TemporaryDirectory(prefix=f"train_bench_{net}_") as out:
        return train(cfg, out, progress=False)


GENERALIST = TrainConfig(task=TaskSpec(state="jnn3d", actions="horizontal", frame_stack=4, observe_bearing=True),
                         n_step=3, num_envs=8, tasks=TaskPool(worlds="procedural:0-999"), total_steps=100_000,
                         torch_threads=THREADS)
"""The shipped generalist's training configuration (issue 13, ``models/generalist/config.yaml``)."""


VARIANTS = {"shield": {"collision_prevention": True}, "sensors": {"randomise": SensorRandomisation()}}
"""The generalist's configuration trained under collision prevention (``agent.shield``; the fifth run,
``results/generalist/gen5_shield``) and with randomised sensors (``sim.randomise``; ``models/generalist_sensors``)."""


def bench_generalist_train(total_steps: int, learning_starts: int, seed: int, **changes) -> dict:
    cfg = dataclasses.replace(GENERALIST, mission=MISSION, total_steps=total_steps, learning_starts=learning_starts,
                              replay_size=10_000, checkpoint_every=total_steps + 1, seed=seed, **changes)
    with tempfile.TemporaryDirectory(prefix="train_bench_generalist_") as out:
        return train(cfg, out, progress=False)


def env_steps_per_s(tasks: TaskPool | None, steps: int, seed: int) -> float:
    """Random-action env steps/s (all vehicles) of GENERALIST's task on D1, or over ``tasks``."""
    env = DeliveryVecEnv(GENERALIST.num_envs, MISSION, task=GENERALIST.task, tasks=tasks)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    for _ in range(20):  # warm-up: compiled kernels, the first worlds
        env.step(rng.integers(0, 3, env.num_envs))
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(rng.integers(0, 3, env.num_envs))
    return steps * env.num_envs / (time.perf_counter() - t0)


def env_share_corrected(summary: dict, learning_starts: int, updates_per_s: float) -> float:
    """Fraction of the training loop's wall time not spent in learning steps (env, acting, bookkeeping)."""
    learn_s = max(summary["steps"] - learning_starts, 0) / updates_per_s
    wall_s = summary["steps"] / float(summary["steps_per_s"])  # unrounded, unlike summary["wall_s"]
    return 1.0 - learn_s / wall_s


# ---------------------------------------------------------------------------------------------
# Machine load
# ---------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------------


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="short timings and a short training loop (smoke run)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the networks, the fill actions and training")
    args = parser.parse_args()
    min_s, repeats = (0.3, 2) if args.quick else (1.0, 3)
    total_steps, learning_starts = (600, 100) if args.quick else (3000, 200)
    fill_transitions = 256 if args.quick else 1024
    torch.set_num_threads(THREADS)
    torch.set_flush_denormal(True)  # as agent.train does

    load = LoadMeter()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s); batch {BATCH_SIZE}; "
          f"{'quick' if args.quick else 'full'} run (best of {repeats} x >= {min_s:g} s; "
          f"train {total_steps} steps, learning from {learning_starts})")

    result: dict = {}
    for net in NETS:
        memory, env = filled_memory(net, fill_transitions, args.seed)
        rates = bench_updates(net, memory, env, min_s, repeats, args.seed)
        env.close()
        result[f"updates_per_s_{net}"] = rates["ours"]
        result[f"baseline_updates_per_s_{net}"] = rates["baseline"]
        result[f"ratio_vs_baseline_{net}"] = rates["ours"] / rates["baseline"]
        result[f"sample_per_s_{net}"] = rates["sample"]
        print(f"updates/s      {net:<6s} {rates['ours']:9,.1f} ours  {rates['baseline']:9,.1f} baseline  "
              f"ratio {rates['ours'] / rates['baseline']:5.2f} x   ({rates['parameters']:,} weights; "
              f"image {tuple(env.single_observation_space['image'].shape)}; "
              f"sample + to_tensors alone {rates['sample']:,.0f}/s, {len(memory)} transitions)")

    for net in TRAIN_NETS:
        summary = bench_train(net, total_steps, learning_starts, args.seed)
        train_sps = float(summary["steps_per_s"])
        updates_per_s = result[f"updates_per_s_{net}"]
        overhead = 1.0 - train_sps / updates_per_s
        overhead_corrected = env_share_corrected(summary, learning_starts, updates_per_s)
        projected_min = PAPER_STEPS / train_sps / 60.0
        result[f"train_sps_{net}"] = train_sps
        result[f"env_overhead_{net}"] = overhead
        result[f"env_overhead_corrected_{net}"] = overhead_corrected
        result[f"projected_125k_min_{net}"] = projected_min
        print(f"train loop     {net:<6s} {train_sps:9,.1f} env steps/s  (learner alone {updates_per_s:,.1f} updates/s; "
              f"{summary['episodes']} episodes in {summary['wall_s']} s)  -> 125k steps in {projected_min:,.1f} min")
        print(f"env + acting   {net:<6s} {100 * overhead:8.1f} % of a step (1 - train_sps / updates_per_s); "
              f"{100 * overhead_corrected:.1f} % counting only the {summary['steps'] - learning_starts} "
              f"steps that learned")

    summary = bench_generalist_train(total_steps, learning_starts, args.seed)
    gen_sps = float(summary["steps_per_s"])
    memory, env = filled_memory("jnn3d", fill_transitions, args.seed, task=GENERALIST.task)
    gen_ups = bench_updates("jnn3d", memory, env, min_s, repeats, args.seed)["ours"]
    env.close()
    result.update(generalist_train_sps=gen_sps, generalist_updates_per_s=gen_ups,
                  generalist_projected_min=GENERALIST.total_steps / gen_sps / 60.0)
    print(f"generalist     {gen_sps:9,.1f} env steps/s in the train loop ({summary['episodes']} episodes), learner "
          f"{gen_ups:,.1f} updates/s  -> its {GENERALIST.total_steps:,} steps in "
          f"{result['generalist_projected_min']:,.1f} min")
    for name, changes in VARIANTS.items():
        sps = float(bench_generalist_train(total_steps, learning_starts, args.seed, **changes)["steps_per_s"])
        result.update({f"generalist_{name}_train_sps": sps, f"generalist_{name}_projected_min":
                       GENERALIST.total_steps / sps / 60.0, f"ratio_generalist_{name}_vs_generalist": sps / gen_sps})
        print(f"generalist     {name:<8s}{sps:9,.1f} env steps/s in the train loop  ratio to the generalist's "
              f"{sps / gen_sps:5.2f} x  -> {GENERALIST.total_steps:,} steps in "
              f"{result[f'generalist_{name}_projected_min']:,.1f} min")
    env_steps = 30 if args.quick else 150
    d1_sps, pool_sps = (env_steps_per_s(None, env_steps, args.seed),
                        env_steps_per_s(GENERALIST.tasks, env_steps, args.seed))
    result.update(env_sps_d1=d1_sps, env_sps_pool=pool_sps, ratio_env_pool_vs_d1=pool_sps / d1_sps)
    print(f"env alone      {d1_sps:9,.1f} steps/s on D1, {pool_sps:,.1f} over the task pool  ratio pool/D1 "
          f"{pool_sps / d1_sps:5.2f} x  ({GENERALIST.num_envs} vehicles, random actions)")

    for net in NETS:
        print(f"ratio          ours/baseline updates/s {net:<6s} {result[f'ratio_vs_baseline_{net}']:6.2f} x")
    print(f"ratio          learner updates/s / train loop steps/s jnn3d "
          f"{result['updates_per_s_jnn3d'] / result['train_sps_jnn3d']:6.2f} x")

    wall_s = load.report(result)
    result.update(torch_version=torch.__version__, threads=torch.get_num_threads(), quick=bool(args.quick),
                  batch_size=BATCH_SIZE, train_total_steps=total_steps, train_learning_starts=learning_starts,
                  wall_s=round(wall_s, 1), numpy_version=np.__version__, python=platform.python_version())
    print(json.dumps(result))


if __name__ == "__main__":
    main()
