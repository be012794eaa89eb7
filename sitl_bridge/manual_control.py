"""Sticks over MAVLink: MANUAL_CONTROL as PX4 reads it, and the stick laws of POSCTL and ALTCTL.

PX4 (``mavlink_receiver.cpp``, ``handle_message_manual_control``) reads x as pitch (forward +), y as roll
(right +), r as yaw (right +), each / 1000, and z 0..1000 as throttle -1..1 (500 centred). With
COM_RC_IN_MODE 1, 2 or 3 that is a manual-control source: POSCTL and ALTCTL may be selected (and armed
in) while it is younger than COM_RC_LOSS_T. Each axis is shaped as PX4's ``Sticks`` does: a deadzone
(MPC_HOLD_DZ), then expo (``(1 - e) x + e x^3``).

POSCTL (PX4's ``FlightTaskManualPosition``, MPC_POS_MODE 0): the horizontal sticks set a velocity in
the heading frame, MPC_VEL_MANUAL at full stick (within MPC_XY_VEL_MAX); centred and slower than
MPC_HOLD_MAX_XY, the position is held. ALTCTL: the horizontal sticks set a tilt, MPC_MAN_TILT_MAX at
full stick, i.e. an acceleration ``g tan(tilt)``, with no horizontal hold. Both: the throttle sets the
climb rate (MPC_Z_VEL_MAX_UP up, MPC_Z_VEL_MAX_DN down), centred and slower than MPC_HOLD_MAX_Z the
altitude is held; the yaw stick sets the yaw rate, MPC_MAN_Y_MAX at full stick; on the ground, more
than 0.3 throttle takes off.
"""

from __future__ import annotations

import math

import numpy as np

from sim.dynamics import GRAVITY_MPS2, VelocityLoop
from sitl_bridge.guidance import Control, hold_position
from sitl_bridge.setpoints import Sticks

TAKEOFF_THROTTLE = 0.3
"""Throttle (-1..1) above which a vehicle on the ground in POSCTL/ALTCTL takes off."""
MAVLINK_SOURCES = (1, 2, 3)
"""COM_RC_IN_MODE values under which MANUAL_CONTROL is a manual-control source."""


def shape(x: float, deadzone: float, expo: float) -> float:
    """PX4's stick shaping: the deadzone (its edge maps to 0, full stays full), then expo."""
    if abs(x) <= deadzone:
        return 0.0
    x = math.copysign((abs(x) - deadzone) / (1.0 - deadzone), x)
    return (1.0 - expo) * x + expo * x ** 3


class ManualControlInput:
    """MANUAL_CONTROL of ``vehicle`` (its latest sticks and when they came)."""

    def __init__(self, vehicle):
        self.vehicle = vehicle

    def handlers(self) -> dict:
        return {"MANUAL_CONTROL": self.on_manual_control}

    def on_manual_control(self, msg, link) -> None:
        v = self.vehicle
        if msg.target not in (0, v.sysid) or int(v.params["COM_RC_IN_MODE"]) not in MAVLINK_SOURCES:
            return
        v.sticks, v.sticks_us = Sticks.from_message(msg), v.now_us


def manual_fresh(v) -> bool:
    """Whether ``v`` has manual control: MANUAL_CONTROL younger than COM_RC_LOSS_T from an accepted source."""
    return (int(v.params["COM_RC_IN_MODE"]) in MAVLINK_SOURCES and v.sticks_us is not None
            and v.now_us - v.sticks_us <= v.params["COM_RC_LOSS_T"] * 1e6)


def _vertical(v, ctl: Control, throttle: float, vel_d: float) -> None:
    """The throttle's climb rate, or an altitude hold at the lock (set when centred and slow)."""
    p = v.params
    if throttle == 0.0 and abs(vel_d) < p["MPC_HOLD_MAX_Z"]:
        if v.manual_lock_z is None:
            v.manual_lock_z = float(v.pos[2])
        ctl.z_ned, ctl.z_hold = v.manual_lock_z, True
    else:
        v.manual_lock_z = None
        ctl.vel_ned[2] = -throttle * (p["MPC_Z_VEL_MAX_UP"] if throttle > 0 else p["MPC_Z_VEL_MAX_DN"])
        ctl.z_hold = False


def manual_control(v, dt_s: float, position: bool) -> Control:
    """The velocity-loop setpoint of POSCTL (``position``) or ALTCTL for one tick of ``dt_s``, from ``v.sticks``."""
    p, s = v.params, v.sticks
    dz = p["MPC_HOLD_DZ"]
    fwd, right = shape(s.pitch, dz, p["MPC_XY_MAN_EXPO"]), shape(s.roll, dz, p["MPC_XY_MAN_EXPO"])
    norm = math.hypot(fwd, right)
    if norm > 1.0:
        fwd, right = fwd / norm, right / norm
    c, sn = math.cos(v.yaw), math.sin(v.yaw)
    stick_ne = np.array([c * fwd - sn * right, sn * fwd + c * right])
    throttle = shape(s.throttle, dz, p["MPC_Z_MAN_EXPO"])
    vel = v.vel
    if position:
        if not stick_ne.any() and math.hypot(vel[0], vel[1]) < p["MPC_HOLD_MAX_XY"]:
            if v.manual_lock_xy is None:
                v.manual_lock_xy = v.pos[:2].copy()
            ctl = hold_position(v.pos, v.yaw, np.array([*v.manual_lock_xy, v.pos[2]]), v.yaw, p)
        else:
            v.manual_lock_xy = None
            ctl = hold_position(v.pos, v.yaw, v.pos, v.yaw, p)
            ctl.vel_ned[:2] = stick_ne * min(p["MPC_VEL_MANUAL"], p["MPC_XY_VEL_MAX"])
    else:  # the tilt's acceleration integrates into the velocity setpoint, which drag slows as it does the vehicle
        acc = stick_ne * GRAVITY_MPS2 * math.tan(math.radians(p["MPC_MAN_TILT_MAX"]))
        sp = v.manual_vel_sp if v.manual_vel_sp is not None else vel[:2].copy()
        sp = (sp + acc * dt_s) * (1.0 - VelocityLoop.drag_per_s * dt_s)
        speed = math.hypot(*sp)
        if speed > p["MPC_XY_VEL_MAX"]:
            sp *= p["MPC_XY_VEL_MAX"] / speed
        v.manual_vel_sp = sp
        ctl = hold_position(v.pos, v.yaw, v.pos, v.yaw, p)
        ctl.vel_ned[:2] = sp
    _vertical(v, ctl, throttle, float(vel[2]))
    ctl.yaw_rate_rps = shape(s.yaw, dz, p["MPC_YAW_EXPO"]) * math.radians(p["MPC_MAN_Y_MAX"])
    return ctl
