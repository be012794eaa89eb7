"""The held-out suite: procedural worlds a model never trained in, its addresses, SPL."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from agent.checkpoint import ModelMeta, load_model, save_model
from agent.networks import QNetwork
from agent.suite import check_held_out, path_length_m, run_suite, spl, suite_tasks
from sim.config import ConfigError
from sim.mission_loader import resolve_mission
from sim.task import TaskSpec
from sim.tasks import parse_worlds

SPECIALIST = "models/jnn2d/best.pt"


def test_spl_is_success_weighted_by_the_shortest_over_the_flown_length():
    # a shortest flight, one twice as long, a failure, one "shorter" than the reference (it entered the goal
    # radius early: capped at 1)
    assert spl([1, 1, 0, 1], [10.0, 20.0, 5.0, 8.0], [10.0, 40.0, 3.0, 6.0]) == pytest.approx((1 + 0.5 + 0 + 1) / 4)
    assert spl([1], [0.0], [0.0]) == 1.0
    with pytest.raises(ValueError):
        spl([1, 0], [1.0], [1.0, 2.0])
    assert path_length_m(np.array([[0.0, 0.0, -5.0], [3.0, 4.0, -6.0], [3.0, 4.0, -5.0]])) == pytest.approx(5.0)


def test_a_suite_is_its_worlds_addresses_and_seed_alone():
    base = resolve_mission("D1")
    a = suite_tasks(base, parse_worlds("procedural:300-302"), 4, seed=7)
    assert suite_tasks(base, parse_worlds("procedural:300-302"), 4, seed=7) == a
    # a world's episodes do not depend on the others
    assert suite_tasks(base, parse_worlds("procedural:302"), 4, seed=7) == a[8:]
    assert suite_tasks(base, parse_worlds("procedural:300-302"), 4, seed=8) != a
    for w in range(3):
        names = [t.destination.address for t in a[4 * w:4 * w + 4]]
        assert len(set(names)) == 4 and all(t.world == f"procedural:{300 + w}" for t in a[4 * w:4 * w + 4])
    with pytest.raises(ConfigError, match="fewer than 200"):
        suite_tasks(base, parse_worlds("procedural:300"), 200, seed=7)


def _pool_model(tmp_path, worlds="procedural:0-99"):
    meta = ModelMeta(task=TaskSpec(state="jnn2d", observe_bearing=True), n_actions=3, image_shape=(1, 30, 100),
                     n_scalars=11, mission=f"tasks {worlds}", config={"tasks": {"worlds": worlds}})
    path = tmp_path / "pool.pt"
    save_model(path, QNetwork(meta.observation_space(), 3), meta)
    return path


def test_a_world_of_the_training_pool_is_refused_by_name(tmp_path, repo_root):
    model = _pool_model(tmp_path)
    _, meta = load_model(model)
    with pytest.raises(ConfigError, match="world procedural:90 is in .*training pool procedural:0-99"):
        check_held_out(parse_worlds("procedural:90-109"), meta)
    check_held_out(parse_worlds("procedural:100-109"), meta)
    check_held_out(parse_worlds("town:0-99"), meta)  # towns are other worlds than the pool's
    tuned = ModelMeta(task=meta.task, n_actions=3, image_shape=(1, 30, 100), n_scalars=11, mission="tasks",
                      config={"tasks": {"worlds": "procedural:0-99"}, "validation": {"worlds": "town:50-59"}})
    with pytest.raises(ConfigError, match="world town:55 is in the model's validation worlds town:50-59"):
        check_held_out(parse_worlds("town:55-70"), tuned)  # chosen on: not held out either
    mixed = ModelMeta(task=meta.task, n_actions=3, image_shape=(1, 30, 100), n_scalars=11, mission="tasks",
                      config={"tasks": {"worlds": "procedural:0-99,town:0-9"}})
    with pytest.raises(ConfigError, match=r"world town:5 is in the model's training pool procedural:0-99,town:0-9 .*"
                                          r"e\.g\. town:10-25"):
        check_held_out(parse_worlds("town:5-20"), mixed)
    check_held_out(parse_worlds("procedural:100-109,town:10-19"), mixed)  # a suite of both families, held out
    proc = subprocess.run([sys.executable, "-m", "agent.evaluate", "--model", str(model),
                           "--suite", "procedural:95-120",
                           "--out", str(tmp_path / "s")], cwd=repo_root, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "world procedural:95 is in" in proc.stderr, proc.stderr
    assert not (tmp_path / "s").exists()


def test_the_suite_writes_its_record_and_a_map_per_world(tmp_path, repo_root):
    out = tmp_path / "suite"
    proc = subprocess.run([sys.executable, "-m", "agent.evaluate", "--model", SPECIALIST, "--suite",
                           "procedural:20000-20002", "--addresses-per-world", "2", "--seed", "3", "--out", str(out)],
                          cwd=repo_root, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((out / "suite.json").read_text())
    assert record["episodes"] == 6 and len(record["rows"]) == 6
    assert sum(record["outcomes"].values()) == 6
    assert record["success_rate"] == record["outcomes"]["success"] / 6
    assert 0.0 <= record["spl"] <= record["success_rate"]
    for row in record["rows"]:
        assert set(row) >= {"world", "address", "start", "outcome", "path_length_m", "shortest_path_m"}
        assert row["shortest_path_m"] > 0.0 and row["path_length_m"] >= 0.0
    assert [r["world"] for r in record["rows"]] == ["procedural:20000"] * 2 + ["procedural:20001"] * 2 + \
        ["procedural:20002"] * 2
    for w in (20000, 20001, 20002):
        assert (out / f"procedural_{w}.png").stat().st_size > 10_000
    assert "SPL" in proc.stdout


def test_an_evaluation_killed_at_any_moment_leaves_the_last_whole_record(tmp_path, repo_root):
    """Issue 15, item 4: ``agent.evaluate --suite`` killed with SIGKILL at three random moments of a rerun
    into the same folder: suite.json is always the last whole record (written atomically), and a rerun
    after the kills writes the same record again."""
    import random
    import signal
    import time

    out = tmp_path / "suite"
    cmd = [sys.executable, "-m", "agent.evaluate", "--model", SPECIALIST, "--suite", "procedural:20010-20011",
           "--addresses-per-world", "2", "--seed", "1", "--out", str(out)]
    t0 = time.monotonic()
    assert subprocess.run(cmd, cwd=repo_root, capture_output=True, timeout=300).returncode == 0
    run_s = time.monotonic() - t0
    first = (out / "suite.json").read_text()
    rng = random.Random(4)
    for _ in range(3):
        proc = subprocess.Popen(cmd, cwd=repo_root, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.3, run_s))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        assert json.loads((out / "suite.json").read_text()) == json.loads(first)
    assert subprocess.run(cmd, cwd=repo_root, capture_output=True, timeout=300).returncode == 0
    assert (out / "suite.json").read_text() == first


def test_the_suite_over_mavlink_ends_as_in_process():
    net, meta = load_model(SPECIALIST)
    tasks = suite_tasks(resolve_mission("D1"), parse_worlds("procedural:20010"), 2, seed=0, distance_m=(10.0, 40.0))
    local, _ = run_suite(net, meta, tasks, seed=0)
    remote, paths = run_suite(net, meta, tasks, seed=0, over_mavlink=True, progress=False)
    assert remote["outcome_per_episode"] == local["outcome_per_episode"], remote["reasons"]
    assert remote["steps_per_episode"] == local["steps_per_episode"]
    assert all(len(p) == n + 1 for p, n in zip(paths, remote["steps_per_episode"]))
