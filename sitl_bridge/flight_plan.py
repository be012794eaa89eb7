"""The mission (MAV_MISSION_TYPE_MISSION): its items as uploaded, what this autopilot can fly of them, and
each item's target in the local frame.

PX4 parses an uploaded item by its command and frame (``mavlink_mission.cpp``: an unknown command is
``MAV_MISSION_UNSUPPORTED``, a navigation item in a frame it does not know ``MAV_MISSION_UNSUPPORTED_FRAME``)
and keeps the list it accepted whole. This autopilot flies waypoints (hold time param1, acceptance
radius param2), take-off, land (at its latitude/longitude, or where it is when both are 0), return to
launch, and DO_CHANGE_SPEED (param2 m/s, -1 or 0 keep); the rest of PX4's commands are refused at upload,
so a client learns at once what will not be flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

M = mavlink
NAV_COMMANDS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
DO_COMMANDS = (M.MAV_CMD_DO_CHANGE_SPEED,)
GLOBAL_FRAMES = {M.MAV_FRAME_GLOBAL: "amsl", M.MAV_FRAME_GLOBAL_INT: "amsl",
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT: "home", M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "home"}
"""The frames of a position item, by where its altitude is measured from."""
MAX_MISSION_ITEMS = 500


class PlanError(Exception):
    """An upload this autopilot refuses; ``result`` is the MAV_MISSION_RESULT it answers."""

    def __init__(self, result: int, text: str):
        super().__init__(text)
        self.result = result


@dataclass(frozen=True)
class PlanItem:
    """One MISSION_ITEM_INT as uploaded (latitude/longitude in 1e-7 degrees): a mission item, or a rally point
    (``mission_type`` MAV_MISSION_TYPE_RALLY, ``sitl_bridge.rally``), sent back unchanged on download."""

    command: int
    frame: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    autocontinue: int = 1
    mission_type: int = M.MAV_MISSION_TYPE_MISSION

    def message(self, mav, seq: int, target_system: int, target_component: int, current: bool = False):
        return mav.mission_item_int_encode(target_system, target_component, seq, self.frame, self.command,
                                           int(current), self.autocontinue, self.param1, self.param2, self.param3,
                                           self.param4, self.x, self.y, self.z, self.mission_type)

    @property
    def is_nav(self) -> bool:
        return self.command in NAV_COMMANDS


def check_plan(items: list[PlanItem]) -> None:
    """PlanError for the first item this autopilot cannot fly (module docstring)."""
    for seq, it in enumerate(items):
        if it.command not in NAV_COMMANDS and it.command not in DO_COMMANDS:
            raise PlanError(M.MAV_MISSION_UNSUPPORTED, f"item {seq}: command {it.command} not supported")
        if it.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND):
            if it.frame not in GLOBAL_FRAMES:
                raise PlanError(M.MAV_MISSION_UNSUPPORTED_FRAME, f"item {seq}: frame {it.frame} not supported")
            if not -90e7 <= it.x <= 90e7:
                raise PlanError(M.MAV_MISSION_INVALID_PARAM5_X, f"item {seq}: latitude out of range")
            if not -180e7 <= it.y <= 180e7:
                raise PlanError(M.MAV_MISSION_INVALID_PARAM6_Y, f"item {seq}: longitude out of range")
            if not math.isfinite(it.z) and it.command != M.MAV_CMD_NAV_LAND:
                raise PlanError(M.MAV_MISSION_INVALID_PARAM7, f"item {seq}: altitude not finite")


def item_target_ned(item: PlanItem, projection, origin_alt_amsl_m: float, home_ned: np.ndarray,
                    here_ned: np.ndarray) -> np.ndarray:
    """Where a position item points, local NED: its latitude/longitude (here's when both are 0) and its
    altitude (above home, or above mean sea level; here's when not finite)."""
    target = np.array(here_ned, dtype=float)
    if item.x != 0 or item.y != 0:
        target[0], target[1] = projection.project(item.x * 1e-7, item.y * 1e-7)
    if math.isfinite(item.z):
        target[2] = home_ned[2] - item.z if GLOBAL_FRAMES.get(item.frame) == "home" else origin_alt_amsl_m - item.z
    return target
