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

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sim.camera import CameraModel, frame_keys, render_depth
from sim.dynamics import VehicleState, VelocityLoop, fly
from sim.mission import Mission, resolve_mission
from sim.observe import SCALAR_BOUND, Observer
from sim.task import (DRONE_RADIUS_M, QUIET, ActionDecoder, Judge, TaskSpec, draw_starts, mission_best_return,
                      outcomes)
from sim.world import World, load_mission_world

__all__ = ["DeliveryEnv", "DeliveryVecEnv"]


class DeliveryVecEnv(VectorEnv):
    """N drones flying one mission. See the module docstring, ``sim.task`` and ``sim.observe``."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, mission: str | Path | Mission = "missions/D1.yaml",
                 task: TaskSpec | None = None, *, world: World | None = None, loop: VelocityLoop | None = None,
                 noise: bool = True, render_mode: str | None = None, **task_options):
        """``task`` says what the agent observes and does; or give its fields as keywords (``state="jnn2d"``,
        ``frame_stack=4``, ``observe_bearing=True``, ...: ``sim.task.TaskSpec``), as ``gymnasium.make`` does."""
        if task is not None and task_options:
            raise TypeError(f"give either task= or its fields, not both (got {sorted(task_options)})")
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.task = task if task is not None else TaskSpec(**task_options)
        self.mission = m = resolve_mission(mission)
        self.world = world if world is not None else load_mission_world(m)
        self.num_envs, self.render_mode = num_envs, render_mode
        self.loop = loop or VelocityLoop()
        self.camera = CameraModel(max_range_m=m.depth_max_m)
        self.noise = m.noise if noise else QUIET
        self.step_s = m.step_s
        self.observer = Observer(self.task, self.camera, m.geofence, num_envs, self.loop.MPC_XY_VEL_MAX)
        self.decoder = ActionDecoder(self.task.actions, num_envs, m.step_s, m.cruise_alt_m, self.loop)
        self.judge = Judge(m, num_envs)
        self.last_setpoint = self.decoder.current()
        """The setpoint the last step flew (``sim.dynamics.Setpoint``, mission frame)."""
        self.wind_ned = np.array([m.wind.north_mps, m.wind.east_mps, m.wind.down_mps])
        self.best_possible_return = mission_best_return(m, self.task.actions, self.loop)
        self._spaces()

        n = num_envs
        self.vehicle = VehicleState.hovering(np.zeros((n, 3)), np.zeros(n))
        self.episode_return = np.zeros(n, dtype=np.float64)
        self.prev_done = np.zeros(n, dtype=bool)
        self.motion_key = np.zeros(n, dtype=np.uint64)
        self.depth_key = np.zeros(n, dtype=np.uint64)
        self._rngs = [np.random.default_rng() for _ in range(n)]
        self._depth = np.zeros((n, self.camera.band_rows, self.camera.width), dtype=np.float32)

    def _spaces(self) -> None:
        t = self.task
        obs = {"image": spaces.Box(0.0, 1.0, t.image_shape(self.camera.band_rows, self.camera.width), np.float32)}
        if t.n_scalars:
            obs["scalars"] = spaces.Box(-SCALAR_BOUND, SCALAR_BOUND, (t.n_scalars,), np.float32)
        self.single_observation_space = spaces.Dict(obs)
        self.single_action_space = spaces.Discrete(t.n_actions)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    @property
    def vel_sp_frd(self) -> np.ndarray:
        """(N, 3) the vertical action set's body velocity setpoint, forward-right-down, m/s."""
        return self.decoder.vel_sp_frd

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rngs = [np.random.default_rng(seed + i) for i in range(self.num_envs)]
        mask = np.ones(self.num_envs, dtype=bool)
        if options and options.get("reset_mask") is not None:
            mask = np.asarray(options["reset_mask"], dtype=bool)
        self._reset_vehicles(mask)
        self._observe(mask, only=None if mask.all() else mask)  # the others' stacks stay: no time passed for them
        self.prev_done[mask] = False
        return self.observer.obs(), self._info(np.zeros(self.num_envs, dtype=np.int8),
                                               np.zeros(self.num_envs, dtype=bool))

    def _reset_vehicles(self, mask: np.ndarray) -> None:
        idx = np.flatnonzero(mask)
        start = draw_starts(self.mission, self.noise, [self._rngs[i] for i in idx])
        pos = np.column_stack([start.north_east_m, np.full(idx.size, -self.mission.cruise_alt_m)])
        self.motion_key[idx], self.depth_key[idx] = start.motion_key, start.depth_key
        self.vehicle.copy_from(VehicleState.hovering(pos, start.yaw_rad), mask)
        self.decoder.reset(mask, self.vehicle.yaw_rad)
        self.judge.reset(mask, self.vehicle.pos_ned)
        self.episode_return[mask] = 0.0

    # ------------------------------------------------------------------ step
    def step(self, actions):
        actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        if np.any((actions < 0) | (actions >= self.single_action_space.n)):
            raise ValueError(f"actions must be in [0, {self.single_action_space.n}), got {actions}")
        resetting = self.prev_done.copy()
        if resetting.any():
            self._reset_vehicles(resetting)
        active = ~resetting

        setpoint = self.last_setpoint = self.decoder.decode(actions, self.vehicle.yaw_rad, active)
        event, _, _ = fly(self.vehicle, setpoint, self.step_s, self.loop, self.world, active=active,
                          wind_ned=self.wind_ned, radius_m=DRONE_RADIUS_M, fence_ned=self.judge.fence_ned,
                          goal_ne=self.judge.goal_ned[:, :2], goal_radius_m=self.mission.goal_radius_m,
                          noise_key=self.motion_key, noise_step=self.judge.steps, noise_std_mps2=self.noise.accel_mps2)
        reward, terminated, truncated = self.judge.step(self.vehicle.pos_ned, event, active)
        self.episode_return += reward

        self._observe(resetting)
        self.prev_done = terminated | truncated
        return self.observer.obs(), reward, terminated, truncated, self._info(event, self.prev_done)

    # ------------------------------------------------------------------ observations
    def _observe(self, fresh: np.ndarray, only: np.ndarray | None = None) -> None:
        """Render the cameras and push the new frame of every vehicle (of ``only``, if given); ``fresh``
        vehicles fill their whole stack with it."""
        keys = frame_keys(self.depth_key, self.judge.steps)
        render_depth(self.world, self.vehicle.pos_ned, self.vehicle.yaw_rad, self.camera, keys,
                     self.noise.depth_frac, out=self._depth)
        self.observer.push(self._depth, self.vehicle.pos_ned, self.vehicle.yaw_rad, self.judge.goal_ned, fresh,
                           self.decoder.vel_sp_frd, mask=only)

    def _info(self, event: np.ndarray, done: np.ndarray) -> dict[str, Any]:
        every = np.ones(self.num_envs, dtype=bool)
        return {
            "outcome": outcomes(event, done), "_outcome": done.copy(),
            "episode_return": self.episode_return.copy(), "_episode_return": done.copy(),
            "episode_steps": self.judge.steps.copy(), "_episode_steps": done.copy(),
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
