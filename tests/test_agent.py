"""The Double DQN agent: the target it learns, its schedule, memory, checkpoints, learning and resuming."""

import csv
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest
import torch
import yaml

from agent.checkpoint import ModelMeta, load_model, save_model
from agent.dqn import double_dqn_target, soft_update
from agent.evaluation import evaluate
from agent.networks import QNetwork, count_parameters
from agent.policy import greedy_actions, linear_epsilon
from agent.replay import ReplayMemory
from agent.train import TrainConfig, Validation, config_differences, seed_streams, train, train_config
from sim.config import ConfigError, from_dict, to_dict
from sim.env import DeliveryVecEnv
from sim.mission_loader import resolve_mission
from sim.randomise import SensorRandomisation
from sim.task import TaskSpec
from sim.tasks import TaskPool

SHORT_MISSION = """\
name: S
world: empty.yaml
destination: {north_m: 24.0, east_m: 0.0}
time_limit_steps: 25
noise: {start_pos_m: 0.3, start_yaw_deg: 3.0}
"""


@pytest.fixture()
def short_mission(tmp_path):
    (tmp_path / "empty.yaml").write_text("name: empty\n")
    path = tmp_path / "S.yaml"
    path.write_text(SHORT_MISSION)
    return str(path)


def test_double_dqn_target_known_answer():
    reward = torch.tensor([1.0, -1.0, 100.0])
    terminated = torch.tensor([False, False, True])
    next_online = torch.tensor([[1.0, 5.0], [3.0, 2.0], [9.0, 0.0]])  # picks actions 1, 0, 0
    next_target = torch.tensor([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]])  # values them 20, 30, (terminal)
    y = double_dqn_target(reward, terminated, next_online, next_target, gamma=0.5)
    torch.testing.assert_close(y, torch.tensor([1.0 + 0.5 * 20.0, -1.0 + 0.5 * 30.0, 100.0]))
    # n-step returns bootstrap with gamma ** n, per sample
    y = double_dqn_target(reward, terminated, next_online, next_target, gamma=torch.tensor([0.25, 0.125, 0.5]))
    torch.testing.assert_close(y, torch.tensor([1.0 + 0.25 * 20.0, -1.0 + 0.125 * 30.0, 100.0]))


def test_soft_update_moves_target_by_tau():
    a, b = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    before = b.weight.detach().clone()
    soft_update(b, a, 0.25)
    torch.testing.assert_close(b.weight, 0.75 * before + 0.25 * a.weight.detach())


def test_epsilon_schedule_is_the_papers():
    assert linear_epsilon(0, 1.0, 0.1, 50_000) == 1.0
    assert linear_epsilon(25_000, 1.0, 0.1, 50_000) == pytest.approx(0.55)
    assert linear_epsilon(50_000, 1.0, 0.1, 50_000) == pytest.approx(0.1)
    assert linear_epsilon(124_999, 1.0, 0.1, 50_000) == pytest.approx(0.1)


def test_cnn_has_the_consistent_layout_weight_count():
    env = DeliveryVecEnv(mission="missions/D1.yaml", state="cnn")
    assert count_parameters(QNetwork(env.single_observation_space, 3)) == 1_204_899


def test_replay_stores_each_frame_once_and_skips_autoreset_steps():
    mem = ReplayMemory(capacity=16, num_envs=2, image_shape=(1, 2, 2), n_scalars=1, seed=0)
    frames = [np.full((2, 1, 2, 2), t, dtype=np.uint8) for t in range(5)]
    mem.add_observation(frames[0], np.zeros((2, 1)))
    for t in range(4):
        is_transition = np.array([t != 2, True])  # vehicle 0's step 2 was an autoreset step
        mem.add_step(np.array([t, t]), np.array([t, t], np.float32), np.array([t == 1, False]), is_transition)
        mem.add_observation(frames[t + 1], np.full((2, 1), t + 1.0))
    batch = mem.sample(2000)
    first = batch["image"][:, 0, 0, 0]
    np.testing.assert_array_equal(batch["next_image"][:, 0, 0, 0], first + 1)  # s' is the next row
    np.testing.assert_array_equal(batch["action"], first)
    np.testing.assert_array_equal(batch["next_scalars"][:, 0], first + 1)
    assert mem.image.nbytes == 8 * 2 * 4  # rows x envs x pixels, uint8: no second copy for s'
    assert len(mem) == 7  # 8 steps, one autoreset step
    assert batch["terminated"][first == 1].any() and not batch["terminated"][first == 3].any()


def test_replay_n_step_returns_stop_at_the_episode_end():
    # one vehicle: steps 0-2 an episode that terminates at 2; 3 the autoreset step; 4-5 an episode truncated
    # at 5; 6 the autoreset step; 7 the newest transition. Frame t holds the value t.
    mem = ReplayMemory(capacity=32, num_envs=1, image_shape=(1, 1, 1), n_scalars=1, seed=0)
    mem.add_observation(np.zeros((1, 1, 1, 1), np.uint8), np.zeros((1, 1)))
    for t in range(8):
        mem.add_step(np.array([t]), np.array([t + 1.0], np.float32), np.array([t == 2]), np.array([t not in (3, 6)]))
        mem.add_observation(np.full((1, 1, 1, 1), t + 1, np.uint8), np.full((1, 1), t + 1.0))
    batch = mem.sample(3000, n_step=3, gamma=0.5)
    got = {int(a): (float(r), bool(d), int(n), int(nxt)) for a, r, d, n, nxt in
           zip(batch["action"], batch["reward"], batch["terminated"], batch["steps"], batch["next_image"][:, 0, 0, 0])}
    assert got == {
        0: (1 + 0.5 * 2 + 0.25 * 3, True, 3, 3),  # three rewards, the last one terminal: no bootstrap
        1: (2 + 0.5 * 3, True, 2, 3),
        2: (3.0, True, 1, 3),
        4: (5 + 0.5 * 6, False, 2, 6),  # cut by the truncation: bootstraps from the episode's last frame
        5: (6.0, False, 1, 6),
        7: (8.0, False, 1, 8),  # the newest transition: its successor is the current frame
    }
    one = mem.sample(3000, n_step=1, gamma=0.5)  # the one-step transition is unchanged
    np.testing.assert_array_equal(one["reward"], one["action"] + 1.0)
    np.testing.assert_array_equal(one["next_image"][:, 0, 0, 0], one["action"] + 1)
    assert (one["steps"] == 1).all()


def test_model_save_load_round_trip(tmp_path):
    env = DeliveryVecEnv(num_envs=3, mission="missions/D1.yaml", state="jnn3d")
    net = QNetwork(env.single_observation_space, 6)
    obs, _ = env.reset(seed=0)
    meta = ModelMeta(task=TaskSpec(state="jnn3d"), n_actions=6, image_shape=(1, 20, 100), n_scalars=10, mission="D1")
    save_model(tmp_path / "m.pt", net, meta)
    loaded, meta2 = load_model(tmp_path / "m.pt")
    assert meta2 == meta and meta2.task.actions == "vertical"
    np.testing.assert_array_equal(greedy_actions(net, obs), greedy_actions(loaded, obs))
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="junk.pt"):
        load_model(tmp_path / "junk.pt")


def test_dueling_head_is_value_plus_centred_advantage(tmp_path):
    env = DeliveryVecEnv(num_envs=4, mission="missions/D1.yaml", state="jnn3d")
    net = QNetwork(env.single_observation_space, 6, dueling=True)
    assert count_parameters(net) == count_parameters(QNetwork(env.single_observation_space, 6)) + 513
    obs, _ = env.reset(seed=0)
    image, scalars = torch.from_numpy(obs["image"]), torch.from_numpy(obs["scalars"])
    with torch.no_grad():
        q = net(image, scalars)
        net.value.bias += 5.0  # V moves every action's Q alike
        torch.testing.assert_close(net(image, scalars), q + 5.0)
        net.advantage.bias += 3.0  # a common shift of the advantages is not a Q: it is centred away
        torch.testing.assert_close(net(image, scalars), q + 5.0)
    save_model(tmp_path / "d.pt", net, ModelMeta(task=TaskSpec(state="jnn3d"), n_actions=6, image_shape=(1, 20, 100),
                                                 n_scalars=10, dueling=True))
    loaded, _ = load_model(tmp_path / "d.pt")
    assert loaded.dueling
    np.testing.assert_array_equal(greedy_actions(net, obs), greedy_actions(loaded, obs))


def test_train_config_is_strict():
    with pytest.raises(ConfigError, match="task.state: state must be one of"):
        from_dict(TrainConfig, {"task": {"state": "resnet"}})
    with pytest.raises(ConfigError, match="task.observe_setpoint: observe_setpoint needs the vertical actions"):
        from_dict(TrainConfig, {"task": {"state": "jnn2d", "observe_setpoint": True}})
    with pytest.raises(ConfigError, match="run.yaml: task.state: state must be one of"):  # the flat layout too
        train_config({"net": "resnet"}, "run.yaml")
    with pytest.raises(ConfigError, match="learning_rat: unknown key"):
        from_dict(TrainConfig, {"learning_rat": 0.1})


def test_configs_and_models_saved_before_the_task_spec_read_as_they_were_made(repo_root):
    flat = {"net": "jnn3d", "observe_setpoint": True, "n_step": 3, "seed": 2}
    cfg = train_config(flat, record=True)  # a run's record from before the spec (and before seeding: 1)
    assert cfg.task == TaskSpec(state="jnn3d", actions="vertical", observe_setpoint=True) and cfg.n_step == 3
    assert cfg.seeding == 1
    assert train_config(to_dict(cfg)) == cfg
    assert config_differences(flat, replace(cfg, seed=5)) == {"seed": 2}
    assert config_differences(flat, replace(cfg, task=TaskSpec(state="jnn3d"))) == {"observe_setpoint": True}
    _, meta = load_model(repo_root / "models" / "jnn3d" / "best.pt")  # saved with the flat metadata
    assert meta.task == TaskSpec(state="jnn3d", observe_setpoint=True, observe_bearing=True)
    assert meta.image_shape == (1, 20, 100) and meta.n_scalars == 15 and meta.mission == "D1"


def tiny(mission, **kw):
    base = dict(mission=mission, task=TaskSpec(state="jnn2d"), total_steps=2500, learning_starts=300,
                epsilon_anneal_steps=1500, replay_size=5000, learning_rate=1e-3, checkpoint_every=1000, seed=0)
    return TrainConfig(**(base | kw))


def test_learns_to_deliver_in_worlds_it_never_saw(tmp_path):
    """Double DQN over a pool of ten procedural worlds, short deliveries; then greedy flights to addresses of
    ten other worlds, against the same network untrained."""
    pool = TaskPool(worlds="procedural:0-9", distance_m=(10.0, 30.0))
    cfg = TrainConfig(task=TaskSpec(state="jnn2d", observe_bearing=True), tasks=pool, total_steps=1000,
                      learning_rate=1e-3, learning_starts=200, epsilon_anneal_steps=600, num_envs=4,
                      replay_size=5000, checkpoint_every=1000, seed=0)
    summary = train(cfg, tmp_path / "run", progress=False)
    with open(tmp_path / "run" / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert {int(r["task"].split()[0].split(":")[1]) for r in rows} <= set(range(10))  # the pool's worlds only
    assert len({r["task"] for r in rows}) > 20
    assert summary["steps"] == 1000
    for name in ("last.pt", "episodes.csv", "learning_curve.png", "config.yaml", "summary.yaml"):
        assert (tmp_path / "run" / name).exists(), name
    with pytest.raises(ConfigError, match="holds a run already"):  # nothing of a finished run is overwritten
        train(cfg, tmp_path / "run", progress=False)
    assert yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())["tasks"]["worlds"] == "procedural:0-9"

    rng = np.random.default_rng(5)
    unseen = [replace(pool, worlds="procedural:100-109").draw(resolve_mission("D1"), rng) for _ in range(20)]
    trained, meta = load_model(tmp_path / "run" / "last.pt")
    torch.manual_seed(cfg.seed)
    untrained = QNetwork(meta.observation_space(), meta.n_actions)

    def success(net) -> float:
        return evaluate(net, meta, unseen, seed=0)["success_rate"]

    before, after = success(untrained), success(trained)
    print(f"success in unseen worlds: untrained {before:.2f}, trained {after:.2f}")
    # 20 greedy flights after 1,000 steps: it passed 0.75 on earlier machines; this one gets 0.60 from the same
    # code and seed (and from older numpy and gymnasium): a short run's network is not the same on another CPU.
    # The untrained network gets 0.00.
    assert after >= 0.5 and after >= before + 0.3, (before, after)


def test_same_seed_same_run(tmp_path, short_mission):
    cfg = tiny(short_mission, total_steps=300, learning_starts=100)
    train(cfg, tmp_path / "a", progress=False)
    train(cfg, tmp_path / "b", progress=False)
    for name in ("best.pt", "last.pt", "episodes.csv", "learning_curve.png", "config.yaml"):
        assert (tmp_path / "a" / name).exists(), name
    read = lambda p: [(r["return"], r["outcome"]) for r in csv.DictReader(open(p / "episodes.csv"))]  # noqa: E731
    assert read(tmp_path / "a") == read(tmp_path / "b")
    rows = list(csv.DictReader(open(tmp_path / "a" / "episodes.csv")))
    lengths = [int(r["length"]) for r in rows]  # a step is an env.step, each episode's autoreset step included
    assert [int(r["end_step"]) for r in rows] == [sum(lengths[:k + 1]) + k for k in range(len(rows))]
    a, _ = load_model(tmp_path / "a" / "last.pt")
    b, _ = load_model(tmp_path / "b" / "last.pt")
    for pa, pb in zip(a.parameters(), b.parameters()):
        torch.testing.assert_close(pa, pb)


def test_a_fine_tune_starts_from_the_model_it_names_and_refuses_another_network(tmp_path, short_mission):
    cfg = tiny(short_mission, total_steps=300, learning_starts=100)
    train(cfg, tmp_path / "a", progress=False)
    start = tmp_path / "a" / "last.pt"
    train(replace(cfg, init=str(start), learning_starts=10_000), tmp_path / "b", progress=False)  # nothing learnt
    a, _ = load_model(start)
    b, _ = load_model(tmp_path / "b" / "last.pt")
    train(replace(cfg, learning_starts=10_000), tmp_path / "f", progress=False)  # the seed's own weights
    fresh, _ = load_model(tmp_path / "f" / "last.pt")
    for pa, pb in zip(a.parameters(), b.parameters()):
        torch.testing.assert_close(pa, pb)  # the fine-tune's network is the model it started from
    assert any(not torch.equal(pa, pf) for pa, pf in zip(a.parameters(), fresh.parameters()))
    learnt = train(replace(cfg, init=str(start)), tmp_path / "c", progress=False)
    assert learnt["steps"] == 300
    c, _ = load_model(tmp_path / "c" / "last.pt")
    assert any(not torch.equal(pa, pc) for pa, pc in zip(a.parameters(), c.parameters()))  # and it learns on
    other = replace(cfg, task=TaskSpec(state="jnn2d", frame_stack=2), init=str(start))
    with pytest.raises(ConfigError, match="init: .*last.pt is a jnn2d network .*frame stack 1"):
        train(other, tmp_path / "d", progress=False)
    with pytest.raises(ConfigError, match="init: .*nothing.pt: cannot read the model"):
        train(replace(cfg, init=str(tmp_path / "nothing.pt")), tmp_path / "e", progress=False)


def test_a_killed_run_resumes_from_its_checkpoint(tmp_path, short_mission, repo_root):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "agent.train", "--out", str(out), "--mission", short_mission, "--net", "jnn2d",
           "--total-steps", "900", "--learning-starts", "100", "--checkpoint-every", "300", "--replay-size", "5000",
           "--no-progress"]
    proc = subprocess.Popen(cmd, cwd=repo_root, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (out / "resume.pt").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert (out / "resume.pt").exists() and not (out / "last.pt").exists()
    saved_step = torch.load(out / "resume.pt", weights_only=False)["step"]
    before = list(csv.DictReader(open(out / "episodes.csv")))
    cfg = TrainConfig(mission=short_mission, task=TaskSpec(state="jnn2d"), total_steps=900, learning_starts=100,
                      checkpoint_every=300, replay_size=5000)
    summary = train(cfg, out, resume=True, progress=False)
    after = list(csv.DictReader(open(out / "episodes.csv")))
    assert saved_step >= 300 and summary["steps"] == 900
    assert after[:len(before)] == [r for r in before if int(r["end_step"]) <= saved_step]
    assert int(after[-1]["end_step"]) > saved_step
    with pytest.raises(ConfigError, match="differs from the run being resumed"):
        train(TrainConfig(**{**cfg.__dict__, "gamma": 0.5}), out, resume=True, progress=False)


KILL_RUN_STEPS = "1200"
"""Room for ten kills: each comes 0-0.3 s after a checkpoint (every 40 steps), and on a free machine the run goes
on 60 steps in 0.3 s, so ten may reach step 1,000; at 800 steps the tenth kill could come after the run's end."""
KILL_RUN = ["--net", "jnn3d", "--actions", "horizontal",
            "--observe-bearing", "--frame-stack", "2", "--n-step", "3", "--num-envs", "2",
            "--total-steps", KILL_RUN_STEPS, "--learning-starts", "300", "--batch-size", "16",
            "--checkpoint-every", "40", "--replay-size", "1000",
            "--seed", "4", "--no-progress"]
KILL_RUN_CONFIG = ("tasks: {worlds: 'procedural:0-4'}\n"
                   "validation: {worlds: 'town:100-101', addresses_per_world: 1, every_steps: 400}\n")
"""A small run over a task pool, validated every 400 steps, a resume checkpoint every 40 steps; learning
from step 300 (the kills fall before and after it)."""


def _episodes_without_wall(path) -> list[dict]:
    with open(path) as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def test_a_run_killed_ten_times_ends_exactly_as_the_run_never_killed(tmp_path):
    """Issue 15, item 4: SIGKILL at ten random moments (each once the run has written a checkpoint since it
    started, then 0-0.3 s later: mid-step, mid-episode, mid-write), ``--resume`` each time. The checkpoints
    carry the environment with its episodes in flight, so the killed run's episode log, validation log and
    networks equal those of the same run never killed, bit for bit (only the wall times differ).

    Each run is ``agent.train``'s command line (``main``) in a process of its own, forked from a server
    that has imported torch and matplotlib once (multiprocessing's forkserver): a fresh interpreter would
    spend most of the test importing them twelve times."""
    import multiprocessing
    import os
    import random

    from agent.train import main

    config = tmp_path / "config.yaml"
    config.write_text(KILL_RUN_CONFIG)
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(["torch", "torch._dynamo", "torch.optim", "matplotlib.pyplot", "agent.train",
                                "agent.plots"])  # torch's optimizers import _dynamo, the curve matplotlib: seconds

    def start(out):
        p = ctx.Process(target=main, args=(["--out", str(out), "--resume", "--config", str(config), *KILL_RUN],))
        p.start()
        return p

    def checkpoint_mtime(out):
        return (out / "resume.pt").stat().st_mtime_ns if (out / "resume.pt").exists() else 0

    reference = tmp_path / "reference"
    unkilled = start(reference)
    killed, rng, kills, steps_at_kill = tmp_path / "killed", random.Random(15), 0, []
    while kills < 10:
        before, proc = checkpoint_mtime(killed), start(killed)
        deadline = time.time() + 120
        while proc.is_alive() and checkpoint_mtime(killed) == before and time.time() < deadline:
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.3))
        if not proc.is_alive():
            break
        os.kill(proc.pid, signal.SIGKILL)
        proc.join()
        kills += 1
        assert not (killed / "last.pt").exists()
        steps_at_kill.append(torch.load(killed / "resume.pt", weights_only=False)["step"])
    print(f"killed at checkpoints of steps {steps_at_kill}")
    assert kills == 10, f"the run ended after {kills} kills (exit {proc.exitcode})"
    assert steps_at_kill == sorted(steps_at_kill) and steps_at_kill[-1] < int(KILL_RUN_STEPS), steps_at_kill
    final = start(killed)
    final.join(300)
    unkilled.join(300)
    assert final.exitcode == 0 and unkilled.exitcode == 0, (final.exitcode, unkilled.exitcode)

    episodes = _episodes_without_wall(killed / "episodes.csv")
    assert episodes == _episodes_without_wall(reference / "episodes.csv")
    assert [int(r["episode"]) for r in episodes] == list(range(1, len(episodes) + 1))  # no gap, no duplicate
    assert int(episodes[-1]["end_step"]) <= int(KILL_RUN_STEPS) and len(episodes) > 10
    assert _episodes_without_wall(killed / "validation.csv") == _episodes_without_wall(reference / "validation.csv")
    assert len(list(killed.glob("replay-*.npz"))) == 1  # the last checkpoint's; older ones removed
    assert not list(killed.glob(".*.tmp*"))  # nor a file half-written when a kill came
    for name in ("best.pt", "last.pt"):
        a, meta_a = load_model(killed / name)
        b, meta_b = load_model(reference / name)
        assert meta_a == meta_b, name
        for pa, pb in zip(a.parameters(), b.parameters()):
            torch.testing.assert_close(pa, pb, rtol=0, atol=0)


def test_a_run_saved_before_a_setting_existed_resumes_with_its_default(tmp_path, short_mission):
    cfg = tiny(short_mission, total_steps=300, learning_starts=100, checkpoint_every=150, n_step=3)
    out = tmp_path / "run"
    train(cfg, out, progress=False)
    (out / "last.pt").unlink()
    saved = yaml.safe_load((out / "config.yaml").read_text())
    del saved["task"]["observe_setpoint"]  # as in a run folder written before the option existed
    (out / "config.yaml").write_text(yaml.safe_dump(saved))
    summary = train(cfg, out, resume=True, progress=False)  # continues from step 150
    assert summary["steps"] == 300 and (out / "last.pt").exists()
    (out / "last.pt").unlink()
    task = saved.pop("task")  # the layout before the task spec: the task's fields at the top, the state as net
    saved |= {("net" if k == "state" else k): v for k, v in task.items()}
    (out / "config.yaml").write_text(yaml.safe_dump(saved))
    assert train(cfg, out, resume=True, progress=False)["steps"] == 300
    del saved["n_step"]  # now the run would have had the default, one-step targets: not this run
    (out / "config.yaml").write_text(yaml.safe_dump(saved))
    with pytest.raises(ConfigError, match="n_step: differs from the run being resumed"):
        train(cfg, out, resume=True, progress=False)


def test_a_run_over_a_task_pool_resumes_and_refuses_another_pool(tmp_path):
    pool = TaskPool(worlds="procedural:0-4", distance_m=(10.0, 30.0))
    validation = Validation(worlds="town:100-102", addresses_per_world=1, every_steps=100)
    sensors = SensorRandomisation(cars=(2, 6))  # each episode its own camera, GNSS error and traffic too
    cfg = TrainConfig(task=TaskSpec(state="jnn3d", actions="horizontal", observe_bearing=True), tasks=pool,
                      validation=validation, randomise=sensors, total_steps=300, learning_starts=50,
                      checkpoint_every=150, num_envs=2, replay_size=2000, seed=0)
    out = tmp_path / "run"
    train(cfg, out, progress=False)

    def validations():
        with open(out / "validation.csv") as f:
            return [(int(r["step"]), float(r["success_rate"]), float(r["mean_return"])) for r in csv.DictReader(f)]

    rows = validations()
    assert [r[0] for r in rows] == [100, 200, 300]  # every 100 steps, the last at the end
    best = max(rows, key=lambda r: (r[1], r[2]))
    meta = torch.load(out / "best.pt", weights_only=True)["meta"]
    assert (meta["step"], meta["success_rate"]) == best[:2]  # best.pt: the best validation, not a training window
    (out / "last.pt").unlink()
    summary = train(cfg, out, resume=True, progress=False)  # continues from step 150
    assert summary["steps"] == 300 and (out / "last.pt").exists()
    assert [r[0] for r in validations()] == [100, 200, 300]  # cut back to step 150 and done again: no duplicate
    assert summary["best_validation_success_rate"] == max(r[1] for r in validations() + [best])
    with open(out / "episodes.csv") as f:
        assert {r["task"].split()[0] for r in csv.DictReader(f)} <= {f"procedural:{w}" for w in range(5)}
    with pytest.raises(ConfigError, match="tasks: differs from the run being resumed"):
        train(replace(cfg, tasks=replace(pool, worlds="procedural:5-9")), out, resume=True, progress=False)
    with pytest.raises(ConfigError, match="randomise: differs from the run being resumed"):
        train(replace(cfg, randomise=replace(sensors, cars=(0, 6))), out, resume=True, progress=False)
    assert train_config(yaml.safe_load((out / "config.yaml").read_text())).randomise == sensors


def test_a_runs_generators_are_independent_streams_and_its_record_says_which():
    explore, replay, env_seed = seed_streams(TrainConfig(seed=3))
    first = [explore.random(), np.random.default_rng(replay).random(), np.random.default_rng(env_seed).random()]
    assert len(set(first)) == 3  # exploration, replay sampling and vehicle 0's episodes: three streams
    explore, replay, env_seed = seed_streams(TrainConfig(seed=3, seeding=1))  # the runs made before
    assert explore.random() == np.random.default_rng(replay).random() == np.random.default_rng(env_seed).random()
    assert train_config({"seed": 3}).seeding == 2 and train_config({"seed": 3}, record=True).seeding == 1
    assert config_differences({"seed": 3}, TrainConfig(seed=3, seeding=1)) == {}  # an old record: seeding 1
    with pytest.raises(ConfigError, match="seeding: expected one of"):
        TrainConfig(seeding=3).validate()


def test_validation_worlds_lie_outside_the_pool_and_need_one():
    pool = TaskPool(worlds="town:0-99")
    with pytest.raises(ConfigError, match=r"validation.worlds: town:90-120 shares 10 worlds with the training pool"):
        TrainConfig(tasks=pool, validation=Validation(worlds="town:90-120")).validate()
    TrainConfig(tasks=pool, validation=Validation(worlds="procedural:90-120")).validate()  # other worlds
    with pytest.raises(ConfigError, match="validation: needs a tasks: block"):
        TrainConfig(validation=Validation()).validate()
    with pytest.raises(ConfigError, match="every_steps: must be >= 1"):
        train_config({"tasks": {"worlds": "town:0-9"}, "validation": {"every_steps": 0}})
    with pytest.raises(ConfigError, match="validation.sensors: expected a sensor overlay file .*no such file"):
        train_config({"tasks": {"worlds": "town:0-9"}, "validation": {"sensors": "missions/sensors/none.yaml"}})


def test_every_reader_of_a_runs_config_refuses_a_key_it_does_not_know():
    with pytest.raises(ConfigError, match="run/config.yaml: learning_rat: unknown key"):
        config_differences({"learning_rat": 0.1}, TrainConfig(), "run/config.yaml")



def test_an_evaluations_plot_draws_the_outcomes_only_a_flight_has(tmp_path):
    """Over MAVLink a flight can end in a failsafe or an error (a GNSS outage, a refused arming): the episode plot
    draws them (grey) rather than failing after the record is written."""
    from agent.plots import episode_scatter
    path = episode_scatter([190.0, -3.0, 0.0], ["success", "failsafe", "error"], tmp_path / "episodes.png", "t")
    assert path.exists() and path.stat().st_size > 1000
