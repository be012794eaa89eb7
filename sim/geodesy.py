"""PX4's map projection (``lib/geo``): azimuthal equidistant about a reference point, spherical earth.

Used for every local <-> global conversion the autopilot makes (GLOBAL_POSITION_INT, HOME_POSITION,
fence vertices), so that a position agrees with a real PX4's to well under a centimetre within 1 km, and for
a real place's map (``sim.osm``): a building at a latitude and longitude lies where a PX4 vehicle's local
frame puts that latitude and longitude. The sphere is PX4's approximation: against the WGS-84 ellipsoid its
distances are off by a few parts in a thousand (the same for the vehicle, its map and its orders).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

EARTH_RADIUS_M = 6371000.0
"""PX4's CONSTANTS_RADIUS_OF_EARTH."""


@dataclass(frozen=True)
class MapProjection:
    """Reference point (degrees) of the local frame; ``project`` gives north/east metres from it."""

    lat0_deg: float
    lon0_deg: float

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(lat, lon) degrees -> (north, east) metres."""
        lat0, lon0 = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_dlon = math.cos(lon - lon0)
        arg = min(max(math.sin(lat0) * sin_lat + math.cos(lat0) * cos_lat * cos_dlon, -1.0), 1.0)
        c = math.acos(arg)
        k = 1.0 if abs(c) < 1e-15 else c / math.sin(c)
        north = k * (math.cos(lat0) * sin_lat - math.sin(lat0) * cos_lat * cos_dlon) * EARTH_RADIUS_M
        east = k * cos_lat * math.sin(lon - lon0) * EARTH_RADIUS_M
        return north, east

    def reproject(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(north, east) metres -> (lat, lon) degrees."""
        lat0, lon0 = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
        c = math.hypot(x, y)
        if c < 1e-15:
            return self.lat0_deg, self.lon0_deg
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
        return math.degrees(lat), (math.degrees(lon) + 540.0) % 360.0 - 180.0

    def project_many(self, lat_deg, lon_deg) -> tuple[np.ndarray, np.ndarray]:
        """``project`` over arrays of degrees: (north, east) metres, float64 arrays of their shape."""
        lat0, lon0 = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        lat, dlon = np.radians(np.asarray(lat_deg, float)), np.radians(np.asarray(lon_deg, float)) - lon0
        sin_lat, cos_lat, cos_dlon = np.sin(lat), np.cos(lat), np.cos(dlon)
        c = np.arccos(np.clip(math.sin(lat0) * sin_lat + math.cos(lat0) * cos_lat * cos_dlon, -1.0, 1.0))
        sin_c = np.sin(c)
        k = np.where(np.abs(c) < 1e-15, 1.0, c / np.where(sin_c == 0.0, 1.0, sin_c))
        north = k * (math.cos(lat0) * sin_lat - math.sin(lat0) * cos_lat * cos_dlon) * EARTH_RADIUS_M
        east = k * cos_lat * np.sin(dlon) * EARTH_RADIUS_M
        return north, east
