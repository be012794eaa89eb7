"""Deliver over MAVLink: ``python -m agent.fly --mission missions/D1.yaml``.

With no ``--connect`` it starts an embedded ``sitl_bridge`` (a child process, on free loopback ports,
in lockstep, as fast as it goes unless ``--speed``) and flies against it over real MAVLink UDP; with
``--connect udpin://0.0.0.0:14540`` it flies whatever autopilot talks there -- our bridge or a PX4 --
unchanged. The flight, top to bottom:

1. connect, wait for the autopilot's heartbeat and health;
2. upload the mission's geo-fence and read it back;
3. arm, take off to the cruise altitude, wait until the vehicle holds still;
4. stream a first setpoint, switch to offboard;
5. every agent step (timed by the vehicle's clock: the depth frames' ``time_boot_us``) build the
   observation from the depth frame and telemetry with the environments' own code, pick the action,
   turn it into a velocity (and yaw-rate) setpoint and keep streaming it, answering every frame;
6. at the destination fly over the delivery point itself (DO_REPOSITION), land there (the delivery) and wait
   for the disarm; or, with ``--drop gripper``, descend to ``DROP_HEIGHT_M`` over it, release the parcel with
   MAV_CMD_DO_GRIPPER (as PX4's payload deliverer takes it), climb back and hold there.

A vehicle already in the air when the flight starts (after a gripper drop) skips the arming and take-off:
it climbs or descends to the cruise altitude where it is and flies from there.

Any other end -- fence breach, collision, autopilot failsafe, time limit, lost telemetry or camera,
Ctrl-C, an error -- commands hold then land where possible, reports the reason and exits non-zero.
Ends are told from standard MAVLink (positions, SYS_STATUS, HEARTBEAT) and the depth frames' collision
flag, never from STATUSTEXT. ``--camera virtual`` renders the depth here (``agent.virtual_camera``), for
an autopilot that has no depth stream.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from agent.checkpoint import ModelMeta, atomic_write, load_model
from agent.navigator import Navigation, Navigator, guide, navigation_for
from agent.navigator import add_flag as add_navigation_flag
from agent.orders import DROPS
from agent.policy import best_allowed, q_values
from agent.shield import CollisionPrevention, add_flag, allowed_actions, shield_for
from agent.vehicle_link import CommandRefused, DepthCamera, LinkError, VehicleLink
from agent.virtual_camera import VirtualCamera
from pymavlink.dialects.v20 import common as M
from sim.camera import CameraModel
from sim.config import ConfigError
from sim.dynamics import EVENT_NONE, Setpoint, VelocityLoop
from sim.mission import CAMERA_MODELS, Mission, resolve_mission, with_camera
from sim.observe import Observer
from sim.task import EVENT_OUTCOMES, ActionDecoder, Judge, TaskSpec, compile_kernels
from sim.world import load_mission_world
from sitl_bridge.fence import box_items
from sitl_bridge.geo import MapProjection
from sitl_bridge.ports import free_port_blocks
from sitl_bridge.px4 import VELOCITY_XY_Z_YAW_RATE_MASK, VELOCITY_YAW_RATE_MASK, FlightMode, mode_name
from sitl_bridge.server import speed_label

REPO = Path(__file__).resolve().parent.parent
SHIPPED_MODEL = REPO / "models" / "generalist" / "last.pt"
"""The default network: the generalist (``models/generalist``), trained over procedural neighbourhoods and never
in the built-in one, which delivers to any address (99-100 % on D1, D2 and D3; the D1 specialists stay in
``models/`` for the paper's tables)."""


EMBEDDED_SETTLE_M = 0.02
"""Against the embedded bridge the take-off counts as settled within 2 cm and 2 cm/s (its acceleration
noise keeps the vehicle moving by about that much) ..."""
EMBEDDED_SETTLE_QUIET_M = 0.001
"""... and with the noise off within 1 mm and 1 mm/s, so that offboard starts where the environment's
reset does: with the vertical actions nothing holds the altitude, and a 2 cm residual changed a
near-tied decision after 7 steps."""
LANDING_CLEARANCE_M = 1.0
"""A way down counts as clear when nothing comes within this of it (the drone's 0.4 m radius, 0.6 m to spare)."""
CRASHED_STATES = (M.MAV_STATE_EMERGENCY, M.MAV_STATE_FLIGHT_TERMINATION)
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
"""HEARTBEAT system_status of a vehicle that crashed or was terminated (the bridge's and PX4's)."""
DEPART_TOLERANCE_M = 0.3
"""A departure (``Flight.depart_ne``) has arrived within this, horizontally, metres."""
EMBEDDED_LOCKSTEP_TIMEOUT_S = 30.0
"""Wall seconds the embedded bridge holds its clock for the agent's answer to a frame (see ``bridge_config``)."""


@dataclass(frozen=True)
class FlyConfig:
    telemetry_timeout_s: float = 2.0
    """Wall seconds without any MAVLink message before the flight is abandoned."""
    camera_timeout_s: float = 2.0
    """Wall seconds without a depth frame (in offboard) before the flight is abandoned."""
    connect_timeout_s: float = 30.0
    takeoff_timeout_s: float = 120.0
    """Sim... and wall seconds allowed for take-off and settling (the vehicle clock may run fast)."""
    land: bool = True
    """End the flight on the ground (land) or, on success, as ``drop`` says; an evaluation episode ends at the
    outcome instead (False)."""
    drop: str = "land"
    """On success: ``land`` at the point and disarm, or ``gripper``: release the parcel over it and hold (``DROPS``)."""
    land_failed: bool = True
    """A flight that ends otherwise than in success, with the vehicle whole and in the air, lands where it stops
    (False: it holds there, for a companion that brings it home with the agent, as ``agent.serve`` does)."""
    prevention: CollisionPrevention | None = None
    """The shield over the network's choice (``agent.shield``: no forward step into what the camera shows
    ahead), or None: the network's greedy action always."""
    navigation: Navigation | None = None
    """Waypoints round what the drone has seen, shown to the network in place of the goal once it makes no
    progress (``agent.navigator``), or None: the network always sees the goal."""
    settle_alt_m: float = 0.05
    settle_speed_mps: float = 0.05
    """After take-off the agent starts once altitude and speed are this close to a hover at the cruise
    altitude. The embedded bridge uses 2 cm and 2 cm/s, so that flights start from the same state the
    environments start from (a hover at the cruise altitude) to about a centimetre."""


@dataclass
class FlightResult:
    outcome: str  # success | collision | geofence | timeout | failsafe | error | interrupted
    reason: str
    steps: int = 0
    episode_return: float = 0.0
    flight_time_s: float = 0.0
    path_length_m: float = 0.0
    wall_s: float = 0.0
    landed: bool = False
    landing_miss_m: float | None = None
    """On success, how far from the delivery point it touched down (horizontally, metres)."""
    dropped: bool = False
    """A gripper delivery released its parcel (the autopilot's final ACCEPTED of DO_GRIPPER)."""
    drop_miss_m: float | None = None
    """How far from the delivery point the parcel was released (horizontally, metres)."""
    drop_error: str | None = None
    """Why a gripper delivery that reached the point did not release its parcel."""
    refused: int | None = None
    """With collision prevention (``FlyConfig.prevention``), the forward steps it refused; None without it."""
    navigated: int | None = None
    """With navigation (``FlyConfig.navigation``), the decisions made toward a waypoint in place of the goal; None
    without it."""
    held_without_fix: int = 0
    """Steps the agent held the vehicle, deciding nothing, while the GNSS had no fix (``GNSS_LOSS_LIMIT_S``)."""
    holding: bool = False
    """The flight left the vehicle holding in the air, armed and whole (after a gripper drop, or a failure with
    ``FlyConfig.land_failed`` off)."""
    resends: int = 0
    """Commands the autopilot did not answer in time, sent again (a flight with resends may not repeat)."""
    lockstep_misses: int = 0
    """Frames an embedded bridge stopped waiting for the agent's answer (a flight with misses may not repeat)."""
    path_ned: list = field(default_factory=list)
    decisions: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.outcome == "success"

    def line(self, mission: str) -> str:
        lat = [d["latency_ms"] for d in self.decisions]
        timing = f", decisions {np.median(lat):.1f} ms (max {max(lat):.1f}) after their frames" if lat else ""
        return (f"{mission}: {self.outcome} ({self.reason}) in {self.steps} steps, {self.flight_time_s:.1f} s of flight, "
                f"path {self.path_length_m:.1f} m, return {self.episode_return:.2f}, wall {self.wall_s:.1f} s"
                f"{timing}{', landed' if self.landed else ''}"
                f"{f' {self.landing_miss_m:.2f} m from the point' if self.landing_miss_m is not None else ''}"
                f"{f', dropped {self.drop_miss_m:.2f} m from the point' if self.dropped else ''}"
                f"{f', not dropped: {self.drop_error}' if self.drop_error else ''}"
                f"{f', {self.resends} resends' if self.resends else ''}"
                f"{f', {self.refused} forward steps refused' if self.refused else ''}"
                f"{f', {self.navigated} decisions toward waypoints' if self.navigated else ''}"
                f"{f', held {self.held_without_fix} steps without a GNSS fix' if self.held_without_fix else ''}"
                + (f", {self.lockstep_misses} lockstep frames missed (not repeatable)" if self.lockstep_misses else ""))


class FlightEnded(Exception):
    def __init__(self, outcome: str, reason: str):
        super().__init__(reason)
        self.outcome, self.reason = outcome, reason


VIRTUAL_CAMERA = "virtual"
"""``--camera virtual``: ``agent.virtual_camera.VirtualCamera`` instead of a depth stream."""
SPEED_LIMITS = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN")
"""The autopilot's velocity limits the action decoder clips to (PX4 parameters, m/s)."""


class Pilot:
    """The agent's side of one delivery, no I/O: telemetry -> ``Observer`` -> network -> ``ActionDecoder``,
    and the ``Judge`` keeping the return and saying when the episode ends -- the environment's own parts,
    so a flight decides and scores as a training episode does."""

    def __init__(self, mission: Mission, net, task: TaskSpec, loop: VelocityLoop = VelocityLoop(),
                 trained_loop: VelocityLoop = VelocityLoop(), prevention: CollisionPrevention | None = None,
                 navigation: Navigation | None = None):
        """``loop``: the autopilot's velocity limits; ``trained_loop``: those the network was trained with
        (they scale the observed setpoint); ``prevention``: the shield over the network's choice
        (``agent.shield``), or None; ``navigation``: the waypoints it is shown (``agent.navigator``), or None."""
        self.mission, self.net, self.task, self.prevention = mission, net, task, prevention
        self.refused = 0
        """Decisions whose network choice the shield refused."""
        self.navigated = 0
        """Decisions made toward a waypoint in place of the goal."""
        self.camera = camera = CameraModel(max_range_m=mission.depth_max_m)
        self.observer = Observer(task, camera, mission.geofence, 1, trained_loop.MPC_XY_VEL_MAX)
        self.decoder = ActionDecoder(task.actions, 1, mission.step_s, mission.cruise_alt_m, loop)
        self.judge = Judge(mission, 1)
        self.navigator = (None if navigation is None else
                          Navigator(self.observer.fence_ned[0], self.judge.goal_ned[0], camera, navigation))
        self.steps = 0
        self.episode_return = 0.0
        self.setpoint = self.decoder.current()

    def engage(self, yaw_rad: float) -> Setpoint:
        """The agent takes control, heading ``yaw_rad``: the hover setpoint to fly until its first decision."""
        self.decoder.reset(np.ones(1, dtype=bool), np.array([yaw_rad]))
        self.setpoint = self.decoder.current()
        return self.setpoint

    def step_ended(self, pos_ned: np.ndarray) -> bool:
        """A step's time is up at ``pos_ned`` (3,) mission frame: score it (the first call starts the
        episode there); True when the time limit is reached."""
        if self.steps == 0:
            self.judge.reset(np.ones(1, dtype=bool), pos_ned[None])
            return self.judge.steps[0] >= self.mission.time_limit_steps
        verdict = self.judge.step(pos_ned[None], np.array([EVENT_NONE]), np.ones(1, dtype=bool))
        self.episode_return += float(verdict.reward[0])
        return bool(verdict.truncated[0])

    def decide(self, depth_m: np.ndarray, pos_ned: np.ndarray, yaw_rad: float) -> tuple[int, Setpoint]:
        """The depth frame (rows, W) m and the pose at it -> the action and the setpoint to fly."""
        pos_b, yaw_b = pos_ned[None], np.array([yaw_rad])
        self.observer.push(depth_m[None], pos_b, yaw_b, self.judge.goal_ned, np.array([self.steps == 0]),
                           self.decoder.vel_sp_frd)
        obs = shown = self.observer.obs()
        steer = None
        if self.navigator is not None:  # as agent.evaluate guides (no decision is made without a GNSS fix)
            shown, steer = guide(obs, self.task, self.camera, [self.navigator], pos_b, yaw_b, self.observer.fence_ned)
            self.navigated += int(self.navigator.waypoint_ne is not None)
        q = q_values(self.net, shown)
        action = int(best_allowed(q, steer)[0])
        if self.prevention is not None:  # the shield judges by the goal itself (agent.shield)
            allowed = allowed_actions(obs, self.task, self.camera, self.mission.goal_radius_m, self.prevention)
            if not allowed[0, action]:  # the network's choice refused: the best of what the shield allows
                self.refused += 1
                action = int(best_allowed(q, allowed if steer is None else allowed & steer)[0])
        self.setpoint = self.decoder.decode(np.array([action]), yaw_b)
        self.steps += 1
        return action, self.setpoint

    def event_at(self, pos_ned: np.ndarray) -> str | None:
        """The task's outcome if ``pos_ned`` (3,) ends the episode (geofence or success), else None."""
        return EVENT_OUTCOMES.get(int(self.judge.events_at(pos_ned[None])[0]))

    def finish(self, outcome: str, pos_ned: np.ndarray) -> None:
        """The episode ended with ``outcome``: a task outcome's terminal reward replaces the step's progress,
        as in training (an autopilot failsafe or an error is not the task's and earns nothing)."""
        code = next((c for c, name in EVENT_OUTCOMES.items() if name == outcome), None)
        if code is not None:
            verdict = self.judge.step(pos_ned[None], np.array([code]), np.ones(1, dtype=bool))
            self.episode_return += float(verdict.reward[0])


def mavlink_setpoint(sp: Setpoint, offset_z_m: float) -> tuple[int, float, np.ndarray, float]:
    """Vehicle 0's ``Setpoint`` (mission frame) -> SET_POSITION_TARGET_LOCAL_NED's type mask, z (the
    autopilot's local frame: mission z - ``offset_z_m``), velocity NED and yaw rate."""
    if sp.z_hold[0]:
        return VELOCITY_XY_Z_YAW_RATE_MASK, float(sp.z_ned[0] - offset_z_m), sp.vel_ned[0], float(sp.yaw_rate_rps[0])
    return VELOCITY_YAW_RATE_MASK, 0.0, sp.vel_ned[0], float(sp.yaw_rate_rps[0])


FENCE_NEAR_M = 5.0
"""An autopilot that leaves offboard for hold, return or land with the vehicle this close to the mission's
fence (or beyond it) is taken to act on its geofence (PX4's GF_ACTION), not on a failsafe: a predicted
breach holds the vehicle short of the line, and braking from 5 m/s takes about 4 m."""
FENCE_ACTIONS = (FlightMode.HOLD, FlightMode.RETURN, FlightMode.LAND)


def origin_offset_ned(link: VehicleLink, projection: MapProjection, home_alt_m: float) -> np.ndarray:
    """(3,) m: where the autopilot's local origin (its GPS_GLOBAL_ORIGIN, asked for) lies in the mission's frame,
    so that mission frame = autopilot local frame + this."""
    link.request_message(M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
    link.until(lambda: link.telemetry.origin, 5.0, "GPS_GLOBAL_ORIGIN")
    o = link.telemetry.origin
    n, e = projection.project(o.latitude * 1e-7, o.longitude * 1e-7)
    return np.array([n, e, -(o.altitude * 1e-3 - home_alt_m)])


def way_down(world, pos_ned: np.ndarray, point_ne, cruise_alt_m: float) -> tuple[str, float]:
    """How to land a delivery that ended at ``pos_ned`` (3,) within the goal radius of ``point_ne``: ``"point"`` (fly
    over the point at the cruise altitude, then down its column, which the address keeps clear) if that line is
    clear, else ``"here"`` (straight down) if the column below the vehicle is, else the clearer of the two; and
    that way's clearance, metres. Pure: the world's primitives only."""
    from sim.geometry import segment_clearance
    above = np.array([pos_ned[0], pos_ned[1], -cruise_alt_m])
    over = np.array([point_ne[0], point_ne[1], -cruise_alt_m])
    ground = np.array([pos_ned[0], pos_ned[1], 0.0])
    to_point, _ = segment_clearance(world.kind, world.params, above, over, 0.1)
    if to_point > LANDING_CLEARANCE_M:
        return "point", float(to_point)
    down, _ = segment_clearance(world.kind, world.params, above, ground, 0.1)
    return ("here", float(down)) if down > to_point else ("point", float(to_point))


def fence_margin_m(fence, pos_ned: np.ndarray) -> float:
    """How far inside ``fence`` (``sim.mission.Geofence``) the mission-frame position is, metres (< 0 outside)."""
    n, e, alt = float(pos_ned[0]), float(pos_ned[1]), -float(pos_ned[2])
    return min(n - fence.north_min_m, fence.north_max_m - n, e - fence.east_min_m, fence.east_max_m - e,
               alt - fence.alt_min_m, fence.alt_max_m - alt)


class Flight:
    """One delivery flight of ``net`` on ``mission`` through ``link`` and ``camera``."""

    def __init__(self, mission: Mission, net, meta: ModelMeta, link: VehicleLink, camera: DepthCamera | VirtualCamera,
                 config: FlyConfig = FlyConfig(), log=print, flight_log=None,
                 depart_ne: tuple[float, float] | None = None, world=None):
        """``depart_ne``: a point (north, east, mission frame) to fly to at the cruise altitude after the take-off,
        by DO_REPOSITION, before the agent takes control: the end of a known-clear way out of a tight spot, such
        as an address's approach from its street (``Address.street_ne``) for a vehicle leaving a delivery.
        ``world``: the mission's world (``sim.world.load_mission_world``), to choose the way down at the end
        (``way_down``); without it the vehicle flies over the point and lands there."""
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
        link, m, cfg = self.link, self.m, self.cfg
        # 1. connect and wait for health; the autopilot's frame and speed limits
        link.wait_autopilot(cfg.connect_timeout_s)
        self.log(f"connected to system {link.target_system} on {link.url}")
        link.wait_health(cfg.connect_timeout_s)
        self.offset_ned = origin_offset_ned(link, self.projection, m.home.alt_m)
        self.camera.align(self.offset_ned)
        self.pilot = Pilot(m, self.net, self.meta.task, self._speed_limits(), prevention=self.cfg.prevention,
                           navigation=self.cfg.navigation)
        # 2. the geo-fence: upload, read back
        f = m.geofence
        items = box_items(self.projection, f.north_min_m, f.north_max_m, f.east_min_m, f.east_max_m)
        link.upload_fence(items)
        back = link.download_fence()
        if [(i.command, i.x, i.y) for i in back] != [(i.command, i.x, i.y) for i in items]:
            raise LinkError("the fence read back from the autopilot differs from the one uploaded")
        self.log(f"geo-fence uploaded and verified ({len(items)} vertices)")
        if cfg.prevention is not None:
            self.log(f"collision prevention on: no forward step with an obstacle within {cfg.prevention.clear_m:g} m ahead")
        if cfg.navigation is not None:
            self.log(f"navigation on: waypoints round what the camera has seen after {cfg.navigation.patience_steps} "
                     f"decisions without progress")
        # 3. arm and take off to the cruise altitude (or, in the air already, go to it); wait until it holds still
        if self._airborne():
            here = self.mission_pos(link.telemetry.local)
            self.log(f"in the air already: to {m.cruise_alt_m:g} m where it is")
            self._hold_over((here[0], here[1]), "the cruise altitude where the vehicle is")
        else:
            if self.no_fix_since_us is not None:  # the autopilot refuses to arm without a fix (PX4 does): let it pass
                self.log("waiting for a GNSS fix to arm")
                link.until(lambda: self.no_fix_since_us is None, cfg.connect_timeout_s, "a GNSS fix to arm")
            link.arm()
            link.takeoff(m.home.alt_m + m.cruise_alt_m)
            self.log(f"taking off to {m.cruise_alt_m:g} m")
            z_cruise = -m.cruise_alt_m - self.offset_ned[2]  # in the autopilot's local frame
            link.until(lambda: self._holding_at(z_cruise), cfg.takeoff_timeout_s, "take-off to the cruise altitude")
        if self.depart_ne is not None:
            self.log(f"departing to ({self.depart_ne[0]:.1f}, {self.depart_ne[1]:.1f}) before the agent takes control")
            self._hold_over(self.depart_ne, "the departure to its point")
        # 4. first setpoint (a hover), then offboard
        self.setpoint = mavlink_setpoint(self.pilot.engage(link.telemetry.attitude.yaw), self.offset_ned[2])
        self._send(0)  # not an answer to a frame (stamped 0): the answer follows the mode switch
        link.set_mode(FlightMode.OFFBOARD)
        self.in_offboard = True
        self.log("offboard: the agent has control")
        # 5. the agent's loop, on the vehicle's clock
        self._agent_loop()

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

    def _speed_limits(self) -> VelocityLoop:
        """The velocity limits to decode actions with: the autopilot's (its parameters), where they are below
        those the network was trained with; the trained ones where the autopilot does not say."""
        trained = VelocityLoop()
        limits = {}
        for name in SPEED_LIMITS:
            try:
                theirs = self.link.read_param(name)
            except LinkError as err:
                self.log(f"{err}: decoding with the trained {name} ({getattr(trained, name):g} m/s)")
                continue
            if theirs != getattr(trained, name):
                self.log(f"the autopilot's {name} is {theirs:g} m/s, the network was trained at "
                         f"{getattr(trained, name):g} m/s: the agent flies within the lower")
            limits[name] = min(theirs, getattr(trained, name))
        return replace(trained, **limits)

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
                    if self.pilot.step_ended(pos):
                        raise FlightEnded("timeout", f"time limit of {m.time_limit_steps} steps")
                    if self.no_fix_since_us is None:
                        self._decide(frame, pos, yaw, t_ms)
                    else:
                        self._hold_without_fix()
                    next_ms += step_ms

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


# ---------------------------------------------------------------------- the embedded bridge
EMBEDDED_PARAMS = {"PD_GRIPPER_EN": 1}
"""PX4 parameters of the embedded bridge's vehicle: a delivery drone, with a gripper (``--drop gripper``)."""


def bridge_config(mission: str, speed: float = math.inf, seed: int = 0, noise: bool = True, vehicles: int = 1,
                  dynamics: str = "reduced", lockstep: bool = True, camera_stream: bool = True):
    """A bridge on free loopback ports, in lockstep with its companion by default, its vehicle set up with
    ``EMBEDDED_PARAMS``. It waits up to ``EMBEDDED_LOCKSTEP_TIMEOUT_S`` for an answer: it lives and dies with
    this process, so a long wait hangs nobody, and a loaded machine that stalls the agent for a second must not
    change the flight."""
    from sitl_bridge.server import BridgeConfig
    off, off_bind, gcs, gcs_bind, cam = free_port_blocks(5, vehicles)
    return BridgeConfig(mission=mission, speed=speed, seed=seed, noise=noise, vehicles=vehicles,
                        dynamics=dynamics, lockstep=lockstep, lockstep_timeout_s=EMBEDDED_LOCKSTEP_TIMEOUT_S,
                        camera_stream=camera_stream, params=dict(EMBEDDED_PARAMS),
                        offboard_port=off, offboard_bind_port=off_bind, gcs_port=gcs, gcs_bind_port=gcs_bind,
                        camera_port=cam)


def _bridge_child(config, ready, stop, misses) -> None:
    import os
    import threading

    from sitl_bridge.server import Bridge
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C, then stops us
    bridge = Bridge(config, stop_event=stop)
    threading.Thread(target=lambda: (bridge.ready.wait(), ready.set()), daemon=True).start()
    parent = os.getppid()

    def orphaned() -> None:  # a parent killed with SIGKILL cannot stop us: we stop when it is gone
        while not stop.wait(0.5):
            if os.getppid() != parent:
                stop.set()
    threading.Thread(target=orphaned, daemon=True).start()
    bridge.run()
    misses[:] = bridge.lockstep_misses


class EmbeddedBridge:
    """``sitl_bridge`` in a child process (its own interpreter, so the agent and the simulator do not
    share a GIL), stopped when the ``with`` block ends."""

    def __init__(self, config):
        ctx = mp.get_context("spawn")
        self.config = config
        self._ready, self._stop = ctx.Event(), ctx.Event()
        self._misses = ctx.Array("q", config.vehicles, lock=False)
        self.proc = ctx.Process(target=_bridge_child, args=(config, self._ready, self._stop, self._misses),
                                daemon=True, name="sitl_bridge")

    def __enter__(self) -> "EmbeddedBridge":
        self.proc.start()
        if not self._ready.wait(120.0) or not self.proc.is_alive():
            self.__exit__()
            raise LinkError("the embedded sitl_bridge did not start")
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self.proc.join(10.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(5.0)

    @property
    def lockstep_misses(self) -> list[int]:
        """Per vehicle, the frames the bridge stopped waiting for its companion (read after the ``with``)."""
        return list(self._misses)

    @property
    def connect_url(self) -> str:
        return f"udpin://127.0.0.1:{self.config.offboard_port}"

    @property
    def camera_url(self) -> str:
        return f"udp://127.0.0.1:{self.config.camera_port}"


# ---------------------------------------------------------------------- records and the CLI
IN_FLIGHT = "in_flight"
"""``result.json``'s outcome from the flight's start until its end is written: a record still saying it
after the process is gone is a flight whose process was stopped (killed) in the air, and the
autopilot's failsafe had the vehicle (PX4's offboard loss: hold, then land)."""


def write_started(out: Path, mission: Mission, connect: str) -> None:
    """result.json at the start of the flight: outcome ``IN_FLIGHT`` (replaced, atomically, at its end)."""
    record = {"outcome": IN_FLIGHT, "mission": mission.name, "connect": connect,
              "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
              "reason": "the flight has not ended; if its process is gone, it was stopped in the air and the "
                        "autopilot's failsafe took the vehicle (flight.jsonl has what it flew)"}
    atomic_write(out / "result.json", lambda tmp: Path(tmp).write_text(json.dumps(record, indent=1)))


def write_record(out: Path, mission: Mission, result: FlightResult, world=None) -> None:
    """result.json and the trajectory over the map (the simulator's drawing code)."""
    summary = {k: v for k, v in vars(result).items() if k not in ("path_ned",)}
    summary["mission"] = mission.name
    atomic_write(out / "result.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=1)))
    if world is None or len(result.path_ned) < 2:
        return
    from sim.draw import map_figure, save
    path = np.asarray(result.path_ned)
    fig = map_figure(world, mission, paths=[path], outcomes=[result.outcome],
                     title=f"{mission.name} over MAVLink: {result.outcome}, return {result.episode_return:.1f}")
    save(fig, out / "trajectory.png")


def fly(mission, model: str | Path | None = None, connect: str | None = None, camera: str | None = None,
        out: str | Path | None = None, speed: float = math.inf, seed: int = 0, noise: bool = True,
        dynamics: str = "reduced", config: FlyConfig = FlyConfig(), log=print, plot: bool = True) -> FlightResult:
    """Fly one delivery; with no ``connect`` against an embedded bridge. Writes the record into ``out``.
    ``camera``: the depth stream's URL, or ``virtual`` to render the depth from the mission's world at the pose
    the autopilot reports (``agent.virtual_camera``; the embedded bridge then sends no stream)."""
    m = resolve_mission(mission)
    virtual = camera is not None and camera.strip().lower() == VIRTUAL_CAMERA
    torch.set_num_threads(1)
    net, meta = load_model(model or SHIPPED_MODEL)
    out = Path(out) if out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
    bridge = None
    if connect is None:
        bridge = EmbeddedBridge(bridge_config(m, speed, seed, noise, dynamics=dynamics, camera_stream=not virtual))
        bridge.__enter__()
        connect, camera = bridge.connect_url, camera or bridge.camera_url
        settle = EMBEDDED_SETTLE_M if noise else EMBEDDED_SETTLE_QUIET_M
        config = replace(config, settle_alt_m=min(config.settle_alt_m, settle),
                         settle_speed_mps=min(config.settle_speed_mps, settle))
        log(f"embedded sitl_bridge: {connect}, camera {camera}, speed {speed_label(speed)}, lockstep")
    link = cam = None
    world = load_mission_world(m)
    try:
        link = VehicleLink(connect, tlog=str(out / "flight.tlog") if out else None)
        if virtual:
            cam = VirtualCamera(link, world, CameraModel(max_range_m=m.depth_max_m), sensor=m.camera)
        else:
            cam = DepthCamera(camera or "udp://0.0.0.0:5600")
        result = recorded_flight(m, net, meta, link, cam, out, config, log, world, plot=plot)
    finally:
        for closer in (link, cam):
            if closer is not None:
                closer.close()
        if bridge is not None:
            bridge.__exit__()
    if bridge is not None:
        result.lockstep_misses = bridge.lockstep_misses[0]
        if out:
            write_record(out, m, result)  # again, with the misses
    return result


def recorded_flight(m: Mission, net, meta: ModelMeta, link: VehicleLink, cam, out: Path | None,
                    config: FlyConfig = FlyConfig(), log=print, world=None,
                    depart_ne: tuple[float, float] | None = None, plot: bool = True) -> FlightResult:
    """One ``Flight`` over an open link, recorded in ``out`` (if given): result.json says ``in_flight``
    from the start, flight.jsonl is written a line at a time, and at the end result.json has the outcome
    and, with ``world`` and ``plot``, trajectory.png draws the path over it."""
    if out is None:
        return Flight(m, net, meta, link, cam, config, log=log, depart_ne=depart_ne, world=world).run()
    out.mkdir(parents=True, exist_ok=True)
    write_started(out, m, link.url)
    with open(out / "flight.jsonl", "w", buffering=1) as flight_log:  # a line at a time: a kill keeps them
        result = Flight(m, net, meta, link, cam, config, log=log, flight_log=flight_log, depart_ne=depart_ne,
                        world=world).run()
    write_record(out, m, result, world if plot else None)
    return result


def fly_many(mission: Mission, net, meta: ModelMeta, first_seed: int, count: int, speed: float = math.inf,
             noise: bool = True, dynamics: str = "reduced",
             config: FlyConfig = FlyConfig(land=False, settle_alt_m=0.02, settle_speed_mps=0.02),
             virtual_camera: bool = False, prevention: CollisionPrevention | None = None,
             navigation: Navigation | None = None) -> list[FlightResult]:
    """``count`` flights at once: one embedded bridge with ``count`` vehicles (vehicle i seeded
    ``first_seed + i``), one agent thread per vehicle, all in lockstep with the bridge's clock; with
    ``virtual_camera`` each agent renders its own depth and the bridge sends no stream; ``prevention``
    (``agent.shield``) and ``navigation`` (``agent.navigator``) replace ``config``'s."""
    import threading
    config = replace(config, prevention=prevention, navigation=navigation)
    results: list[FlightResult | None] = [None] * count
    world = load_mission_world(mission) if virtual_camera else None
    with EmbeddedBridge(bridge_config(mission, speed, first_seed, noise, vehicles=count, dynamics=dynamics,
                                      camera_stream=not virtual_camera)) as b:
        c = b.config

        def one(i: int) -> None:
            link = VehicleLink(f"udpin://127.0.0.1:{c.offboard_port + i}")
            cam = (VirtualCamera(link, world, CameraModel(max_range_m=mission.depth_max_m), sensor=mission.camera)
                   if virtual_camera
                   else DepthCamera(f"udp://127.0.0.1:{c.camera_port + i}"))
            try:
                results[i] = Flight(mission, net, meta, link, cam, config, log=lambda text: None).run()
            finally:
                link.close()
                cam.close()
        threads = [threading.Thread(target=one, args=(i,), daemon=True) for i in range(count)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    results = [r if r is not None else FlightResult("error", "the flight thread failed") for r in results]
    for r, misses in zip(results, b.lockstep_misses):
        r.lockstep_misses = misses
    return results


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agent.fly", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--mission", default="missions/D1.yaml", help="mission YAML (default %(default)s)")
    p.add_argument("--connect", default=None,
                   help="autopilot MAVLink URL, e.g. udpin://0.0.0.0:14540; default: start an embedded sitl_bridge")
    p.add_argument("--camera", default=None, help="depth stream URL (default: the bridge's, udp://0.0.0.0:5600), or "
                                                  "'virtual': rendered here from the mission's world at the pose the "
                                                  "autopilot reports (for an autopilot with no depth stream)")
    p.add_argument("--model", default=None, help="network file (default: the shipped model for the mission)")
    p.add_argument("--out", default=None, help="folder for the flight record (default runs/fly/MISSION)")
    p.add_argument("--speed", default="max", help="embedded bridge: sim-time factor or 'max' (default max)")
    p.add_argument("--seed", type=int, default=0, help="embedded bridge: seed of the start jitter and noise")
    p.add_argument("--no-noise", dest="noise", action="store_false", help="embedded bridge: no noise")
    p.add_argument("--dynamics", choices=("reduced", "jsbsim"), default="reduced", help="embedded bridge dynamics")
    p.add_argument("--camera-model", choices=CAMERA_MODELS, default=None,
                   help="override the mission's depth camera (the embedded bridge's stream, or --camera virtual): "
                        "raycast (exact) or stereo (a rendered pair matched by StereoSGBM, sim.stereo)")
    p.add_argument("--drop", choices=DROPS, default="land",
                   help="land at the point and disarm, or release the parcel from the gripper over it "
                        "(MAV_CMD_DO_GRIPPER) and hold there (default %(default)s)")
    p.add_argument("--no-plot", dest="plot", action="store_false", help="do not draw the trajectory")
    add_flag(p)
    add_navigation_flag(p)
    args = p.parse_args(argv)
    speed = math.inf if args.speed in ("max", "inf") else float(args.speed)
    try:
        mission = with_camera(resolve_mission(args.mission), args.camera_model)
        task = load_model(args.model or SHIPPED_MODEL)[1].task
        shield = shield_for(task, args.collision_prevention)
        navigation = navigation_for(task, args.navigation, mission.camera.model)
    except (ConfigError, ValueError, OSError) as e:
        print(f"agent.fly: {e}", file=sys.stderr)
        return 2
    out = Path(args.out or REPO / "runs" / "fly" / mission.name)
    try:
        result = fly(mission, args.model, args.connect, args.camera, out, speed, args.seed, args.noise,
                     args.dynamics, config=FlyConfig(drop=args.drop, prevention=shield, navigation=navigation), plot=args.plot)
    except (ValueError, OSError, LinkError) as e:
        print(f"agent.fly: {e}", file=sys.stderr)
        return 2
    print(result.line(mission.name))
    print(f"flight record: {out}/ (result.json, flight.jsonl, flight.tlog{', trajectory.png' if args.plot else ''})")
    return 0 if result.ok else 1


if __name__ == "__main__":
    sys.exit(main())
