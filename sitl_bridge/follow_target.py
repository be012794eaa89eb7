"""Follow target: FOLLOW_TARGET messages and the AUTO.FOLLOW_TARGET mode, as PX4's follow-target task flies it.

A ground station (MAVSDK's FollowMe) selects the mode (main AUTO, sub FOLLOW_TARGET) and sends the
target's position -- FOLLOW_TARGET: latitude/longitude 1e-7 deg, altitude AMSL, and a velocity, used
where all three components are finite -- about once a second. As PX4's FlightTaskAutoFollowTarget
(``src/modules/flight_mode_manager/tasks/AutoFollowTarget``), the vehicle keeps FLW_TGT_DST metres from
the target at FLW_TGT_FA degrees from its course (0 in front, 90 to the right, 180 behind; the course is
the target's direction of motion, kept while it moves slower than 1 m/s, north at first), FLW_TGT_HT
above home (FLW_TGT_ALT_M 0; 1, above the ground, is the same over this flat ground) or above the
target (2), faces the target when it is more than 1 m away, and flies at most FLW_TGT_MAX_VEL. With
an altitude error over 3 m it only climbs or descends. Before the first position it hovers; a target
silent for 3 s is taken to stand still.
"""

from __future__ import annotations

import math

import numpy as np

from sitl_bridge.guidance import Control, hold_position
from sitl_bridge.px4 import LandedState

COURSE_MIN_SPEED_MPS = 1.0
STALE_S = 3.0
ALTITUDE_GATE_M = 3.0
FACE_MIN_M = 1.0


class FollowTarget:
    """The target of ``vehicle`` (local NED position and velocity, as last heard) and its follow law."""

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.pos_ned: np.ndarray | None = None
        self.vel_ned = np.zeros(3)
        self.heard_us = 0
        self.course_rad = 0.0

    def handlers(self) -> dict:
        return {"FOLLOW_TARGET": self.on_follow_target}

    def on_follow_target(self, msg, link) -> None:
        v = self.vehicle
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, float(msg.alt)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
            return
        n, e = v.projection.project(lat, lon)
        pos = np.array([n, e, v.origin_alt_amsl_m - alt])
        vel = np.array([float(x) for x in msg.vel])
        if np.all(np.isfinite(vel)):
            self.vel_ned = vel
        elif self.pos_ned is not None and v.now_us > self.heard_us:  # from the positions, as PX4's estimator
            self.vel_ned = (pos - self.pos_ned) / ((v.now_us - self.heard_us) / 1e6)
        self.pos_ned, self.heard_us = pos, v.now_us

    def control(self) -> Control:
        v, p = self.vehicle, self.vehicle.params
        if self.pos_ned is None:
            ctl = hold_position(v.pos, v.yaw, v.hold_pos, v.hold_yaw, p)
            ctl.active = v.landed != LandedState.ON_GROUND
            return ctl
        stale = v.now_us - self.heard_us > STALE_S * 1e6
        vel = np.zeros(3) if stale else self.vel_ned
        speed = math.hypot(vel[0], vel[1])
        if speed >= COURSE_MIN_SPEED_MPS:
            self.course_rad = math.atan2(vel[1], vel[0])
        age_s = (v.now_us - self.heard_us) / 1e6
        target = self.pos_ned + (0.0 if stale else min(age_s, STALE_S)) * vel  # where it is now
        angle = self.course_rad + math.radians(p["FLW_TGT_FA"])
        dist = p["FLW_TGT_DST"]
        goal = np.array([target[0] + dist * math.cos(angle), target[1] + dist * math.sin(angle), 0.0])
        height = p["FLW_TGT_HT"]
        goal[2] = (target[2] if int(p["FLW_TGT_ALT_M"]) == 2 else v.home_ned[2]) - height
        off = target[:2] - v.pos[:2]
        yaw = math.atan2(off[1], off[0]) if math.hypot(*off) > FACE_MIN_M else v.yaw
        if abs(goal[2] - v.pos[2]) > ALTITUDE_GATE_M:
            return hold_position(v.pos, v.yaw, np.array([v.pos[0], v.pos[1], goal[2]]), yaw, p)
        ctl = hold_position(v.pos, v.yaw, goal, yaw, p)
        ctl.vel_ned[:2] += vel[:2]
        h = math.hypot(ctl.vel_ned[0], ctl.vel_ned[1])
        limit = min(p["FLW_TGT_MAX_VEL"], p["MPC_XY_VEL_MAX"])
        if h > limit:
            ctl.vel_ned[:2] *= limit / h
        return ctl
