"""What clients ask of a vehicle, as the autopilot keeps it: the offboard target (a SET_POSITION_TARGET_LOCAL_NED or
SET_ATTITUDE_TARGET resolved to the local NED frame, ``sitl_bridge.offboard``) and the sticks (MANUAL_CONTROL,
``sitl_bridge.manual_control``). Plain values: the vehicle holds them, the flight modes read them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    attitude: Attitude | None = None
    """A SET_ATTITUDE_TARGET's attitude and thrust (then nothing else is given)."""


@dataclass(frozen=True)
class Attitude:
    """An attitude setpoint: ZYX Euler angles, rad (NaN where the attitude is ignored), the body yaw rate, rad/s
    (NaN if ignored), and the collective thrust, 0..1 of full (NaN if ignored)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_rps: float
    thrust: float


@dataclass(frozen=True)
class Sticks:
    """Stick positions as PX4 holds them: pitch (forward +), roll (right +), yaw (right +) in -1..1, throttle -1..1."""

    pitch: float = 0.0
    roll: float = 0.0
    throttle: float = 0.0
    yaw: float = 0.0

    @classmethod
    def from_message(cls, msg) -> Sticks:
        def axis(value: int, lo: float = -1.0) -> float:
            return min(max(float(value) / 1000.0, lo), 1.0)

        return cls(pitch=axis(msg.x), roll=axis(msg.y), throttle=2.0 * axis(msg.z, 0.0) - 1.0, yaw=axis(msg.r))
