"""The reduced PX4 velocity loop responds like PX4's and collisions are never tunnelled through."""

import math

import numpy as np
import pytest

from sim.dynamics import (
    EVENT_COLLISION,
    EVENT_GEOFENCE,
    EVENT_NONE,
    GRAVITY_MPS2,
    Setpoint,
    VehicleState,
    VelocityLoop,
    fly,
)
from sim.world import Cable, WorldSpec, compile_world

EMPTY = compile_world(WorldSpec(name="empty"))
FAR = np.array([-1e4, -1e4, -1e4, 1e4, 1e4, 1e4])


def run(vel_sp, seconds, world=EMPTY, start=(0.0, 0.0, -20.0), vel0=(0.0, 0.0, 0.0), wind=(0.0, 0.0, 0.0),
        z_hold=False, yaw_rate=0.0, fence=FAR, loop=VelocityLoop()):
    """Fly one vehicle, sampling the state every 20 ms. Returns (times, positions, velocities, accelerations,
    events)."""
    st = VehicleState.hovering(np.array([start]), np.zeros(1))
    st.vel_ned[0] = vel0
    sp = Setpoint(np.array([vel_sp], dtype=float), np.array([yaw_rate]), np.array([start[2]]), np.array([z_hold]))
    pos, vel, acc, events = [], [], [], []
    for _ in range(int(round(seconds * loop.physics_hz))):
        ev, _, _ = fly(st, sp, 1.0 / loop.physics_hz, loop, world, active=np.ones(1, bool), wind_ned=np.array(wind),
                       radius_m=0.4, fence_ned=fence)
        pos.append(st.pos_ned[0].copy())
        vel.append(st.vel_ned[0].copy())
        acc.append(st.acc_ned[0].copy())
        events.append(int(ev[0]))
        if ev[0] != EVENT_NONE:
            break
    t = (np.arange(len(pos)) + 1) / loop.physics_hz
    return t, np.array(pos), np.array(vel), np.array(acc), np.array(events), st


def rise_time(t, v, target):
    return t[np.argmax(v >= 0.632 * target)]


def test_horizontal_step_rise_time_is_px4_like():
    t, _, vel, _, _, _ = run((2.0, 0.0, 0.0), 10.0)
    assert rise_time(t, vel[:, 0], 2.0) == pytest.approx(0.66, abs=0.08)
    assert vel[:, 0].max() < 2.0 * 1.10  # the integrator overshoots a little, as PX4's does
    assert vel[-1, 0] == pytest.approx(2.0, abs=0.05)


def test_speed_and_climb_limits():
    _, _, vel, _, _, _ = run((20.0, 0.0, 0.0), 8.0)
    assert np.hypot(vel[-1, 0], vel[-1, 1]) == pytest.approx(5.0, abs=0.1)
    _, _, vel, _, _, _ = run((0.0, 0.0, -10.0), 5.0)
    assert -vel[-1, 2] == pytest.approx(3.0, abs=0.1)
    _, _, vel, _, _, _ = run((0.0, 0.0, 10.0), 5.0)
    assert vel[-1, 2] == pytest.approx(1.5, abs=0.1)


def test_tilt_limit_bounds_horizontal_acceleration():
    _, _, _, acc, _, _ = run((5.0, 0.0, 0.0), 2.0, vel0=(-5.0, 0.0, 0.0))
    horizontal = np.hypot(acc[:, 0], acc[:, 1])
    assert horizontal.max() <= GRAVITY_MPS2 * math.tan(math.radians(45.0)) * 1.25  # vertical thrust may exceed hover
    assert horizontal.max() > 5.0  # the limit, not the gain, is what binds here


def test_integrator_holds_position_in_steady_wind():
    _, pos, vel, _, _, _ = run((0.0, 0.0, 0.0), 20.0, wind=(3.0, -2.0, 0.0))
    assert np.abs(vel[-1, :2]).max() < 0.05
    drift = np.hypot(*(pos[-1, :2] - pos[-250, :2]))
    assert drift < 0.1  # no drift over the last 5 s


def test_altitude_hold_tracks_the_z_setpoint():
    st_z = -5.0
    _, pos, _, _, _, _ = run((4.0, 0.0, 0.0), 10.0, start=(0.0, 0.0, st_z), z_hold=True)
    assert np.abs(pos[:, 2] - st_z).max() < 0.05


def test_yaw_rate_integrates_to_the_commanded_turn():
    loop = VelocityLoop()
    st = VehicleState.hovering(np.array([[0.0, 0.0, -5.0]]), np.zeros(1))
    turn = Setpoint(np.zeros((1, 3)), np.array([math.radians(30.0)]), np.array([-5.0]), np.array([True]))
    still = Setpoint(np.zeros((1, 3)), np.zeros(1), np.array([-5.0]), np.array([True]))
    args = dict(active=np.ones(1, bool), wind_ned=np.zeros(3), radius_m=0.4, fence_ned=FAR)
    fly(st, turn, 1.0, loop, EMPTY, **args)
    fly(st, still, 1.0, loop, EMPTY, **args)
    assert math.degrees(st.yaw_rad[0]) == pytest.approx(30.0, abs=0.5)


def test_a_5mps_pass_at_a_2cm_cable_collides():
    cable = compile_world(WorldSpec(name="c", cables=(Cable(from_m=(10.0, -20.0, 5.0), to_m=(10.0, 20.0, 5.0),
                                                            radius_m=0.01),)))
    t, pos, _, _, events, _ = run((5.0, 0.0, 0.0), 4.0, world=cable, start=(0.0, 0.0, -5.0), vel0=(5.0, 0.0, 0.0),
                                  z_hold=True)
    assert events[-1] == EVENT_COLLISION
    # stopped at the first sub-step in contact: within one 10 cm sub-step past touching (sphere + cable radius)
    assert 10.0 - 0.41 <= pos[-1, 0] < 10.0 - 0.41 + 0.11


def test_a_pass_just_clear_of_the_cable_does_not_collide():
    # sphere radius 0.4 + cable radius 0.01: 0.5 m below the cable is clear
    cable = compile_world(WorldSpec(name="c", cables=(Cable(from_m=(10.0, -20.0, 5.5), to_m=(10.0, 20.0, 5.5),
                                                            radius_m=0.01),)))
    _, pos, _, _, events, _ = run((5.0, 0.0, 0.0), 4.0, world=cable, start=(0.0, 0.0, -5.0), vel0=(5.0, 0.0, 0.0),
                                  z_hold=True)
    assert (events == EVENT_NONE).all() and pos[-1, 0] > 15.0


def test_ground_is_an_obstacle_and_fence_breach_is_reported():
    _, _, _, _, events, _ = run((0.0, 0.0, 1.5), 5.0, start=(0.0, 0.0, -1.5))
    assert events[-1] == EVENT_COLLISION
    fence = np.array([-10.0, -10.0, -12.0, 10.0, 10.0, -1.0])
    _, pos, _, _, events, _ = run((5.0, 0.0, 0.0), 5.0, start=(0.0, 0.0, -5.0), z_hold=True, fence=fence)
    assert events[-1] == EVENT_GEOFENCE and pos[-1, 0] > 10.0


def test_batch_equals_one_by_one():
    loop = VelocityLoop()
    rng = np.random.default_rng(0)
    n = 8
    start = np.column_stack([rng.uniform(-5, 5, (n, 2)), -rng.uniform(3, 8, n)])
    vel_sp = rng.uniform(-4, 4, (n, 3))
    batch = VehicleState.hovering(start, rng.uniform(-3, 3, n))
    yaw0 = batch.yaw_rad.copy()
    sp = Setpoint(vel_sp, rng.uniform(-1, 1, n), start[:, 2].copy(), rng.uniform(size=n) < 0.5)
    keys = rng.integers(0, 2**63, n, dtype=np.uint64)
    args = dict(wind_ned=np.zeros(3), radius_m=0.4, fence_ned=FAR, noise_std_mps2=0.3)
    fly(batch, sp, 2.0, loop, EMPTY, active=np.ones(n, bool), noise_key=keys, noise_step=np.arange(n), **args)
    for i in range(n):
        one = VehicleState.hovering(start[i:i + 1], yaw0[i:i + 1])
        spi = Setpoint(vel_sp[i:i + 1], sp.yaw_rate_rps[i:i + 1], sp.z_ned[i:i + 1], sp.z_hold[i:i + 1])
        fly(one, spi, 2.0, loop, EMPTY, active=np.ones(1, bool), noise_key=keys[i:i + 1],
            noise_step=np.arange(n)[i:i + 1], **args)
        np.testing.assert_array_equal(one.pos_ned[0], batch.pos_ned[i])


def test_duration_must_be_whole_substeps():
    st = VehicleState.hovering(np.zeros((1, 3)), np.zeros(1))
    sp = Setpoint(np.zeros((1, 3)), np.zeros(1), np.zeros(1), np.zeros(1, bool))
    with pytest.raises(ValueError, match="multiple of the physics step"):
        fly(st, sp, 0.013, VelocityLoop(), EMPTY, active=np.ones(1, bool),
            wind_ned=np.zeros(3), radius_m=0.4, fence_ned=FAR)
