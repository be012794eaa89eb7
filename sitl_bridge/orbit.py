"""MAV_CMD_DO_ORBIT and the ORBIT mode, as PX4's commander and its orbit flight task (FlightTaskOrbit) fly them.

The command (COMMAND_LONG or COMMAND_INT) switches an armed vehicle in the air to the orbit mode (PX4's
main mode POSCTL, sub mode ORBIT) and sets: param 1 the radius, m, signed (positive clockwise seen from
above; |r| in [1, MC_ORBIT_RAD_MAX], NaN keeps it, 1 m at the start); param 2 the tangential speed, m/s
(NaN keeps it, 1 m/s at the start), limited to MPC_XY_VEL_MAX and to sqrt(2 |r|) (PX4's 2 m/s^2 of
centripetal acceleration); param 3 the yaw behaviour (ORBIT_YAW_BEHAVIOUR: 0 front to the centre,
1 the initial heading, 2 uncontrolled, 3 front along the tangent, 4 by the yaw stick -- here as 2);
params 5, 6 the centre's latitude/longitude (NaN, or INT32_MAX in COMMAND_INT: where the vehicle is);
param 7 the altitude AMSL (NaN: where it is). The vehicle first flies to the nearest point of the circle,
then circles; ORBIT_EXECUTION_STATUS goes out while it orbits.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl_bridge.guidance import Control, hold_position, wrap_pi
from sitl_bridge.px4 import FlightMode, LandedState

M = mavlink
RADIUS_MIN_M = 1.0
RADIUS_MAX_M = 1000.0
"""PX4's MC_ORBIT_RAD_MAX default."""
CENTRIPETAL_MAX_MPS2 = 2.0
APPROACH_DONE_M = 2.0
"""Within this of the circle (horizontally), the approach ends and the orbit begins."""
INT32_MAX = 2**31 - 1


class Orbit:
    """The orbit of ``vehicle``: centre (local NED), signed radius, speed, yaw behaviour."""

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.centre_ned = np.zeros(3)
        self.radius_m = RADIUS_MIN_M
        self.speed_mps = 1.0
        self.yaw_behaviour = M.ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TO_CIRCLE_CENTER
        self.initial_yaw_rad = 0.0
        self.circling = False

    def command(self, p, is_int: bool) -> tuple[int, bool]:
        """DO_ORBIT's parameters -> (MAV_RESULT, whether to switch to the orbit mode now)."""
        v = self.vehicle
        if not v.armed or v.crashed or v.landed == LandedState.ON_GROUND:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, False
        radius = p[0] if math.isfinite(p[0]) else (self.radius_m if v.mode == FlightMode.ORBIT else RADIUS_MIN_M)
        if not RADIUS_MIN_M <= abs(radius) <= RADIUS_MAX_M:
            v.statustext(M.MAV_SEVERITY_CRITICAL, "Orbit radius limit exceeded")
            return M.MAV_RESULT_DENIED, False
        lat, lon = p[4], p[5]
        if is_int:
            lat, lon = (math.nan if lat == INT32_MAX else lat * 1e-7), (math.nan if lon == INT32_MAX else lon * 1e-7)
        centre = v.pos.copy() if v.mode != FlightMode.ORBIT else self.centre_ned.copy()
        if math.isfinite(lat) and math.isfinite(lon):
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                return M.MAV_RESULT_DENIED, False
            centre[0], centre[1] = v.projection.project(lat, lon)
        if math.isfinite(p[6]):
            centre[2] = v.origin_alt_amsl_m - p[6]
        speed = p[1] if math.isfinite(p[1]) else (self.speed_mps if v.mode == FlightMode.ORBIT else 1.0)
        if math.isfinite(p[2]) and int(p[2]) in range(5):
            self.yaw_behaviour = int(p[2])
        self.centre_ned, self.radius_m = centre, float(radius)
        self.speed_mps = float(np.clip(speed, -v.params["MPC_XY_VEL_MAX"], v.params["MPC_XY_VEL_MAX"]))
        limit = math.sqrt(CENTRIPETAL_MAX_MPS2 * abs(self.radius_m))
        self.speed_mps = float(np.clip(self.speed_mps, -limit, limit))
        if v.mode != FlightMode.ORBIT:
            self.initial_yaw_rad = v.yaw
        self.circling = False  # to the (new) circle first, as PX4's task approaches it again
        return M.MAV_RESULT_ACCEPTED, True

    def control(self) -> Control:
        """The velocity-loop setpoint: to the circle, then around it (clockwise for a positive radius)."""
        v, p = self.vehicle, self.vehicle.params
        off = v.pos[:2] - self.centre_ned[:2]
        dist = math.hypot(off[0], off[1])
        r = abs(self.radius_m)
        radial = off / dist if dist > 1e-6 else np.array([math.cos(v.yaw + math.pi), math.sin(v.yaw + math.pi)])
        nearest = self.centre_ned[:2] + radial * r
        if not self.circling and (abs(dist - r) > APPROACH_DONE_M or abs(v.pos[2] - self.centre_ned[2]) > 0.8):
            return hold_position(v.pos, v.yaw, np.array([*nearest, self.centre_ned[2]]), v.yaw, p)
        self.circling = True
        sign = 1.0 if self.radius_m > 0 else -1.0
        tangent = sign * np.array([-radial[1], radial[0]])  # clockwise (north -> east) for a positive radius
        speed = self.speed_mps  # negative: the other way round
        vel = tangent * speed + p["MPC_XY_P"] * (r - dist) * radial
        ctl = hold_position(v.pos, v.yaw, np.array([v.pos[0], v.pos[1], self.centre_ned[2]]), v.yaw, p)
        ctl.vel_ned[:2] = vel
        rate = speed / r * sign  # the heading turns with the vehicle around the centre
        b = self.yaw_behaviour
        if b == M.ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TO_CIRCLE_CENTER:
            target = math.atan2(-radial[1], -radial[0])
        elif b == M.ORBIT_YAW_BEHAVIOUR_HOLD_INITIAL_HEADING:
            target = self.initial_yaw_rad
        elif b == M.ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TANGENT_TO_CIRCLE:
            target = math.atan2(tangent[1] * speed, tangent[0] * speed)
        else:
            ctl.yaw_rate_rps = 0.0
            return ctl
        ff = 0.0 if b == M.ORBIT_YAW_BEHAVIOUR_HOLD_INITIAL_HEADING else rate
        ctl.yaw_rate_rps = ff + p["MC_YAW_P"] * wrap_pi(target - v.yaw)
        return ctl

    def execution_status(self, mav):
        """ORBIT_EXECUTION_STATUS while orbiting (None otherwise): time, signed radius, the centre (GLOBAL frame)."""
        v = self.vehicle
        if v.mode != FlightMode.ORBIT:
            return None
        lat, lon = v.projection.reproject(float(self.centre_ned[0]), float(self.centre_ned[1]))
        return mav.orbit_execution_status_encode(v.now_us, self.radius_m, M.MAV_FRAME_GLOBAL, round(lat * 1e7),
                                                 round(lon * 1e7), float(v.origin_alt_amsl_m - self.centre_ned[2]))
