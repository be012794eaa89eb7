"""Flying the vehicle around a fuzz: ``take_off`` before it (the ``hover`` phase), and ``PatrolFlyer``, a client
flying an offboard mission (``patrol_square``) through it over the fuzz's own offboard socket."""

from __future__ import annotations

import math
import time
from collections import Counter

from sitl_bridge.link import signing_timestamp
from sitl_bridge.mavlink import common as M
from sitl_bridge.mavlink import mavutil
from sitl_bridge.px4 import FlightMode, decode_custom_mode
from sitl_bridge.server import Bridge
from sitl_bridge.testing.gcs import CHECK_SYSID, POSITION_ONLY, command


def patrol_square(fence, side_m: float = 20.0) -> tuple[list[tuple[float, float]], float]:
    """A square from home (north, east corners) and an altitude for ``PatrolFlyer`` inside the box ``fence``
    (a ``sim.mission.Geofence``), 2 m or more from its faces."""
    north = side_m if fence.north_max_m - 2.0 >= side_m else -side_m
    east = side_m if fence.east_max_m - 2.0 >= side_m else -side_m
    return [(0.0, 0.0), (north, 0.0), (north, east), (0.0, east)], min(8.0, fence.alt_max_m - 3.0)


class PatrolFlyer:
    """A client flying an offboard mission through the fuzz's own offboard socket, as an operator whose radio
    link an attacker shares: arm, take off, then position setpoints around a square at ``alt_m``
    (``patrol_square``), lap after lap. It sees only what the vehicle sends back on that link (HEARTBEAT
    for mode, arming and a crash; LOCAL_POSITION_NED, asked for again when the fuzz has slowed it) and, in
    vehicle time, sends a setpoint every 100 ms and at most one command a second. Whenever the fuzz's
    valid commands land it or take it out of offboard, it takes over again; a crash ends its mission.
    ``key``: it signs (MAVLink 2), as the bridge's own links do (``sitl_bridge.link``)."""

    SYSID = 246
    SETPOINT_MS, COMMAND_MS = 100, 1000

    def __init__(self, home_alt_amsl_m: float, corners_ne: list[tuple[float, float]], alt_m: float,
                 key: bytes | None = None):
        self.mav = M.MAVLink(None, srcSystem=self.SYSID, srcComponent=1)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = signing_timestamp()
            self.mav.signing.sign_outgoing = True
        self.takeoff_alt_amsl_m, self.alt_m = home_alt_amsl_m + alt_m, alt_m
        self.corners = list(corners_ne)
        self.t_ms = 0  # vehicle time: the newest time_boot_ms heard
        self.armed = self.crashed = False
        self.mode = None
        self.pos_ned = None
        self.pos_ms = self.setpoint_ms = self.command_ms = -10**9
        self.offboard_since_ms = None
        self.corner = 0
        self.stats = Counter()
        self.heartbeat_ms: list[int] = []
        """Vehicle times of the heartbeats heard on the link during the fuzz."""
        self._heartbeat_pending = False

    def observe(self, m) -> None:
        if m.get_srcSystem() != 1 or m.get_srcComponent() != 1:
            return
        t = m.get_type()
        if hasattr(m, "time_boot_ms"):
            self.t_ms = max(self.t_ms, int(m.time_boot_ms))
            if self._heartbeat_pending:  # dated by the first time-stamped message after it (same tick)
                self.heartbeat_ms.append(int(m.time_boot_ms))
                self._heartbeat_pending = False
        if t == "HEARTBEAT":
            self._heartbeat_pending = True
            self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = int(m.custom_mode)
            if self.mode == FlightMode.OFFBOARD and mode != FlightMode.OFFBOARD:
                self.stats["taken_out_of_offboard"] += 1
            self.mode = mode
            if m.system_status == M.MAV_STATE_EMERGENCY and not self.crashed:
                self.crashed = True
                self.stats["crashed_at_s"] = round(self.t_ms / 1e3, 1)
        elif t == "LOCAL_POSITION_NED":
            self.pos_ned, self.pos_ms = (m.x, m.y, m.z), self.t_ms

    def act(self, send) -> None:
        """Send what the mission needs now (``send(message)`` puts it on the link)."""
        t = self.t_ms
        if self.crashed or self.mode is None:
            return
        in_offboard = self.mode == FlightMode.OFFBOARD
        if in_offboard:
            self.offboard_since_ms = self.offboard_since_ms if self.offboard_since_ms is not None else t
        elif self.offboard_since_ms is not None:
            self.stats["offboard_ms"] += t - self.offboard_since_ms
            self.offboard_since_ms = None
        may_command = t - self.command_ms >= self.COMMAND_MS
        if may_command and t - self.pos_ms > 1000:  # the fuzz slowed or stopped LOCAL_POSITION_NED: 10 Hz again
            self._command(send, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)
            self.stats["position_stream_restored"] += 1
            return
        if self.pos_ned is None:
            return
        alt = -self.pos_ned[2]
        if not self.armed:
            if may_command:
                self._command(send, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
                self.stats["arm_requests"] += 1
            return
        if self.mode == FlightMode.TAKEOFF:
            return  # climbing
        if alt < 1.0 and not in_offboard:  # on the ground: take off (in the air, the setpoints climb)
            if may_command:
                self._command(send, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), self.takeoff_alt_amsl_m)
                self.stats["takeoff_requests"] += 1
            return
        if t - self.setpoint_ms >= self.SETPOINT_MS:
            k = len(self.corners)
            n, e = self.corners[self.corner % k]
            if math.hypot(self.pos_ned[0] - n, self.pos_ned[1] - e) < 1.5 and in_offboard:
                self.corner += 1
                self.stats["corners_reached"] += 1
                n, e = self.corners[self.corner % k]
            send(self.mav.set_position_target_local_ned_encode(t, 1, 1, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY, n, e,
                                                               -self.alt_m, 0, 0, 0, 0, 0, 0, 0, 0))
            self.setpoint_ms = t
            self.stats["setpoints"] += 1
        if not in_offboard and may_command:
            main, sub = decode_custom_mode(FlightMode.OFFBOARD)
            self._command(send, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
            self.stats["offboard_requests"] += 1

    def _command(self, send, cmd: int, *params) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        send(self.mav.command_long_encode(1, 1, cmd, 0, *p))
        self.command_ms = self.t_ms

    def figures(self) -> dict:
        """What the mission did: laps, time in offboard (vehicle s), requests it had to make again, a crash."""
        st = dict(self.stats)
        if self.offboard_since_ms is not None:
            st["offboard_ms"] = st.get("offboard_ms", 0) + self.t_ms - self.offboard_since_ms
        gaps = [b - a for a, b in zip(self.heartbeat_ms, self.heartbeat_ms[1:], strict=False)]
        out = {"laps": self.corner // len(self.corners), "vehicle_s": round(self.t_ms / 1e3, 1),
               "offboard_s": round(st.pop("offboard_ms", 0) / 1e3, 1), "crashed": self.crashed,
               "heartbeats": len(self.heartbeat_ms), "heartbeat_gap_max_ms": max(gaps, default=None),
               "heartbeat_gaps_over_1500_ms": sum(g > 1500 for g in gaps)}
        out.update(st)
        return out


def take_off(bridge: Bridge, alt_m: float = 5.0, timeout_s: float = 30.0) -> None:
    """Arm and take off from the GCS port (then close it, for the fuzz to take it)."""
    cfg = bridge.config
    conn = mavutil.mavlink_connection(f"udpin:{cfg.host}:{cfg.gcs_port}", source_system=CHECK_SYSID)
    try:
        assert conn.wait_heartbeat(timeout=10.0) is not None, "no heartbeat before the fuzz"
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED, "arming before the fuzz"
        assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), bridge.mission.home.alt_m + alt_m) == \
            M.MAV_RESULT_ACCEPTED, "take-off before the fuzz"
        ap = bridge.autopilots[0]
        end = time.monotonic() + timeout_s
        while not (ap.mode == FlightMode.HOLD and -ap.pos[2] > alt_m - 0.5) and time.monotonic() < end:
            time.sleep(0.05)
        assert ap.mode == FlightMode.HOLD, "the take-off before the fuzz did not finish"
    finally:
        conn.close()
