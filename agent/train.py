"""Train a Double DQN agent: ``python -m agent.train --mission missions/D1.yaml --net jnn3d --seed 0 --out runs/NAME``.

The paper's schedule by default (Table 4): 125,000 steps, epsilon 1.0 -> 0.1 over 50,000, minibatch
32, replay 100,000, tau 0.01, gamma 0.99, Adam 0.00025, one learning step per environment step,
one-step Double DQN targets. The options beyond the paper (``--observe-setpoint``, ``--observe-bearing``,
``--n-step``, ``--dueling``) are off by default.
With a ``tasks:`` block (``sim.tasks.TaskPool``, not in the paper) each episode draws its own task -- a
procedural world of the pool, a start on its streets, an address -- and ``mission`` gives the rules alone.
Writes into the run folder: ``config.yaml``, ``episodes.csv``, ``learning_curve.png``, ``best.pt``
(each time a training episode beats the best return so far; over a task pool, each time the share of
successes in the last 100 episodes beats the best so far -- or, with a ``validation:`` block, each time
a greedy evaluation on worlds outside the pool beats the best so far, logged in ``validation.csv``;
with a ``randomise:`` block, ``sim.randomise``, each episode's sensors are drawn too),
``last.pt`` (the end) and, every
``checkpoint_every`` steps, ``resume.pt`` + ``replay-STEP.npz`` so that ``--resume`` continues a killed
run from the last saved step (network, target, optimizer, replay, RNG states, counters, episode log, and
the environment with its episodes in flight: a resumed run goes on exactly as the run would have).
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import pickle
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import yaml
from tqdm import tqdm

from agent.checkpoint import ModelMeta, atomic_write, load_model, save_model
from agent.dqn import ddqn_update, make_optimizer, to_tensors
from agent.networks import QNetwork, count_parameters
from agent.policy import epsilon_greedy, linear_epsilon
from agent.replay import ReplayMemory, quantize
from agent.shield import CollisionPrevention, allowed_actions, supports, unsupported
from sim.camera import CameraModel
from sim.config import ConfigError, from_dict, to_dict
from sim.env import DeliveryVecEnv
from sim.mission import load_sensors, with_sensors
from sim.mission_loader import resolve_mission
from sim.randomise import SensorRandomisation
from sim.task import TaskSpec, nest_task
from sim.tasks import TaskPool

EPISODE_FIELDS = ("episode", "end_step", "return", "length", "outcome", "epsilon", "wall_s", "task")
VALIDATION_FIELDS = ("step", "success_rate", "mean_return", "success", "collision", "geofence", "timeout", "wall_s")
SUCCESS_WINDOW = 100
"""Over a task pool, ``best.pt`` is chosen by the share of successes in this many last training episodes."""


@dataclass(frozen=True)
class Validation:
    """Not in the paper: choose ``best.pt`` of a run over a task pool on worlds outside the pool. Every
    ``every_steps`` (and at the end) the online network flies the held-out suite of ``worlds`` greedily
    (``agent.suite``: ``addresses_per_world`` addresses each, drawn with ``seed``; the run's rules), and
    ``best.pt`` is the network of the highest success rate (ties: the higher mean return). These worlds
    are tuned on: a suite refuses them as it refuses the pool's."""

    worlds: str = "procedural:5000-5049"
    addresses_per_world: int = 2
    seed: int = 0
    every_steps: int = 10_000
    sensors: str | None = None
    """A sensor overlay file (``missions/sensors/*.yaml``, ``sim.mission.load_sensors``) the validation flies with,
    e.g. other drones for a run that learns among them. None: the run's mission's own sensors."""

    def validate(self) -> None:
        from sim.tasks import parse_worlds
        parse_worlds(self.worlds)
        if self.sensors is not None and not Path(self.sensors).is_file():
            raise ConfigError("sensors", f"expected a sensor overlay file (got {self.sensors!r}: no such file)")
        for name in ("addresses_per_world", "every_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(name, f"must be >= 1 (got {getattr(self, name)})")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (saved as the run's ``config.yaml``)."""

    mission: str = "missions/D1.yaml"
    task: TaskSpec = field(default_factory=TaskSpec)
    """What the agent observes and does: the state and network (cnn, jnn2d, jnn3d), the action set, the
    frame stack and the observation options (``sim.task.TaskSpec``)."""
    tasks: TaskPool | None = None
    """Not in the paper: train over a pool of tasks (``sim.tasks.TaskPool``: procedural worlds, starts on their
    streets, their addresses), each episode its own; ``mission`` then gives the rules alone (step, cruise
    altitude, goal radius, time limit, wind, noise). None: every episode flies ``mission``."""
    randomise: SensorRandomisation | None = None
    """Not in the paper: each episode draws its camera (exact, or the fitted stereo camera), GNSS error and
    traffic (``sim.randomise.SensorRandomisation``). None: every episode senses as ``mission`` says."""
    validation: Validation | None = None
    """Not in the paper: ``best.pt`` chosen on worlds outside the pool (``Validation``); needs ``tasks``. None:
    chosen by the training episodes."""
    init: str | None = None
    """Not in the paper: start from this model file's weights (``agent.checkpoint``; a fine-tune), the online and the
    target network both; its task and head must be the run's. None: from the seed's random weights. A resumed
    run continues from its checkpoint, not from here."""
    seed: int = 0
    total_steps: int = 125_000
    """Environment steps (all vehicles together), one learning step each after ``learning_starts``. A step is
    one vehicle's ``env.step``, the autoreset step after an episode's end included (it returns the next
    episode's first observation and is not stored as a transition): about one step in 35 on D1. The progress
    bar, ``episodes.csv``'s ``end_step``, the summary's ``steps_per_s`` and ``bench/train_bench.py`` all count
    steps so."""
    learning_starts: int = 1_000
    epsilon_start: float = 1.0
    epsilon_end: float = 0.1
    epsilon_anneal_steps: int = 50_000
    batch_size: int = 32
    replay_size: int = 100_000
    gamma: float = 0.99
    tau: float = 0.01
    learning_rate: float = 0.00025
    num_envs: int = 1
    n_step: int = 1
    """Not in the paper (it learns from one-step targets): bootstrap from n-step returns (Rainbow's multi-step)."""
    dueling: bool = False
    """Not in the paper: a dueling head, Q = V + A - mean A (``agent.networks``)."""
    collision_prevention: bool = False
    """Not in the paper: learn under the shield that flights fly with (``agent.shield``: no forward step into what
    the camera shows ahead): the actions taken, the explored ones too, are the shield's, and the Double DQN
    target's argmax ranges over the actions the shield allows in s'. Needs the horizontal actions and a state
    with the goal's offset."""
    torch_threads: int = 1
    """Torch intra-op threads: one is fastest for these small networks on a CPU."""
    checkpoint_every: int = 25_000
    """Steps between resume checkpoints (network, optimizer and replay)."""
    seeding: int = 2
    """How ``seed`` becomes the run's generators (``seed_streams``): 2, independent streams for the agent's
    exploration, the replay memory's sampling and the environment's episodes (``SeedSequence(seed).spawn``);
    1, the one stream the runs made before this field used (all three from ``seed`` itself). A run's record
    without the field is a seeding-1 run."""

    def validate(self) -> None:
        for name in ("total_steps", "batch_size", "replay_size", "num_envs", "torch_threads", "checkpoint_every",
                     "n_step"):
            if getattr(self, name) < 1:
                raise ConfigError(name, f"must be >= 1 (got {getattr(self, name)})")
        if not 0.0 <= self.epsilon_end <= self.epsilon_start <= 1.0:
            raise ConfigError("epsilon_end", "expected 0 <= epsilon_end <= epsilon_start <= 1")
        if not 0.0 < self.tau <= 1.0:
            raise ConfigError("tau", f"must be in (0, 1] (got {self.tau})")
        if not 0.0 <= self.gamma <= 1.0:
            raise ConfigError("gamma", f"must be in [0, 1] (got {self.gamma})")
        if self.collision_prevention and not supports(self.task):
            raise ConfigError("collision_prevention", unsupported(self.task))
        if self.seeding not in SEEDINGS:
            raise ConfigError("seeding", f"expected one of {SEEDINGS} (got {self.seeding})")
        if self.validation is not None:
            from sim.tasks import parse_worlds
            if self.tasks is None:
                raise ConfigError("validation", "needs a tasks: block (it chooses among networks trained over a pool)")
            shared = parse_worlds(self.validation.worlds).overlap(self.tasks.world_set)
            if shared:
                raise ConfigError("validation.worlds", f"{self.validation.worlds} shares {len(shared)} worlds with the "
                                  f"training pool {self.tasks.worlds} (the first: {shared[0]}): validation worlds lie "
                                  "outside it")

    @property
    def net(self) -> str:
        return self.task.state


SEEDINGS = (1, 2)
RECORD_DEFAULTS = {"seeding": 1}
"""What a run's record (its ``config.yaml``) that lacks a key had: the value runs had before the key existed,
where that is not the key's default today."""


def seed_streams(cfg: TrainConfig) -> tuple[np.random.Generator, np.random.SeedSequence | int, int]:
    """The run's generators from its seed: (the agent's exploration, the replay memory's seed, the environment's
    base seed: the first episode's reset seed, vehicle i taking + i)."""
    if cfg.seeding == 1:
        return np.random.default_rng(cfg.seed), cfg.seed, cfg.seed
    explore, replay, env = np.random.SeedSequence(cfg.seed).spawn(3)
    return np.random.default_rng(explore), replay, int(env.generate_state(1)[0])


def train_config(data: dict, source: str | None = None, record: bool = False) -> TrainConfig:
    """A ``TrainConfig`` from YAML data, strictly (an unknown key is an error, a missing one has its
    default, or with ``record`` -- a run's own ``config.yaml`` -- the value runs had before the key existed,
    ``RECORD_DEFAULTS``). A config from before ``TaskSpec`` (the task's fields at the top level) is read too."""
    try:
        data = nest_task(data)
        if record:
            data = {**RECORD_DEFAULTS, **data}
        return from_dict(TrainConfig, data)
    except ConfigError as err:
        raise ConfigError(err.field, err.reason, source) from None


def flat_config(cfg: TrainConfig) -> dict:
    """The config's fields with the task's among them (``state``, ``observe_bearing``, ...), by the names
    its differences are reported with."""
    d = to_dict(cfg)
    return {**{k: v for k, v in d.items() if k != "task"}, **d["task"]}


def config_differences(held: dict, cfg: TrainConfig, source: str | None = None) -> dict:
    """``{field: the run's value}`` where a run's saved ``config.yaml`` (``held``) differs from ``cfg``.
    One rule for every reader of a run's config: a field the run predates has its default; a key
    ``TrainConfig`` does not know is an error (``ConfigError`` naming ``source``)."""
    theirs, wanted = flat_config(train_config(held, source, record=True)), flat_config(cfg)
    return {k: theirs[k] for k in wanted if theirs[k] != wanted[k]}


def train(cfg: TrainConfig, out: str | Path, resume: bool = False, progress: bool = True) -> dict:
    """Run (or resume) a training run into ``out``; returns a summary dict."""
    # Adam's moments of weights whose gradients die out decay into denormal floats, which the CPU handles
    # ~40x slower: without this the update slowed from ~90 to ~57 per second by step 100k. The flag is the
    # thread's (MXCSR) and must not outlive the run: PX4's bytewise parameter encoding, for one, sends small
    # integers as denormal floats, which it would read back as 0.
    torch.set_flush_denormal(True)
    try:
        return _train(cfg, out, resume, progress)
    finally:
        torch.set_flush_denormal(False)


def _train(cfg: TrainConfig, out: str | Path, resume: bool, progress: bool) -> dict:
    """The run (``train``), as one linear loop: act, remember, log the episodes, learn, validate and checkpoint."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.torch_threads)
    rng, replay_seed, env_seed = seed_streams(cfg)

    # ---- environment, networks, optimizer, memory, and the run so far (a new one, or its checkpoint)
    env = DeliveryVecEnv(num_envs=cfg.num_envs, mission=cfg.mission, task=cfg.task, tasks=cfg.tasks,
                         randomise=cfg.randomise)
    online, target, optimizer, memory, meta = _learner(cfg, env, replay_seed)
    step, episodes, best_return, wall_before, rng, carried = _run_so_far(out, cfg, resume, rng, online, target,
                                                                         optimizer, memory)
    shield = CollisionPrevention() if cfg.collision_prevention else None
    validator = _Validator(cfg, env.mission, out, resumed_at=step) if cfg.validation is not None else None
    if validator is not None:
        best_return = validator.best[0]
    env, obs, resetting = _first_observation(cfg, env, memory, carried, env_seed + 1_000_003 * len(episodes))
    t_start = time.time()
    bar = tqdm(total=cfg.total_steps, initial=step, disable=not progress, unit="step", dynamic_ncols=True,
               desc=f"{cfg.net} {_trained_on(cfg, env.mission.name)}")
    loss = float("nan")
    while step < cfg.total_steps:
        # ---- act
        epsilon = linear_epsilon(step, cfg.epsilon_start, cfg.epsilon_end, cfg.epsilon_anneal_steps)
        allowed = None if shield is None else allowed_actions(obs, cfg.task, env.camera, env.mission.goal_radius_m,
                                                              shield)
        actions = epsilon_greedy(online, obs, epsilon, cfg.task.n_actions, rng, allowed)
        obs, reward, terminated, truncated, info = env.step(actions)
        # ---- remember (the autoreset step is no transition)
        memory.add_step(actions, reward, terminated, ~resetting)
        memory.add_observation(quantize(obs["image"]), obs.get("scalars"))
        step += cfg.num_envs
        bar.update(cfg.num_envs)
        done = terminated | truncated
        # ---- log the episodes that ended (best.pt when one beats the best so far)
        for i in np.flatnonzero(done):
            wall_s = wall_before + time.time() - t_start
            episodes.append(_episode_row(info, i, len(episodes) + 1, step, epsilon, wall_s))
            best_return = _best_after_episode(out, cfg, online, meta, validator, episodes,
                                              float(info["episode_return"][i]), best_return, step)
        resetting = done

        # ---- learn
        if step >= cfg.learning_starts:
            for _ in range(cfg.num_envs):
                batch = _sample_batch(cfg, memory, env, shield)
                loss = ddqn_update(online, target, optimizer, batch, cfg.gamma, cfg.tau)

        # ---- validate, report and checkpoint
        if validator is not None and (step % cfg.validation.every_steps < cfg.num_envs or step >= cfg.total_steps):
            best_return = validator.run(online, meta, step, wall_before + time.time() - t_start)
        if done.any():
            _show(bar, episodes, best_return, epsilon, loss)
        if step % cfg.checkpoint_every < cfg.num_envs and step < cfg.total_steps:
            _save_resume(out, step, episodes, best_return, wall_before + time.time() - t_start, rng, online, target,
                         optimizer, memory, (env, obs, resetting))
    bar.close()
    save_model(out / "last.pt", online, replace(meta, step=step))
    return _finish(out, cfg, episodes, step, best_return, wall_before + time.time() - t_start)


def _run_so_far(out: Path, cfg: TrainConfig, resume: bool, rng: np.random.Generator, online, target, optimizer,
                memory):
    """Where the run starts: (step, episodes, best_return, wall_before, rng, carried) of the checkpoint
    resumed from (``_load_resume``; its networks, optimizer and memory loaded in place), else those of a
    new run (``_begin``: step 0, no episodes, best -inf, 0 s, ``rng`` itself, nothing carried).
    ``best_return`` is what best.pt was chosen by -- an episode's return, or over a task pool a success rate."""
    step, episodes, best_return, wall_before = 0, [], -np.inf, 0.0
    carried = None  # a resumed run's environment, observation and autoreset flags, as they were at its checkpoint
    if resume:  # a run killed while writing a file leaves its temporary copy (atomic_write): not part of the run
        for stale in out.glob(".*.tmp*"):
            stale.unlink(missing_ok=True)
    if resume and (out / "resume.pt").exists():
        step, episodes, best_return, wall_before, rng, carried = _load_resume(out, cfg, online, target, optimizer,
                                                                              memory)
    else:
        _begin(out, cfg, resume)
    return step, episodes, best_return, wall_before, rng, carried


def _first_observation(cfg: TrainConfig, env: DeliveryVecEnv, memory: ReplayMemory, carried, seed: int):
    """The loop's start, (env, obs, resetting): a resumed run's ``carried`` environment as it was; else (a new
    run, or a checkpoint without its environment) ``env`` reset with ``seed``, every vehicle beginning an
    episode, its first observation in ``memory``, no vehicle resetting ((N,) bool)."""
    if carried is not None:  # the episodes in flight go on: the run continues exactly as if never stopped
        return carried
    obs, _ = env.reset(seed=seed)
    memory.add_observation(quantize(obs["image"]), obs.get("scalars"))
    return env, obs, np.zeros(cfg.num_envs, dtype=bool)


def _episode_row(info: dict, i: int, number: int, step: int, epsilon: float, wall_s: float) -> dict:
    """The ``episodes.csv`` row of vehicle ``i``'s episode that ended at ``step`` (the run's ``number``-th)."""
    return {"episode": number, "end_step": step, "return": round(float(info["episode_return"][i]), 4),
            "length": int(info["episode_steps"][i]), "outcome": info["outcome"][i],
            "epsilon": round(epsilon, 4), "wall_s": round(wall_s, 2), "task": info["task"][i]}


def _best_after_episode(out: Path, cfg: TrainConfig, online, meta: ModelMeta, validator, episodes: list[dict],
                        ep_return: float, best_return: float, step: int) -> float:
    """``best.pt`` after the newest of ``episodes`` ended (return ``ep_return``) if it beats the best so far --
    the paper's checkpoint, its return; over a task pool without a validation, the success rate of the last
    ``SUCCESS_WINDOW`` episodes. Returns the best so far."""
    if cfg.tasks is None and ep_return > best_return:  # the paper's checkpoint: the best training episode so far
        best_return = ep_return
        save_model(out / "best.pt", online, replace(meta, step=step, episode_return=best_return))
    elif cfg.tasks is not None and validator is None and len(episodes) >= SUCCESS_WINDOW:
        rate = _success_rate(episodes[-SUCCESS_WINDOW:])
        if rate > best_return:
            best_return = rate
            save_model(out / "best.pt", online, replace(meta, step=step, success_rate=rate))
    return best_return


def _sample_batch(cfg: TrainConfig, memory: ReplayMemory, env: DeliveryVecEnv, shield) -> dict:
    """A replay minibatch as tensors (``cfg.batch_size`` transitions, ``cfg.n_step`` targets), with the
    shield's (B, A) ``next_allowed`` of its bootstrap observations when there is one."""
    sampled = memory.sample(cfg.batch_size, cfg.n_step, cfg.gamma)
    batch = to_tensors(sampled)
    if shield is not None:
        batch["next_allowed"] = torch.from_numpy(next_allowed(sampled, cfg.task, env.camera,
                                                              env.mission.goal_radius_m, shield))
    return batch


def next_allowed(sampled: dict, task, camera: CameraModel, goal_radius_m: float,
                 shield: CollisionPrevention) -> np.ndarray:
    """(B, A) bool: what the shield allows in a replay batch's bootstrap observations (their newest frames, from
    the memory's uint8 images)."""
    newest = {"image": sampled["next_image"][:, -1:].astype(np.float32) / 255.0, "scalars": sampled["next_scalars"]}
    return allowed_actions(newest, task, camera, goal_radius_m, shield)


def _trained_on(cfg: TrainConfig, mission_name: str) -> str:
    """What a run trains on, in words: the mission's name, or its task pool."""
    return mission_name if cfg.tasks is None else f"tasks {cfg.tasks.worlds}"


def _success_rate(episodes: list[dict]) -> float:
    return sum(e["outcome"] == "success" for e in episodes) / len(episodes)


def _show(bar, episodes: list[dict], best_return: float, epsilon: float, loss: float) -> None:
    recent = [e["return"] for e in episodes[-100:]]
    bar.set_postfix(ep=len(episodes), mean100=f"{np.mean(recent):.1f}",
                    success100=f"{_success_rate(episodes[-100:]):.2f}",
                    best=f"{best_return:.2f}", eps=f"{epsilon:.2f}",
                    loss=f"{loss:.3f}", refresh=False)


def _learner(cfg: TrainConfig, env: DeliveryVecEnv, replay_seed):
    """The online and target networks (initialised from the run's seed), the optimizer, the replay memory and
    the models' metadata."""
    torch.manual_seed(cfg.seed)
    obs_space = env.single_observation_space
    online = QNetwork(obs_space, cfg.task.n_actions, dueling=cfg.dueling)
    if cfg.init is not None:
        online.load_state_dict(_initial_weights(cfg))
    target = copy.deepcopy(online)
    optimizer = make_optimizer(online, cfg.learning_rate)
    image_shape = obs_space["image"].shape
    memory = ReplayMemory(cfg.replay_size, cfg.num_envs, image_shape, cfg.task.n_scalars, seed=replay_seed)
    meta = ModelMeta(task=cfg.task, n_actions=cfg.task.n_actions, image_shape=tuple(image_shape),
                     n_scalars=cfg.task.n_scalars, mission=_trained_on(cfg, env.mission.name), dueling=cfg.dueling,
                     config=to_dict(cfg),
                     parameters=count_parameters(online))
    return online, target, optimizer, memory, meta


def _initial_weights(cfg: TrainConfig) -> dict:
    """The state dict of the model file ``cfg.init`` (a fine-tune's start); ``ConfigError`` on the field ``init``
    where the file cannot be read or its network is not the run's (task, head)."""
    try:
        net, meta = load_model(cfg.init)
    except ValueError as err:
        raise ConfigError("init", str(err)) from None
    if meta.task != cfg.task or meta.dueling != cfg.dueling:
        raise ConfigError("init", f"{cfg.init} is a {meta.task.state} network ({meta.task.actions} actions, frame "
                                  f"stack {meta.task.frame_stack}, dueling {meta.dueling}) with task "
                                  f"{to_dict(meta.task)}; the run's task is {to_dict(cfg.task)}, dueling {cfg.dueling}")
    return net.state_dict()


def _begin(out: Path, cfg: TrainConfig, resume: bool) -> None:
    """A new run: its config and an empty episode log (a folder holding a run is refused)."""
    if (out / "config.yaml").exists() and not resume:
        raise ConfigError("", "holds a run already: pass --resume to continue it, or choose another --out", str(out))
    if resume:
        print(f"{out}: nothing to resume, starting a new run", file=sys.stderr)
    atomic_write(out / "config.yaml", lambda tmp: Path(tmp).write_text(yaml.safe_dump(to_dict(cfg), sort_keys=False)))
    _write_episodes(out, [])


def _finish(out: Path, cfg: TrainConfig, episodes: list[dict], step: int, best_return: float, wall_s: float) -> dict:
    """The episode log, the learning curve and the summary of a finished run; returns the summary."""
    from agent.plots import learning_curve
    _write_episodes(out, episodes)
    trained_on = _trained_on(cfg, resolve_mission(cfg.mission).name)
    validation = []
    if cfg.validation is not None and (out / "validation.csv").exists():
        with open(out / "validation.csv", newline="") as f:
            validation = list(csv.DictReader(f))
    learning_curve(episodes, cfg, out / "learning_curve.png", title=f"{cfg.net} on {trained_on}, seed {cfg.seed}",
                   validation=validation)
    best_key = ("best_return" if cfg.tasks is None else f"best_success_rate_{SUCCESS_WINDOW}" if cfg.validation is None
                else "best_validation_success_rate")
    summary = {"steps": step, "episodes": len(episodes), best_key: best_return, "wall_s": round(wall_s, 1),
               "steps_per_s": round(step / max(wall_s, 1e-9), 1),
               "successes_last_100": sum(e["outcome"] == "success" for e in episodes[-100:])}
    atomic_write(out / "summary.yaml", lambda tmp: Path(tmp).write_text(yaml.safe_dump(summary, sort_keys=False)))
    return summary


class _Validator:
    """A run's validation (``Validation``): its suite made once, its log (``validation.csv``, kept atomically and
    cut back to the resumed step), the best so far."""

    def __init__(self, cfg: TrainConfig, rules, out: Path, resumed_at: int):
        from agent.suite import suite_tasks
        from sim.tasks import parse_worlds
        v = cfg.validation
        self.out = out
        rules = with_sensors(rules, load_sensors(v.sensors)) if v.sensors is not None else rules
        self.tasks = suite_tasks(rules, parse_worlds(v.worlds, "validation.worlds"), v.addresses_per_world, v.seed,
                                 cfg.tasks.distance_m, cfg.tasks.fence_margin_m)
        self.seed = v.seed
        self.prevention = CollisionPrevention() if cfg.collision_prevention else None
        self.rows = []
        if resumed_at and (out / "validation.csv").exists():
            with open(out / "validation.csv", newline="") as f:
                self.rows = [{k: float(x) if k in ("success_rate", "mean_return", "wall_s") else int(x)
                              for k, x in r.items()} for r in csv.DictReader(f) if int(r["step"]) <= resumed_at]
        self.best = max(((r["success_rate"], r["mean_return"]) for r in self.rows), default=(-np.inf, -np.inf))
        if resumed_at and (out / "best.pt").exists():  # best.pt may be newer than the checkpoint resumed from
            rate = torch.load(out / "best.pt", weights_only=True)["meta"].get("success_rate")
            if rate is not None and rate > self.best[0]:
                self.best = (rate, np.inf)

    def run(self, online, meta: ModelMeta, step: int, wall_s: float) -> float:
        """Fly the suite with the online network; ``best.pt`` if it is the best so far. Returns the best success
        rate."""
        from agent.evaluation import evaluate
        result = evaluate(online, meta, self.tasks, seed=self.seed, prevention=self.prevention)
        row = {"step": step, "success_rate": round(result["success_rate"], 4),
               "mean_return": round(result["mean_return"], 4), **{k: result["outcomes"][k] for k in
                                                                  ("success", "collision", "geofence", "timeout")},
               "wall_s": round(wall_s, 2)}
        self.rows.append(row)
        if (row["success_rate"], row["mean_return"]) > self.best:
            self.best = (row["success_rate"], row["mean_return"])
            save_model(self.out / "best.pt", online, replace(meta, step=step, success_rate=row["success_rate"]))

        def write(tmp):
            with open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=VALIDATION_FIELDS)
                w.writeheader()
                w.writerows(self.rows)

        atomic_write(self.out / "validation.csv", write)
        return self.best[0]


def _write_episodes(out: Path, episodes: list[dict]) -> None:
    def write(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=EPISODE_FIELDS)
            w.writeheader()
            w.writerows(episodes)

    atomic_write(out / "episodes.csv", write)


def _save_resume(out, step, episodes, best_return, wall_s, rng, online, target, optimizer, memory, carried) -> None:
    """The checkpoint ``--resume`` continues from, committed in two phases so that a kill at any moment
    leaves a whole checkpoint, this one or the one before: the replay memory goes to a file of its own
    step (``replay-STEP.npz``), then ``resume.pt`` (networks, optimizer, generators, counters, the
    episode log, the replay file's name and, pickled, the environment mid-episode with its observation)
    replaces the last one atomically, and only then are older replay files removed. ``episodes.csv``
    follows, for people and plots (a resume reads the log from ``resume.pt``)."""
    replay = memory.state_dict()
    replay_name = f"replay-{step:09d}.npz"

    def write_replay(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **{k: v for k, v in replay.items() if k != "rng"})

    atomic_write(out / replay_name, write_replay)
    state = {"step": step, "best_return": best_return, "wall_s": wall_s, "rng": rng.bit_generator.state,
             "replay_rng": replay["rng"], "replay_file": replay_name, "online": online.state_dict(),
             "target": target.state_dict(), "optimizer": optimizer.state_dict(), "torch_rng": torch.get_rng_state(),
             "episodes": [dict(e) for e in episodes], "env": pickle.dumps(carried, protocol=pickle.HIGHEST_PROTOCOL)}
    atomic_write(out / "resume.pt", lambda tmp: torch.save(state, tmp))
    for old in [*out.glob("replay-*.npz"), out / "replay.npz"]:
        if old.name != replay_name:
            old.unlink(missing_ok=True)
    _write_episodes(out, episodes)


def _load_resume(out, cfg, online, target, optimizer, memory):
    saved = yaml.safe_load((out / "config.yaml").read_text()) or {}
    differ = sorted(config_differences(saved, cfg, str(out / "config.yaml")))
    if differ:
        raise ConfigError(differ[0], "differs from the run being resumed (use the same settings)",
                          str(out / "config.yaml"))
    state = torch.load(out / "resume.pt", map_location="cpu", weights_only=False)
    online.load_state_dict(state["online"])
    target.load_state_dict(state["target"])
    optimizer.load_state_dict(state["optimizer"])
    torch.set_rng_state(state["torch_rng"])
    with np.load(out / state.get("replay_file", "replay.npz")) as z:  # checkpoints before it: one replay.npz
        memory.load_state_dict({k: z[k] for k in z.files} | {"rng": state["replay_rng"]})
    carried = None
    if "env" in state:  # checkpoints before it had none
        try:
            carried = pickle.loads(state["env"])
        except Exception as e:  # e.g. saved by another version of the code: fall back to fresh episodes
            print(f"{out / 'resume.pt'}: its environment does not load ({type(e).__name__}: {e}); "
                  f"the episodes in flight start again", file=sys.stderr)
    if carried is None:  # the newest row's successor will be a fresh episode's first observation: not a transition
        memory.valid[(memory.ptr - 1) % memory.rows] = False
    best_return = state["best_return"]
    if (out / "best.pt").exists():  # best.pt may be newer than the checkpoint
        best_meta = torch.load(out / "best.pt", weights_only=True)["meta"]
        best_return = max(best_return, best_meta["episode_return" if cfg.tasks is None else "success_rate"])
    rng = np.random.default_rng()
    rng.bit_generator.state = state["rng"]
    if "episodes" in state:
        episodes = state["episodes"]
    else:  # checkpoints before it: the log as episodes.csv held it
        with open(out / "episodes.csv", newline="") as f:
            episodes = [row for row in csv.DictReader(f) if int(row["end_step"]) <= state["step"]]
    for e in episodes:
        e.update(episode=int(e["episode"]), end_step=int(e["end_step"]), length=int(e["length"]),
                 **{"return": float(e["return"]), "epsilon": float(e["epsilon"]), "wall_s": float(e["wall_s"])})
    print(f"resuming {out} at step {state['step']} ({len(episodes)} episodes"
          f"{', the episodes in flight with it' if carried is not None else ''})", file=sys.stderr)
    return state["step"], episodes, best_return, state["wall_s"], rng, carried


def _add_flags(parser: argparse.ArgumentParser, cls, prefix: str = "") -> list[str]:
    """One flag per field of dataclass ``cls`` (a nested dataclass's fields too); returns the dests."""
    dests = []
    for f in dataclasses.fields(cls):
        if f.default is None:
            continue  # an optional block (tasks:): its own flag or the config file
        if dataclasses.is_dataclass(f.default_factory if f.default is dataclasses.MISSING else f.default):
            dests += _add_flags(parser, f.default_factory, f"{prefix}{f.name}.")
            continue
        flags = [f"--{f.name.replace('_', '-')}"] + (["--net"] if cls is TaskSpec and f.name == "state" else [])
        dest = f"{prefix}{f.name}"
        if isinstance(f.default, bool):
            parser.add_argument(*flags[::-1], dest=dest, action=argparse.BooleanOptionalAction, default=None)
        else:
            parser.add_argument(*flags[::-1], dest=dest, type=type(f.default), default=None, metavar=f.name.upper())
        dests.append(dest)
    return dests


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agent.train", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="run folder")
    parser.add_argument("--config", help="TrainConfig YAML; command-line options override it")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--tasks", metavar="WORLDS", help="train over a task pool in these generated worlds, "
                        "procedural:A-B or town:A-B (the config's tasks.worlds; its other fields from the config or "
                        "their defaults)")
    parser.add_argument("--validation", metavar="WORLDS", help="choose best.pt on these worlds outside the pool, "
                        "e.g. procedural:5000-5049 (the config's validation.worlds; its other fields from the config "
                        "or their defaults: 2 addresses per world, every 10,000 steps)")
    parser.add_argument("--init", metavar="MODEL", help="start from this model file's weights (a fine-tune; the "
                        "config's init)")
    dests = _add_flags(parser, TrainConfig)  # --net (or --state), --frame-stack, --observe-bearing: the task's
    args = parser.parse_args(argv)
    try:
        data = {}
        if args.config:
            data = yaml.safe_load(Path(args.config).read_text()) or {}
            train_config(data, args.config)  # the file's own errors name the file
            data = nest_task(data)
        for dest in dests:  # the flags over the file, as given (an action set left out stays the state's own)
            value = getattr(args, dest)
            if value is not None:
                *parents, name = dest.split(".")
                node = data
                for parent in parents:
                    node = node.setdefault(parent, {})
                node[name] = value
        if args.tasks:
            data["tasks"] = {**(data.get("tasks") or {}), "worlds": args.tasks}
        if args.init:
            data["init"] = args.init
        if args.validation:
            data["validation"] = {**(data.get("validation") or {}), "worlds": args.validation}
        cfg = train_config(data)
        summary = train(cfg, args.out, resume=args.resume, progress=not args.no_progress)
    except (ConfigError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(" ".join(f"{k}={v}" for k, v in summary.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
