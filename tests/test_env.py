"""doorstep/Delivery-v0 behaves as a gymnasium user expects, for every mission and state."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim  # noqa: F401  (registers the environment)
from sim.actions import HORIZONTAL_ACTION_NAMES
from sim.env import DeliveryVecEnv
from sim.mission import Destination, Geofence, Mission, Noise, Start
from sim.observe import SCALAR_NAMES, XY_SCALE_M
from sim.world import House, WorldSpec, compile_world

STATES = ("cnn", "jnn2d", "jnn3d")
QUIET = Noise(0.0, 0.0, 0.0, 0.0)


def make(mission="missions/D1.yaml", **kw):
    return gym.make("doorstep/Delivery-v0", mission=str(mission), **kw)


def run_episode(env, actions, seed):
    obs, _ = env.reset(seed=seed)
    frames, rewards = [obs], []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        frames.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return frames, rewards, info


@pytest.mark.parametrize("state", STATES)
def test_env_checker_passes(mission_file, state):
    env = make(mission_file, state=state)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    rows = 30 if state != "jnn3d" else 20
    assert obs["image"].shape == (1, rows, 100) and obs["image"].dtype == np.float32
    if state in SCALAR_NAMES:
        assert obs["scalars"].shape == (len(SCALAR_NAMES[state]),)
    assert env.action_space.n == (6 if state == "jnn3d" else 3)


def test_actions_can_be_chosen_independently_of_state():
    assert make(state="jnn3d", actions="horizontal").action_space.n == 3
    assert make(state="cnn", actions="vertical").action_space.n == 6
    with pytest.raises(ValueError, match="state must be one of"):
        make(state="rgb")


@pytest.mark.parametrize("state", STATES)
def test_same_seed_same_episode_different_seed_different(state):
    env = make(state=state)
    actions = np.random.default_rng(3).integers(0, env.action_space.n, 60)
    f1, r1, _ = run_episode(env, actions, seed=7)
    f2, r2, _ = run_episode(env, actions, seed=7)
    f3, r3, _ = run_episode(env, actions, seed=8)
    assert r1 == r2
    for a, b in zip(f1, f2):
        np.testing.assert_array_equal(a["image"], b["image"])
    assert r1 != r3 or not np.array_equal(f1[1]["image"], f3[1]["image"])


def test_vector_env_is_the_single_env_batched():
    vec = gym.make_vec("doorstep/Delivery-v0", num_envs=4, vectorization_mode="vector_entry_point",
                       mission="missions/D1.yaml", state="jnn2d")
    single = make(state="jnn2d")
    actions = np.random.default_rng(0).integers(0, 3, (40, 4))
    obs_v, _ = vec.reset(seed=11)
    obs_s, _ = single.reset(seed=11)
    for t in range(40):
        np.testing.assert_array_equal(obs_v["image"][0], obs_s["image"])
        np.testing.assert_array_equal(obs_v["scalars"][0], obs_s["scalars"])
        obs_v, r_v, te_v, tr_v, _ = vec.step(actions[t])
        obs_s, r_s, te_s, tr_s, _ = single.step(actions[t, 0])
        assert r_v[0] == pytest.approx(r_s) and te_v[0] == te_s and tr_v[0] == tr_s
        if te_s or tr_s:
            break
    # the other vehicles got other seeds
    assert not np.array_equal(obs_v["image"][0], obs_v["image"][1])


def custom(world_spec=None, **kw):
    mission = Mission(name="T", destination=Destination(north_m=60.0, east_m=0.0), noise=QUIET, **kw)
    world = compile_world(world_spec or WorldSpec(name="empty"))
    return DeliveryVecEnv(num_envs=1, mission=mission, world=world, state="jnn2d")


def test_reward_is_minus_one_plus_progress_then_plus_100_on_success():
    env = custom()
    obs, info = env.reset(seed=0)
    d_prev = 60.0
    total = 0.0
    for _ in range(40):
        obs, r, term, trunc, info = env.step(np.array([1]))
        total += r[0]
        if term[0]:
            break
        d_now = math.hypot(60.0 - info["pos_ned"][0, 0], info["pos_ned"][0, 1])
        assert r[0] == pytest.approx(-1.0 + d_prev - d_now, abs=1e-4)
        d_prev = d_now
    assert term[0] and not trunc[0] and r[0] == 100.0
    assert info["outcome"][0] == "success" and info["_outcome"][0]
    assert info["episode_return"][0] == pytest.approx(total, abs=1e-3)
    assert total <= env.best_possible_return + 1e-6


def test_collision_terminates_with_minus_100():
    wall = WorldSpec(name="wall", houses=(House(north_m=20.0, east_m=0.0, length_m=2.0, width_m=30.0, height_m=10.0),))
    env = custom(wall)
    env.reset(seed=0)
    for _ in range(20):
        _, r, term, trunc, info = env.step(np.array([1]))
        if term[0]:
            break
    assert term[0] and not trunc[0] and r[0] == -100.0 and info["outcome"][0] == "collision"
    assert info["pos_ned"][0, 0] < 19.0 - 0.39
    assert info["collided_with"][0] == "house" and info["_collided_with"][0]  # what it hit, by its label


def test_what_a_collision_hit_is_named_in_a_batch_of_worlds(tmp_path, monkeypatch):
    """With a list of missions (each vehicle its own world in the stack) the label is that of the object in the
    vehicle's own world: a pole ahead of one, a house ahead of the other; the suite's rows carry it."""
    from agent import suite
    monkeypatch.setattr(suite, "shortest_path_m", lambda task: 10.0)  # (drawn worlds only; not what is tested)
    (tmp_path / "pole.yaml").write_text("name: pole\npoles: [{north_m: 12, east_m: 0, height_m: 9}]\n")
    (tmp_path / "wall.yaml").write_text("name: wall\nhouses: [{north_m: 12, east_m: 0, length_m: 2, width_m: 30, "
                                        "height_m: 10}]\n")
    missions = [Mission(name="T", destination=Destination(north_m=60.0, east_m=0.0), noise=QUIET,
                        world=str(tmp_path / f"{w}.yaml")) for w in ("pole", "wall")]
    env = DeliveryVecEnv(num_envs=2, mission=missions, state="jnn3d", actions="horizontal", noise=False)
    env.reset(seed=0)
    hits = ["", ""]
    forward = HORIZONTAL_ACTION_NAMES.index("forward")
    for _ in range(20):
        _, _, term, _, info = env.step(np.array([forward, forward]))
        for i in np.flatnonzero(term):
            hits[i] = hits[i] or info["collided_with"][i]
        env.retire(term)
        if all(hits):
            break
    assert hits == ["pole", "house"]
    result = {"outcome_per_episode": ["collision", "success"], "returns": [-100.0, 90.0], "steps_per_episode": [3, 9],
              "collided_with": ["pole", ""]}
    record = suite.suite_result(missions, result, [np.zeros((2, 3))] * 2, 0)
    assert record["collisions_by_what"] == {"pole": 1} and record["rows"][0]["collided_with"] == "pole"
    assert "collided_with" not in record["rows"][1]


def test_geofence_breach_terminates_with_minus_100():
    env = custom(start=Start(north_m=0.0, east_m=0.0, yaw_deg=-90.0),
                 geofence=Geofence(north_min_m=-10, north_max_m=100, east_min_m=-6, east_max_m=10))
    env.reset(seed=0)
    for _ in range(10):
        _, r, term, _, info = env.step(np.array([1]))
        if term[0]:
            break
    assert term[0] and r[0] == -100.0 and info["outcome"][0] == "geofence"


def test_time_limit_truncates_and_autoreset_step_is_not_a_transition():
    env = custom(time_limit_steps=3)
    obs0, _ = env.reset(seed=0)
    for _ in range(3):
        obs, r, term, trunc, info = env.step(np.array([0]))  # turning in place never reaches the goal
    assert trunc[0] and not term[0] and info["outcome"][0] == "timeout"
    assert info["episode_steps"][0] == 3
    # the next step resets: its action is ignored, reward 0, neither terminated nor truncated
    obs, r, term, trunc, info = env.step(np.array([1]))
    assert r[0] == 0.0 and not term[0] and not trunc[0] and not info["_outcome"][0]
    np.testing.assert_array_equal(obs["image"], obs0["image"])
    np.testing.assert_allclose(info["pos_ned"][0], [0.0, 0.0, -5.0])


def test_horizontal_actions_turn_left_30_and_right_24_degrees():
    env = custom()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0]))
    _, _, _, _, info = env.step(np.array([1]))  # the rate decays during the next step (yaw lag)
    assert math.degrees(info["yaw_rad"][0]) == pytest.approx(-30.0, abs=0.5)
    for a in (2, 2, 1):
        _, _, _, _, info = env.step(np.array([a]))
    assert math.degrees(info["yaw_rad"][0]) == pytest.approx(-30.0 + 48.0, abs=0.5)


def test_vertical_actions_change_the_body_velocity_setpoint():
    env = DeliveryVecEnv(num_envs=1, mission=Mission(name="T", destination=Destination(north_m=140.0, east_m=0.0),
                                                     noise=QUIET),
                         world=compile_world(WorldSpec(name="e")), state="jnn3d")
    env.reset(seed=0)
    for _ in range(4):
        env.step(np.array([0]))  # +0.5 m/s forward, four times
    env.step(np.array([5]))  # -0.5 m/s down = climb
    np.testing.assert_allclose(env.vel_sp_frd[0], [2.0, 0.0, -0.5])
    env.step(np.array([4]))  # and back to level flight
    for _ in range(20):
        env.step(np.array([0]))
    assert np.hypot(*env.vel_sp_frd[0, :2]) == pytest.approx(5.0)  # clipped to PX4's horizontal limit
    assert env.vehicle.yaw_rad[0] == pytest.approx(0.0, abs=1e-9)


def test_goal_block_follows_the_bearing_and_scalars_are_documented():
    env = custom()
    obs, _ = env.reset(seed=0)
    block = obs["image"][0, 0, 20:, :]
    cols = np.flatnonzero(block[0] == 1.0)
    assert block.min() == 0.0 and len(cols) == 10 and cols.min() == 45  # dead ahead: centred
    px, py, dx, dy, dt = obs["scalars"][0, :5] * XY_SCALE_M
    assert (px, py, dx, dy, dt) == pytest.approx((0.0, 0.0, 60.0, 0.0, 60.0), abs=1e-4)
    env.step(np.array([2]))
    obs, *_ = env.step(np.array([2]))  # turned right: the goal moves to the left of the image
    cols = np.flatnonzero(obs["image"][0, 0, 25] == 1.0)
    assert cols.max() < 45
    assert obs["scalars"][0, 3] < 0  # and to the left in the heading frame (dy < 0)


def test_frame_stack_shapes_and_reset_fill():
    env = DeliveryVecEnv(num_envs=2, mission="missions/D1.yaml", state="jnn3d", frame_stack=4)
    obs, _ = env.reset(seed=0)
    assert obs["image"].shape == (2, 4, 20, 100)
    assert all(np.array_equal(obs["image"][:, 0], obs["image"][:, k]) for k in range(4))
    obs2, *_ = env.step(np.array([0, 0]))
    np.testing.assert_array_equal(obs2["image"][:, 2], obs["image"][:, 3])


def test_best_possible_return_for_d1_matches_the_papers_best_flights():
    env = make(state="jnn2d").unwrapped
    assert env.best_possible_return == pytest.approx(205.0, abs=0.5)


def test_observe_setpoint_appends_the_body_velocity_setpoint():
    mission = Mission(name="T", destination=Destination(north_m=140.0, east_m=0.0), noise=QUIET)
    env = DeliveryVecEnv(mission=mission, world=compile_world(WorldSpec(name="e")), state="jnn3d",
                         observe_setpoint=True)
    assert env.single_observation_space["scalars"].shape == (13,)
    env.reset(seed=0)
    for a in (0, 0, 2, 5):
        obs, *_ = env.step(np.array([a]))
    np.testing.assert_allclose(obs["scalars"][0, 10:], np.array([1.0, 0.5, -0.5]) / 5.0, rtol=1e-6)
    plain = DeliveryVecEnv(mission=mission, world=env.world, state="jnn3d")
    plain.reset(seed=0)
    for a in (0, 0, 2, 5):
        plain_obs, *_ = plain.step(np.array([a]))
    np.testing.assert_array_equal(obs["scalars"][0, :10], plain_obs["scalars"][0])  # the paper's ten, unchanged
    with pytest.raises(ValueError, match="observe_setpoint needs the vertical actions"):
        DeliveryVecEnv(mission=mission, state="jnn2d", observe_setpoint=True)


def test_observe_bearing_appends_the_goals_direction():
    mission = Mission(name="T", destination=Destination(north_m=100.0, east_m=-100.0), noise=QUIET)
    env = DeliveryVecEnv(mission=mission, world=compile_world(WorldSpec(name="e")), state="jnn3d",
                         observe_setpoint=True, observe_bearing=True)
    assert env.single_observation_space["scalars"].shape == (15,)
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(obs["scalars"][0, 13:], [np.sqrt(0.5), -np.sqrt(0.5)], atol=1e-6)  # 45 deg left
    for _ in range(6):  # fly forward (north): the goal swings further to the left
        obs, _, terminated, truncated, info = env.step(np.array([0]))
    assert not (terminated | truncated).any()
    north_m, east_m = 100.0 - info["pos_ned"][0, 0], -100.0 - info["pos_ned"][0, 1]
    assert north_m < 95.0
    np.testing.assert_allclose(obs["scalars"][0, 13:], np.array([north_m, east_m]) / np.hypot(north_m, east_m),
                               atol=1e-5)
    with pytest.raises(ValueError, match="observe_bearing needs a state with scalars"):
        DeliveryVecEnv(mission=mission, state="cnn", observe_bearing=True)


def test_a_partial_reset_leaves_the_other_vehicles_stacks_alone():
    """reset(options={"reset_mask": ...}) with frame stacks: a vehicle that was not reset sees exactly what it
    would have seen had the other never been reset (its stack does not shift at the other's reset)."""
    runs = []
    for partial in (False, True):
        env = DeliveryVecEnv(num_envs=2, mission="missions/D1.yaml", state="jnn2d", frame_stack=3)
        obs, _ = env.reset(seed=4)
        seen = []
        for t in range(6):
            if partial and t == 3:
                obs, _ = env.reset(options={"reset_mask": np.array([False, True])})
                seen.append({k: v[0].copy() for k, v in obs.items()})
            obs, *_ = env.step(np.array([1, t % 3]))
            seen.append({k: v[0].copy() for k, v in obs.items()})
        runs.append(seen)
    plain, partial = runs
    assert len(partial) == len(plain) + 1
    for key in plain[0]:
        np.testing.assert_array_equal(partial[3][key], plain[2][key])  # the reset's own return: vehicle 0 as it was
        for a, b in zip(plain, partial[:3] + partial[4:]):
            np.testing.assert_array_equal(a[key], b[key])



def test_a_retired_vehicle_is_neither_flown_nor_rendered_and_the_others_fly_as_without(monkeypatch):
    """retire(mask): the others' observations are exactly those of a batch that never retired one; the retired one
    stays where it was, its camera is not rendered (the renderer sees only the running rows) until reset."""
    import sim.env as env_module
    rendered = []
    real = env_module.sense_depth
    monkeypatch.setattr(env_module, "sense_depth", lambda world, pos, *a, **k: rendered.append(len(pos)) or
                        real(world, pos, *a, **k))
    runs = []
    for retiring in (False, True):
        env = DeliveryVecEnv(num_envs=3, mission="missions/D1.yaml", state="jnn3d", frame_stack=2)
        obs, _ = env.reset(seed=9)
        seen, parked = [], None
        for t in range(5):
            if retiring and t == 2:
                env.retire(np.array([False, True, False]))
                parked = env.vehicle.pos_ned[1].copy()
                rendered.clear()
            obs, *_ = env.step(np.array([0, 1, 2]))
            seen.append({k: v[[0, 2]].copy() for k, v in obs.items()})
        runs.append(seen)
        if retiring:
            np.testing.assert_array_equal(env.vehicle.pos_ned[1], parked)
            assert rendered == [2, 2, 2]
            env.reset(seed=9)
            assert not env.retired.any() and rendered[-1] == 3
    for a, b in zip(*runs):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
