"""Collision prevention (``agent.shield``): no forward step into what the depth band shows ahead."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from agent.checkpoint import load_model
from agent.evaluation import evaluate
from agent.flight.pilot import Pilot
from agent.policy import greedy_actions
from agent.shield import FORWARD, CollisionPrevention, allowed_actions, corridor_clearance_m, shield_for
from agent.testing.lockstep import pilot_beside_env
from agent.train import TrainConfig, train
from sim.camera import CameraModel, render_depth
from sim.config import ConfigError
from sim.env import DeliveryVecEnv
from sim.mission import Destination, Geofence, Mission, Start
from sim.mission_loader import resolve_mission
from sim.task import TaskSpec
from sim.tasks import TaskPool

CAMERA = CameraModel()
TASK = TaskSpec(state="jnn3d", actions="horizontal", observe_bearing=True)


class Always:
    """A network that always wants ``action`` most, and the others in the order given (``agent.policy``'s
    interface)."""

    def __init__(self, *order: int):
        self.q = np.zeros(3, dtype=np.float32)
        for rank, a in enumerate(order):
            self.q[a] = 3.0 - rank

    def q_values(self, obs):
        return np.tile(self.q, (len(obs["image"]), 1))


def wall_mission(tmp_path, wall_north_m: float, goal_north_m: float) -> Mission:
    """An empty field but for a wide house whose south wall stands ``wall_north_m`` north of the start; the
    destination ``goal_north_m`` north."""
    world = tmp_path / f"wall{wall_north_m:g}.yaml"
    world.write_text(f"name: wall\nhouses: [{{north_m: {wall_north_m + 3.0}, east_m: 0, length_m: 6, width_m: 40, "
                     f"height_m: 12}}]\n")
    return Mission(name="W", world=str(world), start=Start(0.0, 0.0, 0.0),
                   destination=Destination(goal_north_m, 0.0),
                   geofence=Geofence(north_min_m=-100, north_max_m=100, east_min_m=-100, east_max_m=100))


def test_the_corridor_is_the_drones_path_ahead(tmp_path):
    """A wall square to the view at 6 m: 6 m ahead in the corridor. A post 2 m to the side of the path, or 1.5 m
    above it, is not in it."""
    from sim.world_loader import load_world
    pos, yaw = np.array([[0.0, 0.0, -5.0]]), np.zeros(1)
    for spec, expected in (("houses: [{north_m: 9, east_m: 0, length_m: 6, width_m: 40, height_m: 12}]", 6.0),
                           ("poles: [{north_m: 4, east_m: 2.0, height_m: 12, radius_m: 0.1}]", np.inf),
                           ("houses: [{north_m: 5, east_m: 0, length_m: 2, width_m: 4, height_m: 3.5}]", np.inf)):
        path = tmp_path / "w.yaml"
        path.write_text(f"name: w\n{spec}\n")
        depth = render_depth(load_world(str(path)), pos, yaw, CAMERA)
        clear = corridor_clearance_m(depth, CAMERA, 0.6, 0.6)
        assert clear[0] == pytest.approx(expected, abs=0.05), spec


def test_forward_is_refused_short_of_a_wall_unless_the_goal_comes_first(tmp_path):
    """A wall 6 m ahead: forward is refused (a step and its stop need 7.5 m), the turns are not; 9 m ahead it is
    let be; with the goal radius beginning 2 m ahead, short of the wall, it is let be at 6 m too."""
    shield = CollisionPrevention()
    for wall_m, goal_m, forward in ((6.0, 30.0, False), (9.0, 30.0, True), (6.0, 2.0 + 3.0, True)):
        m = wall_mission(tmp_path, wall_m, goal_m)
        env = DeliveryVecEnv(num_envs=1, mission=m, task=TASK, noise=False)
        obs, _ = env.reset(seed=0)
        allowed = allowed_actions(obs, TASK, CAMERA, m.goal_radius_m, shield)
        assert allowed[0, [0, 2]].all() and allowed[0, FORWARD] == forward, (wall_m, goal_m)
    with pytest.raises(ValueError, match="horizontal actions"):
        allowed_actions(obs, TaskSpec(state="jnn3d"), CAMERA, 3.0, shield)


def test_a_policy_that_only_flies_forward_crashes_without_the_shield_and_not_with_it(tmp_path):
    """The goal beyond the wall: always forward meets the wall; with the shield it stops short and turns (here
    to the left, its second choice) until the time runs out, whole."""
    m = replace(wall_mission(tmp_path, 12.0, 40.0), time_limit_steps=20)
    meta = replace(load_model_meta(), task=TASK)
    net = Always(FORWARD, 0, 2)
    bare = evaluate(net, meta, m, episodes=4, seed=0)
    shielded = evaluate(net, meta, m, episodes=4, seed=0, prevention=CollisionPrevention())
    assert bare["outcomes"]["collision"] == 4
    assert shielded["outcomes"]["collision"] == 0 and shielded["outcomes"]["timeout"] == 4
    assert shielded["collision_prevention"]["clear_m"] == 7.5 and bare["collision_prevention"] is None
    north = [p[:, 0].max() for p in shielded["_paths"]]
    assert all(n < 12.0 - 0.4 for n in north), north  # never reached the wall


def load_model_meta():
    from agent.checkpoint import ModelMeta
    return ModelMeta(task=TASK, n_actions=3, image_shape=(1, 20, 100), n_scalars=12)


def test_the_flight_code_refuses_what_the_environment_refuses(repo_root):
    """The shipped generalist in a procedural world it never saw, the shield on: the Pilot (agent.fly's decisions)
    takes, step by step, the environment's masked greedy action, and the shield refuses some steps on the way."""
    net, meta = load_model(repo_root / "models" / "generalist" / "last.pt")
    shield = CollisionPrevention()
    refused = pilot_refused = 0

    def masked_greedy(env, obs, info) -> int:
        nonlocal refused
        allowed = allowed_actions(obs, meta.task, env.camera, env.mission.goal_radius_m, shield)
        wanted = int(greedy_actions(net, obs)[0])
        refused += int(not allowed[0, wanted])
        return int(greedy_actions(net, obs, allowed)[0])

    for seed in range(4):
        task = TaskPool(worlds="procedural:10000-10049").draw(resolve_mission("D1"), np.random.default_rng(seed))
        env = DeliveryVecEnv(1, task, meta.task, noise=False)
        pilot = Pilot(env.mission, net, meta.task, prevention=shield)
        flown, expected = pilot_beside_env(env, pilot, seed, 80, masked_greedy)
        assert flown == expected
        pilot_refused += pilot.refused
    assert refused > 0 and pilot_refused == refused  # the network's choices it refused, counted as a flight counts them


def test_the_command_lines_default_is_on_where_the_policy_allows_it():
    assert shield_for(TASK, None) == CollisionPrevention()
    assert shield_for(TaskSpec(state="jnn3d"), None) is None  # the vertical actions: nothing to refuse
    assert shield_for(TASK, False) is None
    with pytest.raises(ValueError, match="--collision-prevention needs the horizontal actions"):
        shield_for(TaskSpec(state="cnn"), True)
    with pytest.raises(ConfigError, match="collision_prevention: needs the horizontal actions"):
        TrainConfig(task=TaskSpec(state="jnn3d"), collision_prevention=True).validate()


def test_a_run_learns_under_the_shield_and_resumes_with_it(tmp_path):
    """A short run over a pool with the shield (exploration included) crashes less than the same run without it,
    and a resumed run goes on as the run did."""
    import csv

    def episodes(run):
        with open(run / "episodes.csv") as f:
            return [(r["end_step"], r["return"], r["outcome"], r["task"]) for r in csv.DictReader(f)]

    pool = TaskPool(worlds="procedural:0-4", distance_m=(10.0, 30.0))
    cfg = TrainConfig(task=TASK, tasks=pool, collision_prevention=True, total_steps=400, learning_starts=100,
                      checkpoint_every=200, num_envs=4, replay_size=2000, seed=0, epsilon_anneal_steps=300)
    out = tmp_path / "run"
    train(cfg, out, progress=False)
    shielded = episodes(out)
    train(replace(cfg, collision_prevention=False), tmp_path / "bare", progress=False)
    bare = episodes(tmp_path / "bare")
    share = lambda rows: sum(r[2] == "collision" for r in rows) / len(rows)  # noqa: E731
    assert share(shielded) < share(bare), (share(shielded), share(bare))
    (out / "last.pt").unlink()
    summary = train(cfg, out, resume=True, progress=False)  # from step 200, the episodes in flight with it
    assert summary["steps"] == 400 and episodes(out) == shielded  # as the run was
