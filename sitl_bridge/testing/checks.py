"""The checks after a fuzz: does the bridge still run, keep time and fly?

``check_bridge``: the bridge thread is alive, no exception escaped it, heartbeats arrive on
both links 1 s apart in sim time (a HEARTBEAT carries no time, so each one is dated by the
``time_boot_ms`` of the first time-stamped message after it, sent in the same tick), the telemetry is
finite (ATTITUDE, and a GLOBAL_POSITION_INT asked for with REQUEST_MESSAGE), and a fresh pymavlink
client (system id 245) sets HOLD, uploads the mission's fence and arms the vehicle. The checker
retries commands as the command protocol does and drops telemetry that piled up unread: the fuzz may
have raised every stream to the tick rate. After the ``mission`` phase, ``fly_after``: a fresh client lands
the vehicle if it is still up, then flies it from the ground (take-off, an offboard hop, landing).
"""

from __future__ import annotations

import math
import socket
import time

from sitl_bridge.fence import box_items
from sitl_bridge.guidance import landing_time_s
from sitl_bridge.mavlink import common as M
from sitl_bridge.mavlink import mavutil
from sitl_bridge.px4 import FlightMode, decode_custom_mode
from sitl_bridge.server import Bridge
from sitl_bridge.testing.gcs import (
    CHECK_SYSID,
    POSITION_ONLY,
    command,
    drain,
    heartbeat_times,
    home_local_ned,
    param_value,
    upload_fence,
    wait_msg,
)

LANDING_PARAMS = ("MPC_LAND_SPEED", "MPC_Z_VEL_MAX_DN", "MPC_LAND_ALT1", "MPC_LAND_ALT2")
"""What PX4's descent law in a landing reads (``sitl_bridge.guidance.land_speed_mps``)."""

HEARTBEAT_TOL_MS = 25
"""One 20 ms tick of dating slack, plus rounding."""


def check_bridge(bridge: Bridge, heartbeats: int = 5, phase: str = "ground", out: dict | None = None,
                 key: bytes | None = None) -> dict:
    """The checks after a fuzz of ``phase`` (``ground``, ``hover`` or ``mission``; ``sitl_bridge.testing.fuzz.run``
    checks its ``signed`` phase as ``mission``); returns the figures (raises AssertionError on a failure).

    ``hover``: the fuzz hit a vehicle in the air, which it may have crashed or disarmed in flight (then
    arming is rightly denied): arming is tried and recorded, and the telemetry must be finite instead.
    ``mission``: a fresh client must then fly (``fly_after``). The figures go into ``out`` (if given) as
    they are measured, so that a failed check keeps those before it. ``key``: the links are signed, and the
    checker signs with it."""
    cfg = bridge.config
    assert bridge.is_alive(), "the bridge thread died"
    out = {} if out is None else out
    conns = {}
    try:
        for name, port in (("offboard", cfg.offboard_port), ("gcs", cfg.gcs_port)):
            conns[name] = mavutil.mavlink_connection(f"udpin:{cfg.host}:{port}", source_system=CHECK_SYSID)
            if key is not None:
                conns[name].setup_signing(key, sign_outgoing=True, link_id=0 if name == "offboard" else 1)
            # the fuzz may have raised every stream to the tick rate: room for the backlog of the other link
            conns[name].port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        timeout = 3.0 + (heartbeats + 2) * 1.0 / min(cfg.speed, 100.0) * 1.5
        for name, conn in conns.items():
            out[f"{name}_heartbeat_gaps_ms"] = _check_heartbeats(name, conn, heartbeats, timeout)
        off, gcs = conns["offboard"], conns["gcs"]
        drain(off)
        drain(gcs)
        att = wait_msg(off, "ATTITUDE", timeout_s=5.0)
        # the fuzz may have slowed or stopped the position streams: ask for one
        r = command(off, M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT))
        assert r == M.MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE GLOBAL_POSITION_INT after the fuzz: {r}"
        # it comes just before the ack (pymavlink keeps the last message of each type in .messages)
        gpi = off.messages.get("GLOBAL_POSITION_INT") or wait_msg(off, "GLOBAL_POSITION_INT", timeout_s=2.0)
        assert gpi is not None, "no GLOBAL_POSITION_INT after the fuzz, even on request"
        assert att is not None, "no ATTITUDE after the fuzz"
        values = [att.roll, att.pitch, att.yaw, att.yawspeed, gpi.relative_alt, gpi.lat, gpi.lon]
        assert all(math.isfinite(v) for v in values), f"non-finite telemetry after the fuzz: {att} {gpi}"
        if phase == "mission":
            fly_after(off, gcs, bridge, out=out)
            return out
        if phase == "hover":
            ap = bridge.autopilots[0]
            out["flying_end_state"] = {"armed": ap.armed, "crashed": ap.crashed, "landed": int(ap.landed),
                                       "mode": int(ap.mode), "pos_ned": [round(float(v), 2) for v in ap.pos]}
            r = command(off, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            out["arm_result_after_fuzz"] = r
            assert r is not None, "no COMMAND_ACK to an arm command after the fuzz"
            return out
        _check_still_flyable(bridge, off, gcs)
        out["armed_after_fuzz"] = True
    finally:
        for c in conns.values():
            c.close()
    assert bridge.is_alive(), "the bridge thread died during the checks"
    return out


def _check_heartbeats(name: str, conn, heartbeats: int, timeout_s: float) -> list[int]:
    """``heartbeats`` gaps between dated heartbeats on one link, each 1 s of sim time; returns them, ms."""
    drain(conn)
    hb = conn.wait_heartbeat(timeout=10.0)
    assert hb is not None, f"no heartbeat on the {name} link after the fuzz"
    times = heartbeat_times(conn, heartbeats + 1, timeout_s)
    assert len(times) == heartbeats + 1, f"{name}: only {len(times)} dated heartbeats within {timeout_s:.1f} s"
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    bad = [g for g in gaps if abs(g - 1000) > HEARTBEAT_TOL_MS]
    assert not bad, f"{name}: heartbeat gaps {gaps} ms (sim time), expected 1000 +- {HEARTBEAT_TOL_MS}"
    return gaps


def _check_still_flyable(bridge: Bridge, off, gcs, disarm: bool = True) -> None:
    """A vehicle on the ground after the fuzz still holds, takes the mission's fence, arms (and disarms)."""
    hold = int(FlightMode.HOLD)
    r = command(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (hold >> 16) & 0xFF,
                (hold >> 24) & 0xFF)
    assert r == M.MAV_RESULT_ACCEPTED, f"DO_SET_MODE HOLD after the fuzz: {r}"
    fence = bridge.mission.geofence
    items = box_items(bridge.projection, fence.north_min_m, fence.north_max_m, fence.east_min_m, fence.east_max_m)
    r = upload_fence(gcs, items)
    assert r == M.MAV_MISSION_ACCEPTED, f"fence upload after the fuzz: MISSION_ACK {r}"
    r = command(off, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert r == M.MAV_RESULT_ACCEPTED, f"arming after the fuzz: {r} (autopilot mode " \
                                       f"{bridge.autopilots[0].mode}, prearm {bridge.autopilots[0].prearm_failure()})"
    if disarm:
        r = command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        assert r == M.MAV_RESULT_ACCEPTED, f"disarming after the fuzz: {r}"


def _vehicle_state(conn, st: dict, until, timeout_s: float, each=None) -> bool:
    """Read ``conn`` into ``st`` (armed, mode, crashed, landed, pos_ned) until ``until(st)`` or the timeout;
    ``each()`` runs between reads (a setpoint stream). Whether ``until`` came true."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if each is not None:
            each()
        m = conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE"], blocking=True,
                            timeout=0.01)
        if m is None or m.get_srcSystem() != 1:
            continue
        t = m.get_type()
        if t == "HEARTBEAT" and m.get_srcComponent() == 1:
            st.update(armed=bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), mode=int(m.custom_mode),
                      crashed=m.system_status == M.MAV_STATE_EMERGENCY)
        elif t == "LOCAL_POSITION_NED":
            st["pos_ned"], st["t_ms"] = (m.x, m.y, m.z), int(m.time_boot_ms)
        elif t == "EXTENDED_SYS_STATE":
            st["landed"] = int(m.landed_state)
        if {"armed", "pos_ned", "landed"} <= st.keys() and until(st):
            return True
    return False


LANDING_SLACK = 1.25
"""The landing after a fuzz may take this many times what PX4's descent law gives from its height (the speed's
ramps and the wind are left out of the law)..."""
LANDING_EXTRA_S = 15.0
"""... plus this, vehicle seconds: the land detector's confirmation and the last metres."""


def landing_expected_s(conn, st: dict, out: dict) -> float:
    """Vehicle seconds PX4's landing takes from where the vehicle is (``st``'s LOCAL_POSITION_NED, the local origin
    on the ground at the take-off point), at the descent law (``sitl_bridge.guidance.landing_time_s``) of the
    parameters the vehicle reports now and the height over its home (HOME_POSITION), which the fuzz may have
    moved; the figures go into ``out``."""
    params = {name: param_value(conn, name) for name in LANDING_PARAMS}
    missing = [name for name, value in params.items() if value is None]
    assert not missing, f"no PARAM_VALUE for {missing} after the fuzz"
    home = home_local_ned(conn)
    assert home is not None, "no HOME_POSITION after the fuzz, even on request"
    height_m, home_m = -float(st["pos_ned"][2]), -float(home[2])
    expected = landing_time_s(height_m, params, home_height_m=home_m)
    out.update(landing_from_m=round(height_m, 1), landing_home_m=round(home_m, 1), landing_params=params,
               landing_expected_s=round(expected, 1))
    return expected


def _vehicle_ms(conn) -> int:
    """The vehicle's clock now, ms (the next time-stamped message's time_boot_ms)."""
    m = wait_msg(conn, ["ATTITUDE", "LOCAL_POSITION_NED"], timeout_s=5.0)
    assert m is not None, "no time-stamped telemetry"
    return int(m.time_boot_ms)


def _land_what_the_fuzz_left(off, gcs, st: dict, out: dict, wall: float) -> None:
    """LAND from wherever the fuzz left the vehicle, within the time PX4's descent takes from there, and
    disarm (AssertionError if not)."""
    expected_s = landing_expected_s(off, st, out)
    limit_s = LANDING_SLACK * expected_s + LANDING_EXTRA_S
    assert command(gcs, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED, "LAND after the fuzz"
    t0_ms = _vehicle_ms(off)

    def down_or_late(s) -> bool:
        return s["landed"] == M.MAV_LANDED_STATE_ON_GROUND or s.get("t_ms", t0_ms) - t0_ms > limit_s * 1e3

    # judged by the vehicle's clock; the wall clock only stops a bridge that stopped (4x the nominal time)
    _vehicle_state(off, st, down_or_late, 4 * limit_s * wall + 30)
    out["landing_took_s"] = round((st.get("t_ms", t0_ms) - t0_ms) / 1e3, 1)
    assert st["landed"] == M.MAV_LANDED_STATE_ON_GROUND, (
        f"the vehicle the fuzz left in the air did not land within {limit_s:.0f} s of vehicle time ({LANDING_SLACK} x "
        f"the {expected_s:.0f} s PX4's landing takes from there, + {LANDING_EXTRA_S:.0f} s): {st}")
    if not _vehicle_state(off, st, lambda s: not s["armed"], 5 * wall + 2):  # COM_DISARM_LAND may be off
        assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == M.MAV_RESULT_ACCEPTED, "disarm after landing"


def fly_after(off, gcs, bridge: Bridge, hop_m: float = 10.0, alt_m: float = 5.0, out: dict | None = None) -> dict:
    """A fresh client flies after the fuzz, over MAVLink alone: it asks for the streams it needs (as MAVSDK
    does on connecting), lands the vehicle if the fuzz left it in the air, then from the ground sets HOLD,
    uploads the mission's fence, arms, takes off to ``alt_m``, flies ``hop_m`` north in offboard (position
    setpoints, 10 Hz of vehicle time) and lands, and the vehicle disarms. Returns the figures; raises
    AssertionError where the flight fails."""
    wall = 1.0 / min(bridge.config.speed, 100.0)  # wall seconds per vehicle second, about (the nominal speed)
    for msg_id, us in ((M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000), (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000)):
        assert command(off, M.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), float(us)) == M.MAV_RESULT_ACCEPTED, \
            f"SET_MESSAGE_INTERVAL {msg_id} after the fuzz"
    st: dict = {}
    assert _vehicle_state(off, st, lambda s: True, 10.0), "no HEARTBEAT, LOCAL_POSITION_NED and EXTENDED_SYS_STATE"
    out = {} if out is None else out
    out["crashed_by_fuzz"] = bool(st["crashed"])
    assert not st["crashed"], "the fuzz crashed the vehicle (flight terminated): nothing left to fly"
    out["left_in_the_air"] = bool(st["armed"])
    if st["armed"]:
        _land_what_the_fuzz_left(off, gcs, st, out, wall)
    _check_still_flyable(bridge, off, gcs, disarm=False)
    home_alt = bridge.mission.home.alt_m
    assert command(off, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), home_alt + alt_m) == M.MAV_RESULT_ACCEPTED, \
        "take-off after the fuzz"
    up = _vehicle_state(off, st, lambda s: s["mode"] == FlightMode.HOLD and -s["pos_ned"][2] > alt_m - 0.5,
                        30 * wall + 5)
    assert up, f"the take-off after the fuzz did not reach {alt_m} m: {st}"
    start = st["pos_ned"]
    target = (start[0] + hop_m, start[1], -alt_m)
    last = [0.0]

    def setpoint() -> None:
        if time.monotonic() - last[0] >= 0.1 * wall:
            off.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY, *target,
                                                       0, 0, 0, 0, 0, 0, 0, 0)
            last[0] = time.monotonic()

    _vehicle_state(off, st, lambda s: False, 0.5 * wall + 0.1, each=setpoint)  # setpoints first, as PX4 wants
    main, sub = decode_custom_mode(FlightMode.OFFBOARD)
    assert command(off, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub) == \
        M.MAV_RESULT_ACCEPTED, "OFFBOARD after the fuzz"
    setpoint()

    def miss(s) -> float:
        return math.dist(s["pos_ned"], target)

    arrived = _vehicle_state(off, st, lambda s: miss(s) < 0.5, 40 * wall + 5, each=setpoint)
    assert arrived, f"the offboard hop after the fuzz did not arrive: {miss(st):.2f} m from {target}, {st}"
    out["hop_miss_m"] = round(miss(st), 2)
    assert command(off, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED, "LAND at the end of the flight after the fuzz"
    down = _vehicle_state(off, st, lambda s: not s["armed"], 60 * wall + 5)
    assert down, f"the vehicle did not land and disarm after the flight: {st}"
    out["flight_after_fuzz"] = "ok"
    return out
