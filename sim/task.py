"""The delivery task, defined once for training, flight over MAVLink and the bridge.

- ``TaskSpec``: what the agent observes and what its actions are (state, action set, frame stack, the
  observation options). A training config embeds it and a saved model carries it.
- ``draw_starts``: where an episode starts, drawn from the vehicle's generator in one fixed order, and
  the vehicle's noise keys; ``sim.env`` starts its episodes with it and ``sitl_bridge`` its vehicles.
- ``ActionDecoder``: actions -> velocity-loop setpoints (``sim.dynamics.Setpoint``), holding the vertical
  set's body-frame velocity setpoint between steps.
- ``Judge``: the reward (paper Eq. 11) and how an episode ends, from the vehicles' positions and the
  events the physics (or the autopilot) reports. ``Judge.events_at`` is the fence and goal check on a
  reported position, the same one the physics makes every sub-step (``sim.dynamics.fence_goal_event``).

``sim.env.DeliveryVecEnv.step`` is physics + decoder + judge; ``agent.fly`` is telemetry -> observer ->
network -> decoder, with the judge deciding the outcome. Everything here is batched over N vehicles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sim.actions import (
    ACTION_SETS,
    DELTA_V_MPS,
    FORWARD_MPS,
    N_ACTIONS,
    frd_to_ned,
    horizontal_setpoint,
    vertical_setpoint,
)
from sim.config import ConfigError
from sim.dynamics import EVENT_COLLISION, EVENT_GEOFENCE, EVENT_SUCCESS, Setpoint, VelocityLoop, fence_goal_events
from sim.mission import Mission, Noise
from sim.observe import SCALAR_NAMES, STATES, image_shape

SUCCESS_REWARD = 100.0
FAILURE_REWARD = -100.0
STEP_PENALTY = -1.0
OUTCOMES = ("success", "collision", "geofence", "timeout")
EVENT_OUTCOMES = {EVENT_SUCCESS: "success", EVENT_COLLISION: "collision", EVENT_GEOFENCE: "geofence"}
"""The outcome each terminal event stands for (the time limit is the fourth outcome, ``timeout``)."""
DRONE_RADIUS_M = 0.4
"""The vehicle's collision sphere, m: closer to an obstacle than this is a collision."""
DEFAULT_ACTIONS = {"cnn": "horizontal", "jnn2d": "horizontal", "jnn3d": "vertical"}
"""The paper's pairing of states and action sets."""


# ---------------------------------------------------------------------- what the agent sees and does
@dataclass(frozen=True)
class TaskSpec:
    """The agent's side of the task. Valid on construction (``ConfigError`` naming the field otherwise)."""

    state: str = "jnn3d"
    """The state and its network: cnn, jnn2d or jnn3d (``sim.observe``)."""
    actions: str = ""
    """horizontal or vertical (``sim.actions``); empty: the paper's pairing (``DEFAULT_ACTIONS``), which
    the spec then holds."""
    frame_stack: int = 1
    """Depth frames per observation, newest last."""
    observe_setpoint: bool = False
    """Vertical actions only, not in the paper: append the body velocity setpoint (forward, right, down) /
    MPC_XY_VEL_MAX to the scalars -- without it the state does not say how fast the vehicle is meant to fly."""
    observe_bearing: bool = False
    """States with scalars, not in the paper: append the goal's relative bearing as (cos, sin)."""

    def __post_init__(self) -> None:
        if self.actions == "" and self.state in DEFAULT_ACTIONS:
            object.__setattr__(self, "actions", DEFAULT_ACTIONS[self.state])
        self.validate()

    def validate(self) -> None:
        if self.state not in STATES:
            raise ConfigError("state", f"state must be one of {STATES}, got {self.state!r}")
        if self.actions not in ACTION_SETS:
            raise ConfigError("actions", f"actions must be one of {ACTION_SETS}, got {self.actions!r}")
        if isinstance(self.frame_stack, bool) or not (isinstance(self.frame_stack, int) and self.frame_stack >= 1):
            raise ConfigError("frame_stack", f"frame_stack must be a positive integer, got {self.frame_stack!r}")
        if self.observe_setpoint and (self.actions != "vertical" or self.state not in SCALAR_NAMES):
            raise ConfigError("observe_setpoint", "observe_setpoint needs the vertical actions and a state with "
                                                  "scalars (jnn2d, jnn3d)")
        if self.observe_bearing and self.state not in SCALAR_NAMES:
            raise ConfigError("observe_bearing", "observe_bearing needs a state with scalars (jnn2d, jnn3d)")

    @property
    def n_actions(self) -> int:
        return N_ACTIONS[self.actions]

    @property
    def n_scalars(self) -> int:
        """Scalars per observation: the state's, then 3 for the setpoint and 2 for the bearing (0 for cnn)."""
        if self.state not in SCALAR_NAMES:
            return 0
        return len(SCALAR_NAMES[self.state]) + 3 * self.observe_setpoint + 2 * self.observe_bearing

    def image_shape(self, band_rows: int, width: int) -> tuple[int, int, int]:
        """(frame_stack, height, width) of the observation's image."""
        return (self.frame_stack, *image_shape(self.state, band_rows, width))



TASK_KEYS_BEFORE_SPEC = ("net", "actions", "frame_stack", "observe_setpoint", "observe_bearing")
"""The task's fields in a config or model file written before ``TaskSpec``: at the top level, the state as ``net``."""


def nest_task(saved: dict) -> dict:
    """Saved data (a training config, a model's metadata) with the task's fields under ``task:``, moved there
    from the top level where the data was written before ``TaskSpec`` (``net`` becoming ``state``; a field
    the file predates then has its default)."""
    if not isinstance(saved, dict):
        raise ConfigError("", "expected a mapping")
    flat = {k: saved[k] for k in TASK_KEYS_BEFORE_SPEC if k in saved}
    if not flat:
        return saved
    if "task" in saved:
        raise ConfigError(next(iter(flat)), "belongs under task: (or give no task: at all)")
    task = {("state" if k == "net" else k): v for k, v in flat.items()}
    return {k: v for k, v in saved.items() if k not in flat} | {"task": task}


# ---------------------------------------------------------------------- where an episode starts
class Starts(NamedTuple):
    """Start poses and noise keys of the vehicles drawn, in the order of the generators given."""

    north_east_m: np.ndarray  # (K, 2) local NED, m
    yaw_rad: np.ndarray  # (K,)
    motion_key: np.ndarray  # (K,) uint64: the velocity-tracking noise
    depth_key: np.ndarray  # (K,) uint64: the depth noise (``sim.camera.frame_keys``)


def draw_starts(mission: Mission | Sequence[Mission], noise: Noise, rngs: Sequence[np.random.Generator]) -> Starts:
    """One start per generator: the mission's start (or generator j's own mission's) with its jitter, then the
    two noise keys.

    The draw order is fixed -- north and east jitter (only when ``noise.start_pos_m`` > 0), the heading
    jitter, the keys -- so an episode is the same wherever it is flown (environment or bridge).
    """
    k = len(rngs)
    ne, yaw = np.zeros((k, 2)), np.zeros(k)
    keys = np.zeros((k, 2), dtype=np.uint64)
    jit = noise.start_pos_m
    missions = [mission] * k if isinstance(mission, Mission) else list(mission)
    if len(missions) != k:
        raise ValueError(f"expected one mission or {k}, got {len(missions)}")
    for j, (m, rng) in enumerate(zip(missions, rngs)):
        dn, de = rng.uniform(-jit, jit, size=2) if jit > 0 else (0.0, 0.0)
        dyaw = rng.uniform(-1.0, 1.0) * math.radians(noise.start_yaw_deg)
        ne[j] = (m.start.north_m + dn, m.start.east_m + de)
        yaw[j] = math.radians(m.start.yaw_deg) + dyaw
        keys[j] = rng.integers(0, 2**63, size=2, dtype=np.uint64)
    return Starts(ne, yaw, keys[:, 0].copy(), keys[:, 1].copy())


QUIET = Noise(start_pos_m=0.0, start_yaw_deg=0.0, accel_mps2=0.0, depth_frac=0.0)
"""No noise at all (``noise=False``): no start jitter, exact velocity tracking, exact depth."""


# ---------------------------------------------------------------------- actions -> setpoints
class ActionDecoder:
    """Actions of N vehicles -> the velocity-loop setpoint of the coming step (mission frame).

    Horizontal: a velocity along the heading or a yaw rate, altitude held at the cruise altitude (z
    setpoint). Vertical: the body setpoint changes by 0.5 m/s per action, clipped to the loop's limits,
    and is flown in the frame of the heading at the start of the episode, z free.
    """

    def __init__(self, actions: str, num: int, step_s: float, cruise_alt_m: float, loop: VelocityLoop):
        if actions not in ACTION_SETS:
            raise ValueError(f"actions must be one of {ACTION_SETS}, got {actions!r}")
        self.actions, self.num, self.step_s, self.loop = actions, num, step_s, loop
        self.z_ned = np.full(num, -cruise_alt_m)
        self.vel_sp_frd = np.zeros((num, 3))
        """(N, 3) the vertical set's body velocity setpoint, forward-right-down, m/s."""
        self.heading0 = np.zeros(num)
        """(N,) the heading at the start of the episode, rad: the frame of ``vel_sp_frd``."""

    def reset(self, mask: np.ndarray, yaw_rad: np.ndarray) -> None:
        """New episodes for ``mask`` (N,) bool; ``yaw_rad`` (N,) their headings now."""
        self.vel_sp_frd[mask] = 0.0
        self.heading0[mask] = yaw_rad[mask]

    def decode(self, actions: np.ndarray, yaw_rad: np.ndarray, active: np.ndarray | None = None) -> Setpoint:
        """Actions (N,) int and headings (N,) rad -> the setpoint; only ``active`` vehicles' state moves."""
        n = self.num
        if self.actions == "horizontal":
            vel, yaw_rate = horizontal_setpoint(actions, yaw_rad, self.step_s)
            return Setpoint(vel, yaw_rate, self.z_ned.copy(), np.ones(n, dtype=bool))
        lp = self.loop
        new = vertical_setpoint(actions, self.vel_sp_frd, lp.MPC_XY_VEL_MAX, lp.MPC_Z_VEL_MAX_UP, lp.MPC_Z_VEL_MAX_DN)
        moved = np.ones(n, dtype=bool) if active is None else active
        self.vel_sp_frd[moved] = new[moved]
        return self.current()

    def current(self) -> Setpoint:
        """The setpoint in force without a new action: at an episode's start, a hover."""
        n = self.num
        if self.actions == "horizontal":
            return Setpoint(np.zeros((n, 3)), np.zeros(n), self.z_ned.copy(), np.ones(n, dtype=bool))
        return Setpoint(frd_to_ned(self.vel_sp_frd, self.heading0), np.zeros(n), self.z_ned.copy(),
                        np.zeros(n, dtype=bool))


# ---------------------------------------------------------------------- reward and outcome
def step_reward(d_prev_m: np.ndarray, d_now_m: np.ndarray, success: np.ndarray, failure: np.ndarray) -> np.ndarray:
    """+100 on success, -100 on collision or geofence breach, else -1 + (d_prev - d_now). (N,) float32."""
    r = STEP_PENALTY + (d_prev_m - d_now_m)
    r = np.where(success, SUCCESS_REWARD, r)
    r = np.where(failure, FAILURE_REWARD, r)
    return r.astype(np.float32)


class Verdict(NamedTuple):
    """One step's judgement of N vehicles."""

    reward: np.ndarray  # (N,) float32
    terminated: np.ndarray  # (N,) bool: success, collision or geofence
    truncated: np.ndarray  # (N,) bool: the time limit


class Judge:
    """Reward and the end of the episode for N vehicles flying ``mission``, step by step."""

    def __init__(self, mission: Mission, num: int):
        self.mission, self.num = mission, num
        self.goal_ned = np.tile([mission.destination.north_m, mission.destination.east_m, -mission.cruise_alt_m],
                                (num, 1))
        """(N, 3) the goal: the cruise altitude above the destination."""
        self.fence_ned = np.tile(mission.geofence.box_ned(), (num, 1))
        """(N, 6) each vehicle's fence box, NED (``Geofence.box_ned``)."""
        self.d_prev = np.zeros(num)
        self.steps = np.zeros(num, dtype=np.int64)
        """(N,) steps taken in the current episode."""

    def assign(self, index: int, task: Mission) -> None:
        """Vehicle ``index`` flies ``task`` from its next episode (its destination and fence; the rules -- goal
        radius, time limit -- stay the judge's mission's)."""
        self.goal_ned[index] = (task.destination.north_m, task.destination.east_m, -task.cruise_alt_m)
        self.fence_ned[index] = task.geofence.box_ned()

    def goal_distance(self, pos_ned: np.ndarray) -> np.ndarray:
        """(N,) horizontal distance to the destination, m."""
        off = self.goal_ned[:, :2] - pos_ned[:, :2]
        return np.hypot(off[:, 0], off[:, 1])

    def reset(self, mask: np.ndarray, pos_ned: np.ndarray) -> None:
        """New episodes for ``mask`` (N,) bool, starting at ``pos_ned`` (N, 3)."""
        self.d_prev[mask] = self.goal_distance(pos_ned)[mask]
        self.steps[mask] = 0

    def step(self, pos_ned: np.ndarray, event: np.ndarray, active: np.ndarray) -> Verdict:
        """The step that ended at ``pos_ned`` (N, 3) with ``event`` (N,) EVENT_*; inactive vehicles get 0."""
        self.steps[active] += 1
        d_now = self.goal_distance(pos_ned)
        success = event == EVENT_SUCCESS
        failure = (event == EVENT_COLLISION) | (event == EVENT_GEOFENCE)
        reward = step_reward(self.d_prev, d_now, success, failure)
        reward[~active] = 0.0
        self.d_prev = d_now
        terminated = active & (success | failure)
        truncated = active & ~terminated & (self.steps >= self.mission.time_limit_steps)
        return Verdict(reward, terminated, truncated)

    def events_at(self, pos_ned: np.ndarray) -> np.ndarray:
        """(N,) EVENT_GEOFENCE, EVENT_SUCCESS or EVENT_NONE for reported positions (N, 3): the physics'
        own fence and goal check (a collision is the physics' or the autopilot's to report)."""
        return fence_goal_events(pos_ned, self.fence_ned, self.goal_ned[:, :2], self.mission.goal_radius_m)


def compile_kernels() -> None:
    """Compile the judge's numba kernel now: its first call compiles it (seconds without a cache), which
    must not happen while a lockstepped bridge waits on the caller's answer."""
    fence_goal_events(np.zeros((1, 3)), np.zeros(6), np.zeros((1, 2)), 1.0)


def outcomes(event: np.ndarray, done: np.ndarray) -> np.ndarray:
    """(N,) object: the outcome of the episodes that ended (``done``), "" for the others."""
    out = np.full(event.shape[0], "", dtype=object)
    out[done] = "timeout"
    for code, name in EVENT_OUTCOMES.items():
        out[done & (event == code)] = name
    return out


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


def mission_best_return(mission: Mission, actions: str, loop: VelocityLoop) -> float:
    """``best_possible_return`` from the mission's start to its destination."""
    d = math.hypot(mission.destination.north_m - mission.start.north_m,
                   mission.destination.east_m - mission.start.east_m)
    return best_possible_return(d, mission.goal_radius_m, actions, mission.step_s, loop.MPC_XY_VEL_MAX)
