"""The Flight: one delivery flown through a link, phase by phase -- connect and check, the fence, take-off (or,
in the air already, the cruise altitude where it is), offboard, the agent's loop on the vehicle's clock (with
the GNSS hold), and the safe end: landing over the delivery point, the gripper drop, or hold then land."""

from __future__ import annotations

import json
import math
import time

import numpy as np
from pymavlink.dialects.v20 import common as M

from agent.checkpoint import ModelMeta
from agent.flight.config import FlightResult, FlyConfig
from agent.flight.geometry import fence_margin_m, way_down
from agent.flight.link import mavlink_setpoint, origin_offset_ned, speed_limits, upload_fence
from agent.flight.pilot import Pilot
from agent.vehicle_link import CommandRefused, DepthCamera, LinkError, VehicleLink
from agent.virtual_camera import VirtualCamera
from sim.geodesy import MapProjection
from sim.mission import Mission
from sim.task import compile_kernels
from sitl_bridge.px4 import VELOCITY_XY_Z_YAW_RATE_MASK, FlightMode, mode_name

CRASHED_STATES = (M.MAV_STATE_EMERGENCY, M.MAV_STATE_FLIGHT_TERMINATION)
"""HEARTBEAT system_status of a vehicle that crashed or was terminated (the bridge's and PX4's)."""
DROP_HEIGHT_M = 2.0
"""A gripper drop releases the parcel this high above the ground (home's altitude), metres: low enough to drop
a parcel, high enough above an address's clear 1.5 m column that the drone's 0.4 m never touches the ground."""
GNSS_LOSS_LIMIT_S = 4.0
"""While the autopilot reports no 3D fix (GPS_RAW_INT) its position is unusable (it holds what it last knew): the
agent makes no decision and holds the vehicle where it is (zero velocity at the cruise altitude), and goes on
when the fix returns. A fix lost for this long, of vehicle time, ends the flight: the vehicle lands where it
is. PX4 itself dead reckons for EKF2_NOAID_TOUT (5 s) and then descends without a position: landing short of
it, in hold, is the gentler of the two. (A street's outages last 2-8 s.)"""
GNSS_SETTLE_SIGMAS = 3.0
"""With a GNSS that reports its accuracy (GPS_RAW_INT h_acc, v_acc), a hold counts as reached within this many
times it (metres, and metres per second of speed): the position it holds jumps with every fix."""
GRIPPER_TIMEOUT_S = 30.0
"""Wall seconds a release may stay IN_PROGRESS (PX4's PD_GRIPPER_TO is 3 s of vehicle time by default)."""
DEPART_TOLERANCE_M = 0.3
"""A departure (``Flight.depart_ne``) has arrived within this, horizontally, metres."""
FENCE_NEAR_M = 5.0
"""An autopilot that leaves offboard for hold, return or land with the vehicle this close to the mission's
fence (or beyond it) is taken to act on its geofence (PX4's GF_ACTION), not on a failsafe: a predicted
breach holds the vehicle short of the line, and braking from 5 m/s takes about 4 m."""
FENCE_ACTIONS = (FlightMode.HOLD, FlightMode.RETURN, FlightMode.LAND)
TRAFFIC_HOLD_LIMIT_STEPS = 90
"""A flight holds for traffic (``Flight.traffic``) this many steps in a row at most; then the agent flies on (its
camera sees the other vehicle as any obstacle)."""
TRAFFIC_ALT_TOLERANCE_M = 0.3
"""After a hold for traffic, the agent decides again once within this of the cruise altitude, metres."""


def battery_reading(sys_status) -> dict:
    """A SYS_STATUS's battery: ``remaining_pct`` and ``voltage_v``, each None where the autopilot sends "unknown"
    (-1 and UINT16_MAX)."""
    pct, mv = sys_status.battery_remaining, sys_status.voltage_battery
    return {"remaining_pct": None if pct < 0 else int(pct), "voltage_v": None if mv == 65535 else mv / 1000.0}


class FlightEnded(Exception):
    def __init__(self, outcome: str, reason: str):
        super().__init__(reason)
        self.outcome, self.reason = outcome, reason


class Flight:
    """One delivery flight of ``net`` on ``mission`` through ``link`` and ``camera``."""

    def __init__(self, mission: Mission, net, meta: ModelMeta, link: VehicleLink, camera: DepthCamera | VirtualCamera,
                 config: FlyConfig = FlyConfig(), log=print, flight_log=None,
                 depart_ne: tuple[float, float] | None = None, world=None, traffic=None):
        """``depart_ne``: a point (north, east, mission frame) to fly to at the cruise altitude after the take-off,
        by DO_REPOSITION, before the agent takes control: the end of a known-clear way out of a tight spot, such
        as an address's approach from its street (``Address.street_ne``) for a vehicle leaving a delivery.
        ``world``: the mission's world (``sim.world_loader.load_mission_world``), to choose the way down at the end
        (``way_down``); without it the vehicle flies over the point and lands there. ``traffic``: a fleet's
        separation, asked at each of the agent's decisions, ``traffic(pos_ned)`` -> None (decide) or the altitude
        above home to hold at, deciding nothing, while another vehicle passes; ``traffic(None)`` when the agent's
        loop ends (the vehicle can no longer give way)."""
        self.traffic = traffic
        self.traffic_held = 0
        """Consecutive steps held for traffic (``TRAFFIC_HOLD_LIMIT_STEPS``)."""
        self.m, self.net, self.meta = mission, net, meta
        self.depart_ne, self.world = depart_ne, world
        self.link, self.camera, self.cfg, self.log = link, camera, config, log
        self.flight_log = flight_log
        self.projection = MapProjection(mission.home.lat_deg, mission.home.lon_deg)
        self.pilot: Pilot | None = None
        self.offset_ned = np.zeros(3)  # mission frame = autopilot local frame + offset
        self.result = FlightResult("error", "not flown")
        self.event: tuple[str, str] | None = None
        self.in_offboard = False
        self.t0_ms: int | None = None
        self.setpoint: tuple | None = None  # (mask, z, vel, yaw rate); None: frames are answered "hold where you are"
        self.gnss_accuracy_m = (0.0, 0.0)
        """(horizontal, vertical) accuracy the autopilot's GNSS reports (GPS_RAW_INT h_acc, v_acc; 0: unknown)."""
        self.no_fix_since_us: int | None = None
        self.action, self.setpoint_log = None, None
        compile_kernels()  # before the link: a lockstepped bridge would wait on us (and give up) meanwhile
        link.on_message = self._on_message
        link.on_statustext = lambda severity, text: self.log(f"autopilot: {text}")  # logged, never decided on
        link.attach_camera(camera, self._answer)

    # ------------------------------------------------------------------ telemetry watch
    def mission_pos(self, local) -> np.ndarray:
        return np.array([local.x, local.y, local.z], dtype=np.float64) + self.offset_ned

    def _on_message(self, msg) -> None:
        """Decisions from standard MAVLink only: positions (the task's own checks), SYS_STATUS, HEARTBEAT (armed,
        mode). STATUSTEXT is logged (``on_statustext``), never read for a decision: its wording is the autopilot's."""
        t = msg.get_type()
        if t == "GPS_RAW_INT":
            self._gnss(msg)
        if t == "SYS_STATUS":
            reading = battery_reading(msg)
            start = (self.result.battery or {}).get("start")
            known = start is not None and start["voltage_v"] is not None
            self.result.battery = {"start": start if known else reading, "end": reading}
        if t == "LOCAL_POSITION_NED" and self.in_offboard:
            pos = self.mission_pos(msg)
            self.result.path_ned.append(pos.tolist())
            if self.event is None:
                self.event = self._check(pos)
            if self.flight_log:
                self._log_position(msg, pos)
        elif t == "SYS_STATUS" and self.in_offboard and self.event is None:
            fence = M.MAV_SYS_STATUS_GEOFENCE
            if msg.onboard_control_sensors_present & fence and not msg.onboard_control_sensors_health & fence:
                self.event = ("geofence", "the autopilot reports its geofence breached (SYS_STATUS)")
        elif t == "HEARTBEAT" and self.in_offboard and self.event is None and msg.get_srcComponent() == 1:
            if not msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                self.event = ("collision", "the vehicle disarmed in flight")
            elif msg.custom_mode != FlightMode.OFFBOARD:
                self.event = self._left_offboard(msg.custom_mode)

    def _gnss(self, msg) -> None:
        """GPS_RAW_INT: its accuracy (for the settle checks), and in offboard a fix lost for ``GNSS_LOSS_LIMIT_S``."""
        if msg.fix_type >= M.GPS_FIX_TYPE_3D_FIX:
            self.no_fix_since_us = None
            self.gnss_accuracy_m = (getattr(msg, "h_acc", 0) / 1000.0, getattr(msg, "v_acc", 0) / 1000.0)
            return
        if self.no_fix_since_us is None:
            self.no_fix_since_us = msg.time_usec
        lost_s = (msg.time_usec - self.no_fix_since_us) / 1e6
        if self.in_offboard and self.event is None and lost_s >= GNSS_LOSS_LIMIT_S:
            self.event = ("failsafe", f"no GNSS fix for {lost_s:.1f} s (GPS_RAW_INT fix type {msg.fix_type}): the "
                                      f"position is unusable, landing where it is")

    def _tolerances(self) -> tuple[float, float, float]:
        """(horizontal m, vertical m, speed m/s) within which a hold counts as reached: the configured ones, widened
        to ``GNSS_SETTLE_SIGMAS`` times the GNSS accuracy the autopilot reports."""
        h, v = self.gnss_accuracy_m
        k = GNSS_SETTLE_SIGMAS
        return (max(DEPART_TOLERANCE_M, k * h), max(self.cfg.settle_alt_m, k * v),
                max(self.cfg.settle_speed_mps, k * h))

    def _left_offboard(self, mode: int) -> tuple[str, str]:
        """The autopilot took the vehicle out of offboard: its geofence, if it is at the fence, else a failsafe."""
        where = ""
        local = self.link.telemetry.local
        if local is not None:
            margin = fence_margin_m(self.m.geofence, self.mission_pos(local))
            if mode in FENCE_ACTIONS and margin < FENCE_NEAR_M:
                return ("geofence", f"the autopilot switched to {mode_name(mode)} {abs(margin):.1f} m "
                                    f"{'inside' if margin >= 0 else 'outside'} the fence")
            where = f", {margin:.1f} m inside the fence"
        return ("failsafe", f"the autopilot left offboard for {mode_name(mode)}{where}")

    def _check(self, pos: np.ndarray):
        """The task's terminal events (the judge's), on every position the autopilot reports."""
        outcome = self.pilot.event_at(pos)
        if outcome == "success":
            return ("success", "reached the destination")
        if outcome == "geofence":
            return ("geofence", f"left the mission's fence at ({pos[0]:.1f}, {pos[1]:.1f}, alt {-pos[2]:.1f})")
        return None

    def _log_position(self, msg, pos: np.ndarray) -> None:
        tel = self.link.telemetry
        self.flight_log.write(json.dumps({
            "time_boot_ms": msg.time_boot_ms, "pos_ned": [round(v, 4) for v in pos],
            "vel_ned": [round(msg.vx, 4), round(msg.vy, 4), round(msg.vz, 4)],
            "yaw_rad": round(tel.attitude.yaw, 5) if tel.attitude else None,
            "mode": mode_name(tel.mode), "action": self.action, "setpoint": self.setpoint_log}) + "\n")

    # ------------------------------------------------------------------ the flight
    def run(self) -> FlightResult:
        wall0 = time.monotonic()
        try:
            self._fly()
        except FlightEnded as e:
            self.result.outcome, self.result.reason = e.outcome, e.reason
        except CommandRefused as e:
            self.result.outcome, self.result.reason = "error", str(e)
        except LinkError as e:
            self.result.outcome, self.result.reason = "error", str(e)
        except KeyboardInterrupt:
            self.result.outcome, self.result.reason = "interrupted", "Ctrl-C"
        finally:
            self.in_offboard = False
            if self.traffic is not None:
                self.traffic(None)  # the agent's loop is over: from here the vehicle cannot give way
            if self.pilot is not None:
                self.result.episode_return = self.pilot.episode_return
                if self.pilot.prevention is not None:
                    self.result.refused = self.pilot.refused
                if self.pilot.navigator is not None:
                    self.result.navigated = self.pilot.navigated
            self._safe_end()
            self.result.resends = self.link.resends
            self.result.wall_s = time.monotonic() - wall0
            p = np.asarray(self.result.path_ned)
            if len(p) > 1:
                self.result.path_length_m = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        return self.result

    def _fly(self) -> None:
        self._connect()  # 1. connect and wait for health; the autopilot's frame and speed limits
        self._upload_fence()  # 2. the geo-fence: upload, read back
        self._climb()  # 3. arm and take off to the cruise altitude (or, in the air already, go to it)
        if self.depart_ne is not None:
            self.log(f"departing to ({self.depart_ne[0]:.1f}, {self.depart_ne[1]:.1f}) before the agent takes control")
            self._hold_over(self.depart_ne, "the departure to its point")
        self._engage()  # 4. first setpoint (a hover), then offboard
        self._agent_loop()  # 5. the agent's loop, on the vehicle's clock

    def _connect(self) -> None:
        """Connect and wait for health; the autopilot's frame (``offset_ned``) and the Pilot, decoding within the
        autopilot's speed limits."""
        link, m, cfg = self.link, self.m, self.cfg
        link.wait_autopilot(cfg.connect_timeout_s)
        self.log(f"connected to system {link.target_system} on {link.url}")
        link.wait_health(cfg.connect_timeout_s)
        self.offset_ned = origin_offset_ned(link, self.projection, m.home.alt_m)
        self.camera.align(self.offset_ned)
        self.pilot = Pilot(m, self.net, self.meta.task, speed_limits(link, self.log), prevention=self.cfg.prevention,
                           navigation=self.cfg.navigation)

    def _upload_fence(self) -> None:
        """The geo-fence: upload, read back; and what the agent flies with (the shield, the navigator)."""
        cfg = self.cfg
        vertices = upload_fence(self.link, self.projection, self.m.geofence)
        self.log(f"geo-fence uploaded and verified ({vertices} vertices)")
        if cfg.prevention is not None:
            self.log(f"collision prevention on: no forward step with an obstacle within {cfg.prevention.clear_m:g} m "
                     f"ahead")
        if cfg.navigation is not None:
            self.log(f"navigation on: waypoints round what the camera has seen after {cfg.navigation.patience_steps} "
                     f"decisions without progress")

    def _climb(self) -> None:
        """Arm and take off to the cruise altitude (or, in the air already, go to it where it is); wait until the
        vehicle holds still."""
        link, m, cfg = self.link, self.m, self.cfg
        if self._airborne():
            here = self.mission_pos(link.telemetry.local)
            self.log(f"in the air already: to {m.cruise_alt_m:g} m where it is")
            self._hold_over((here[0], here[1]), "the cruise altitude where the vehicle is")
            return
        if self.no_fix_since_us is not None:  # the autopilot refuses to arm without a fix (PX4 does): let it pass
            self.log("waiting for a GNSS fix to arm")
            link.until(lambda: self.no_fix_since_us is None, cfg.connect_timeout_s, "a GNSS fix to arm")
        link.arm()
        link.takeoff(m.home.alt_m + m.cruise_alt_m)
        self.log(f"taking off to {m.cruise_alt_m:g} m")
        z_cruise = -m.cruise_alt_m - self.offset_ned[2]  # in the autopilot's local frame
        link.until(lambda: self._holding_at(z_cruise), cfg.takeoff_timeout_s, "take-off to the cruise altitude")

    def _engage(self) -> None:
        """A first setpoint (a hover), then offboard: the agent has control."""
        link = self.link
        self.setpoint = mavlink_setpoint(self.pilot.engage(link.telemetry.attitude.yaw), self.offset_ned[2])
        self._send(0)  # not an answer to a frame (stamped 0): the answer follows the mode switch
        link.set_mode(FlightMode.OFFBOARD)
        self.in_offboard = True
        self.log("offboard: the agent has control")

    def _airborne(self) -> bool:
        """Armed and in the air (EXTENDED_SYS_STATE's landed state), as after a gripper drop."""
        tel = self.link.telemetry
        return (tel.heartbeat is not None and tel.armed and tel.local is not None and tel.ext_state is not None
                and tel.ext_state.landed_state == M.MAV_LANDED_STATE_IN_AIR)

    def _hold_over(self, ne, what: str, alt_m: float | None = None) -> None:
        """Fly to ``ne`` (north, east, mission frame) at ``alt_m`` above home (default the cruise altitude) by
        DO_REPOSITION (which switches to HOLD there, as on PX4) and wait until the vehicle holds still over it."""
        link, m, cfg = self.link, self.m, self.cfg
        alt_m = m.cruise_alt_m if alt_m is None else alt_m
        lat, lon = self.projection.reproject(*ne)
        link.command(M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan, lat, lon,
                     m.home.alt_m + alt_m)
        target = np.asarray(ne) - self.offset_ned[:2]  # in the autopilot's local frame
        z_target = -alt_m - self.offset_ned[2]
        link.until(lambda: self._holding_at(z_target, target, floor=0.05), cfg.takeoff_timeout_s, what)

    def _holding_at(self, z_local: float, ne_local=None, floor: float = 0.0) -> bool:
        """The vehicle holds still (HOLD) at ``z_local`` (and over ``ne_local``, if given), both in the autopilot's
        local frame, within ``_tolerances`` (each at least ``floor``)."""
        tel = self.link.telemetry
        if tel.mode != FlightMode.HOLD or tel.local is None:
            return False
        v = math.sqrt(tel.local.vx ** 2 + tel.local.vy ** 2 + tel.local.vz ** 2)
        hor_tol, alt_tol, speed_tol = self._tolerances()
        if ne_local is not None and math.hypot(tel.local.x - ne_local[0], tel.local.y - ne_local[1]) >= hor_tol:
            return False
        return abs(tel.local.z - z_local) < max(alt_tol, floor) and v < max(speed_tol, floor)

    def _over_the_point(self) -> None:
        """Before the delivery's landing or drop: over the delivery point, where the line to it is clear
        (``way_down``)."""
        d, local = self.m.destination, self.link.telemetry.local
        way = "point"
        if self.world is not None and local is not None:
            way, clear_m = way_down(self.world, self.mission_pos(local), (d.north_m, d.east_m), self.m.cruise_alt_m)
            if way == "here":
                self.log(f"delivering where it is: the line to the point is not clear (the column down: "
                         f"{clear_m:.1f} m)")
                return
        try:
            self._hold_over((d.north_m, d.east_m), "the vehicle over the delivery point")
        except (CommandRefused, LinkError) as e:
            self.log(f"delivering where it is: {e}")

    def _gripper_drop(self) -> None:
        """Down to ``DROP_HEIGHT_M`` where the vehicle holds, release the parcel (DO_GRIPPER, waiting through its
        IN_PROGRESS for the final answer), and back up to the cruise altitude, holding there. A release refused
        or unanswered is kept in ``drop_error``; the vehicle climbs back all the same."""
        link, d = self.link, self.m.destination
        here = self.mission_pos(link.telemetry.local)
        try:
            self._hold_over((here[0], here[1]), "the vehicle low over the delivery point", DROP_HEIGHT_M)
            link.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_RELEASE, progress_timeout_s=GRIPPER_TIMEOUT_S)
            at = self.mission_pos(link.telemetry.local)
            self.result.dropped = True
            self.result.drop_miss_m = round(math.hypot(at[0] - d.north_m, at[1] - d.east_m), 3)
            self.log(f"parcel released {self.result.drop_miss_m:.2f} m from the point, {-at[2]:.1f} m up")
        except (CommandRefused, LinkError) as e:
            self.result.drop_error = str(e)
            self.log(f"the gripper did not release: {e}")
        self._hold_over((here[0], here[1]), "the climb back to the cruise altitude")

    def _send(self, time_boot_ms: int) -> None:
        mask, z, vel, yaw_rate = self.setpoint
        self.link.send_setpoint(mask, z, vel, yaw_rate, time_boot_ms)

    def _answer(self, frames) -> None:
        """Answer every frame with the setpoint in force (before offboard: hold where it is)."""
        for frame in frames:
            if self.setpoint is None:
                local = self.link.telemetry.local
                z = local.z if local is not None else 0.0
                self.link.send_setpoint(VELOCITY_XY_Z_YAW_RATE_MASK, z, np.zeros(3), 0.0, frame.time_boot_us // 1000)
            else:
                self._send(frame.time_boot_us // 1000)

    def _agent_loop(self) -> None:
        link, cam, m, cfg = self.link, self.camera, self.m, self.cfg
        step_ms = int(round(m.step_s * 1000))
        next_ms = None
        start_ms = link.telemetry.local.time_boot_ms  # frames from before offboard are only answered
        cam.last_frame_wall = time.monotonic()
        while True:
            link.wait(0.05)  # answers the frames acted on below
            now = time.monotonic()
            if now - link.telemetry.last_rx_wall > cfg.telemetry_timeout_s:
                raise FlightEnded("error", f"no telemetry for {cfg.telemetry_timeout_s:g} s")
            if now - cam.last_frame_wall > cfg.camera_timeout_s:
                raise FlightEnded("error", f"no depth frame for {cfg.camera_timeout_s:g} s")
            for frame in link.pending:
                t_ms = frame.time_boot_us // 1000
                if frame.collided and self.event is None:
                    self.event = ("collision", self.camera.collision_reason)
                if self.event is not None:
                    self._finish()
                if next_ms is None and t_ms >= start_ms:
                    next_ms = t_ms
                    self.t0_ms = t_ms
                if next_ms is not None and t_ms >= next_ms:
                    tel = link.telemetry  # up to this frame: the bridge holds its clock until we answer
                    pos, yaw = self.mission_pos(tel.local), float(tel.attitude.yaw)
                    if self._held_for_traffic(pos):
                        next_ms += step_ms  # a step given to another vehicle: not the agent's, not timed
                        continue
                    if self.pilot.step_ended(pos):
                        raise FlightEnded("timeout", f"time limit of {m.time_limit_steps} steps")
                    if self.no_fix_since_us is None:
                        self._decide(frame, pos, yaw, t_ms)
                    else:
                        self._hold_without_fix()
                    next_ms += step_ms

    def _held_for_traffic(self, pos: np.ndarray) -> bool:
        """Whether this step holds for traffic (``traffic``): at the altitude it gives, or, after a hold, back down to
        the cruise altitude before the agent decides again (it was trained there); at most
        ``TRAFFIC_HOLD_LIMIT_STEPS`` in a row, then the agent goes on (said once)."""
        if self.traffic is None or self.no_fix_since_us is not None:
            return False
        alt_m = self.traffic(pos)
        if alt_m is None and self.traffic_held and abs(-pos[2] - self.m.cruise_alt_m) > TRAFFIC_ALT_TOLERANCE_M:
            alt_m = self.m.cruise_alt_m  # released: down to the cruise altitude first
        if alt_m is None:
            self.traffic_held = 0
            return False
        if self.traffic_held >= TRAFFIC_HOLD_LIMIT_STEPS:
            if self.traffic_held == TRAFFIC_HOLD_LIMIT_STEPS:
                self.log(f"held {TRAFFIC_HOLD_LIMIT_STEPS} steps for traffic: the agent goes on")
                self.traffic_held += 1
            return False
        if not self.traffic_held:
            self.log(f"holding for traffic at {alt_m:.1f} m")
        self.traffic_held += 1
        self.result.held_for_traffic += 1
        self.setpoint = (VELOCITY_XY_Z_YAW_RATE_MASK, -alt_m - float(self.offset_ned[2]), np.zeros(3), 0.0)
        self.action, self.setpoint_log = None, [0.0, 0.0, 0.0, 0.0]
        return True

    def _hold_without_fix(self) -> None:
        """A step without a GNSS fix (``GNSS_LOSS_LIMIT_S``): no decision; hold where it is, at its altitude (the
        barometer's: it stays good)."""
        local = self.link.telemetry.local
        z = float(local.z) if local is not None else -self.m.cruise_alt_m - float(self.offset_ned[2])
        self.setpoint = (VELOCITY_XY_Z_YAW_RATE_MASK, z, np.zeros(3), 0.0)
        self.action, self.setpoint_log = None, [0.0, 0.0, 0.0, 0.0]
        self.result.held_without_fix += 1

    def _decide(self, frame, pos: np.ndarray, yaw: float, t_ms: int) -> None:
        action, setpoint = self.pilot.decide(frame.depth_m, pos, yaw)
        self.setpoint = mavlink_setpoint(setpoint, self.offset_ned[2])
        self.action = action
        _, _, vel, yaw_rate = self.setpoint
        self.setpoint_log = [round(float(v), 4) for v in vel] + [round(yaw_rate, 5)]
        self.result.steps = self.pilot.steps
        latency_ms = (time.monotonic() - frame.received_s) * 1000.0  # frame in -> setpoint chosen
        decision = {"time_boot_ms": t_ms, "pos_ned": pos.tolist(), "yaw_rad": yaw, "action": action,
                    "latency_ms": round(latency_ms, 3)}
        nav = self.pilot.navigator
        if nav is not None and nav.waypoint_ne is not None:
            decision["waypoint_ne"] = [round(float(v), 3) for v in nav.waypoint_ne]
        self.result.decisions.append(decision)

    def _finish(self) -> None:
        outcome, reason = self.event
        local = self.link.telemetry.local
        self.pilot.finish(outcome, self.mission_pos(local) if local is not None else np.zeros(3))
        if self.t0_ms is not None and local is not None:
            self.result.flight_time_s = (local.time_boot_ms - self.t0_ms) / 1000.0
        raise FlightEnded(outcome, reason)

    def _safe_end(self) -> None:
        """Land (on success over the delivery point itself, by DO_REPOSITION first: the goal radius is larger than
        an address's clearance from its house; hold first otherwise) and wait for the disarm; or, on success with
        the gripper, release the parcel there and hold at the cruise altitude (``_gripper_drop``). A vehicle that
        reports a crash once down (HEARTBEAT's system_status) has not landed: the outcome becomes a collision."""
        link = self.link
        try:
            tel = link.telemetry
            if tel.heartbeat is None or not tel.armed:
                return
            failed = self.result.outcome != "success"
            holding = tel.mode == FlightMode.HOLD
            if (failed or not self.cfg.land) and tel.mode not in (FlightMode.HOLD, FlightMode.LAND):
                try:
                    link.set_mode(FlightMode.HOLD)  # the agent lets go of the vehicle
                    holding = True
                except (CommandRefused, LinkError) as e:
                    self.log(f"hold: {e}")
            if not self.cfg.land:
                return
            if failed and holding and not self.cfg.land_failed and self.result.outcome != "collision":
                self.log("holding where it stopped")
                self.result.holding = True
                return
            if self.result.outcome == "success":  # on the point itself, not anywhere within the goal radius of it
                self._over_the_point()
                if self.cfg.drop == "gripper":
                    self._gripper_drop()
                    self.result.holding = True
                    return
            link.land()
            self.log("landing")
            link.until(lambda: not link.telemetry.armed, self.cfg.takeoff_timeout_s, "landing and disarm")
            if link.telemetry.heartbeat.system_status in CRASHED_STATES:
                self.result.outcome, self.result.reason = "collision", "the vehicle crashed as it landed"
                return
            self.result.landed = True
            if self.result.outcome == "success" and link.telemetry.local is not None:
                pos, d = self.mission_pos(link.telemetry.local), self.m.destination
                self.result.landing_miss_m = round(math.hypot(pos[0] - d.north_m, pos[1] - d.east_m), 3)
        except (CommandRefused, LinkError, KeyboardInterrupt) as e:
            self.log(f"could not land: {e}")
