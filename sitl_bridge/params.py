"""The autopilot's parameters: PX4 names, types and defaults, and PX4's bytewise encoding on the wire.

PX4 sends an INT32 parameter as the four bytes of the integer reinterpreted as the float field of
PARAM_VALUE / PARAM_SET (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), not as a converted float.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamSpec:
    name: str
    type: int
    default: float
    min: float = -math.inf
    max: float = math.inf
    doc: str = ""


SPECS = (
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.0, 80.0, "take-off altitude above home, m"),
    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "offboard setpoints older than this are lost, s"),
    ParamSpec("COM_OBL_RC_ACT", INT32, 0, 0, 7, "offboard-loss action with RC (no RC here: hold, then land)"),
    ParamSpec("COM_FAIL_ACT_T", REAL32, 5.0, 0.0, 25.0, "hold before a failsafe's final action (land), s"),
    ParamSpec("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "auto-disarm after landing, s (<= 0 off)"),
    ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 20.0, "auto-disarm when armed but not taking off, s (<= 0 off)"),
    ParamSpec("GF_ACTION", INT32, 2, 0, 5, "geofence action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land"),
    ParamSpec("GF_MAX_HOR_DIST", REAL32, 0.0, 0.0, 10000.0, "max horizontal distance from home, m (0 off)"),
    ParamSpec("GF_MAX_VER_DIST", REAL32, 0.0, 0.0, 10000.0, "max altitude above home, m (0 off)"),
    ParamSpec("GF_PREDICT", INT32, 1, 0, 1, "act on the predicted stopping point, not only on the position"),
    ParamSpec("MPC_XY_VEL_MAX", REAL32, 5.0, 0.0, 20.0, "horizontal speed limit, m/s"),
    ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 3.0, 0.5, 8.0, "climb rate limit, m/s"),
    ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 1.5, 0.5, 4.0, "descent rate limit, m/s"),
    ParamSpec("MPC_XY_P", REAL32, 0.95, 0.0, 2.0, "position loop gain, 1/s"),
    ParamSpec("MPC_Z_P", REAL32, 1.0, 0.0, 1.5, "altitude loop gain, 1/s"),
    ParamSpec("MPC_XY_VEL_P_ACC", REAL32, 1.8, 1.2, 5.0, "horizontal velocity P, 1/s"),
    ParamSpec("MPC_XY_VEL_I_ACC", REAL32, 0.4, 0.0, 60.0, "horizontal velocity I, 1/s^2"),
    ParamSpec("MPC_XY_VEL_D_ACC", REAL32, 0.2, 0.1, 2.0, "horizontal velocity D"),
    ParamSpec("MPC_Z_VEL_P_ACC", REAL32, 4.0, 2.0, 15.0, "vertical velocity P, 1/s"),
    ParamSpec("MPC_Z_VEL_I_ACC", REAL32, 2.0, 0.2, 3.0, "vertical velocity I, 1/s^2"),
    ParamSpec("MPC_TILTMAX_AIR", REAL32, 45.0, 20.0, 89.0, "tilt limit, deg"),
    ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, 0.6, 3.0, "landing descent rate, m/s"),
    ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, 1.0, 5.0, "take-off climb rate, m/s"),
    ParamSpec("MPC_YAWRAUTO_MAX", REAL32, 45.0, 0.0, 360.0, "yaw rate limit in auto modes, deg/s"),
    ParamSpec("MC_YAW_P", REAL32, 2.8, 0.0, 5.0, "yaw angle gain, 1/s"),
    ParamSpec("NAV_ACC_RAD", REAL32, 2.0, 0.05, 200.0, "acceptance radius, m"),
    ParamSpec("RTL_RETURN_ALT", REAL32, 10.0, 0.0, 150.0, "return altitude above home, m"),
    ParamSpec("MAV_SYS_ID", INT32, 1, 1, 250, "system id"),
    ParamSpec("SYS_AUTOSTART", INT32, 4001, 0, 9999999, "airframe (4001: generic quadcopter)"),
    ParamSpec("SYS_HAS_MAG", INT32, 1, 0, 2, "magnetometer present"),
    ParamSpec("CAL_ACC0_ID", INT32, 1310988, 0, 2**31 - 1, "calibrated accelerometer id"),
    ParamSpec("CAL_GYRO0_ID", INT32, 1310988, 0, 2**31 - 1, "calibrated gyro id"),
    ParamSpec("CAL_MAG0_ID", INT32, 197388, 0, 2**31 - 1, "calibrated magnetometer id"),
    ParamSpec("COM_RC_IN_MODE", INT32, 4, 0, 4, "RC input: 4 = none (stick input disabled)"),
)


def encode(value: float, ptype: int) -> float:
    """Value -> the float that goes in PARAM_VALUE.param_value (bytewise for integers)."""
    if ptype == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode(wire: float, ptype: int) -> float:
    """PARAM_SET.param_value as sent -> the value (bytewise for integers)."""
    if ptype == INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


class ParamError(ValueError):
    pass


class Params:
    """The parameter table: ordered (PARAM_VALUE.param_index is the position), typed, bounded."""

    def __init__(self, overrides: dict[str, float] | None = None):
        self.specs = {s.name: s for s in SPECS}
        self.names = [s.name for s in SPECS]
        self.values = {s.name: float(s.default) for s in SPECS}
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def set(self, name: str, value: float) -> float:
        """Set and return the stored value; raises ParamError for unknown names and bad values."""
        spec = self.specs.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name!r}")
        if not math.isfinite(value):
            raise ParamError(f"{name}: value must be finite, got {value}")
        if spec.type == INT32:
            value = float(int(value))
        if not spec.min <= value <= spec.max:
            raise ParamError(f"{name}: {value} is outside [{spec.min}, {spec.max}]")
        self.values[name] = value
        return value

    def param_value(self, mav: mavlink.MAVLink, name: str) -> mavlink.MAVLink_param_value_message:
        spec = self.specs[name]
        return mav.param_value_encode(name.encode(), encode(self.values[name], spec.type), spec.type, len(self.names),
                                      self.index(name))
