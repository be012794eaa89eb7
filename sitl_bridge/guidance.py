"""The laws the flight modes fly by: from where the vehicle is and where it should be to a velocity-loop setpoint.

``Control`` is what the autopilot asks of the velocity loop (``sim.dynamics`` or JSBSim) for one tick.
Gains and limits are PX4 parameters (``MPC_XY_P``, ``MPC_XY_VEL_MAX``, ``MC_YAW_P``, ``MPC_YAWRAUTO_MAX``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sitl_bridge.setpoints import OffboardTarget


def wrap_pi(a: float) -> float:
    """An angle, rad, wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class Control:
    """What the autopilot asks of the velocity loop for one tick."""

    vel_ned: np.ndarray
    """Velocity setpoint, local NED, m/s (z used where not ``z_hold``)."""
    yaw_rate_rps: float
    z_ned: float
    """Altitude-hold target, local NED z, m (used where ``z_hold``)."""
    z_hold: bool
    active: bool
    """Fly this vehicle this tick (a vehicle resting on the ground is not simulated)."""
    ground_check: bool
    """Touching the ground is a collision (off while the autopilot handles ground contact itself)."""


def land_speed_mps(height_m: float, params) -> float:
    """The descent rate of a landing at ``height_m`` over home, m/s, as PX4's ``FlightTaskAuto`` sets it: the
    descent limit MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2, linear between
    (PX4's ``math::interpolate``, which returns the low value for a height at or below MPC_LAND_ALT2 first), and
    never faster than the sink limit MPC_Z_VEL_MAX_DN (PX4 caps it at MPC_Z_V_AUTO_DN, ours the velocity loop's)."""
    low_m, high_m = params["MPC_LAND_ALT2"], params["MPC_LAND_ALT1"]
    slow, fast = params["MPC_LAND_SPEED"], params["MPC_Z_VEL_MAX_DN"]
    if height_m <= low_m:
        speed = slow
    elif height_m >= high_m:
        speed = fast
    else:
        speed = slow + (fast - slow) * (height_m - low_m) / (high_m - low_m)
    return min(speed, fast)


def landing_time_s(height_m: float, params, home_height_m: float = 0.0, step_m: float = 0.1) -> float:
    """Seconds a landing at ``land_speed_mps`` takes from ``height_m`` above the ground down to it, with home
    ``home_height_m`` above the ground (the law reads the height over home, as PX4's does without a range
    finder), the time to reach each speed left out. A timeout that follows from the height, not the clock."""
    total, h = 0.0, max(float(height_m), 0.0)
    while h > 0.0:
        dh = min(step_m, h)
        total += dh / max(land_speed_mps(h - dh / 2 - home_height_m, params), 1e-3)
        h -= dh
    return total


def idle() -> Control:
    """Disarmed or crashed: nothing to fly."""
    return Control(vel_ned=np.zeros(3), yaw_rate_rps=0.0, z_ned=0.0, z_hold=False, active=False, ground_check=True)


def hold_position(pos_ned: np.ndarray, yaw_rad: float, target_ned: np.ndarray, target_yaw_rad: float,
                  params) -> Control:
    """Fly to ``target_ned`` (horizontal P, speed-limited; altitude held at its z) and turn to ``target_yaw_rad``."""
    v = params["MPC_XY_P"] * (target_ned[:2] - pos_ned[:2])
    speed = math.hypot(v[0], v[1])
    if speed > params["MPC_XY_VEL_MAX"]:
        v *= params["MPC_XY_VEL_MAX"] / speed
    yaw_rate = params["MC_YAW_P"] * wrap_pi(target_yaw_rad - yaw_rad)
    lim = math.radians(params["MPC_YAWRAUTO_MAX"])
    return Control(vel_ned=np.array([v[0], v[1], 0.0]), yaw_rate_rps=min(max(yaw_rate, -lim), lim),
                   z_ned=float(target_ned[2]), z_hold=True, active=True, ground_check=True)


def track_offboard(pos_ned: np.ndarray, yaw_rad: float, target: OffboardTarget, params) -> Control:
    """Follow an offboard target: velocity feed-forward plus position feedback on each axis it gives,
    altitude hold where it gives z, its yaw rate, or a turn to its yaw."""
    vel = np.zeros(3)
    for k in range(2):
        ff = target.vel_ned[k] if math.isfinite(target.vel_ned[k]) else 0.0
        fb = params["MPC_XY_P"] * (target.pos_ned[k] - pos_ned[k]) if math.isfinite(target.pos_ned[k]) else 0.0
        vel[k] = ff + fb
    z_hold = math.isfinite(target.pos_ned[2])
    z_sp = float(target.pos_ned[2]) if z_hold else 0.0
    vel[2] = target.vel_ned[2] if (not z_hold and math.isfinite(target.vel_ned[2])) else 0.0
    if math.isfinite(target.yaw_rate_rps):
        yaw_rate = float(target.yaw_rate_rps)
    elif math.isfinite(target.yaw_rad):
        yaw_rate = params["MC_YAW_P"] * wrap_pi(target.yaw_rad - yaw_rad)
    else:
        yaw_rate = 0.0
    return Control(vel_ned=vel, yaw_rate_rps=yaw_rate, z_ned=z_sp, z_hold=z_hold, active=True, ground_check=True)
