"""The delivery task: reward (paper Eq. 11), outcomes and the best possible return."""

from __future__ import annotations

import math

import numpy as np

from sim.actions import DELTA_V_MPS, FORWARD_MPS

SUCCESS_REWARD = 100.0
FAILURE_REWARD = -100.0
STEP_PENALTY = -1.0
OUTCOMES = ("success", "collision", "geofence", "timeout")


def step_reward(d_prev_m: np.ndarray, d_now_m: np.ndarray, success: np.ndarray, failure: np.ndarray) -> np.ndarray:
    """+100 on success, -100 on collision or geofence breach, else -1 + (d_prev - d_now). (N,) float32."""
    r = STEP_PENALTY + (d_prev_m - d_now_m)
    r = np.where(success, SUCCESS_REWARD, r)
    r = np.where(failure, FAILURE_REWARD, r)
    return r.astype(np.float32)


def best_possible_return(distance_m: float, goal_radius_m: float, actions: str, step_s: float = 1.0,
                         xy_max_mps: float = 5.0) -> float:
    """Upper bound on an episode's return: the straight line at the action set's best speed profile.

    Every non-terminal step earns -1 + the metres it gains; the terminal step earns +100. Flying the
    straight line with ideal tracking, step i gains s_i metres (horizontal: 4 m per step; vertical:
    the setpoint ramps by 0.5 m/s per step up to 5 m/s, gaining the mean of the two setpoints), and
    the episode ends on the first step that brings the distance within the goal radius. For D1
    (145.2 m, horizontal) this is 100 + 3 * 35 = 205, the paper's best flights' level (204.75).
    """
    remaining = distance_m
    total = 0.0
    v = 0.0
    while True:
        if actions == "horizontal":
            gain = FORWARD_MPS * step_s
        else:
            v_next = min(v + DELTA_V_MPS, xy_max_mps)
            gain = 0.5 * (v + v_next) * step_s
            v = v_next
        if remaining - gain <= goal_radius_m:
            return SUCCESS_REWARD + total
        remaining -= gain
        total += STEP_PENALTY + gain
        if total < -1e6:
            return math.nan
