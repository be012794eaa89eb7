"""Gymnasium environments: ``doorstep/Delivery-v0``, natively batched.

``DeliveryVecEnv`` is the implementation: N vehicles in arrays, one numba call for the physics of
all of them and one for their cameras. ``DeliveryEnv`` is the same thing with N = 1 (no second
implementation). Autoreset mode is ``NEXT_STEP`` (Gymnasium's default): the step after an episode's
end resets that vehicle, ignores its action and returns reward 0 with terminated = truncated =
False -- that step is not a transition. Terminated (success, collision, geofence) is kept apart from
truncated (the time limit).

Seeding: ``reset(seed=s)`` gives vehicle i its own generator seeded ``s + i``, so vehicle 0 of a
batch replays the single environment seeded ``s``. All of the simulator's randomness (start jitter,
velocity-tracking noise, depth noise) comes from those generators.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sim.actions import ACTION_SETS, N_ACTIONS, frd_to_ned, horizontal_setpoint, vertical_setpoint
from sim.camera import CameraModel, render_depth
from sim.dynamics import EVENT_COLLISION, EVENT_GEOFENCE, EVENT_SUCCESS, Setpoint, VehicleState, VelocityLoop, fly
from sim.mission import Mission, Noise, load_mission
from sim.observe import SCALAR_BOUND, STATES, SCALAR_NAMES, Observer, image_shape
from sim.task import best_possible_return, step_reward
from sim.world import World, load_world

DRONE_RADIUS_M = 0.4
DEFAULT_ACTIONS = {"cnn": "horizontal", "jnn2d": "horizontal", "jnn3d": "vertical"}
REPO_MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def resolve_mission(mission: str | Path | Mission) -> Mission:
    """A Mission, a path to a mission YAML, or the name of a shipped one (``D1``)."""
    if isinstance(mission, Mission):
        return mission
    path = Path(mission)
    if not path.exists() and (REPO_MISSIONS / path.name).exists():
        path = REPO_MISSIONS / path.name
    elif not path.exists() and (REPO_MISSIONS / f"{mission}.yaml").exists():
        path = REPO_MISSIONS / f"{mission}.yaml"
    return load_mission(path)


def _mix64(x: np.ndarray) -> np.ndarray:
    """splitmix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    x = np.asarray(x, dtype=np.uint64) + np.uint64(0x9E3779B97F4A7C15)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


class DeliveryVecEnv(VectorEnv):
    """N drones flying one mission. See the module docstring and ``sim.observe`` for the states."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, mission: str | Path | Mission = "missions/D1.yaml", state: str = "jnn3d",
                 actions: str | None = None, frame_stack: int = 1, world: World | None = None,
                 loop: VelocityLoop | None = None, noise: bool = True, observe_setpoint: bool = False,
                 observe_bearing: bool = False, render_mode: str | None = None):
        """``observe_setpoint`` (vertical actions only, not in the paper): append the body-frame velocity
        setpoint (forward, right, down) / MPC_XY_VEL_MAX to the scalars -- the vertical actions change it,
        and without it the state does not say how fast the vehicle is meant to fly.
        ``observe_bearing`` (states with scalars, not in the paper): append the goal's relative bearing as
        (cos, sin), its direction at any range (``sim.observe``)."""
        if state not in STATES:
            raise ValueError(f"state must be one of {STATES}, got {state!r}")
        actions = actions or DEFAULT_ACTIONS[state]
        if actions not in ACTION_SETS:
            raise ValueError(f"actions must be one of {ACTION_SETS}, got {actions!r}")
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if not (isinstance(frame_stack, int) and frame_stack >= 1):
            raise ValueError(f"frame_stack must be a positive integer, got {frame_stack!r}")
        self.mission = resolve_mission(mission)
        m = self.mission
        self.world = world if world is not None else load_world(
            m.world, keep_clear_ne_m=((m.start.north_m, m.start.east_m), (m.destination.north_m, m.destination.east_m)))
        self.state_kind, self.action_set, self.frame_stack = state, actions, frame_stack
        if observe_setpoint and (actions != "vertical" or state not in SCALAR_NAMES):
            raise ValueError("observe_setpoint needs the vertical actions and a state with scalars (jnn2d, jnn3d)")
        if observe_bearing and state not in SCALAR_NAMES:
            raise ValueError("observe_bearing needs a state with scalars (jnn2d, jnn3d)")
        self.observe_setpoint, self.observe_bearing = observe_setpoint, observe_bearing
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.loop = loop or VelocityLoop()
        self.camera = CameraModel(max_range_m=m.depth_max_m)
        self.noise = m.noise if noise else Noise(**{f.name: 0.0 for f in dataclasses.fields(Noise)})
        self.step_s = m.step_s
        self.observer = Observer(state, self.camera, m.geofence, num_envs, frame_stack, observe_setpoint,
                                 self.loop.MPC_XY_VEL_MAX, observe_bearing=observe_bearing)

        # ---- spaces
        h, w = image_shape(state, self.camera.band_rows, self.camera.width)
        obs = {"image": spaces.Box(0.0, 1.0, (frame_stack, h, w), np.float32)}
        if self.observer.n_scalars:
            obs["scalars"] = spaces.Box(-SCALAR_BOUND, SCALAR_BOUND, (self.observer.n_scalars,), np.float32)
        self.single_observation_space = spaces.Dict(obs)
        self.single_action_space = spaces.Discrete(N_ACTIONS[actions])
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)

        # ---- task constants
        f = m.geofence
        self.fence_ned = np.array([f.north_min_m, f.east_min_m, -f.alt_max_m, f.north_max_m, f.east_max_m, -f.alt_min_m])
        self.goal_ned = np.tile([m.destination.north_m, m.destination.east_m, -m.cruise_alt_m], (num_envs, 1))
        self.wind_ned = np.array([m.wind.north_mps, m.wind.east_mps, m.wind.down_mps])
        start_distance = math.hypot(m.destination.north_m - m.start.north_m, m.destination.east_m - m.start.east_m)
        self.best_possible_return = best_possible_return(start_distance, m.goal_radius_m, actions, m.step_s,
                                                         self.loop.MPC_XY_VEL_MAX)

        # ---- batched state
        n = num_envs
        self.vehicle = VehicleState.hovering(np.zeros((n, 3)), np.zeros(n))
        self.vel_sp_frd = np.zeros((n, 3))
        self.heading0 = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.episode_return = np.zeros(n, dtype=np.float64)
        self.d_prev = np.zeros(n)
        self.prev_done = np.zeros(n, dtype=bool)
        self.motion_key = np.zeros(n, dtype=np.uint64)
        self.depth_key = np.zeros(n, dtype=np.uint64)
        self._rngs = [np.random.default_rng() for _ in range(n)]
        self._depth = np.zeros((n, self.camera.band_rows, self.camera.width), dtype=np.float32)

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rngs = [np.random.default_rng(seed + i) for i in range(self.num_envs)]
        mask = np.ones(self.num_envs, dtype=bool)
        if options and options.get("reset_mask") is not None:
            mask = np.asarray(options["reset_mask"], dtype=bool)
        self._reset_vehicles(mask)
        self._observe(mask)
        self.prev_done[mask] = False
        return self._obs(), self._info(np.zeros(self.num_envs, dtype=np.int8), np.zeros(self.num_envs, dtype=bool))

    def _reset_vehicles(self, mask: np.ndarray) -> None:
        m = self.mission
        idx = np.flatnonzero(mask)
        jit = self.noise.start_pos_m
        pos = np.zeros((idx.size, 3))
        yaw = np.zeros(idx.size)
        for j, i in enumerate(idx):
            rng = self._rngs[i]
            dn, de = rng.uniform(-jit, jit, size=2) if jit > 0 else (0.0, 0.0)
            dyaw = rng.uniform(-1.0, 1.0) * math.radians(self.noise.start_yaw_deg)
            pos[j] = (m.start.north_m + dn, m.start.east_m + de, -m.cruise_alt_m)
            yaw[j] = math.radians(m.start.yaw_deg) + dyaw
            self.motion_key[i], self.depth_key[i] = rng.integers(0, 2**63, size=2, dtype=np.uint64)
        self.vehicle.copy_from(VehicleState.hovering(pos, yaw), mask)
        self.vel_sp_frd[mask] = 0.0
        self.heading0[mask] = yaw
        self.steps[mask] = 0
        self.episode_return[mask] = 0.0
        self.d_prev[mask] = self._goal_distance()[mask]

    def _goal_distance(self) -> np.ndarray:
        off = self.goal_ned[:, :2] - self.vehicle.pos_ned[:, :2]
        return np.hypot(off[:, 0], off[:, 1])

    # ------------------------------------------------------------------ step
    def step(self, actions):
        actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        if np.any((actions < 0) | (actions >= self.single_action_space.n)):
            raise ValueError(f"actions must be in [0, {self.single_action_space.n}), got {actions}")
        resetting = self.prev_done.copy()
        if resetting.any():
            self._reset_vehicles(resetting)
        active = ~resetting

        setpoint = self._setpoint(actions, active)
        event, _, _ = fly(self.vehicle, setpoint, self.step_s, self.loop, self.world, active=active,
                          wind_ned=self.wind_ned, radius_m=DRONE_RADIUS_M, fence_ned=self.fence_ned,
                          goal_ne=self.goal_ned[:, :2], goal_radius_m=self.mission.goal_radius_m,
                          noise_key=self.motion_key, noise_step=self.steps, noise_std_mps2=self.noise.accel_mps2)
        self.steps[active] += 1

        d_now = self._goal_distance()
        success = event == EVENT_SUCCESS
        failure = (event == EVENT_COLLISION) | (event == EVENT_GEOFENCE)
        reward = step_reward(self.d_prev, d_now, success, failure)
        reward[resetting] = 0.0
        self.d_prev = d_now
        terminated = active & (success | failure)
        truncated = active & ~terminated & (self.steps >= self.mission.time_limit_steps)
        self.episode_return += reward

        self._observe(resetting)
        self.prev_done = terminated | truncated
        return self._obs(), reward, terminated, truncated, self._info(event, self.prev_done)

    def _setpoint(self, actions: np.ndarray, active: np.ndarray) -> Setpoint:
        n = self.num_envs
        z_ned = np.full(n, -self.mission.cruise_alt_m)
        if self.action_set == "horizontal":
            vel, yaw_rate = horizontal_setpoint(actions, self.vehicle.yaw_rad, self.step_s)
            return Setpoint(vel, yaw_rate, z_ned, np.ones(n, dtype=bool))
        lp = self.loop
        new = vertical_setpoint(actions, self.vel_sp_frd, lp.MPC_XY_VEL_MAX, lp.MPC_Z_VEL_MAX_UP, lp.MPC_Z_VEL_MAX_DN)
        self.vel_sp_frd[active] = new[active]
        return Setpoint(frd_to_ned(self.vel_sp_frd, self.heading0), np.zeros(n), z_ned, np.zeros(n, dtype=bool))

    # ------------------------------------------------------------------ observations
    def _observe(self, fresh: np.ndarray) -> None:
        """Render every camera and push the new frame; ``fresh`` vehicles fill their whole stack."""
        keys = _mix64(self.depth_key ^ _mix64(self.steps.astype(np.uint64)))
        render_depth(self.world, self.vehicle.pos_ned, self.vehicle.yaw_rad, self.camera, keys,
                     self.noise.depth_frac, out=self._depth)
        self.observer.push(self._depth, self.vehicle.pos_ned, self.vehicle.yaw_rad, self.goal_ned, fresh,
                           self.vel_sp_frd)

    def _obs(self) -> dict[str, np.ndarray]:
        return self.observer.obs()

    def _info(self, event: np.ndarray, done: np.ndarray) -> dict[str, Any]:
        outcome = np.full(self.num_envs, "", dtype=object)
        outcome[done] = "timeout"
        outcome[done & (event == EVENT_SUCCESS)] = "success"
        outcome[done & (event == EVENT_COLLISION)] = "collision"
        outcome[done & (event == EVENT_GEOFENCE)] = "geofence"
        every = np.ones(self.num_envs, dtype=bool)
        return {
            "outcome": outcome, "_outcome": done.copy(),
            "episode_return": self.episode_return.copy(), "_episode_return": done.copy(),
            "episode_steps": self.steps.copy(), "_episode_steps": done.copy(),
            "pos_ned": self.vehicle.pos_ned.copy(), "_pos_ned": every,
            "yaw_rad": self.vehicle.yaw_rad.copy(), "_yaw_rad": every,
        }


class DeliveryEnv(gym.Env):
    """The single environment: ``DeliveryVecEnv`` with N = 1. Same arguments but ``num_envs``."""

    metadata = {"render_modes": []}

    def __init__(self, **kwargs):
        if "num_envs" in kwargs:
            raise TypeError("DeliveryEnv is the single environment; use gymnasium.make_vec for a batch")
        self.vec = DeliveryVecEnv(num_envs=1, **kwargs)
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space
        self.mission, self.world = self.vec.mission, self.vec.world
        self.best_possible_return = self.vec.best_possible_return

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs, info = self.vec.reset(seed=seed, options=options)
        return self._one(obs), self._one_info(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.vec.step(np.asarray([action]))
        return self._one(obs), float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._one_info(info)

    @staticmethod
    def _one(obs):
        return {k: v[0] for k, v in obs.items()}

    @staticmethod
    def _one_info(info):
        return {k: v[0] for k, v in info.items() if not k.startswith("_") and info[f"_{k}"][0]}
