"""The vehicle against the ceiling of the fence in force, watched during a fuzz.

PX4's geofence ceiling is GF_MAX_VER_DIST above home (0: none), acted on unless GF_ACTION is none or a warning;
any client may change both, and home too (DO_SET_HOME where the vehicle is, in the air as well: the ceiling moves
with it). So the ceiling "in force" is the one of the parameters and home of the moment, and a vehicle leaves it
only if it was inside it since it came into force and then climbs past it: a ceiling lowered below the vehicle,
or a home moved over it, is not a climb. ``CeilingWatch.sample`` reads the vehicle (from the fuzz's thread: it
reads, never writes) and keeps the worst such excess; ``figures`` says it, with the fence and parameters in force
at the end.
"""

from __future__ import annotations

import math

from sitl_bridge.px4 import GeofenceAction

FENCE_PARAMS = ("GF_ACTION", "GF_MAX_VER_DIST", "GF_MAX_HOR_DIST", "GF_PREDICT")


def ceiling_over_home_m(params) -> float | None:
    """The ceiling over home the autopilot acts on, m, or None (none set, or an action that does not act)."""
    ceiling = float(params["GF_MAX_VER_DIST"])
    return ceiling if GeofenceAction.acts(params["GF_ACTION"]) and ceiling > 0 else None


class CeilingWatch:
    """Samples of one vehicle (``sitl_bridge.vehicle.Vehicle``) against the ceiling in force."""

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.samples = 0
        self.highest_m = 0.0
        """The highest the vehicle was above the local origin (the ground at the take-off point), m."""
        self.worst_excess_m = 0.0
        """How far above the ceiling in force it climbed at worst, m (0: never)."""
        self.worst = None
        """The sample of the worst excess: height over home, the ceiling, GF_PREDICT."""
        self.climbs_out = 0
        """How many times it climbed from inside the ceiling in force to above it."""
        self.home_moves = 0
        self._key = None
        self._inside = False
        self._above = False

    def sample(self) -> None:
        v = self.vehicle
        pos, home = v.pos.copy(), v.home_ned.copy()
        ceiling = ceiling_over_home_m(v.params)
        over_home = float(home[2] - pos[2])
        self.samples += 1
        self.highest_m = max(self.highest_m, float(-pos[2]))
        key = (ceiling, float(home[2]))
        if self._key is not None and key[1] != self._key[1]:
            self.home_moves += 1
        if key != self._key:  # a new ceiling in force: judged once the vehicle has been inside it
            self._key, self._inside, self._above = key, ceiling is not None and over_home <= ceiling, False
            return
        if ceiling is None:
            return
        if over_home <= ceiling:
            self._inside, self._above = True, False
            return
        if not self._inside:
            return
        if not self._above:
            self.climbs_out += 1
            self._above = True
        if over_home - ceiling > self.worst_excess_m:
            self.worst_excess_m = over_home - ceiling
            self.worst = {"over_home_m": round(over_home, 2), "ceiling_m": ceiling,
                          "GF_PREDICT": int(v.params["GF_PREDICT"])}

    def figures(self) -> dict:
        """The watch's figures and the fence in force now (its parameters, zones, home)."""
        v = self.vehicle
        zones = v.geofence.zones
        return {"samples": self.samples, "highest_m": round(self.highest_m, 1),
                "ceiling_worst_excess_m": round(self.worst_excess_m, 2), "ceiling_worst": self.worst,
                "ceiling_climbs_out": self.climbs_out, "home_moves": self.home_moves,
                "fence_in_force": {**{name: float(v.params[name]) for name in FENCE_PARAMS},
                                   "ceiling_m": ceiling_over_home_m(v.params),
                                   "polygons": len(zones.polygons), "circles": len(zones.circles),
                                   "home_m": round(-float(v.home_ned[2]), 1)},
                "height_over_home_m": round(float(v.home_ned[2] - v.pos[2]), 1)
                if all(map(math.isfinite, v.pos)) else None}
