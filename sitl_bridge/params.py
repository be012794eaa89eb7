"""The autopilot's parameter table (the PX4 parameters of ``sim.px4_params``) and PX4's bytewise encoding.

PX4 sends an INT32 parameter as the four bytes of the integer reinterpreted as the float field of
PARAM_VALUE / PARAM_SET (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), not as a converted float.
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as mavlink

from sim import px4_params
from sim.px4_params import SPECS, ParamSpec

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
MAV_PARAM_TYPE = {px4_params.INT32: INT32, px4_params.REAL32: REAL32}
"""The table's type tag -> MAV_PARAM_TYPE."""


def mav_param_type(spec: ParamSpec) -> int:
    return MAV_PARAM_TYPE[spec.type]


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
        if spec.type == px4_params.INT32:
            value = float(int(value))
        if not spec.min <= value <= spec.max:
            raise ParamError(f"{name}: {value} is outside [{spec.min}, {spec.max}]")
        self.values[name] = value
        return value

    def mav_type(self, name: str) -> int:
        """``name``'s MAV_PARAM_TYPE."""
        return mav_param_type(self.specs[name])

    def param_value(self, mav: mavlink.MAVLink, name: str) -> mavlink.MAVLink_param_value_message:
        ptype = self.mav_type(name)
        return mav.param_value_encode(name.encode(), encode(self.values[name], ptype), ptype, len(self.names),
                                      self.index(name))
