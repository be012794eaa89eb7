"""One emulated PX4 vehicle: flight modes, commands, parameters, the fence, failsafes and telemetry.

No sockets here. The server hands every received message to ``Autopilot.handle`` with the link it
came on (anything with ``.mav``, a pymavlink encoder, and ``.send(message)``), calls ``control`` before
each physics tick (mode logic -> velocity-loop setpoint) and ``after_physics`` after it (crash,
touchdown, fence, failsafes), and asks ``build(msg_id, mav)`` for the telemetry it streams.

Every time is the sim clock's ``now_us`` (time since boot); nothing reads the wall clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim.dynamics import VelocityLoop
from sitl_bridge.fence import FenceError, FenceItem, Geofence, parse_items, stopping_point
from sitl_bridge.geo import MapProjection
from sitl_bridge.params import ParamError, Params, decode as decode_param
from sitl_bridge.px4 import (CAPABILITIES, FORCE_MAGIC, SENSORS, FlightMode, GeofenceAction, LandedState, MainMode,
                             TypeMask, custom_mode, mode_name)

COMP_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF  # 1.15.0 release, PX4's encoding
LAND_SPEED_TOUCHDOWN_MPS = 2.0
"""Ground contact slower than this while landing is a touchdown; faster (or outside take-off/land) a crash."""
TAKEOFF_REACHED_M = 0.1
GROUND_NEAR_M = 1.0
"""Below this height the autopilot handles ground contact itself: a touchdown, or a crash if fast."""
OFFBOARD_CLIMB_OUT_M = 1.0
"""An offboard climb from the ground is a take-off (no ground collision check) up to this height."""
MISSION_RETRY_S = 0.5
MISSION_RETRIES = 10

STREAMABLE = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
    mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_VFR_HUD, mavlink.MAVLINK_MSG_ID_ALTITUDE, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
}
REQUESTABLE = STREAMABLE | {mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION}

OFFBOARD_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                   mavlink.MAV_FRAME_BODY_OFFSET_NED)


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class OffboardTarget:
    """The last SET_POSITION_TARGET_LOCAL_NED, resolved to the local NED frame when it arrived."""

    mask: int
    pos_ned: np.ndarray  # NaN where ignored
    vel_ned: np.ndarray  # NaN where ignored
    yaw_rad: float  # NaN if ignored
    yaw_rate_rps: float  # NaN if ignored
    frame: int
    time_boot_ms: int
    received_us: int


@dataclass
class Transfer:
    """A fence upload in progress on one link."""

    link: object
    peer: tuple[int, int]
    count: int
    items: list = field(default_factory=list)
    deadline_us: int = 0
    retries: int = 0


@dataclass
class Control:
    """What the autopilot asks of the velocity loop for one tick."""

    vel_ned: np.ndarray
    yaw_rate_rps: float
    z_ned: float
    z_hold: bool
    active: bool
    ground_check: bool


class Autopilot:
    """The autopilot of vehicle ``index`` (system id ``sysid``), flying ``state`` row ``index``."""

    def __init__(self, index: int, sysid: int, state, projection: MapProjection, home_alt_amsl_m: float,
                 geofence: Geofence, params: Params, log=None):
        self.index, self.sysid = index, sysid
        self.state = state
        self.projection = projection
        self.origin_alt_amsl_m = home_alt_amsl_m
        self.params = params
        self.geofence = geofence
        self.log = log or (lambda text: None)
        self.armed = False
        self.mode = int(FlightMode.HOLD)
        self.landed = LandedState.ON_GROUND
        self.crashed = False
        self.home_ned = self.pos.copy()
        self.home_yaw = float(self.yaw)
        self.target: OffboardTarget | None = None
        self.hold_pos = self.pos.copy()
        self.hold_yaw = float(self.yaw)
        self.takeoff_z = 0.0
        self.armed_us = 0
        self.touchdown_us: int | None = None
        self.failsafe_land_us: int | None = None
        self.fence_breached = False
        self.last_safe_pos = self.pos.copy()
        self.rtl_phase = ""
        self.rtl_z = 0.0
        self.transfers: dict[int, Transfer] = {}
        self.outbox: list[tuple[object | None, object]] = []  # (link or None for all, message)
        self.statustexts: list[tuple[int, str]] = []
        self.companion_attached = False
        """Lockstep: a companion answers the camera frames (set by its setpoints, cleared by a POWEROFF
        heartbeat or a missed frame)."""
        self.setpoints_received = 0
        self.setpoints_rejected = 0
        self.commands_received = 0
        self.now_us = 0
        self.attitude_fn = None
        """Roll, pitch, yaw from a 6-DOF model, when the dynamics have one (JSBSim)."""

    # ------------------------------------------------------------------ state views
    @property
    def pos(self) -> np.ndarray:
        return self.state.pos_ned[self.index]

    @property
    def vel(self) -> np.ndarray:
        return self.state.vel_ned[self.index]

    @property
    def yaw(self) -> float:
        return float(self.state.yaw_rad[self.index])

    def velocity_loop(self) -> VelocityLoop:
        p = self.params
        return VelocityLoop(MPC_XY_VEL_P_ACC=p["MPC_XY_VEL_P_ACC"], MPC_XY_VEL_I_ACC=p["MPC_XY_VEL_I_ACC"],
                            MPC_XY_VEL_D_ACC=p["MPC_XY_VEL_D_ACC"], MPC_Z_VEL_P_ACC=p["MPC_Z_VEL_P_ACC"],
                            MPC_Z_VEL_I_ACC=p["MPC_Z_VEL_I_ACC"], MPC_Z_P=p["MPC_Z_P"],
                            MPC_XY_VEL_MAX=p["MPC_XY_VEL_MAX"], MPC_Z_VEL_MAX_UP=p["MPC_Z_VEL_MAX_UP"],
                            MPC_Z_VEL_MAX_DN=p["MPC_Z_VEL_MAX_DN"], MPC_TILTMAX_AIR_DEG=p["MPC_TILTMAX_AIR"])

    # ------------------------------------------------------------------ outputs
    def _send(self, link, message) -> None:
        self.outbox.append((link, message))

    def statustext(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT for every link (the server encodes it per link)."""
        self.statustexts.append((severity, text[:50]))
        self.log(f"vehicle {self.index}: {text}")

    def set_mode(self, mode: int, reason: str | None = None) -> None:
        if mode != self.mode and reason:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, reason)
        if mode == FlightMode.HOLD and self.mode != FlightMode.HOLD:
            self.hold_pos, self.hold_yaw = self.pos.copy(), self.yaw
        if mode == FlightMode.RETURN and self.mode != FlightMode.RETURN:
            self.rtl_phase = "climb"
        self.mode = int(mode)

    # ------------------------------------------------------------------ input
    def accepts(self, msg) -> bool:
        """Addressed to us: target system ours or broadcast, component autopilot or broadcast."""
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, COMP_ID)

    def handle(self, msg, link, now_us: int) -> None:
        self.now_us = now_us
        t = msg.get_type()
        if t == "BAD_DATA" or not self.accepts(msg):
            return
        handler = getattr(self, f"_on_{t.lower()}", None)
        if handler is not None:
            handler(msg, link)

    # commands
    def _on_command_long(self, msg, link) -> None:
        self._command(msg, link, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7),
                      is_int=False)

    def _on_command_int(self, msg, link) -> None:
        self._command(msg, link, (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z), is_int=True,
                      frame=msg.frame)

    def _command(self, msg, link, p, is_int: bool, frame: int = 0) -> None:
        self.commands_received += 1
        cmd = msg.command
        try:
            result = self._run_command(cmd, p, link, is_int)
        except (ValueError, OverflowError, TypeError):
            result = mavlink.MAV_RESULT_DENIED
        self._send(link, link.mav.command_ack_encode(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _run_command(self, cmd: int, p, link, is_int: bool) -> int:
        M = mavlink
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p[0], p[1])
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6], is_int)
        if cmd == M.MAV_CMD_NAV_LAND:
            return self._mode_request(FlightMode.LAND)
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._mode_request(FlightMode.RETURN)
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            return self._mode_request(FlightMode.HOLD)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if not math.isfinite(p[1]) or not math.isfinite(p[2]):
                return M.MAV_RESULT_DENIED
            if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return M.MAV_RESULT_UNSUPPORTED
            return self._mode_request(custom_mode(int(p[1]), int(p[2]) if int(p[1]) == MainMode.AUTO else 0))
        if cmd == M.MAV_CMD_DO_REPOSITION:
            return self._reposition(p, is_int)
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return link.set_interval(int(p[0]), p[1]) if int(p[0]) in STREAMABLE else M.MAV_RESULT_DENIED
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]), link)
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, link)
        if cmd == M.MAV_CMD_GET_HOME_POSITION:
            return self._request_message(M.MAVLINK_MSG_ID_HOME_POSITION, link)
        if cmd == M.MAV_CMD_MISSION_START:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Mission rejected: no mission")
            return M.MAV_RESULT_DENIED
        return M.MAV_RESULT_UNSUPPORTED

    def _request_message(self, msg_id: int, link) -> int:
        if msg_id not in REQUESTABLE:
            return mavlink.MAV_RESULT_UNSUPPORTED
        message = self.build(msg_id, link.mav)
        if message is None:
            return mavlink.MAV_RESULT_FAILED
        self._send(link, message)
        return mavlink.MAV_RESULT_ACCEPTED

    def _arm_disarm(self, arm: float, force: float) -> int:
        forced = int(force) == FORCE_MAGIC if math.isfinite(force) else False
        if arm == 1.0:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            failure = None if forced else self.prearm_failure()
            if failure:
                self.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"Arming denied: {failure}")
                return mavlink.MAV_RESULT_DENIED
            self.armed, self.armed_us = True, self.now_us
            self.home_ned, self.home_yaw = self.pos.copy(), self.yaw
            self.hold_pos, self.hold_yaw = self.pos.copy(), self.yaw
            self.last_safe_pos = self.pos.copy()
            self.touchdown_us = None
            self.statustext(mavlink.MAV_SEVERITY_INFO, "Armed by external command")
            return mavlink.MAV_RESULT_ACCEPTED
        if arm == 0.0:
            if not self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if self.landed != LandedState.ON_GROUND and not forced:
                self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
                return mavlink.MAV_RESULT_DENIED
            self.disarm("Disarmed by external command")
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_DENIED

    def disarm(self, reason: str) -> None:
        self.armed = False
        self.failsafe_land_us = None
        self.statustext(mavlink.MAV_SEVERITY_INFO, reason)

    def prearm_failure(self) -> str | None:
        if self.crashed:
            return "vehicle crashed"
        if self.landed != LandedState.ON_GROUND:
            return "not landed"
        if self.mode not in (FlightMode.HOLD, FlightMode.OFFBOARD, FlightMode.TAKEOFF, FlightMode.LAND,
                             FlightMode.POSCTL, FlightMode.ALTCTL):
            return f"mode {mode_name(self.mode)} not armable"
        if self.mode == FlightMode.OFFBOARD and not self._offboard_fresh():
            return "no offboard setpoints"
        if self.geofence.active and not self.geofence.contains(self.pos, self.pos):
            return "vehicle outside geofence"
        return None

    def _takeoff(self, alt_amsl: float, is_int: bool) -> int:
        if not self.armed or self.crashed:
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return mavlink.MAV_RESULT_DENIED
        alt_rel = self.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(alt_amsl):
            home_amsl = self.origin_alt_amsl_m - self.home_ned[2]
            alt_rel = alt_amsl - home_amsl
        if not 0.5 <= alt_rel <= 1000.0:
            return mavlink.MAV_RESULT_DENIED
        self.takeoff_z = self.home_ned[2] - alt_rel
        self.hold_pos, self.hold_yaw = self.pos.copy(), self.yaw
        self.failsafe_land_us = None
        self.mode = int(FlightMode.TAKEOFF)
        return mavlink.MAV_RESULT_ACCEPTED

    def _reposition(self, p, is_int: bool) -> int:
        if not self.armed or self.landed == LandedState.ON_GROUND:
            return mavlink.MAV_RESULT_DENIED
        lat, lon, alt = p[4], p[5], p[6]
        target = self.pos.copy()
        if is_int:
            lat, lon = lat * 1e-7, lon * 1e-7
        if math.isfinite(lat) and math.isfinite(lon) and (lat != 0.0 or lon != 0.0):
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return mavlink.MAV_RESULT_DENIED
            target[0], target[1] = self.projection.project(lat, lon)
        if math.isfinite(alt):
            target[2] = self.origin_alt_amsl_m - alt
        self.set_mode(FlightMode.HOLD)
        self.hold_pos = target
        return mavlink.MAV_RESULT_ACCEPTED

    def _mode_request(self, mode: int) -> int:
        M = mavlink
        if mode == FlightMode.OFFBOARD:
            if not self._offboard_fresh():
                return M.MAV_RESULT_TEMPORARILY_REJECTED
        elif mode == FlightMode.TAKEOFF:
            return self._takeoff(math.nan, False)
        elif mode in (FlightMode.LAND, FlightMode.RETURN, FlightMode.HOLD):
            pass
        elif mode in (FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.MANUAL, FlightMode.STABILIZED):
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Switching denied: no manual control")
            return M.MAV_RESULT_DENIED
        elif mode == FlightMode.MISSION:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Switching denied: no mission")
            return M.MAV_RESULT_DENIED
        else:
            return M.MAV_RESULT_UNSUPPORTED
        self.failsafe_land_us = None
        self.set_mode(mode)
        return M.MAV_RESULT_ACCEPTED

    # offboard
    def _offboard_fresh(self) -> bool:
        return (self.target is not None
                and self.now_us - self.target.received_us <= self.params["COM_OF_LOSS_T"] * 1e6)

    def _on_set_position_target_local_ned(self, msg, link) -> None:
        self.setpoints_received += 1
        mask = int(msg.type_mask)
        if msg.coordinate_frame not in OFFBOARD_FRAMES:
            self.setpoints_rejected += 1
            return

        def pick(values, bits):
            return np.array([v if not (mask & b) and math.isfinite(v) else math.nan for v, b in zip(values, bits)])

        pos = pick((msg.x, msg.y, msg.z), (TypeMask.X_IGNORE, TypeMask.Y_IGNORE, TypeMask.Z_IGNORE))
        vel = pick((msg.vx, msg.vy, msg.vz), (TypeMask.VX_IGNORE, TypeMask.VY_IGNORE, TypeMask.VZ_IGNORE))
        if np.all(np.isnan(pos)) and np.all(np.isnan(vel)) and mask & TypeMask.YAW_IGNORE and mask & TypeMask.YAW_RATE_IGNORE:
            self.setpoints_rejected += 1
            return
        frame = msg.coordinate_frame
        if frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            vel[0], vel[1] = c * vel[0] - s * vel[1], s * vel[0] + c * vel[1]
            if frame == mavlink.MAV_FRAME_BODY_OFFSET_NED:
                pos[0], pos[1] = c * pos[0] - s * pos[1], s * pos[0] + c * pos[1]
        if frame in (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED):
            pos = pos + self.pos
        resolved = np.concatenate((pos, vel))
        if np.any(np.abs(resolved[~np.isnan(resolved)]) > np.finfo(np.float32).max):  # a float32 overflowed (body
            self.setpoints_rejected += 1  # rotation): PX4 sees inf and drops it; the echo could not be packed
            return
        yaw = msg.yaw if not mask & TypeMask.YAW_IGNORE and math.isfinite(msg.yaw) else math.nan
        yaw_rate = msg.yaw_rate if not mask & TypeMask.YAW_RATE_IGNORE and math.isfinite(msg.yaw_rate) else math.nan
        if frame in (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED) and math.isfinite(yaw):
            yaw = wrap_pi(yaw + self.yaw)
        self.target = OffboardTarget(mask, pos, vel, yaw, yaw_rate, frame, int(msg.time_boot_ms), self.now_us)
        self.companion_attached = True
        self._send(link, self.build(mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, link.mav))

    def _on_heartbeat(self, msg, link) -> None:
        if msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER and msg.system_status == mavlink.MAV_STATE_POWEROFF:
            self.companion_attached = False  # the companion says it is going away: lockstep stops waiting

    # parameters
    def _on_param_request_list(self, msg, link) -> None:
        for name in self.params.names:
            self._send(link, self.params.param_value(link.mav, name))

    def _on_param_request_read(self, msg, link) -> None:
        name = self._param_name(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index >= len(self.params):
                return
            name = self.params.names[msg.param_index]
        if name in self.params.specs:
            self._send(link, self.params.param_value(link.mav, name))

    def _on_param_set(self, msg, link) -> None:
        name = self._param_name(msg.param_id)
        if name not in self.params.specs:
            return  # PX4 does not answer a set of an unknown parameter
        try:
            self.params.set(name, decode_param(msg.param_value, self.params.mav_type(name)))
        except ParamError as e:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"param {e}"[:50])
        self._apply_params()
        self._send(link, self.params.param_value(link.mav, name))

    @staticmethod
    def _param_name(raw) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", "replace")
        return raw.split("\x00", 1)[0]

    def _apply_params(self) -> None:
        self.geofence.max_hor_dist_m = self.params["GF_MAX_HOR_DIST"]
        self.geofence.max_ver_dist_m = self.params["GF_MAX_VER_DIST"]

    # mission protocol (fence only; mission and rally lists are empty and read-only)
    def _on_mission_count(self, msg, link) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", 0)
        if mtype != mavlink.MAV_MISSION_TYPE_FENCE:
            self._send(link, link.mav.mission_ack_encode(*peer, mavlink.MAV_MISSION_UNSUPPORTED, mtype))
            return
        if msg.count == 0:
            self._set_fence([])
            self._send(link, link.mav.mission_ack_encode(*peer, mavlink.MAV_MISSION_ACCEPTED, mtype))
            return
        if msg.count > 1024:
            self._send(link, link.mav.mission_ack_encode(*peer, mavlink.MAV_MISSION_NO_SPACE, mtype))
            return
        self.transfers[id(link)] = Transfer(link, peer, int(msg.count))
        self._request_next(self.transfers[id(link)])

    def _request_next(self, tr: Transfer) -> None:
        tr.deadline_us = self.now_us + int(MISSION_RETRY_S * 1e6)
        self._send(tr.link, tr.link.mav.mission_request_int_encode(*tr.peer, len(tr.items),
                                                                   mavlink.MAV_MISSION_TYPE_FENCE))

    def _on_mission_item_int(self, msg, link) -> None:
        self._mission_item(msg, link, int(msg.x), int(msg.y))

    def _on_mission_item(self, msg, link) -> None:
        if not (math.isfinite(msg.x) and math.isfinite(msg.y)) or abs(msg.x) > 90 or abs(msg.y) > 180:
            x = y = 2**31 - 1  # rejected by parse_items as out of range
        else:
            x, y = round(msg.x * 1e7), round(msg.y * 1e7)
        self._mission_item(msg, link, x, y)

    def _mission_item(self, msg, link, x: int, y: int) -> None:
        tr = self.transfers.get(id(link))
        if tr is None or getattr(msg, "mission_type", 0) != mavlink.MAV_MISSION_TYPE_FENCE:
            return
        if msg.seq != len(tr.items):
            if msg.seq > len(tr.items):
                self._request_next(tr)
            return
        tr.items.append(FenceItem(int(msg.command), int(msg.frame), float(msg.param1), x, y,
                                  float(msg.z) if math.isfinite(msg.z) else 0.0))
        tr.retries = 0
        if len(tr.items) < tr.count:
            self._request_next(tr)
            return
        del self.transfers[id(link)]
        try:
            self._set_fence(tr.items)
            result = mavlink.MAV_MISSION_ACCEPTED
        except FenceError as e:
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"Geofence upload rejected: {e}"[:50])
            result = e.result
        self._send(link, link.mav.mission_ack_encode(*tr.peer, result, mavlink.MAV_MISSION_TYPE_FENCE))

    def _set_fence(self, items: list[FenceItem]) -> None:
        zones = parse_items(items, self.projection)
        self.geofence.zones, self.geofence.items = zones, list(items)
        self.fence_breached = False

    def _on_mission_request_list(self, msg, link) -> None:
        mtype = getattr(msg, "mission_type", 0)
        count = len(self.geofence.items) if mtype == mavlink.MAV_MISSION_TYPE_FENCE else 0
        self._send(link, link.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), count, mtype))

    def _on_mission_request_int(self, msg, link) -> None:
        self._send_item(msg, link, as_int=True)

    def _on_mission_request(self, msg, link) -> None:
        self._send_item(msg, link, as_int=False)

    def _send_item(self, msg, link, as_int: bool) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", 0)
        if mtype != mavlink.MAV_MISSION_TYPE_FENCE or not 0 <= msg.seq < len(self.geofence.items):
            self._send(link, link.mav.mission_ack_encode(*peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype))
            return
        item = self.geofence.items[msg.seq]
        if as_int:
            self._send(link, item.message(link.mav, msg.seq, *peer))
        else:
            self._send(link, link.mav.mission_item_encode(*peer, msg.seq, item.frame, item.command, 0, 1, item.param1,
                                                          0, 0, 0, item.x * 1e-7, item.y * 1e-7, item.z, mtype))

    def _on_mission_clear_all(self, msg, link) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if mtype in (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_ALL):
            self._set_fence([])
        self._send(link, link.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                     mavlink.MAV_MISSION_ACCEPTED, mtype))

    def _on_mission_ack(self, msg, link) -> None:
        pass  # the end of a download; nothing to do

    def service_transfers(self) -> None:
        for key, tr in list(self.transfers.items()):
            if self.now_us >= tr.deadline_us:
                tr.retries += 1
                if tr.retries > MISSION_RETRIES:
                    del self.transfers[key]
                    self._send(tr.link, tr.link.mav.mission_ack_encode(*tr.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED,
                                                                       mavlink.MAV_MISSION_TYPE_FENCE))
                else:
                    self._request_next(tr)

    # ------------------------------------------------------------------ control (before physics)
    def control(self, now_us: int) -> Control:
        self.now_us = now_us
        self.service_transfers()
        self._failsafes()
        ctl = self._control()
        if self.pos[2] > -GROUND_NEAR_M:
            ctl.ground_check = False  # near the ground: contact is a touchdown unless it is fast (after_physics)
        return ctl

    def _control(self) -> Control:
        zero = np.zeros(3)
        if self.crashed or not self.armed:
            return Control(zero, 0.0, 0.0, False, False, True)
        on_ground = self.landed == LandedState.ON_GROUND
        mode = self.mode
        if mode == FlightMode.TAKEOFF:
            ctl = self._hold_xy(self.hold_pos, self.hold_yaw)
            climb = self.params["MPC_Z_P"] * (self.takeoff_z - self.pos[2])
            ctl.vel_ned[2] = max(climb, -self.params["MPC_TKO_SPEED"])
            ctl.z_hold = False
            ctl.ground_check = False
            return ctl
        if mode == FlightMode.LAND:
            ctl = self._hold_xy(self.hold_pos if self.landed == LandedState.LANDING else self.pos, self.hold_yaw)
            if self.landed != LandedState.LANDING:
                self.hold_pos, self.hold_yaw = self.pos.copy(), self.yaw
                if not on_ground:
                    self.landed = LandedState.LANDING
            ctl.vel_ned[2] = self.params["MPC_LAND_SPEED"]
            ctl.z_hold, ctl.ground_check = False, False
            ctl.active = not on_ground
            return ctl
        if mode == FlightMode.RETURN:
            return self._return()
        if mode == FlightMode.OFFBOARD and self.target is not None:
            ctl = self._offboard(self.target)
            ctl.ground_check = not on_ground and self.landed != LandedState.TAKEOFF
            return ctl
        # HOLD (and anything else): position hold; on the ground, stay there
        if self.landed == LandedState.LANDING:
            self.landed = LandedState.IN_AIR  # a landing interrupted by another mode
        ctl = self._hold(self.hold_pos, self.hold_yaw)
        ctl.active = not on_ground
        return ctl

    def _hold_xy(self, target: np.ndarray, yaw: float) -> Control:
        p = self.params
        v = p["MPC_XY_P"] * (target[:2] - self.pos[:2])
        speed = math.hypot(v[0], v[1])
        if speed > p["MPC_XY_VEL_MAX"]:
            v *= p["MPC_XY_VEL_MAX"] / speed
        yaw_rate = p["MC_YAW_P"] * wrap_pi(yaw - self.yaw)
        lim = math.radians(p["MPC_YAWRAUTO_MAX"])
        return Control(np.array([v[0], v[1], 0.0]), min(max(yaw_rate, -lim), lim), float(target[2]), True, True, True)

    def _hold(self, target: np.ndarray, yaw: float) -> Control:
        return self._hold_xy(target, yaw)

    def _offboard(self, t: OffboardTarget) -> Control:
        p = self.params
        vel = np.zeros(3)
        for k in range(2):
            ff = t.vel_ned[k] if math.isfinite(t.vel_ned[k]) else 0.0
            fb = p["MPC_XY_P"] * (t.pos_ned[k] - self.pos[k]) if math.isfinite(t.pos_ned[k]) else 0.0
            vel[k] = ff + fb
        z_hold = math.isfinite(t.pos_ned[2])
        z_sp = float(t.pos_ned[2]) if z_hold else 0.0
        vel[2] = t.vel_ned[2] if (not z_hold and math.isfinite(t.vel_ned[2])) else 0.0
        if math.isfinite(t.yaw_rate_rps):
            yaw_rate = float(t.yaw_rate_rps)
        elif math.isfinite(t.yaw_rad):
            yaw_rate = p["MC_YAW_P"] * wrap_pi(t.yaw_rad - self.yaw)
        else:
            yaw_rate = 0.0
        return Control(vel, yaw_rate, z_sp, z_hold, True, True)

    def _return(self) -> Control:
        p = self.params
        home = self.home_ned
        z_return = min(self.pos[2], home[2] - p["RTL_RETURN_ALT"])
        if self.rtl_phase == "climb":
            ctl = self._hold(np.array([self.hold_pos[0], self.hold_pos[1], z_return]), self.hold_yaw)
            if abs(self.pos[2] - z_return) < 0.3:
                self.rtl_phase, self.rtl_z = "cruise", z_return
            return ctl
        if self.rtl_phase == "cruise":
            target = np.array([home[0], home[1], self.rtl_z])
            heading = math.atan2(home[1] - self.pos[1], home[0] - self.pos[0])
            ctl = self._hold(target, heading if math.hypot(*(home[:2] - self.pos[:2])) > 2.0 else self.yaw)
            if math.hypot(*(home[:2] - self.pos[:2])) < p["NAV_ACC_RAD"] and np.linalg.norm(self.vel) < 0.5:
                self.hold_pos, self.hold_yaw = np.array([home[0], home[1], self.pos[2]]), self.yaw
                self.rtl_phase = "land"
            return ctl
        # land at home
        ctl = self._hold_xy(self.hold_pos, self.hold_yaw)
        ctl.vel_ned[2] = p["MPC_LAND_SPEED"]
        ctl.z_hold, ctl.ground_check = False, False
        self.landed = LandedState.LANDING if self.landed != LandedState.ON_GROUND else self.landed
        ctl.active = self.landed != LandedState.ON_GROUND
        return ctl

    def _failsafes(self) -> None:
        if not self.armed or self.crashed:
            return
        if self.mode == FlightMode.OFFBOARD and not self._offboard_fresh():
            self.set_mode(FlightMode.HOLD)
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe activated: no offboard, holding")
            if self.landed != LandedState.ON_GROUND:
                self.failsafe_land_us = self.now_us + int(self.params["COM_FAIL_ACT_T"] * 1e6)
        if self.failsafe_land_us is not None and self.now_us >= self.failsafe_land_us:
            self.failsafe_land_us = None
            self.set_mode(FlightMode.LAND)
            self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: landing")

    # ------------------------------------------------------------------ after physics
    def after_physics(self, collided: bool, obstacle: str, ctl: Control) -> None:
        """Crash, ground contact, landed state, auto-disarm and the geofence, once per tick."""
        if self.crashed or not self.armed:
            return
        pos, vel = self.pos, self.vel
        if collided:
            self.crash(f"Collision with {obstacle}")
            return
        if not ctl.active:
            pass
        elif not ctl.ground_check and pos[2] >= 0.0:  # ground contact while the autopilot handles it
            if vel[2] > LAND_SPEED_TOUCHDOWN_MPS:
                self.crash("Hard landing")
                return
            pos[2] = 0.0
            self.state.vel_ned[self.index] = 0.0
            self.state.acc_ned[self.index] = 0.0
            self.state.vel_int[self.index] = 0.0
            self.state.yaw_rate_rps[self.index] = 0.0
            if self.landed != LandedState.ON_GROUND:
                self.landed = LandedState.ON_GROUND
                self.touchdown_us = self.now_us
                self.statustext(mavlink.MAV_SEVERITY_INFO, "Landing detected")
        elif pos[2] < -0.05 and self.landed == LandedState.ON_GROUND:
            self.landed = (LandedState.TAKEOFF if self.mode in (FlightMode.TAKEOFF, FlightMode.OFFBOARD)
                           else LandedState.IN_AIR)
        if self.mode == FlightMode.TAKEOFF and abs(pos[2] - self.takeoff_z) < TAKEOFF_REACHED_M:
            self.landed = LandedState.IN_AIR
            self.set_mode(FlightMode.HOLD)
            self.hold_pos = np.array([self.hold_pos[0], self.hold_pos[1], self.takeoff_z])
        if self.landed == LandedState.TAKEOFF and self.mode != FlightMode.TAKEOFF and not (
                self.mode == FlightMode.OFFBOARD and pos[2] > -OFFBOARD_CLIMB_OUT_M):
            self.landed = LandedState.IN_AIR
        self._auto_disarm()
        self._geofence()

    def crash(self, reason: str) -> None:
        self.crashed = True
        self.armed = False
        self.state.vel_ned[self.index] = 0.0
        self.statustext(mavlink.MAV_SEVERITY_EMERGENCY, f"{reason}: flight terminated")

    def _auto_disarm(self) -> None:
        if self.landed != LandedState.ON_GROUND:
            return
        t_land = self.params["COM_DISARM_LAND"]
        if self.touchdown_us is not None and t_land > 0 and self.now_us - self.touchdown_us >= t_land * 1e6:
            self.touchdown_us = None
            self.set_mode(FlightMode.HOLD)
            self.disarm("Disarmed by landing")
            return
        t_pre = self.params["COM_DISARM_PRFLT"]
        if self.touchdown_us is None and t_pre > 0 and self.now_us - self.armed_us >= t_pre * 1e6:
            self.disarm("Disarmed: no takeoff")

    def _geofence(self) -> None:
        fence = self.geofence
        action = int(self.params["GF_ACTION"])
        if not fence.active or self.landed == LandedState.ON_GROUND:
            self.fence_breached = False
            return
        check = self.pos if not self.params["GF_PREDICT"] else stopping_point(self.pos, self.vel)
        inside = fence.contains(check, self.home_ned) and fence.contains(self.pos, self.home_ned)
        if inside:
            self.last_safe_pos = self.pos.copy()
            self.fence_breached = False
            return
        if self.fence_breached:
            return
        self.fence_breached = True
        if action == GeofenceAction.NONE:
            return
        self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Geofence breached")
        if action == GeofenceAction.WARNING or self.mode in (FlightMode.LAND, FlightMode.RETURN):
            return
        if action == GeofenceAction.HOLD:
            self.set_mode(FlightMode.HOLD)
            self.hold_pos, self.hold_yaw = self.last_safe_pos.copy(), self.yaw
        elif action == GeofenceAction.RETURN:
            self.set_mode(FlightMode.RETURN)
        else:
            if action == GeofenceAction.TERMINATE:
                self.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Termination not emulated: landing")
            self.set_mode(FlightMode.LAND)

    # ------------------------------------------------------------------ telemetry
    def _global(self, pos_ned: np.ndarray) -> tuple[int, int, int]:
        lat, lon = self.projection.reproject(float(pos_ned[0]), float(pos_ned[1]))
        return round(lat * 1e7), round(lon * 1e7), round((self.origin_alt_amsl_m - float(pos_ned[2])) * 1000.0)

    def attitude(self) -> tuple[float, float, float]:
        """Roll, pitch (from the achieved acceleration: the thrust direction) and yaw, rad."""
        if self.attitude_fn is not None:
            return tuple(float(a) for a in self.attitude_fn())
        acc = self.state.acc_ned[self.index]
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        fwd, right = c * acc[0] + s * acc[1], -s * acc[0] + c * acc[1]
        up = 9.80665 - acc[2]
        return math.atan2(right, up), -math.atan2(fwd, up), self.yaw

    def heartbeat(self, mav) -> object:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode != FlightMode.MANUAL:
            base |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode in (FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RETURN, FlightMode.OFFBOARD,
                         FlightMode.MISSION, FlightMode.POSCTL):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.crashed:
            status = mavlink.MAV_STATE_EMERGENCY
        elif self.failsafe_land_us is not None:
            status = mavlink.MAV_STATE_CRITICAL
        else:
            status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, self.mode, status)

    def build(self, msg_id: int, mav):
        """The message ``msg_id`` as it is now, or None if this autopilot has no such message."""
        M = mavlink
        t_ms = self.now_us // 1000
        pos, vel = self.pos, self.vel
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat(mav)
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch, yaw = self.attitude()
            return mav.attitude_encode(t_ms, roll, pitch, yaw, 0.0, 0.0, float(self.state.yaw_rate_rps[self.index]))
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            roll, pitch, yaw = self.attitude()
            cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                                      math.cos(yaw / 2), math.sin(yaw / 2))
            return mav.attitude_quaternion_encode(t_ms, cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                                                  cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy, 0.0, 0.0,
                                                  float(self.state.yaw_rate_rps[self.index]))
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mav.local_position_ned_encode(t_ms, *map(float, pos), *map(float, vel))
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self._global(pos)
            rel = round((self.home_ned[2] - pos[2]) * 1000.0)
            hdg = round(math.degrees(self.yaw) * 100.0) % 36000
            return mav.global_position_int_encode(t_ms, lat, lon, alt, rel, *(round(float(v) * 100.0) for v in vel), hdg)
        if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon, alt = self._global(pos)
            speed = round(math.hypot(vel[0], vel[1]) * 100.0)
            cog = round(math.degrees(math.atan2(vel[1], vel[0])) * 100.0) % 36000 if speed > 0 else 0
            return mav.gps_raw_int_encode(self.now_us, M.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, 70, 90, speed, cog, 16)
        if msg_id == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            lat, lon, alt = self._global(np.zeros(3))
            return mav.gps_global_origin_encode(lat, lon, alt, self.now_us)
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon, alt = self._global(self.home_ned)
            h = self.home_ned
            return mav.home_position_encode(lat, lon, alt, float(h[0]), float(h[1]), float(h[2]),
                                            (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, self.now_us)
        if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, int(self.landed))
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            health = SENSORS
            if self.fence_breached:
                health &= ~M.MAV_SYS_STATUS_GEOFENCE
            if self.prearm_failure() is not None and not self.armed:
                health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
            return mav.sys_status_encode(SENSORS, SENSORS, health, 200, 16200, 500, 100, 0, 0, 0, 0, 0, 0)
        if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            return mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2500,
                                             [4050] * 4 + [65535] * 6, 500, -1, -1, 100)
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            hdg = round(math.degrees(self.yaw)) % 360
            return mav.vfr_hud_encode(float(math.hypot(vel[0], vel[1])), float(math.hypot(vel[0], vel[1])), hdg,
                                      50 if self.armed else 0, float(self.origin_alt_amsl_m - pos[2]), float(-vel[2]))
        if msg_id == M.MAVLINK_MSG_ID_ALTITUDE:
            amsl = float(self.origin_alt_amsl_m - pos[2])
            rel = float(self.home_ned[2] - pos[2])
            return mav.altitude_encode(self.now_us, amsl, amsl, float(-pos[2]), rel, float(-pos[2]), float(-pos[2]))
        if msg_id == M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            t = self.target
            if t is None:
                return mav.position_target_local_ned_encode(t_ms, M.MAV_FRAME_LOCAL_NED, 0xFFF, *([0.0] * 11))
            f = [float(v) if math.isfinite(v) else 0.0 for v in (*t.pos_ned, *t.vel_ned)]
            return mav.position_target_local_ned_encode(t_ms, M.MAV_FRAME_LOCAL_NED, t.mask, *f, 0.0, 0.0, 0.0,
                                                        t.yaw_rad if math.isfinite(t.yaw_rad) else 0.0,
                                                        t.yaw_rate_rps if math.isfinite(t.yaw_rate_rps) else 0.0)
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, 0, 0,
                                                list(b"doorstep"), [0] * 8, [0] * 8, 0x26AC, 0x0011,
                                                0xD0025E00 + self.sysid, [0] * 18)
        return None
