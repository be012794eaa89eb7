"""The bridge through MAVSDK (the native ``mavsdk`` 4.x binding) over real UDP, as a PX4 SITL vehicle.

One flight through MAVSDK's own plugins (health, params, geofence upload/download, arm, take-off,
offboard velocity in NED and body frames, land, auto-disarm), and the user-style example
``examples/mavsdk_offboard_velocity.py`` run against ``python -m sitl_bridge serve`` as subprocesses.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")
if not hasattr(mavsdk, "Mavsdk"):  # the gRPC wrapper (mavsdk < 4) has another API
    pytest.skip("needs the native mavsdk >= 4 binding", allow_module_level=True)

from mavsdk import Autopilot, ComponentType, Vehicle  # noqa: E402
from mavsdk.plugins.action import Action, ActionError  # noqa: E402
from mavsdk.plugins.geofence import FenceType, Geofence, GeofenceData, Point, Polygon  # noqa: E402
from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

from sitl_bridge import Bridge  # noqa: E402
from sitl_bridge.ports import loopback_config  # noqa: E402
from sitl_bridge.testing.mavsdk_gcs import connect, wait_healthy, wait_home, wait_until  # noqa: E402
from sitl_bridge.testing.process import ServeProcess, serve_ports  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "mavsdk_offboard_velocity.py"
SPEED = 5.0
SLOW_HOST_LOSS_T_S = 10.0
"""COM_OF_LOSS_T in these flights (PX4's default is 1 s): at 5x that is 0.2 s of wall time, and on a loaded
machine MAVSDK's setpoint stream stalls for longer. The offboard-loss failsafe has its own test."""
BAD_TEXTS = ("terminated", "Failsafe", "Geofence breached", "denied", "rejected")


def ned(telemetry: Telemetry) -> tuple[float, float, float]:
    p = telemetry.position_velocity_ned().position
    return p.north_m, p.east_m, p.down_m


def test_mavsdk_flight_health_params_fence_offboard_land():
    texts: list[str] = []
    cfg = loopback_config(speed=SPEED, noise=False, params={"COM_OF_LOSS_T": SLOW_HOST_LOSS_T_S})
    with Bridge(cfg, log=texts.append) as bridge:
        ap = bridge.autopilots[0]
        cruise = bridge.mission.cruise_alt_m
        with connect(cfg.offboard_port, ComponentType.COMPANION_COMPUTER) as system:
            assert system.autopilot_type() == Autopilot.PX4 and system.vehicle_type() == Vehicle.MULTICOPTER
            tel, action, offboard, fence, param = (Telemetry(system), Action(system), Offboard(system),
                                                   Geofence(system), Param(system))
            received: list[str] = []
            tel.subscribe_status_text(lambda st, _ud: received.append(st.text))

            # --- health: what MAVSDK derives from SYS_STATUS, GPS and HOME_POSITION
            # (each flag comes from its own message: wait for all of them, a loaded machine delivers them apart)
            health = wait_healthy(tel, armable=True)
            assert health.is_local_position_ok
            assert health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
            assert health.is_magnetometer_calibration_ok
            home = tel.home()
            m_home = bridge.mission.home
            assert abs(home.latitude_deg - m_home.lat_deg) < 1e-6 and abs(home.longitude_deg - m_home.lon_deg) < 1e-6
            assert abs(home.absolute_altitude_m - m_home.alt_m) < 0.01
            wait_until(lambda: tel.landed_state() == LandedState.ON_GROUND, 5.0, "landed state on ground")
            assert not tel.armed()

            # --- params: float and bytewise int, both ways
            assert action.get_takeoff_altitude() == pytest.approx(cruise)
            assert param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(cruise)
            assert param.get_param_int("GF_ACTION") == 2
            param.set_param_int("GF_ACTION", 3)
            assert ap.params["GF_ACTION"] == 3 and param.get_param_int("GF_ACTION") == 3
            param.set_param_int("GF_ACTION", 2)
            param.set_param_float("COM_DISARM_LAND", 1.5)
            assert ap.params["COM_DISARM_LAND"] == pytest.approx(1.5)

            # --- geofence: the mission's box is on the vehicle; replace it with our polygon, read it back
            initial = fence.download_geofence()
            assert len(initial.polygons) == 1 and not initial.circles
            assert initial.polygons[0].fence_type == FenceType.INCLUSION
            assert [(round(p.latitude_deg * 1e7), round(p.longitude_deg * 1e7)) for p in initial.polygons[0].points] \
                == [(it.x, it.y) for it in ap.geofence.items]
            lat0, lon0 = home.latitude_deg, home.longitude_deg
            vertices = [(lat0 - 0.00041234, lon0 - 0.00052345), (lat0 + 0.00043456, lon0 - 0.00051111),
                        (lat0 + 0.00049876, lon0 + 0.00012345), (lat0 + 0.00010101, lon0 + 0.00054321),
                        (lat0 - 0.00040404, lon0 + 0.00050505)]  # a pentagon of about 90 m x 85 m around home
            fence.upload_geofence(GeofenceData([Polygon([Point(a, b) for a, b in vertices], FenceType.INCLUSION)], []))
            back = fence.download_geofence()
            assert len(back.polygons) == 1 and not back.circles
            assert back.polygons[0].fence_type == FenceType.INCLUSION
            got = [(p.latitude_deg, p.longitude_deg) for p in back.polygons[0].points]
            assert len(got) == len(vertices)
            for (a, b), (c, d) in zip(vertices, got):
                assert abs(a - c) <= 1.5e-7 and abs(b - d) <= 1.5e-7  # MISSION_ITEM_INT: 1e-7 degrees
            assert len(ap.geofence.zones.polygons) == 1 and ap.geofence.zones.polygons[0][0]  # enforced, inclusion
            assert len(ap.geofence.zones.polygons[0][1]) == 5

            # --- arm and take off to MIS_TAKEOFF_ALT (the mission's cruise altitude)
            action.arm()
            wait_until(tel.armed, 5.0, "armed")
            action.takeoff()
            wait_until(lambda: tel.flight_mode() == FlightMode.HOLD and tel.landed_state() == LandedState.IN_AIR
                       and tel.position().relative_altitude_m > cruise - 0.3, 15.0, "take-off done, holding")
            assert tel.position().relative_altitude_m == pytest.approx(cruise, abs=0.25)
            assert tel.in_air()

            # --- offboard, NED frame: west at 2 m/s, turning to face west
            n0, e0, d0 = ned(tel)
            offboard.set_velocity_ned(VelocityNedYaw(0.0, -2.0, 0.0, 270.0))
            offboard.start()
            wait_until(lambda: tel.flight_mode() == FlightMode.OFFBOARD and offboard.is_active(), 5.0, "offboard")
            wait_until(lambda: ned(tel)[1] < e0 - 5.0, 10.0, "westward motion")
            v = wait_until(lambda: (v := tel.velocity_ned()).east_m_s < -1.8 and v, 5.0, "2 m/s west")
            assert abs(v.north_m_s) < 0.3 and abs(v.down_m_s) < 0.3, v
            n1, e1, d1 = ned(tel)
            assert abs(n1 - n0) < 1.0 and abs(d1 - d0) < 0.5, (n1 - n0, d1 - d0)
            wait_until(lambda: abs(((tel.attitude_euler().yaw_deg + 90.0) + 180.0) % 360.0 - 180.0) < 3.0, 5.0,
                       "facing west")

            # --- offboard, body frame: facing west, "right" is north
            offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 2.0, 0.0, 0.0))
            n1, e1, d1 = ned(tel)
            wait_until(lambda: ned(tel)[0] > n1 + 5.0, 10.0, "northward motion (body right while facing west)")
            n2, e2, d2 = ned(tel)
            assert abs(d2 - d0) < 0.5, d2 - d0
            assert -2.5 < e2 - e1 < 1.0, e2 - e1  # still braking from the westward leg, then nothing east-west
            assert ap.target is not None and ap.target.frame == 8  # MAV_FRAME_BODY_NED, as MAVSDK sends it

            # --- stop offboard (hold), land, auto-disarm
            offboard.stop()
            wait_until(lambda: tel.flight_mode() == FlightMode.HOLD and not offboard.is_active(), 5.0, "hold")
            wait_until(lambda: math.hypot((v := tel.velocity_ned()).north_m_s, v.east_m_s) < 0.2, 10.0, "holding still")
            hold_n, hold_e, _ = ned(tel)
            action.land()
            wait_until(lambda: tel.flight_mode() == FlightMode.LAND, 5.0, "land mode")
            wait_until(lambda: not tel.armed(), 20.0, "auto-disarm after landing")
            assert tel.landed_state() == LandedState.ON_GROUND and not tel.in_air()
            n3, e3, d3 = ned(tel)
            assert abs(d3) < 0.05 and math.hypot(n3 - hold_n, e3 - hold_e) < 1.0  # landed where it held
            assert not ap.crashed and not ap.fence_breached
            assert ap.geofence.contains(ap.pos, ap.home_ned)
            wait_until(lambda: any("Disarmed by landing" in t for t in received), 3.0,
                       "STATUSTEXT 'Disarmed by landing' through MAVSDK")
            assert any("Landing detected" in t for t in received), received
    assert any("Disarmed by landing" in t for t in texts), texts
    assert not [t for t in texts if any(bad in t for bad in BAD_TEXTS)], texts


# ----------------------------------------------------------------------------- the example, as a user runs it
@pytest.mark.parametrize("frame", ["ned", "body"])
def test_example_offboard_velocity_against_serve(frame):
    off, gcs, cam = serve_ports()
    serve = ServeProcess("--speed", f"{SPEED:g}", "--no-noise", "--offboard-port", str(off), "--gcs-port", str(gcs),
                   "--camera-port", str(cam), "--param", f"COM_OF_LOSS_T={SLOW_HOST_LOSS_T_S:g}")
    try:
        assert serve.ready.wait(60.0), "bridge not ready:\n" + "\n".join(serve.lines)
        run = subprocess.run([sys.executable, str(EXAMPLE), "--connect", f"udpin://0.0.0.0:{off}", "--speed",
                              f"{SPEED:g}", "--frame", frame], cwd=ROOT, capture_output=True, text=True, timeout=90)
    finally:
        rc = serve.stop()
    out = run.stdout + run.stderr
    bridge_out = "\n".join(serve.lines)
    assert run.returncode == 0, f"example failed:\n{out}\n--- bridge:\n{bridge_out}"
    legs = (("-- Go up 2 m/s", "-- Go down 1 m/s") if frame == "ned"
            else ("-- Turn clock-wise", "-- Fly a circle sideways"))
    for step in ("-- Arming", "-- Starting offboard", *legs, "-- Stopping offboard", "-- Landing",
                 "-- Landed and disarmed"):
        assert step in out, f"{step!r} missing:\n{out}"
    for text in ("Armed by external command", "Landing detected", "Disarmed by landing"):
        assert text in bridge_out, f"{text!r} missing:\n{bridge_out}"
    assert not [t for t in serve.lines if any(bad in t for bad in BAD_TEXTS)], bridge_out
    assert rc == 0 and "sitl_bridge stopped after" in bridge_out, bridge_out


def test_mavsdk_mission_upload_start_progress_and_return():
    """MAVSDK's mission example's flow: two waypoints (fly-through, 5 m/s) with return to launch after the
    mission, uploaded and read back, armed, started; progress to the end, then home and disarmed."""
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan

    texts: list[str] = []
    cfg = loopback_config(speed=SPEED, noise=False)
    with Bridge(cfg, log=texts.append) as bridge:
        with connect(cfg.gcs_port) as system:
            tel, action, mission = Telemetry(system), Action(system), Mission(system)
            wait_healthy(tel, armable=True)
            home = wait_home(tel)
            nan = float("nan")

            def waypoint(north_m: float, east_m: float) -> MissionItem:
                lat = home.latitude_deg + math.degrees(north_m / 6371000.0)
                lon = home.longitude_deg + math.degrees(east_m / 6371000.0 / math.cos(math.radians(home.latitude_deg)))
                return MissionItem(lat, lon, 6.0, 5.0, True, nan, nan, MissionItem.CameraAction.NONE, nan, nan,
                                   nan, nan, nan, MissionItem.VehicleAction.NONE)

            plan = MissionPlan([waypoint(15.0, 0.0), waypoint(15.0, -10.0)])
            mission.set_return_to_launch_after_mission(True)
            mission.upload_mission(plan)
            back = mission.download_mission()
            assert len(back.mission_items) == 2
            assert abs(back.mission_items[1].latitude_deg - plan.mission_items[1].latitude_deg) < 2e-7
            assert len(bridge.autopilots[0].plan) == 5  # waypoint, speed, waypoint, speed, return

            progress: list[tuple[int, int]] = []
            mission.subscribe_mission_progress(lambda p, _ud: progress.append((p.current, p.total)))
            action.arm()
            wait_until(tel.armed, 5.0, "armed")
            mission.start_mission()
            wait_until(lambda: tel.flight_mode() == FlightMode.MISSION, 5.0, "mission mode")
            wait_until(mission.is_mission_finished, 60.0, "the mission finished")
            wait_until(lambda: not tel.armed(), 60.0, "back home, landed and disarmed")
            n, e, _ = ned(tel)
            assert math.hypot(n, e) < 1.0, (n, e)
            assert progress[-1] == (2, 2) and (1, 2) in progress, progress
            assert not [t for t in texts if any(b in t for b in BAD_TEXTS)], texts


def test_mavsdk_calibration_log_list_highres_imu_and_fence_examples(tmp_path):
    """The flows of MAVSDK's calibration, logfile_download, highres_imu, geofence and mission_import examples: the four
    calibrations of the Python example in its order, each to SUCCESS through the '[cal]' texts; the log
    list an immediate 'no log files'; HIGHRES_IMU at the rate asked; the example's fence -- a square about
    home and a placeholder circle far from it -- uploaded, the circle then dropped as PX4 drops it; a plan's
    mission and rally points uploaded."""
    from mavsdk.plugins.calibration import Calibration, CalibrationResult
    from mavsdk.plugins.geofence import Circle
    from mavsdk.plugins.log_files import LogFiles, LogFilesError, LogFilesResult

    texts: list[str] = []
    cfg = loopback_config(speed=SPEED, noise=False)
    with Bridge(cfg, log=texts.append) as bridge:
        with connect(cfg.gcs_port) as system:
            tel, calibration = Telemetry(system), Calibration(system)

            for name in ("gyro", "accelerometer", "magnetometer", "level_horizon"):
                updates: list = []
                getattr(calibration, f"calibrate_{name}_async")(lambda r, p, _ud, u=updates: u.append((r, p)))
                last = wait_until(lambda u=updates: u and u[-1][0] != CalibrationResult.NEXT and u[-1], 30.0,
                                  f"the {name} calibration's end")
                assert last[0] == CalibrationResult.SUCCESS, (name, last[0], [p.status_text for _, p in updates])
                progress = [p.progress for r, p in updates if p.has_progress]
                assert progress and progress == sorted(progress) and progress[-1] <= 1.0, (name, progress)
                if name in ("accelerometer", "magnetometer"):  # the six sides' instructions reach the user
                    instructions = [p.status_text for _, p in updates if p.has_status_text]
                    assert sum("side done" in t for t in instructions) >= 6, instructions

            with pytest.raises(LogFilesError) as err:
                LogFiles(system).get_entries()
            assert err.value.result == LogFilesResult.NO_LOGFILES  # an answer: without one, MAVSDK says TIMEOUT

            tel.set_rate_imu(200.0)
            imu = wait_until(lambda: (i := tel.imu()).timestamp_us > 0 and i, 10.0, "HIGHRES_IMU")
            a = imu.acceleration_frd
            assert abs(a.forward_m_s2) < 0.1 and abs(a.right_m_s2) < 0.1
            assert a.down_m_s2 == pytest.approx(-9.81, abs=0.05)
            m = imu.magnetic_field_frd
            assert math.hypot(m.forward_gauss, m.right_gauss, m.down_gauss) == pytest.approx(0.45, abs=0.01)

            home = wait_home(tel)
            d = 0.0001
            square = Polygon([Point(home.latitude_deg - d, home.longitude_deg - d),
                              Point(home.latitude_deg + d, home.longitude_deg - d),
                              Point(home.latitude_deg + d, home.longitude_deg + d),
                              Point(home.latitude_deg - d, home.longitude_deg + d)], FenceType.INCLUSION)
            # the example's placeholder circle at (0, 0) has radius 0, which MAVSDK 4.x refuses itself
            # (INVALID_ARGUMENT, nothing sent); one of 5 m reaches the autopilot (radius 0: the pymavlink tests)
            placeholder = Circle(Point(0.0, 0.0), 5.0, FenceType.INCLUSION)
            Geofence(system).upload_geofence(GeofenceData([square], [placeholder]))
            fence = bridge.autopilots[0].geofence
            assert len(fence.items) == 5 and len(fence.zones.polygons) == 1 and fence.zones.circles == ()
            wait_until(lambda: any("doesn't contain Home" in t for t in texts), 5.0, "the dropped circle's text")

            # the mission_import example: a QGroundControl plan imported, its mission and rally points uploaded
            from mavsdk.plugins.mission_raw import MissionRaw
            plan = tmp_path / "example.plan"
            plan.write_text(json.dumps(_qgc_plan(home.latitude_deg, home.longitude_deg)))
            raw = MissionRaw(system)
            imported = raw.import_qgroundcontrol_mission(str(plan))
            assert len(imported.mission_items) >= 2 and len(imported.rally_items) == 2
            raw.upload_mission(imported.mission_items)
            raw.upload_rally_points(imported.rally_items)  # PX4 stores them: without, MAVSDK raises UNSUPPORTED
            rally = bridge.autopilots[0].rally
            assert [(r.x, r.y) for r in rally] == [(i.x, i.y) for i in imported.rally_items]
            assert len(bridge.autopilots[0].plan) == len(imported.mission_items)


def _qgc_plan(lat_deg: float, lon_deg: float) -> dict:
    """A QGroundControl plan about a home: two waypoints 20 m up and two rally points (QGC's file format)."""
    def waypoint(k, dn, de):
        return {"type": "SimpleItem", "command": 16, "frame": 3, "doJumpId": k, "autoContinue": True,
                "params": [0, 0, 0, None, lat_deg + dn, lon_deg + de, 20], "Altitude": 20,
                "AltitudeMode": 1, "AMSLAltAboveTerrain": None}
    return {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
            "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 5, "hoverSpeed": 5,
                        "plannedHomePosition": [lat_deg, lon_deg, 0],
                        "items": [waypoint(1, 0.0003, 0.0), waypoint(2, 0.0003, 0.0004)]},
            "geoFence": {"version": 2, "circles": [], "polygons": []},
            "rallyPoints": {"version": 2, "points": [[lat_deg - 0.0002, lon_deg, 0], [lat_deg, lon_deg - 0.0003, 0]]}}


def test_mavsdk_manual_control_example_flow():
    """MAVSDK's manual_control example (Python): an input, arm, take off, an input, position control, then the
    sticks at 10 Hz: forward flies along the heading, throttle up climbs, centred holds; and land."""
    from mavsdk.plugins.manual_control import ManualControl

    texts: list[str] = []
    cfg = loopback_config(speed=SPEED, noise=False, params={"COM_RC_LOSS_T": SLOW_HOST_LOSS_T_S})
    with Bridge(cfg, log=texts.append) as bridge:
        ap = bridge.autopilots[0]
        with connect(cfg.offboard_port) as system:
            tel, action, manual = Telemetry(system), Action(system), ManualControl(system)
            wait_healthy(tel)
            manual.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
            action.arm()
            action.takeoff()
            wait_until(lambda: ned(tel)[2] < -2.0, 20.0, "the take-off")
            manual.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
            manual.start_position_control()
            wait_until(lambda: tel.flight_mode() == FlightMode.POSCTL, 5.0, "position control")

            def sticks(pitch: float, throttle: float, until, what: str, timeout_s: float = 30.0):
                end = time.monotonic() + timeout_s
                while not until():
                    assert time.monotonic() < end, f"timed out after {timeout_s} s waiting for {what}"
                    manual.set_manual_control_input(pitch, 0.0, throttle, 0.0)
                    time.sleep(0.1)

            n0, e0, d0 = ned(tel)
            sticks(0.6, 0.5, lambda: ned(tel)[0] > n0 + 5.0, "forward flight along the heading (north)")
            n, e, d = ned(tel)
            assert abs(e - e0) < 0.5 and abs(d - d0) < 0.3, (n, e, d)
            sticks(0.0, 0.9, lambda: ned(tel)[2] < d0 - 2.0, "the climb")
            sticks(0.0, 0.5, lambda: math.hypot(*(lambda v: (v.north_m_s, v.east_m_s, v.down_m_s))(
                tel.position_velocity_ned().velocity)) < 0.05, "the hold")
            assert tel.flight_mode() == FlightMode.POSCTL
            action.land()
            wait_until(lambda: not tel.armed(), 60.0, "landed and disarmed")
            assert not [t for t in texts if any(b in t for b in BAD_TEXTS)], texts
            assert ap.crashed is False


def test_mavsdk_do_orbit_example_flow(tmp_path):
    """MAVSDK's do_orbit example (Python): arm, take off, orbit 10 m at 2 m/s about a point 10 m above the
    take-off, facing the centre (MAVSDK reports PX4's orbit as POSCTL); then return to launch, land, disarm."""
    from mavsdk.plugins.action import OrbitYawBehavior

    texts: list[str] = []
    world = tmp_path / "open.yaml"
    world.write_text("name: open field\n")  # the circle crosses no house or tree
    cfg = loopback_config(speed=SPEED, noise=False, world=str(world))
    with Bridge(cfg, log=texts.append) as bridge:
        with connect(cfg.gcs_port) as system:
            tel, action = Telemetry(system), Action(system)
            wait_healthy(tel)
            position = tel.position()
            orbit_height = position.absolute_altitude_m + 10.0
            action.arm()
            action.takeoff()
            wait_until(lambda: tel.flight_mode() == FlightMode.HOLD and ned(tel)[2] < -2.0, 30.0, "the take-off")
            proj = bridge.autopilots[0].projection
            lat, lon = proj.reproject(30.0, -20.0)  # the circle inside the mission's fence
            action.do_orbit(10.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon, orbit_height)
            wait_until(lambda: tel.flight_mode() == FlightMode.POSCTL, 5.0, "the orbit (POSCTL to MAVSDK)")

            def on_circle():
                n, e, d = ned(tel)
                v = tel.position_velocity_ned().velocity
                return (abs(math.hypot(n - 30.0, e + 20.0) - 10.0) < 0.5 and abs(d + 10.0) < 0.3
                        and abs(math.hypot(v.north_m_s, v.east_m_s) - 2.0) < 0.2)

            wait_until(on_circle, 60.0, "circling 10 m about the centre at 2 m/s, 10 m up")
            n, e, _ = ned(tel)
            yaw = math.radians(tel.heading().heading_deg)
            assert abs((yaw - math.atan2(-20.0 - e, 30.0 - n) + math.pi) % (2 * math.pi) - math.pi) < math.radians(10.0)
            action.return_to_launch()
            wait_until(lambda: not tel.armed(), 120.0, "home, landed and disarmed")
            assert not [t for t in texts if any(b in t for b in BAD_TEXTS)], texts


def test_mavsdk_offboard_attitude_example_flow(tmp_path):
    """MAVSDK's offboard attitude example (Python): arm, a zero attitude, offboard, 70 % thrust up, roll 30 deg
    then -30 deg at 60 %, hover at 60 %, stop, land -- each 2 s of vehicle time. Rolling right flies east at
    heading 0, rolling left brings it back west; thrust above MPC_THR_HOVER (0.5) climbs."""
    from mavsdk.plugins.offboard import Attitude

    texts: list[str] = []
    world = tmp_path / "open.yaml"
    world.write_text("name: open field\n")
    cfg = loopback_config(speed=SPEED, noise=False, world=str(world),
                          params={"COM_OF_LOSS_T": SLOW_HOST_LOSS_T_S, "GF_ACTION": 0})  # it climbs past the D1 fence
    with Bridge(cfg, log=texts.append) as bridge:
        with connect(cfg.offboard_port, ComponentType.COMPANION_COMPUTER) as system:
            tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
            wait_healthy(tel)
            action.arm()
            offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
            offboard.start()
            wait_until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 5.0, "offboard")

            def hold(attitude: Attitude, vehicle_s: float = 2.0):
                """Send ``attitude`` for ``vehicle_s`` of the vehicle's clock (a loaded machine runs it slower
                than SPEED: 2 s of wall time / SPEED could be 1 s of flight)."""
                end_us = bridge.now_us + int(vehicle_s * 1e6)
                while bridge.now_us < end_us:
                    offboard.set_attitude(attitude)
                    time.sleep(0.02)

            hold(Attitude(0.0, 0.0, 0.0, 0.7))
            _, e0, d_up = ned(tel)
            assert d_up < -1.0, d_up  # climbing
            hold(Attitude(30.0, 0.0, 0.0, 0.6))
            _, e_right, _ = ned(tel)
            v_east = tel.position_velocity_ned().velocity.east_m_s
            assert e_right > e0 + 2.0 and v_east > 2.0, (e0, e_right, v_east)
            hold(Attitude(-30.0, 0.0, 0.0, 0.6))
            assert tel.position_velocity_ned().velocity.east_m_s < v_east - 5.0  # rolled left: now going west
            hold(Attitude(0.0, 0.0, 0.0, 0.6))
            offboard.stop()
            action.land()
            wait_until(lambda: not tel.armed(), 120.0, "landed and disarmed")
            assert not [t for t in texts if any(b in t for b in ("terminated", "Failsafe"))], texts


def test_mavsdk_follow_me_example_flow(tmp_path):
    """MAVSDK's follow_me example (Python): arm, its config (8 m above the target, 2 m in front of it, 10 m/s),
    take off, start (AUTO.FOLLOW_TARGET), three target positions; the vehicle keeps its place to each and
    faces it; stop (hold) and land."""
    from mavsdk.plugins.follow_me import Config, FollowMe, TargetLocation

    texts: list[str] = []
    world = tmp_path / "open.yaml"
    world.write_text("name: open field\n")
    cfg = loopback_config(speed=SPEED, noise=False, world=str(world), params={"GF_ACTION": 0})
    with Bridge(cfg, log=texts.append) as bridge:
        ap = bridge.autopilots[0]
        with connect(cfg.offboard_port) as system:
            tel, action, follow = Telemetry(system), Action(system), FollowMe(system)
            wait_healthy(tel)
            home = wait_home(tel)
            action.arm()
            follow.set_config(Config(8.0, 2.0, 0.02, Config.FollowAltitudeMode.TARGET_GPS, 10.0, 0.0))
            assert ap.params["FLW_TGT_DST"] == 2.0 and ap.params["FLW_TGT_ALT_M"] == 2
            action.takeoff()
            wait_until(lambda: tel.flight_mode() == FlightMode.HOLD and ned(tel)[2] < -2.0, 30.0, "the take-off")
            follow.start()
            wait_until(follow.is_active, 5.0, "follow me active")
            for north, east in ((10.0, 0.0), (10.0, -20.0), (-5.0, -20.0)):
                lat, lon = ap.projection.reproject(north, east)
                follow.set_target_location(TargetLocation(lat, lon, home.absolute_altitude_m, 0.0, 0.0, 0.0))

                def in_place(n0=north, e0=east) -> bool:  # 2 m in front (north: no course yet), 8 m up
                    n, e, d = ned(tel)
                    return math.hypot(n - (n0 + 2.0), e - e0) < 0.3 and abs(d + 8.0) < 0.3

                wait_until(in_place, 30.0, f"the vehicle in its place to the target at ({north}, {east})")
            facing_south = (math.radians(tel.heading().heading_deg) - math.pi + math.pi) % (2 * math.pi) - math.pi
            assert abs(facing_south) < 0.2  # the target is 2 m south of it
            follow.stop()
            wait_until(lambda: tel.flight_mode() == FlightMode.HOLD, 5.0, "hold after stop")
            action.land()
            wait_until(lambda: not tel.armed(), 60.0, "landed and disarmed")
            assert not [t for t in texts if any(b in t for b in ("terminated", "Failsafe", "denied"))], texts


def test_mavsdk_failure_injection_example_flow(tmp_path):
    """MAVSDK's failure_injection example (Python): disabled until SYS_FAILURE_EN is 1; then arm, take off, go
    20 m up, GPS off: no fix, and 5 s later (PX4's EKF2_NOAID_TOUT) the position-loss failsafe descends and
    lands where the vehicle is."""
    from mavsdk.plugins.failure import Failure, FailureError, FailureResult, FailureType, FailureUnit
    from mavsdk.plugins.telemetry import FixType

    texts: list[str] = []
    world = tmp_path / "open.yaml"
    world.write_text("name: open field\n")
    cfg = loopback_config(speed=SPEED, noise=False, world=str(world), params={"GF_ACTION": 0})  # 20 m: above D1's fence
    with Bridge(cfg, log=texts.append) as bridge:
        ap = bridge.autopilots[0]
        with connect(cfg.offboard_port) as system:
            tel, action, failure, param = Telemetry(system), Action(system), Failure(system), Param(system)
            wait_healthy(tel)
            with pytest.raises(FailureError) as err:
                failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
            assert err.value.result == FailureResult.DISABLED
            param.set_param_int("SYS_FAILURE_EN", 1)
            action.arm()
            action.takeoff()
            wait_until(lambda: tel.flight_mode() == FlightMode.HOLD and ned(tel)[2] < -2.0, 30.0, "the take-off")
            position = tel.position()
            action.goto_location(position.latitude_deg, position.longitude_deg,
                                 position.absolute_altitude_m + 20.0, 0.0)
            wait_until(lambda: ned(tel)[2] < -15.0, 30.0, "20 m up")
            n0, e0, _ = ned(tel)
            failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
            wait_until(lambda: tel.gps_info().fix_type == FixType.NO_GPS, 5.0, "no GPS fix")
            wait_until(lambda: tel.flight_mode() == FlightMode.LAND, 10.0, "the position-loss failsafe")
            assert any("no position" in t for t in texts), texts
            wait_until(lambda: not tel.armed(), 120.0, "descended, landed and disarmed")
            n, e, d = map(float, ap.pos)
            assert math.hypot(n - n0, e - e0) < 2.0 and d > -0.2, (n, e, d)


def test_mavsdk_set_home_and_terminate():
    """MAVSDK's Action.set_home (DO_SET_HOME by coordinates) moves the home Telemetry reports, and arming keeps it
    (PX4's manual home); Action.terminate in the air stops the motors: the vehicle falls, disarmed, and does not
    arm again."""
    cfg = loopback_config(speed=SPEED, noise=False)
    with Bridge(cfg) as bridge:
        with connect(cfg.gcs_port) as system:
            tel, action = Telemetry(system), Action(system)
            wait_healthy(tel)
            ap = bridge.autopilots[0]
            lat, lon = ap.projection.reproject(15.0, 5.0)
            action.set_home(False, lat, lon, ap.origin_alt_amsl_m)

            def home_ne():
                n, e = ap.projection.project(tel.home().latitude_deg, tel.home().longitude_deg)
                return math.hypot(n - 15.0, e - 5.0) < 0.05

            wait_until(home_ne, 10.0, "Telemetry's home 15 m north, 5 m east")
            action.arm()
            action.takeoff()
            wait_until(lambda: tel.flight_mode() == FlightMode.HOLD and ned(tel)[2] < -2.0, 30.0, "the take-off")
            assert home_ne() and abs(ap.home_ned[0] - 15.0) < 0.05  # arming kept it
            action.terminate()
            wait_until(lambda: tel.landed_state() == LandedState.ON_GROUND and not tel.armed(), 10.0, "the fall")
            assert abs(ned(tel)[2]) < 0.1 and ap.terminated and ap.crashed
            with pytest.raises(ActionError):  # DENIED: no arming after a termination
                action.arm()
