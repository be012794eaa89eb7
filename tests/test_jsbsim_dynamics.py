"""The JSBSim 6-DOF quadcopter (``sitl_bridge.jsbsim_dynamics``) flies like the reduced PX4 model it stands in for.

Velocity step responses are compared with ``sim.dynamics.fly`` over an empty world, with the same
``VelocityLoop``: NRMSE of the stepped velocity component over 6 s at 50 Hz, normalised by the step, at most
5 %; 63 % rise time within 15 % of the reduced model's.
"""

import math

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from sim.dynamics import Setpoint, VehicleState, VelocityLoop, fly  # noqa: E402
from sim.mission import Destination, Mission, Wind  # noqa: E402
from sim.world import WorldSpec, compile_world  # noqa: E402
from sitl_bridge.jsbsim_dynamics import JSBSimDynamics  # noqa: E402

HZ = 50.0
EMPTY = compile_world(WorldSpec(name="empty"))
FAR = np.array([-1e5, -1e5, -1e5, 1e5, 1e5, 1e5])
START = (0.0, 0.0, -5.0)


def setpoint(vel, z_sp=START[2], z_hold=False, yaw_rate=0.0):
    return Setpoint(np.array([vel], dtype=float), np.array([yaw_rate]), np.array([z_sp]), np.array([z_hold]))


def reduced_trace(sp, seconds, loop):
    st = VehicleState.hovering(np.array([START]), np.zeros(1))
    vel = []
    for _ in range(int(round(seconds * HZ))):
        fly(st, sp, 1.0 / HZ, loop, EMPTY, active=np.ones(1, bool), wind_ned=np.zeros(3), radius_m=0.4,
            fence_ned=FAR)
        vel.append(st.vel_ned[0].copy())
    return np.array(vel)


def jsbsim_trace(sp, seconds, loop):
    dyn = JSBSimDynamics(START, 0.0, loop=loop, physics_hz=HZ)
    vel, pos = [], []
    for _ in range(int(round(seconds * HZ))):
        dyn.step(sp)
        vel.append(dyn.state.vel_ned[0].copy())
        pos.append(dyn.state.pos_ned[0].copy())
    return np.array(vel), np.array(pos), dyn


def rise_time(v, target):
    """First time (s) the response reaches 63.2 % of ``target`` (the sign of target gives the direction)."""
    reached = np.sign(target) * v >= 0.632 * abs(target)
    assert reached.any(), "the response never reached 63 % of the step"
    return (np.argmax(reached) + 1) / HZ


STEPS = {
    "north 2 m/s, altitude held": ((2.0, 0.0, 0.0), True, VelocityLoop(), 0),
    "north 8 m/s, altitude held": ((8.0, 0.0, 0.0), True, VelocityLoop(MPC_XY_VEL_MAX=12.0), 0),
    "climb 2 m/s": ((0.0, 0.0, -2.0), False, VelocityLoop(), 2),
}


@pytest.mark.parametrize("name", list(STEPS))
def test_velocity_step_matches_the_reduced_model(name):
    vel_sp, z_hold, loop, axis = STEPS[name]
    sp = setpoint(vel_sp, z_hold=z_hold)
    step = vel_sp[axis]
    ref = reduced_trace(sp, 6.0, loop)
    vel, pos, dyn = jsbsim_trace(sp, 6.0, loop)
    nrmse = float(np.sqrt(np.mean((vel[:, axis] - ref[:, axis]) ** 2)) / abs(step))
    rise_ref, rise = rise_time(ref[:, axis], step), rise_time(vel[:, axis], step)
    report = (f"{name}: NRMSE {nrmse:.2%}, 63 % rise JSBSim {rise:.2f} s vs reduced {rise_ref:.2f} s "
              f"({rise / rise_ref - 1:+.1%}), final {vel[-1, axis]:.3f} m/s")
    print(report)
    assert nrmse <= 0.05, report
    assert abs(rise - rise_ref) <= 0.15 * rise_ref, report
    # the local NED position is the integral of the NED velocity (flat-earth conversion of lat/lon/alt)
    travelled = pos[-1] - np.array(START)
    integral = vel.sum(axis=0) / HZ
    assert np.allclose(travelled, integral, atol=0.02 * abs(step) * 6.0 + 0.02), (travelled, integral)
    if z_hold:
        assert np.abs(pos[:, 2] - START[2]).max() < 0.25, "altitude hold"
        assert np.abs(pos[:, 1]).max() < 0.05, "no sideways drift"
    roll, pitch, _ = dyn.attitude()
    assert abs(roll) < math.radians(2.0) and abs(pitch) < math.radians(10.0)


def test_tilt_stays_near_the_limit_in_a_hard_acceleration():
    loop = VelocityLoop(MPC_XY_VEL_MAX=12.0)
    dyn = JSBSimDynamics(START, 0.0, loop=loop)
    sp = setpoint((12.0, 0.0, 0.0), z_hold=True)
    pitch = []
    for _ in range(100):
        dyn.step(sp)
        pitch.append(dyn.attitude()[1])
    assert math.degrees(-min(pitch)) == pytest.approx(loop.MPC_TILTMAX_AIR_DEG, abs=4.0)


def test_sits_on_the_ground_at_start_without_drifting_then_takes_off_and_lands():
    start = (3.0, -2.0, 0.0)
    dyn = JSBSimDynamics(start, 0.5)
    assert dyn.on_ground
    hold = setpoint((0.0, 0.0, 0.0), z_sp=0.0, z_hold=True)
    for _ in range(int(5 * HZ)):
        dyn.step(hold)
        pos = dyn.state.pos_ned[0]
        assert -0.01 < pos[2] < 0.01, f"the feet must neither sink nor bounce (z = {pos[2]:.4f} m)"
    assert np.hypot(pos[0] - start[0], pos[1] - start[1]) < 0.01
    assert np.abs(dyn.state.vel_ned[0]).max() < 0.01
    assert max(abs(a) for a in dyn.attitude()[:2]) < math.radians(0.5)
    assert dyn.attitude()[2] == pytest.approx(0.5, abs=0.01)
    assert dyn.on_ground

    climb = setpoint((0.0, 0.0, -1.0))
    for _ in range(int(3 * HZ)):
        dyn.step(climb)
    assert not dyn.on_ground
    assert dyn.state.vel_ned[0, 2] == pytest.approx(-1.0, abs=0.1)
    assert dyn.state.pos_ned[0, 2] < -2.0

    sink = setpoint((0.0, 0.0, 1.0))
    for _ in range(int(5 * HZ)):
        dyn.step(sink)
    assert dyn.on_ground
    assert abs(dyn.state.pos_ned[0, 2]) < 0.01
    assert np.hypot(*(dyn.state.pos_ned[0, :2] - start[:2])) < 0.2


def test_yaw_rate_setpoint_turns_the_vehicle():
    dyn = JSBSimDynamics(START, 0.3)
    rate = math.radians(30.0)
    turn = setpoint((0.0, 0.0, 0.0), z_hold=True, yaw_rate=rate)
    for _ in range(int(1 * HZ)):
        dyn.step(turn)
    assert dyn.state.yaw_rate_rps[0] == pytest.approx(rate, rel=0.10), math.degrees(dyn.state.yaw_rate_rps[0])
    assert dyn.body_rates()[2] == pytest.approx(rate, rel=0.10)
    for _ in range(int(1 * HZ)):
        dyn.step(turn)
    # 2 s at 30 deg/s, less the spin-up
    assert math.degrees(dyn.state.yaw_rad[0] - 0.3) == pytest.approx(60.0, abs=6.0)
    assert np.hypot(*dyn.state.pos_ned[0, :2]) < 0.05


def test_steady_wind_is_held_against_by_the_integrator():
    dyn = JSBSimDynamics(START, 0.0, wind_ned=(3.0, -2.0, 0.0))
    hold = setpoint((0.0, 0.0, 0.0), z_hold=True)
    for _ in range(int(12 * HZ)):
        dyn.step(hold)
    assert np.abs(dyn.state.vel_ned[0, :2]).max() < 0.05
    assert dyn.state.vel_int[0, 0] < -0.1 and dyn.state.vel_int[0, 1] > 0.05  # leaning into the wind
    roll, pitch, _ = dyn.attitude()
    # nose up against the north-going air, right wing down against the west-going air
    assert pitch > math.radians(0.5) and roll > math.radians(0.3)


def _hover_with_turbulence(seed, seconds=4.0):
    dyn = JSBSimDynamics(START, 0.0, wind_ned=(3.0, 0.0, 0.0), turbulence="dryden",
                         turbulence_windspeed_20ft_mps=7.7, seed=seed)
    hold = setpoint((0.0, 0.0, 0.0), z_hold=True)
    wind, vel = [], []
    for _ in range(int(seconds * HZ)):
        dyn.step(hold)
        wind.append(dyn.wind_ned())
        vel.append(dyn.state.vel_ned[0].copy())
    return np.array(wind), np.array(vel)


def test_dryden_turbulence_is_felt_seeded_and_repeatable():
    wind_a, vel_a = _hover_with_turbulence(0)
    wind_b, vel_b = _hover_with_turbulence(0)
    wind_c, _ = _hover_with_turbulence(1)
    assert np.array_equal(wind_a, wind_b) and np.array_equal(vel_a, vel_b)
    assert not np.allclose(wind_a, wind_c)
    assert wind_a[:, 0].std() > 0.2  # turbulence on top of the 3 m/s wind
    assert vel_a[50:].std(axis=0).max() > 0.005  # and the vehicle feels it
    assert np.abs(vel_a).max() < 1.0  # without losing control


def test_gust_from_the_mission_pushes_and_the_loop_recovers():
    mission = Mission(name="G", destination=Destination(100.0, 0.0),
                      wind=Wind(gust_mps=4.0, gust_direction_deg=90.0, gust_start_s=0.5, gust_ramp_s=0.5,
                                gust_duration_s=1.0))
    dyn = JSBSimDynamics.from_mission(mission, START, 0.0)
    hold = setpoint((0.0, 0.0, 0.0), z_hold=True)
    east, wind = [], []
    for _ in range(int(6 * HZ)):
        dyn.step(hold)
        east.append(dyn.state.pos_ned[0, 1])
        wind.append(dyn.wind_ned()[1])
    east, wind = np.array(east), np.array(wind)
    assert wind[: int(0.5 * HZ) - 1].max() == 0.0
    assert wind.max() == pytest.approx(4.0, abs=1e-6)
    assert wind[-1] == pytest.approx(0.0, abs=1e-6)
    assert east.max() > 0.1  # pushed east
    assert abs(east[-1]) < east.max()  # and coming back


MISSION = """\
name: T
destination: {north_m: 100.0, east_m: 0.0}
"""


@pytest.mark.parametrize(
    "wind, field, expected",
    [
        ("{north_mps: 2.0}", None, None),  # the steady-wind-only form stays valid
        ("{turbulence: dryden, turbulence_windspeed_20ft_mps: 7.7, gust_mps: 3, gust_start_s: 10}", None, None),
        ("{turbulence: gusty}", "wind.turbulence", "expected one of 'none', 'dryden'"),
        ("{turbulence: dryden}", "wind.turbulence_windspeed_20ft_mps", "must be > 0 with turbulence 'dryden'"),
        ("{turbulence_windspeed_20ft_mps: 5}", "wind.turbulence_windspeed_20ft_mps", "no effect unless"),
        ("{gust_mps: -1}", "wind.gust_mps", "must be >= 0"),
        ("{gust_mps: 3, gust_ramp_s: 0}", "wind.gust_ramp_s", "must be > 0"),
        ("{gust_speed: 3}", "wind.gust_speed", "unknown key"),
    ],
)
def test_mission_wind_fields_load_strictly(tmp_path, wind, field, expected):
    from sim import MissionError, load_mission

    path = tmp_path / "m.yaml"
    path.write_text(MISSION + f"wind: {wind}\n")
    if field is None:
        mission = load_mission(path)
        dyn = JSBSimDynamics.from_mission(mission, START, 0.0)
        assert dyn.state.pos_ned.shape == (1, 3)
        return
    with pytest.raises(MissionError) as err:
        load_mission(path)
    assert str(err.value).startswith(f"{path}: {field}"), str(err.value)
    assert expected in str(err.value)
