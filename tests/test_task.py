"""The task is defined once: the environment and the flight code (``agent.flight.pilot.Pilot``, everything of a
flight but the MAVLink I/O) observe, decide, fly and score alike for the same inputs."""

from dataclasses import replace

import numpy as np
import pytest

from agent.checkpoint import load_model
from agent.flight.link import mavlink_setpoint
from agent.flight.pilot import Pilot
from sim.camera import render_depth
from sim.dynamics import EVENT_GEOFENCE, EVENT_NONE, EVENT_SUCCESS, Setpoint
from sim.env import DeliveryVecEnv
from sim.mission import Start
from sim.mission_loader import resolve_mission
from sim.task import Judge, TaskSpec, draw_starts
from sitl_bridge.px4 import VELOCITY_XY_Z_YAW_RATE_MASK, VELOCITY_YAW_RATE_MASK


class Always:
    """A network that always picks ``action`` (``agent.policy``'s interface)."""

    def __init__(self, action: int, n_actions: int):
        self.q = np.zeros(n_actions, dtype=np.float32)
        self.q[action] = 1.0

    def q_values(self, obs):
        return np.tile(self.q, (len(obs["image"]), 1))


def fly_both(mission, net, task: TaskSpec, seed: int = 0):
    """One episode in the environment (noise off) and the same inputs fed to a Pilot as ``agent.fly`` feeds
    it: the pose at each decision and the depth frame seen there. Returns (env outcome, env return, steps,
    pilot outcome, pilot return) after checking every observation, action and setpoint on the way."""
    env = DeliveryVecEnv(1, mission, task, noise=False)
    pilot = Pilot(env.mission, net, task)
    obs, info = env.reset(seed=seed)
    pos, yaw = info["pos_ned"][0], float(info["yaw_rad"][0])
    hover = pilot.engage(yaw)
    assert (np.array_equal(hover.vel_ned, env.decoder.current().vel_ned)
            and hover.z_hold[0] == (task.actions == "horizontal"))
    while True:
        if pilot.step_ended(pos):
            return (None, float(info["episode_return"][0]), int(info["episode_steps"][0]), "timeout",
                    pilot.episode_return)
        depth = render_depth(env.world, pos[None], np.array([yaw]), env.camera)[0]
        action, setpoint = pilot.decide(depth, pos, yaw)
        seen = pilot.observer.obs()
        for key in obs:
            np.testing.assert_allclose(seen[key], obs[key], atol=1e-6, err_msg=key)
        obs, _, term, trunc, info = env.step(np.array([action]))
        flown = env.last_setpoint
        for field in ("vel_ned", "yaw_rate_rps", "z_ned", "z_hold"):
            np.testing.assert_array_equal(getattr(setpoint, field), getattr(flown, field), err_msg=field)
        pos, yaw = info["pos_ned"][0], float(info["yaw_rad"][0])
        if term[0] or trunc[0]:
            outcome = pilot.event_at(pos)
            if outcome is not None:
                pilot.finish(outcome, pos)
            elif trunc[0]:
                assert pilot.step_ended(pos)
                outcome = "timeout"
            return info["outcome"][0], float(info["episode_return"][0]), int(info["episode_steps"][0]), outcome, \
                pilot.episode_return


@pytest.mark.parametrize("model", ["jnn2d", "jnn3d"])
def test_a_shipped_model_flies_the_same_delivery_through_the_flight_code(model, repo_root):
    net, meta = load_model(repo_root / "models" / model / "best.pt")
    env_outcome, env_return, steps, pilot_outcome, pilot_return = fly_both("D1", net, meta.task)
    assert env_outcome == "success" and pilot_outcome == "success" and steps > 30
    assert pilot_return == pytest.approx(env_return, abs=1e-3)


def test_a_fence_breach_and_a_time_limit_end_both_alike():
    d1 = resolve_mission("D1")
    north = replace(d1, geofence=replace(d1.geofence, north_max_m=60.0),
                    destination=replace(d1.destination, north_m=50.0, east_m=-40.0))
    task = TaskSpec(state="jnn2d")
    outcome = fly_both(north, Always(1, 3), task)  # straight on, north, out of the fence
    assert outcome[0] == outcome[3] == "geofence" and outcome[4] == pytest.approx(outcome[1], abs=1e-3)
    spin = replace(d1, time_limit_steps=7)
    outcome = fly_both(spin, Always(0, 3), task)  # turning on the spot until the time is up
    assert outcome[2] == 7 and outcome[3] == "timeout" and outcome[4] == pytest.approx(outcome[1], abs=1e-3)


def test_the_judge_is_the_physics_fence_and_goal_check():
    m = resolve_mission("D1")
    judge = Judge(m, 4)
    f, d = m.geofence, m.destination
    pos = np.array([[d.north_m + 2.9, d.east_m, -5.0], [f.north_max_m + 0.01, 0.0, -5.0],
                    [0.0, 0.0, -f.alt_max_m - 0.1], [0.0, 0.0, -5.0]])
    assert judge.events_at(pos).tolist() == [EVENT_SUCCESS, EVENT_GEOFENCE, EVENT_GEOFENCE, EVENT_NONE]


def test_environment_and_bridge_draw_the_same_starts():
    m = replace(resolve_mission("D1"), start=Start(north_m=3.0, east_m=-2.0, yaw_deg=40.0))
    env = DeliveryVecEnv(3, m, TaskSpec(state="jnn3d"))
    _, info = env.reset(seed=7)
    start = draw_starts(m, m.noise, [np.random.default_rng(7 + i) for i in range(3)])
    np.testing.assert_array_equal(info["pos_ned"][:, :2], start.north_east_m)
    np.testing.assert_array_equal(info["yaw_rad"], start.yaw_rad)
    assert np.abs(start.north_east_m - [3.0, -2.0]).max() <= m.noise.start_pos_m and len(set(start.depth_key)) == 3


def test_setpoints_go_out_as_px4_type_masks_in_the_autopilots_frame():
    horizontal = Setpoint(np.array([[4.0, 0.0, 0.0]]), np.array([0.1]), np.array([-5.0]), np.array([True]))
    mask, z, vel, yaw_rate = mavlink_setpoint(horizontal, offset_z_m=-0.5)
    assert mask == VELOCITY_XY_Z_YAW_RATE_MASK and z == -4.5 and vel.tolist() == [4.0, 0.0, 0.0] and yaw_rate == 0.1
    vertical = Setpoint(np.array([[1.0, 0.5, -0.5]]), np.zeros(1), np.array([-5.0]), np.array([False]))
    assert mavlink_setpoint(vertical, offset_z_m=-0.5)[0] == VELOCITY_YAW_RATE_MASK


def test_task_spec_is_valid_or_says_which_field():
    assert TaskSpec(state="cnn").actions == "horizontal" and TaskSpec().actions == "vertical"
    assert TaskSpec(state="jnn3d", observe_setpoint=True, observe_bearing=True).n_scalars == 15
    assert TaskSpec(state="jnn2d", frame_stack=4).image_shape(20, 100) == (4, 30, 100)
    with pytest.raises(ValueError, match="frame_stack must be a positive integer"):
        TaskSpec(frame_stack=0)
    with pytest.raises(ValueError, match="observe_bearing needs a state with scalars"):
        TaskSpec(state="cnn", observe_bearing=True)
