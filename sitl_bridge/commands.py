"""COMMAND_LONG / COMMAND_INT: arm and disarm, take-off, land, return, hold, mode changes, reposition,
calibrations (``sitl_bridge.calibration``), the gripper (``sitl_bridge.gripper``), and requests for
messages and streams; every command is answered with a COMMAND_ACK (MAV_RESULT), but DO_GRIPPER on a
vehicle without a gripper, which PX4 leaves unanswered."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.calibration import Calibration
from sitl_bridge.gripper import Gripper
from sitl_bridge.manual_control import manual_fresh
from sitl_bridge.mission_protocol import set_current_item
from sitl_bridge.modes import MANUAL_CONTROL_MODES, NO_POSITION_MODES, FlightModes
from sitl_bridge.offboard import offboard_fresh
from sitl_bridge.px4 import FORCE_MAGIC, FlightMode, GeofenceAction, LandedState, MainMode, custom_mode
from sitl_bridge.telemetry import REQUESTABLE, STREAMABLE, Telemetry
from sitl_bridge.vehicle import Vehicle

M = mavlink
TAKEOFF_ALT_MIN_M = 0.5
TAKEOFF_ALT_MAX_M = 1000.0
"""Take-off altitudes above home that are accepted, m."""
ATTITUDE_MODES = (FlightMode.MANUAL, FlightMode.STABILIZED)
"""Stick-to-attitude modes: this autopilot flies velocity setpoints, so they are DENIED."""


KNOWN_COMMANDS = (
    M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_SET_MESSAGE_INTERVAL,
    M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_ORBIT, M.MAV_CMD_INJECT_FAILURE,
    M.MAV_CMD_PREFLIGHT_CALIBRATION, M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_DO_FLIGHTTERMINATION,
    M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_DO_GRIPPER)
"""The commands this autopilot acts on (DO_GRIPPER only with a gripper, else unanswered, as PX4); any other is
answered UNSUPPORTED."""


class Commands:
    """The command handler of ``vehicle``: changes go through ``modes``, requested messages come from ``telemetry``."""

    def __init__(self, vehicle: Vehicle, modes: FlightModes, telemetry: Telemetry, calibration: Calibration,
                 gripper: Gripper):
        self.vehicle = vehicle
        self.modes = modes
        self.telemetry = telemetry
        self.calibration = calibration
        self.gripper = gripper

    def handlers(self) -> dict:
        return {"COMMAND_LONG": self.on_command_long, "COMMAND_INT": self.on_command_int}

    def on_command_long(self, msg, link) -> None:
        self._command(msg, link, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7),
                      is_int=False)

    def on_command_int(self, msg, link) -> None:
        self._command(msg, link, (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z), is_int=True)

    def _command(self, msg, link, p, is_int: bool) -> None:
        self.vehicle.commands_received += 1
        cmd, progress = msg.command, 0
        try:
            if cmd == M.MAV_CMD_DO_GRIPPER:  # the payload deliverer's, answered later too, or never
                result, progress = self.gripper.command(p, link, msg.get_srcSystem(), msg.get_srcComponent())
            else:
                result = self.run(cmd, p, link, is_int)
        except (ValueError, OverflowError, TypeError):
            result = M.MAV_RESULT_DENIED
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if result is not None:
            self.vehicle.send(link, link.mav.command_ack_encode(cmd, result, progress, 0, *source))
        if self.vehicle.flight_log is not None:  # as PX4's vehicle_command: COMMAND_INT's x, y in degrees
            logged = (*p[:4], p[4] / 1e7, p[5] / 1e7, p[6]) if is_int else p
            self.vehicle.flight_log.command(cmd, logged, source, (msg.target_system, msg.target_component),
                                            getattr(msg, "confirmation", 0), result, progress)

    def run(self, cmd: int, p, link, is_int: bool) -> int:
        """Command ``cmd`` with its seven parameters ``p`` (x, y integers in 1e-7 deg if ``is_int``) -> MAV_RESULT."""
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self.arm_disarm(p[0], p[1])
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return self.takeoff(p[6])
        if cmd == M.MAV_CMD_NAV_LAND:
            return self.mode_request(FlightMode.LAND)
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self.mode_request(FlightMode.RETURN)
        if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            return self.mode_request(FlightMode.HOLD)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            return self._set_mode_command(p)
        if cmd == M.MAV_CMD_DO_REPOSITION:
            return self.reposition(p, is_int)
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.set_message_interval(p, link)
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            return self.message_interval(int(p[0] + 0.5), link)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE and int(p[0] + 0.5) == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            return self.message_interval(int(p[1] + 0.5), link)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            return self.request_message(int(p[0]), link)
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self.request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, link)
        if cmd == M.MAV_CMD_GET_HOME_POSITION:
            return self.request_message(M.MAVLINK_MSG_ID_HOME_POSITION, link)
        if cmd == M.MAV_CMD_MISSION_START:
            return self.mission_start(p[0])
        if cmd == M.MAV_CMD_DO_ORBIT:
            result, switch = self.modes.orbit.command(p, is_int)
            return self.mode_request(FlightMode.ORBIT) if switch else result
        if cmd == M.MAV_CMD_INJECT_FAILURE:
            return self.vehicle.failures.command(p)
        if cmd == M.MAV_CMD_PREFLIGHT_CALIBRATION:
            return self.calibration.command(p)
        if cmd == M.MAV_CMD_DO_SET_HOME:
            return self.set_home(p, is_int)
        if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            return self.terminate(p[0])
        if cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            return M.MAV_RESULT_ACCEPTED if set_current_item(self.vehicle, int(p[0])) else M.MAV_RESULT_DENIED
        return M.MAV_RESULT_UNSUPPORTED

    def mission_start(self, first_item: float) -> int:
        """MAV_CMD_MISSION_START: mission mode from item ``first_item`` (the current one if not a valid index)."""
        v = self.vehicle
        if math.isfinite(first_item) and 0 <= first_item < len(v.plan):
            set_current_item(v, int(first_item))
        return self.mode_request(FlightMode.MISSION)

    def _set_mode_command(self, p) -> int:
        """MAV_CMD_DO_SET_MODE: base mode (custom mode flag required), PX4 main mode, sub mode."""
        if not math.isfinite(p[1]) or not math.isfinite(p[2]):
            return M.MAV_RESULT_DENIED
        if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_UNSUPPORTED
        return self.mode_request(custom_mode(int(p[1]), int(p[2]) if int(p[1]) == MainMode.AUTO else 0))

    @staticmethod
    def set_message_interval(p, link) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on the link it came in on, as PX4's receiver answers it: FAILED for
        HEARTBEAT, a message with no stream here, or a non-zero param 3, 4 or 7 (PX4 supports none of them);
        an interval under the tick runs at the tick (``UdpLink.set_interval``)."""
        msg_id = int(p[0] + 0.5)
        if msg_id not in STREAMABLE or any(math.isfinite(x) and int(x + 0.5) != 0 for x in (p[2], p[3], p[6])):
            return M.MAV_RESULT_FAILED
        return link.set_interval(msg_id, p[1])

    def message_interval(self, msg_id: int, link) -> int:
        """MAV_CMD_GET_MESSAGE_INTERVAL, or REQUEST_MESSAGE of MESSAGE_INTERVAL: the interval ``msg_id``
        streams at on this link (-1 if it does not), as PX4 answers it."""
        if not 0 <= msg_id <= 0xFFFF:
            return M.MAV_RESULT_DENIED
        self.vehicle.send(link, link.mav.message_interval_encode(msg_id, link.interval_us(msg_id)))
        return M.MAV_RESULT_ACCEPTED

    def request_message(self, msg_id: int, link) -> int:
        if msg_id not in REQUESTABLE:
            return M.MAV_RESULT_UNSUPPORTED
        message = self.telemetry.build(msg_id, link.mav)
        if message is None:
            return M.MAV_RESULT_FAILED
        self.vehicle.send(link, message)
        return M.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ arming
    def arm_disarm(self, arm: float, force: float) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM: ``arm`` 1 arms, 0 disarms; ``force`` FORCE_MAGIC skips the checks."""
        forced = int(force) == FORCE_MAGIC if math.isfinite(force) else False
        if arm == 1.0:
            return self._arm(forced)
        if arm == 0.0:
            return self._disarm(forced)
        return M.MAV_RESULT_DENIED

    def _arm(self, forced: bool) -> int:
        v = self.vehicle
        if v.armed:
            return M.MAV_RESULT_ACCEPTED
        failure = None if forced else self.modes.prearm_failure()
        if failure:
            v.statustext(M.MAV_SEVERITY_CRITICAL, f"Arming denied: {failure}")
            return M.MAV_RESULT_DENIED
        v.armed, v.armed_us = True, v.now_us
        v.attitude_vel_sp = v.manual_vel_sp = v.manual_tick_us = None
        if not v.manual_home:  # PX4 sets home at arming, unless a client set it (DO_SET_HOME with coordinates)
            v.home_ned, v.home_yaw = v.pos.copy(), v.yaw
        v.hold_pos, v.hold_yaw = v.pos.copy(), v.yaw
        v.last_safe_pos = v.pos.copy()
        v.touchdown_us = None
        v.statustext(M.MAV_SEVERITY_INFO, "Armed by external command")
        return M.MAV_RESULT_ACCEPTED

    def _disarm(self, forced: bool) -> int:
        v = self.vehicle
        if not v.armed:
            return M.MAV_RESULT_ACCEPTED
        if v.landed != LandedState.ON_GROUND and not forced:
            v.statustext(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return M.MAV_RESULT_DENIED
        self.modes.disarm("Disarmed by external command")
        return M.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ home and termination
    def set_home(self, p, is_int: bool) -> int:
        """MAV_CMD_DO_SET_HOME as PX4's commander takes it: param 1 > 0.5, home where the vehicle is; else home at
        latitude p[4], longitude p[5] (1e-7 degrees in COMMAND_INT), altitude AMSL p[6], heading p[3] degrees (kept
        if NaN, where PX4 stores NaN), DENIED unless all three are finite and on the globe. Where the vehicle is
        needs a position (TEMPORARILY_REJECTED without). The new home is announced (HOME_POSITION); one set by
        coordinates is kept through arming (PX4's manual home), one set where the vehicle is is not."""
        v = self.vehicle
        if p[0] > 0.5:
            if not v.failures.global_position_valid:
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            v.home_ned, v.home_yaw, v.manual_home = v.pos.copy(), v.yaw, False
        else:
            lat, lon, alt = (p[4] * 1e-7, p[5] * 1e-7, p[6]) if is_int else (p[4], p[5], p[6])
            if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
                return M.MAV_RESULT_DENIED
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):  # stricter than PX4, which projects whatever it gets
                return M.MAV_RESULT_DENIED
            north, east = v.projection.project(lat, lon)  # the local frame's reference is always set here
            v.home_ned = np.array([north, east, v.origin_alt_amsl_m - alt])
            if math.isfinite(p[3]):
                v.home_yaw = math.radians(p[3]) % (2 * math.pi)
            v.manual_home = True
        v.announce(M.MAVLINK_MSG_ID_HOME_POSITION)
        return M.MAV_RESULT_ACCEPTED

    def terminate(self, param1: float) -> int:
        """MAV_CMD_DO_FLIGHTTERMINATION as PX4's commander takes it: param 1 > 0.5 on an armed vehicle terminates
        the flight (motors off: it falls; HEARTBEAT's system status FLIGHT_TERMINATION; no mode is accepted
        again); DENIED otherwise."""
        v = self.vehicle
        if not param1 > 0.5 or not v.armed:
            return M.MAV_RESULT_DENIED
        self.modes.crash("Flight termination commanded")
        v.terminated = True
        return M.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ navigation
    def takeoff(self, alt_amsl_m: float) -> int:
        """Take off to ``alt_amsl_m`` (NaN: MIS_TAKEOFF_ALT above home)."""
        v = self.vehicle
        if not v.armed or v.crashed:
            v.statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return M.MAV_RESULT_DENIED
        if not v.failures.global_position_valid:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        alt_rel = v.params["MIS_TAKEOFF_ALT"]
        if math.isfinite(alt_amsl_m):
            home_amsl = v.origin_alt_amsl_m - v.home_ned[2]
            alt_rel = alt_amsl_m - home_amsl
        if not TAKEOFF_ALT_MIN_M <= alt_rel <= TAKEOFF_ALT_MAX_M:
            return M.MAV_RESULT_DENIED
        v.takeoff_z = v.home_ned[2] - alt_rel
        v.hold_pos, v.hold_yaw = v.pos.copy(), v.yaw
        v.failsafe_at_us = None
        v.mode = int(FlightMode.TAKEOFF)
        return M.MAV_RESULT_ACCEPTED

    def reposition(self, p, is_int: bool) -> int:
        """MAV_CMD_DO_REPOSITION: hold at latitude p[4], longitude p[5] (each kept if NaN or both 0), altitude
        AMSL p[6] (kept if NaN), heading p[3] in radians (kept if NaN): PX4 takes param 4 as radians, not the
        degrees MAVLink's spec says, and MAVSDK's goto_location sends radians.

        A target outside the geofence (its zones, GF_MAX_HOR_DIST, GF_MAX_VER_DIST) while GF_ACTION acts on a
        breach is not flown to: the vehicle holds where it is, "Reposition is outside geofence", and the command
        is still ACCEPTED, as PX4's navigator (``geofence_allows_position``) and commander answer it."""
        v = self.vehicle
        if not v.armed or v.crashed or v.landed == LandedState.ON_GROUND:
            return M.MAV_RESULT_DENIED
        if not v.failures.global_position_valid:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        lat, lon, alt = p[4], p[5], p[6]
        target = v.pos.copy()
        if is_int:
            lat, lon = lat * 1e-7, lon * 1e-7
        if math.isfinite(lat) and math.isfinite(lon) and (lat != 0.0 or lon != 0.0):
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return M.MAV_RESULT_DENIED
            target[0], target[1] = v.projection.project(lat, lon)
        if math.isfinite(alt):
            target[2] = v.origin_alt_amsl_m - alt
        self.modes.set_mode(FlightMode.HOLD)
        if not self.fence_allows(target):
            v.statustext(M.MAV_SEVERITY_CRITICAL, "Reposition is outside geofence")
            v.hold_pos = v.pos.copy()
            return M.MAV_RESULT_ACCEPTED
        v.hold_pos = target
        if math.isfinite(p[3]):
            v.hold_yaw = float(p[3])  # param 4: the heading, radians as PX4's navigator reads it (MAVSDK sends it so)
        return M.MAV_RESULT_ACCEPTED

    def fence_allows(self, target_ned: np.ndarray) -> bool:
        """Whether a commanded target (local NED) may be flown to: inside the geofence, or the fence's action
        is none or a warning (PX4's ``Navigator::geofence_allows_position``)."""
        v = self.vehicle
        if not GeofenceAction.acts(v.params["GF_ACTION"]) or not v.geofence.active:
            return True
        return v.geofence.contains(target_ned, v.home_ned)

    def mode_request(self, mode: int) -> int:
        """A mode change asked for by a client: accepted where PX4 would switch (without RC); none after a flight
        termination."""
        v = self.vehicle
        if v.crashed:
            v.statustext(M.MAV_SEVERITY_CRITICAL, "Switching denied: flight terminated")
            return M.MAV_RESULT_DENIED
        if mode not in NO_POSITION_MODES and not v.failures.global_position_valid:
            v.statustext(M.MAV_SEVERITY_CRITICAL, "Switching denied: no global position")
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if mode == FlightMode.OFFBOARD:
            if not offboard_fresh(v):
                return M.MAV_RESULT_TEMPORARILY_REJECTED
        elif mode == FlightMode.TAKEOFF:
            return self.takeoff(math.nan)
        elif mode in (FlightMode.LAND, FlightMode.RETURN, FlightMode.HOLD, FlightMode.ORBIT, FlightMode.FOLLOW_TARGET):
            pass
        elif mode in MANUAL_CONTROL_MODES:
            if not manual_fresh(v):  # PX4: "No manual control input", the switch TEMPORARILY_REJECTED
                v.statustext(M.MAV_SEVERITY_CRITICAL, "Switching denied: no manual control input")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
        elif mode in ATTITUDE_MODES:
            v.statustext(M.MAV_SEVERITY_CRITICAL, "Switching denied: attitude modes are not emulated")
            return M.MAV_RESULT_DENIED
        elif mode == FlightMode.MISSION:
            if not v.plan:
                v.statustext(M.MAV_SEVERITY_CRITICAL, "Switching denied: no mission")
                return M.MAV_RESULT_DENIED
            if v.plan_complete:
                set_current_item(v, 0)  # a finished mission starts over
        else:
            return M.MAV_RESULT_UNSUPPORTED
        v.failsafe_at_us = None
        self.modes.set_mode(mode)
        return M.MAV_RESULT_ACCEPTED
