"""Pure geometry of a flight in the mission's frame: how far inside the fence a position is, and the way down at
the delivery point."""

from __future__ import annotations

import numpy as np

LANDING_CLEARANCE_M = 1.0
"""A way down counts as clear when nothing comes within this of it (the drone's 0.4 m radius, 0.6 m to spare)."""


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
