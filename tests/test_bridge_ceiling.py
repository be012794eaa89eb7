"""The fence's ceiling and the landing, as the million-datagram fuzz found them: home set where the vehicle is, in
the air, lifts the ceiling with it (PX4's behaviour: the fuzz ended 600 m over the ground that way, never above the
ceiling in force); a reposition above the ceiling is not flown (PX4's navigator); a landing descends at PX4's law,
so that one from far up ends in the time that law gives."""

from __future__ import annotations

import math

import pytest

from sim.px4_params import SPECS
from sitl_bridge import Bridge
from sitl_bridge.guidance import land_speed_mps, landing_time_s
from sitl_bridge.mavlink import common as M
from sitl_bridge.ports import loopback_config
from sitl_bridge.testing.ceiling import CeilingWatch
from sitl_bridge.testing.flyer import take_off
from sitl_bridge.testing.gcs import command, connect, home_local_ned, set_param, wait_for

NAN = math.nan
DEFAULTS = {s.name: s.default for s in SPECS}
FAST = dict(speed=8.0, noise=False)


def test_the_descent_law_is_px4s_and_its_time_adds_up():
    p = DEFAULTS  # MPC_LAND_SPEED 0.7, MPC_Z_VEL_MAX_DN 1.5, MPC_LAND_ALT1 10, MPC_LAND_ALT2 5
    assert land_speed_mps(3.0, p) == 0.7 and land_speed_mps(-40.0, p) == 0.7  # under home: the slow speed
    assert land_speed_mps(25.0, p) == 1.5
    assert land_speed_mps(7.5, p) == pytest.approx(1.1)
    # (h - 10) / 1.5 above ALT1, 5 / (0.8 / 5) ln(1.5 / 0.7) between, 5 / 0.7 below
    assert landing_time_s(600.0, p) == pytest.approx(590 / 1.5 + 6.25 * math.log(1.5 / 0.7) + 5 / 0.7, rel=1e-4)
    # 600 m over the ground but 5 m over a home set up there: 0.7 m/s all the way down
    assert landing_time_s(601.0, p, home_height_m=596.0) == pytest.approx(601 / 0.7, rel=1e-4)


def _height_m(m) -> float:
    return -wait_for(m, "LOCAL_POSITION_NED").z


def _climb_to(m, alt_amsl_m: float, timeout_s: float = 60.0) -> None:
    assert command(m, M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, alt_amsl_m) == M.MAV_RESULT_ACCEPTED
    wait_for(m, "LOCAL_POSITION_NED", lambda p: abs(-p.z - alt_amsl_m) < 0.3 and abs(p.vz) < 0.2, timeout_s)


def test_a_reposition_above_the_ceiling_holds_and_home_set_in_the_air_lifts_the_ceiling():
    cfg = loopback_config(**FAST)  # D1: the fence's ceiling GF_MAX_VER_DIST 12 m over home, home on the ground
    with Bridge(cfg) as bridge:
        ap = bridge.autopilots[0]
        watch = CeilingWatch(ap)
        take_off(bridge)  # to 5 m, from the ground station's port
        m = connect(cfg.offboard_port)
        assert ap.params["GF_MAX_VER_DIST"] == 12.0
        # above the ceiling: accepted as PX4 answers it, not flown: "Reposition is outside geofence", holding
        assert command(m, M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, 30.0) == M.MAV_RESULT_ACCEPTED
        wait_for(m, "STATUSTEXT", lambda t: "Reposition is outside geofence" in t.text)
        for _ in range(40):
            watch.sample()
            assert _height_m(m) < 6.0
        _climb_to(m, 10.0)  # under it: flown
        # home where the vehicle is, 10 m up: the ceiling is now 22 m over the ground, and 20 m is inside it
        assert command(m, M.MAV_CMD_DO_SET_HOME, 1.0) == M.MAV_RESULT_ACCEPTED
        assert home_local_ned(m)[2] == pytest.approx(-10.0, abs=0.3)
        _climb_to(m, 20.0)
        assert command(m, M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, 40.0) == M.MAV_RESULT_ACCEPTED
        wait_for(m, "STATUSTEXT", lambda t: "Reposition is outside geofence" in t.text)
        for _ in range(40):
            watch.sample()
            assert _height_m(m) < 20.5
        fig = watch.figures()
        assert fig["home_moves"] == 1 and fig["ceiling_climbs_out"] == 0 and fig["ceiling_worst_excess_m"] == 0.0
        assert fig["fence_in_force"]["ceiling_m"] == 12.0 and fig["fence_in_force"]["home_m"] == pytest.approx(10, 0.1)
        m.close()


def test_a_landing_descends_fast_high_up_and_slow_near_home():
    cfg = loopback_config(**FAST)
    with Bridge(cfg) as bridge:
        take_off(bridge)
        m = connect(cfg.offboard_port)
        assert set_param(m, "GF_MAX_VER_DIST", 50.0) == 50.0
        _climb_to(m, 30.0)
        assert command(m, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        high = wait_for(m, "LOCAL_POSITION_NED", lambda p: -p.z < 20.0, timeout_s=60.0)
        mid = wait_for(m, "LOCAL_POSITION_NED", lambda p: -p.z < 7.5, timeout_s=60.0)
        low = wait_for(m, "LOCAL_POSITION_NED", lambda p: -p.z < 3.0, timeout_s=60.0)
        assert high.vz == pytest.approx(1.5, abs=0.1)  # MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1
        assert mid.vz == pytest.approx(land_speed_mps(-mid.z, bridge.autopilots[0].params), abs=0.1)
        assert low.vz == pytest.approx(0.7, abs=0.1)  # MPC_LAND_SPEED below MPC_LAND_ALT2
        m.close()
