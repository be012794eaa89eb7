"""Offboard control: SET_POSITION_TARGET_LOCAL_NED and SET_ATTITUDE_TARGET to the vehicle's target, and the
companion's heartbeat.

A setpoint is resolved to the local NED frame when it arrives (body frames rotate by the heading then;
offset frames add the position then) and echoed as POSITION_TARGET_LOCAL_NED, as PX4 does. It stays the
target until the next one; it is fresh for ``COM_OF_LOSS_T`` seconds.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.guidance import wrap_pi
from sitl_bridge.px4 import TypeMask
from sitl_bridge.setpoints import Attitude, OffboardTarget

if TYPE_CHECKING:
    from sitl_bridge.telemetry import Telemetry
    from sitl_bridge.vehicle import Vehicle

OFFBOARD_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                   mavlink.MAV_FRAME_BODY_OFFSET_NED)
BODY_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
OFFSET_FRAMES = (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED)
FLOAT32_MAX = np.finfo(np.float32).max


def resolve_attitude(msg, now_us: int) -> OffboardTarget | None:
    """A SET_ATTITUDE_TARGET as a target (None where nothing usable is given: no attitude and no thrust)."""
    mask = int(msg.type_mask)
    nan = math.nan
    roll = pitch = yaw = nan
    if not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        w, x, y, z = (float(c) for c in msg.q)
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if not math.isfinite(norm) or norm < 1e-6:
            return None
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    yaw_rate = (float(msg.body_yaw_rate) if not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                and math.isfinite(msg.body_yaw_rate) else nan)
    thrust = (min(max(float(msg.thrust), 0.0), 1.0) if not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
              and math.isfinite(msg.thrust) else nan)
    if math.isnan(roll) and math.isnan(thrust):
        return None
    none = np.full(3, nan)
    return OffboardTarget(0xFFF, none, none.copy(), nan, nan, mavlink.MAV_FRAME_LOCAL_NED, int(msg.time_boot_ms),
                          now_us, Attitude(roll, pitch, yaw, yaw_rate, thrust))


def offboard_fresh(vehicle: Vehicle) -> bool:
    """The vehicle has a target younger than COM_OF_LOSS_T."""
    return (vehicle.target is not None
            and vehicle.now_us - vehicle.target.received_us <= vehicle.params["COM_OF_LOSS_T"] * 1e6)


def _given(values, bits, mask: int) -> np.ndarray:
    """The values whose ignore bit is clear and that are finite; NaN elsewhere."""
    return np.array([v if not (mask & b) and math.isfinite(v) else math.nan for v, b in zip(values, bits)])


def resolve_target(msg, pos_ned: np.ndarray, yaw_rad: float, now_us: int) -> OffboardTarget | None:
    """A SET_POSITION_TARGET_LOCAL_NED as a target in the local NED frame, or None where PX4 drops it
    (a frame it does not take, nothing given, or a value that overflows float32 once rotated)."""
    mask, frame = int(msg.type_mask), msg.coordinate_frame
    if frame not in OFFBOARD_FRAMES:
        return None
    pos = _given((msg.x, msg.y, msg.z), (TypeMask.X_IGNORE, TypeMask.Y_IGNORE, TypeMask.Z_IGNORE), mask)
    vel = _given((msg.vx, msg.vy, msg.vz), (TypeMask.VX_IGNORE, TypeMask.VY_IGNORE, TypeMask.VZ_IGNORE), mask)
    if (np.all(np.isnan(pos)) and np.all(np.isnan(vel)) and mask & TypeMask.YAW_IGNORE
            and mask & TypeMask.YAW_RATE_IGNORE):
        return None
    if frame in BODY_FRAMES:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        vel[0], vel[1] = c * vel[0] - s * vel[1], s * vel[0] + c * vel[1]
        if frame == mavlink.MAV_FRAME_BODY_OFFSET_NED:
            pos[0], pos[1] = c * pos[0] - s * pos[1], s * pos[0] + c * pos[1]
    if frame in OFFSET_FRAMES:
        pos = pos + pos_ned
    resolved = np.concatenate((pos, vel))
    if np.any(np.abs(resolved[~np.isnan(resolved)]) > FLOAT32_MAX):  # a float32 overflowed (body rotation):
        return None  # PX4 sees inf and drops it; the echo could not be packed
    yaw = msg.yaw if not mask & TypeMask.YAW_IGNORE and math.isfinite(msg.yaw) else math.nan
    yaw_rate = msg.yaw_rate if not mask & TypeMask.YAW_RATE_IGNORE and math.isfinite(msg.yaw_rate) else math.nan
    if frame in BODY_FRAMES and math.isfinite(yaw):
        yaw = wrap_pi(yaw + yaw_rad)
    return OffboardTarget(mask, pos, vel, yaw, yaw_rate, frame, int(msg.time_boot_ms), now_us)


class OffboardSetpoints:
    """SET_POSITION_TARGET_LOCAL_NED and the companion's HEARTBEAT, for one vehicle."""

    def __init__(self, vehicle: Vehicle, telemetry: Telemetry):
        self.vehicle = vehicle
        self.telemetry = telemetry

    def handlers(self) -> dict:
        return {"SET_POSITION_TARGET_LOCAL_NED": self.on_set_position_target_local_ned,
                "SET_ATTITUDE_TARGET": self.on_set_attitude_target, "HEARTBEAT": self.on_heartbeat}

    def on_set_attitude_target(self, msg, link) -> None:
        v = self.vehicle
        v.setpoints_received += 1
        target = resolve_attitude(msg, v.now_us)
        if target is None:
            v.setpoints_rejected += 1
            return
        if v.target is None or v.target.attitude is None:
            v.attitude_vel_sp = None  # from a position or velocity target: start from the velocity flown
        v.target = target

    def on_set_position_target_local_ned(self, msg, link) -> None:
        v = self.vehicle
        v.setpoints_received += 1
        target = resolve_target(msg, v.pos, v.yaw, v.now_us)
        if target is None:
            v.setpoints_rejected += 1
            return
        v.target = target
        v.companion_attached = True
        v.send(link, self.telemetry.build(mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, link.mav))

    def on_heartbeat(self, msg, link) -> None:
        if msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER and msg.system_status == mavlink.MAV_STATE_POWEROFF:
            self.vehicle.companion_attached = False  # the companion says it is going away: lockstep stops waiting
