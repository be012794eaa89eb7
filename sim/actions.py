"""The two discrete action sets of the paper (Tables 2 and 3), as pure functions to setpoints.

``horizontal`` (3 actions, fixed cruise altitude): 0 turn left 30 deg, 1 forward at 4 m/s for one
step, 2 turn right 24 deg. A turn is flown hovering in place: zero velocity and a constant yaw rate
for the whole step (30 or 24 deg per step). Altitude is held at the cruise altitude by PX4's position
loop (a z setpoint).

``vertical`` (6 actions, 3D): the body-frame (forward-right-down) velocity setpoint changes by
0: +0.5 x, 1: -0.5 x, 2: +0.5 y, 3: -0.5 y, 4: +0.5 z (down), 5: -0.5 z (up) m/s, clipped to PX4's
limits (horizontal norm 5 m/s, up 3 m/s, down 1.5 m/s). The heading stays as it was at the start.
"""

from __future__ import annotations

import math

import numpy as np

ACTION_SETS = ("horizontal", "vertical")
N_ACTIONS = {"horizontal": 3, "vertical": 6}

TURN_LEFT_DEG = 30.0
TURN_RIGHT_DEG = 24.0
FORWARD_MPS = 4.0
DELTA_V_MPS = 0.5
HORIZONTAL_ACTION_NAMES = ("left", "forward", "right")
VERTICAL_ACTION_NAMES = ("+x", "-x", "+y", "-y", "+z(down)", "-z(up)")

# body-frame velocity change per vertical action, (6, 3) forward-right-down, m/s
VERTICAL_DELTAS_FRD = DELTA_V_MPS * np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)


def horizontal_setpoint(action: np.ndarray, yaw_rad: np.ndarray, step_s: float):
    """Horizontal set: action (N,) int in {0, 1, 2} -> (vel_ned (N, 3), yaw_rate_rps (N,)).

    Velocity is along the heading at the start of the step; the z component is unused (altitude hold).
    """
    action = np.asarray(action)
    forward = action == 1
    vel = np.zeros((action.shape[0], 3))
    vel[forward, 0] = FORWARD_MPS * np.cos(yaw_rad[forward])
    vel[forward, 1] = FORWARD_MPS * np.sin(yaw_rad[forward])
    yaw_rate = np.where(action == 0, -math.radians(TURN_LEFT_DEG) / step_s,
                        np.where(action == 2, math.radians(TURN_RIGHT_DEG) / step_s, 0.0))
    return vel, yaw_rate


def vertical_setpoint(action: np.ndarray, vel_sp_frd: np.ndarray, xy_max_mps: float = 5.0,
                      up_max_mps: float = 3.0, down_max_mps: float = 1.5) -> np.ndarray:
    """Vertical set: action (N,) in 0..5 and the current body setpoint (N, 3) FRD -> new (N, 3) FRD.

    The horizontal norm is clipped to ``xy_max_mps`` (PX4's MPC_XY_VEL_MAX), z to [-up, +down].
    """
    new = vel_sp_frd + VERTICAL_DELTAS_FRD[np.asarray(action)]
    h = np.hypot(new[:, 0], new[:, 1])
    scale = np.where(h > xy_max_mps, xy_max_mps / np.maximum(h, 1e-12), 1.0)
    new[:, 0] *= scale
    new[:, 1] *= scale
    new[:, 2] = np.clip(new[:, 2], -up_max_mps, down_max_mps)
    return new


def frd_to_ned(vel_frd: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """Rotate body forward-right-down vectors (N, 3) by the heading (N,) to NED (N, 3)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    out = np.empty_like(vel_frd)
    out[:, 0] = c * vel_frd[:, 0] - s * vel_frd[:, 1]
    out[:, 1] = s * vel_frd[:, 0] + c * vel_frd[:, 1]
    out[:, 2] = vel_frd[:, 2]
    return out
