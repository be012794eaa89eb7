"""The autopilot-side geo-fence: MAVLink fence items -> zones, containment and breach prediction.

Zones follow PX4 (``navigator/geofence``): the vehicle must be inside at least one inclusion zone
(polygon or circle) when there is any, outside every exclusion zone, within GF_MAX_HOR_DIST of home
and below GF_MAX_VER_DIST above home (0 = that limit off). A breach is *predicted* when the point the
vehicle would stop at, braking from its current velocity, lies outside: the autopilot then holds at
the last position whose stopping point was inside, so it stops inside and never oscillates across
the line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim.geodesy import MapProjection

POLYGON_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RETURN_POINT = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT
FENCE_COMMANDS = (POLYGON_INCLUSION, POLYGON_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION, RETURN_POINT)
GLOBAL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)

STOP_TIME_S = 0.8
"""Braking time constant of the velocity loop: the stopping distance is |v| * STOP_TIME_S + STOP_MARGIN_M."""
STOP_MARGIN_M = 0.3


@dataclass(frozen=True)
class FenceItem:
    """One MISSION_ITEM_INT of a fence (what a client uploaded, sent back unchanged on download)."""

    command: int
    frame: int
    param1: float
    x: int  # latitude * 1e7
    y: int  # longitude * 1e7
    z: float = 0.0

    def message(self, mav: mavlink.MAVLink, seq: int, target_system: int, target_component: int):
        return mav.mission_item_int_encode(target_system, target_component, seq, self.frame, self.command, 0, 1,
                                           self.param1, 0.0, 0.0, 0.0, self.x, self.y, self.z,
                                           mavlink.MAV_MISSION_TYPE_FENCE)


class FenceError(ValueError):
    """An uploaded fence is invalid; ``result`` is the MAV_MISSION_RESULT to answer with."""

    def __init__(self, seq: int, message: str, result: int = mavlink.MAV_MISSION_INVALID):
        super().__init__(f"fence item {seq}: {message}")
        self.seq, self.result = seq, result


@dataclass(frozen=True)
class Zones:
    """Fence zones in the local frame (north, east metres about the projection's reference)."""

    polygons: tuple[tuple[bool, np.ndarray], ...] = ()  # (inclusion, (K, 2) vertices)
    circles: tuple[tuple[bool, float, float, float], ...] = ()  # (inclusion, north, east, radius)

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles


def parse_items(items: list[FenceItem], projection: MapProjection) -> Zones:
    """Validate a fence upload and build its zones. Raises FenceError naming the bad item."""
    polygons, circles = [], []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command not in FENCE_COMMANDS:
            raise FenceError(i, f"command {it.command} is not a fence item", mavlink.MAV_MISSION_UNSUPPORTED)
        if it.frame not in GLOBAL_FRAMES:
            raise FenceError(i, f"frame {it.frame} is not a global frame", mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
        if not (-90e7 <= it.x <= 90e7 and -180e7 <= it.y <= 180e7):
            raise FenceError(i, f"latitude/longitude {it.x}, {it.y} out of range", mavlink.MAV_MISSION_INVALID_PARAM5_X)
        if it.command in (POLYGON_INCLUSION, POLYGON_EXCLUSION):
            if not math.isfinite(it.param1) or it.param1 != int(it.param1) or not 3 <= it.param1 <= 1024:
                raise FenceError(i, f"polygon vertex count {it.param1} must be an integer in [3, 1024]",
                                 mavlink.MAV_MISSION_INVALID_PARAM1)
            count = int(it.param1)
            if i + count > len(items):
                raise FenceError(i, f"polygon of {count} vertices runs past the last item")
            vertices = []
            for j in range(i, i + count):
                v = items[j]
                if v.command != it.command or v.param1 != it.param1:
                    raise FenceError(j, "polygon vertices must share the command and vertex count of the first")
                if not (-90e7 <= v.x <= 90e7 and -180e7 <= v.y <= 180e7):
                    raise FenceError(j, "latitude/longitude out of range", mavlink.MAV_MISSION_INVALID_PARAM5_X)
                vertices.append(projection.project(v.x * 1e-7, v.y * 1e-7))
            polygons.append((it.command == POLYGON_INCLUSION, np.asarray(vertices, dtype=np.float64)))
            i += count
            continue
        if it.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
            if not (math.isfinite(it.param1) and it.param1 >= 0):
                raise FenceError(i, f"circle radius {it.param1} must be a number >= 0",
                                 mavlink.MAV_MISSION_INVALID_PARAM1)
            n, e = projection.project(it.x * 1e-7, it.y * 1e-7)
            circles.append((it.command == CIRCLE_INCLUSION, n, e, float(it.param1)))
        i += 1
    return Zones(tuple(polygons), tuple(circles))


def without_areas_missing_home(zones: Zones, home_ne) -> tuple[Zones, int]:
    """The zones less the inclusion areas that do not contain home, and how many those were: PX4's navigator
    (geofence.cpp) drops them when it loads a fence with a valid home ("Geofence invalid, doesn't contain Home
    position"). A circle of radius 0 -- MAVSDK's geofence example sends one, as a placeholder -- contains
    nothing, so it goes."""
    n, e = float(home_ne[0]), float(home_ne[1])
    polygons = tuple(p for p in zones.polygons if not p[0] or _in_polygon(p[1], n, e))
    circles = tuple(c for c in zones.circles if not c[0] or math.hypot(n - c[1], e - c[2]) < c[3])
    dropped = len(zones.polygons) + len(zones.circles) - len(polygons) - len(circles)
    return Zones(polygons, circles), dropped


def _in_polygon(vertices: np.ndarray, north: float, east: float) -> bool:
    inside = False
    k = len(vertices)
    for a in range(k):
        n1, e1 = vertices[a]
        n2, e2 = vertices[(a + 1) % k]
        if (e1 > east) != (e2 > east):
            n_cross = n1 + (east - e1) * (n2 - n1) / (e2 - e1)
            if north < n_cross:
                inside = not inside
    return inside


def box_items(projection: MapProjection, north_min: float, north_max: float, east_min: float, east_max: float):
    """A mission's fence box as an inclusion polygon of four vertices (counter-clockwise seen from above)."""
    corners = ((north_min, east_min), (north_max, east_min), (north_max, east_max), (north_min, east_max))
    items = []
    for n, e in corners:
        lat, lon = projection.reproject(n, e)
        items.append(FenceItem(POLYGON_INCLUSION, mavlink.MAV_FRAME_GLOBAL_INT, 4.0,
                               round(lat * 1e7), round(lon * 1e7)))
    return items


@dataclass
class Geofence:
    """Zones plus PX4's distance limits, relative to home."""

    zones: Zones = field(default_factory=Zones)
    items: list[FenceItem] = field(default_factory=list)
    max_hor_dist_m: float = 0.0
    max_ver_dist_m: float = 0.0

    def contains(self, pos_ned: np.ndarray, home_ned: np.ndarray) -> bool:
        north, east, down = float(pos_ned[0]), float(pos_ned[1]), float(pos_ned[2])
        if self.max_hor_dist_m > 0 and math.hypot(north - home_ned[0], east - home_ned[1]) > self.max_hor_dist_m:
            return False
        if self.max_ver_dist_m > 0 and home_ned[2] - down > self.max_ver_dist_m:
            return False
        had_inclusion = inside_inclusion = False
        for inclusion, vertices in self.zones.polygons:
            inside = _in_polygon(vertices, north, east)
            if inclusion:
                had_inclusion = True
                inside_inclusion |= inside
            elif inside:
                return False
        for inclusion, cn, ce, radius in self.zones.circles:
            inside = math.hypot(north - cn, east - ce) <= radius
            if inclusion:
                had_inclusion = True
                inside_inclusion |= inside
            elif inside:
                return False
        return inside_inclusion or not had_inclusion

    @property
    def active(self) -> bool:
        return not self.zones.empty or self.max_hor_dist_m > 0 or self.max_ver_dist_m > 0


def stopping_point(pos_ned: np.ndarray, vel_ned: np.ndarray) -> np.ndarray:
    """Where the vehicle would come to rest braking now: along the velocity, |v| * STOP_TIME_S + margin."""
    speed = float(np.linalg.norm(vel_ned))
    if speed < 1e-6:
        return np.asarray(pos_ned, dtype=np.float64).copy()
    return pos_ned + vel_ned / speed * (speed * STOP_TIME_S + STOP_MARGIN_M)
