"""Rally points (MAV_MISSION_TYPE_RALLY): stored and sent back, as PX4's mission manager keeps them.

PX4 (``mavlink_mission.cpp``, read in its source) takes a rally list of MAV_CMD_NAV_RALLY_POINT items
in a global frame and stores them; its return mode may then head for the nearest one (RTL_TYPE). Here
they are stored (``flight_plan.PlanItem``s of the rally type), listed, downloaded and cleared, and return
mode still flies home: the rally points are kept for the clients that upload them (MAVSDK's
``upload_rally_points``, QGroundControl's plans).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.flight_plan import PlanItem

M = mavlink
MAX_RALLY_ITEMS = 128
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_INT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)


class RallyError(ValueError):
    """An uploaded rally list is invalid; ``result`` is the MAV_MISSION_RESULT to answer with."""

    def __init__(self, seq: int, message: str, result: int):
        super().__init__(f"rally item {seq}: {message}")
        self.seq, self.result = seq, result


def check_rally(items: list[PlanItem]) -> None:
    """RallyError unless every item is a rally point in a global frame with a valid position."""
    for seq, item in enumerate(items):
        if item.command != M.MAV_CMD_NAV_RALLY_POINT:
            raise RallyError(seq, f"command {item.command} is not a rally point", M.MAV_MISSION_UNSUPPORTED)
        if item.frame not in GLOBAL_FRAMES:
            raise RallyError(seq, f"frame {item.frame} is not a global frame", M.MAV_MISSION_UNSUPPORTED_FRAME)
        if abs(item.x) > 900_000_000:
            raise RallyError(seq, "latitude out of range", M.MAV_MISSION_INVALID_PARAM5_X)
        if abs(item.y) > 1_800_000_000:
            raise RallyError(seq, "longitude out of range", M.MAV_MISSION_INVALID_PARAM6_Y)
