"""MAVLink's parameter protocol over a vehicle's ``Params``: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET.

Every answer is a PARAM_VALUE with PX4's bytewise encoding of integers. As PX4 (``mavlink_parameters.cpp``,
read in its source): a read of an unknown name or index, and a set of an unknown name, are answered with
PARAM_ERROR (MAV_PARAM_ERROR_DOES_NOT_EXIST, to the sender), where PX4 before PARAM_ERROR kept silent and
clients waited out their timeout; a set whose ``param_type`` is not the parameter's (INT32 for an integer,
REAL32 for a float) is neither applied nor answered. A rejected value is answered with the value kept,
and a STATUSTEXT says why. A value that changed is then sent again on every link, as PX4 announces a
changed parameter.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.params import ParamError, decode
from sitl_bridge.vehicle import Vehicle


def param_name(raw) -> str:
    """PARAM_*.param_id (16 characters, NUL-padded, bytes or str) -> the name."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


class ParamProtocol:
    """The parameter protocol of ``vehicle``; ``on_set`` runs after every PARAM_SET of a known parameter."""

    def __init__(self, vehicle: Vehicle, on_set: Callable[[], None]):
        self.vehicle = vehicle
        self.params = vehicle.params
        self.on_set = on_set

    def handlers(self) -> dict:
        return {"PARAM_REQUEST_LIST": self.on_param_request_list, "PARAM_REQUEST_READ": self.on_param_request_read,
                "PARAM_SET": self.on_param_set}

    def on_param_request_list(self, msg, link) -> None:
        for name in self.params.names:
            self.vehicle.send(link, self.params.param_value(link.mav, name))

    def on_param_request_read(self, msg, link) -> None:
        name = param_name(msg.param_id)
        if msg.param_index >= 0:
            if msg.param_index >= len(self.params):
                return self._does_not_exist(msg, link, "", msg.param_index)
            name = self.params.names[msg.param_index]
        if name in self.params.specs:
            self.vehicle.send(link, self.params.param_value(link.mav, name))
        else:
            self._does_not_exist(msg, link, name, -1)

    def on_param_set(self, msg, link) -> None:
        name = param_name(msg.param_id)
        if name not in self.params.specs:
            return self._does_not_exist(msg, link, name, -1)
        if msg.param_type != self.params.mav_type(name):
            return  # PX4 neither sets nor answers a value of another type (its PARAM_ERROR for it is a TODO)
        before = self.params[name]
        try:
            self.params.set(name, decode(msg.param_value, self.params.mav_type(name)))
        except ParamError as e:
            self.vehicle.statustext(mavlink.MAV_SEVERITY_WARNING, f"param {e}")
        self.on_set()
        self.vehicle.send(link, self.params.param_value(link.mav, name))
        if self.params[name] != before:  # and, as PX4, the change on every link (MAVSDK's subscriptions hear it)
            self.vehicle.broadcast(lambda mav, n=name: self.params.param_value(mav, n))

    def _does_not_exist(self, msg, link, name: str, index: int) -> None:
        """PARAM_ERROR to the sender: no parameter ``name`` (or at ``index``, when it is >= 0)."""
        self.vehicle.send(link, link.mav.param_error_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                                            name.encode("ascii", "replace")[:16], index,
                                                            mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST))
