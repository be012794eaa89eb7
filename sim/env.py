"""Gymnasium environments: ``doorstep/Delivery-v0``, natively batched.

``DeliveryVecEnv`` is the implementation: N vehicles in arrays, one numba call for the physics of
all of them and one for their cameras. ``DeliveryEnv`` is the same thing with N = 1 (no second
implementation). Autoreset mode is ``NEXT_STEP`` (Gymnasium's default): the step after an episode's
end resets that vehicle, ignores its action and returns reward 0 with terminated = truncated =
False -- that step is not a transition. Terminated (success, collision, geofence) is kept apart from
truncated (the time limit).

Seeding: ``reset(seed=s)`` gives vehicle i its own generator seeded ``s + i``, so vehicle 0 of a
batch replays the single environment seeded ``s``. All of the simulator's randomness (start jitter,
velocity-tracking noise, depth noise; with a task pool, each episode's task) comes from those generators.

Tasks: by default every vehicle flies ``mission``; given a list of N missions, vehicle i flies the i-th
in every episode (their rules -- step, cruise altitude, goal radius, time limit, depth range, wind, noise
-- must agree: they are the batch's). With ``tasks=TaskPool(...)`` (``sim.tasks``) each
episode of each vehicle draws its own task -- a world of the pool, a start on its streets, an address --
and ``mission`` gives the rules alone (step, cruise altitude, goal radius, time limit, wind, noise). The
vehicles' worlds are stacked into one primitive array (``sim.world.stack_worlds``), each vehicle seeing
its own rows, so the physics and the cameras stay one kernel call for the batch. ``env.missions`` holds
what each vehicle flies now, and ``info["task"]`` names it. With ``randomise=SensorRandomisation(...)``
(``sim.randomise``)
each episode of each vehicle draws its camera, GNSS error and traffic as well, into its ``env.missions``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sim.camera import CameraModel, frame_keys
from sim.depth import sense_depth
from sim.dynamics import EVENT_COLLISION, VehicleState, VelocityLoop, fly
from sim.geometry import nearest_obstacle
from sim.gnss import GnssTrack, gnss_keys
from sim.mission import Camera, Mission
from sim.mission_loader import resolve_mission
from sim.observe import SCALAR_BOUND, Observer
from sim.randomise import SensorRandomisation
from sim.task import DRONE_RADIUS_M, QUIET, ActionDecoder, Judge, TaskSpec, draw_starts, mission_best_return, outcomes
from sim.tasks import TaskPool, mission_rules
from sim.traffic import place_traffic, plan_traffic, with_traffic
from sim.world import LABELS, World, stack_worlds
from sim.world_loader import load_mission_world

__all__ = ["DeliveryEnv", "DeliveryVecEnv"]


SENSOR_STREAM = 0x5E
"""With ``reset(seed=s)``, vehicle i's sensor draws come from ``default_rng([s + i, SENSOR_STREAM])``."""


class DeliveryVecEnv(VectorEnv):
    """N drones flying one mission. See the module docstring, ``sim.task`` and ``sim.observe``."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1,
                 mission: str | Path | Mission | Sequence[str | Path | Mission] = "missions/D1.yaml",
                 task: TaskSpec | None = None, *, world: World | None = None, loop: VelocityLoop | None = None,
                 noise: bool = True, render_mode: str | None = None, tasks: TaskPool | None = None,
                 randomise: SensorRandomisation | None = None, **task_options):
        """``task`` says what the agent observes and does; or give its fields as keywords (``state="jnn2d"``,
        ``frame_stack=4``, ``observe_bearing=True``, ...: ``sim.task.TaskSpec``), as ``gymnasium.make`` does.
        ``tasks``: a pool to draw each episode's task from (module docstring). ``randomise``: draw each
        episode's camera, GNSS and traffic too (``sim.randomise``)."""
        self._check_arguments(num_envs, task, task_options, tasks, world)
        self.task = task if task is not None else TaskSpec(**task_options)
        each = self._init_missions(num_envs, mission, tasks, world)
        self.tasks, self.randomise = tasks, randomise
        self._init_worlds(num_envs, each, world)
        self.num_envs, self.render_mode = num_envs, render_mode
        self._init_components(num_envs, each, loop, noise)
        self._spaces()
        self._init_state(num_envs)

    @staticmethod
    def _check_arguments(num_envs, task: TaskSpec | None, task_options: dict, tasks: TaskPool | None,
                         world: World | None) -> None:
        """Refuse arguments that exclude each other (TypeError) and a ``num_envs`` that is no positive integer."""
        if task is not None and task_options:
            raise TypeError(f"give either task= or its fields, not both (got {sorted(task_options)})")
        if tasks is not None and world is not None:
            raise TypeError("give either tasks= (each task has its own world) or world=, not both")
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")

    def _init_missions(self, num_envs: int, mission, tasks: TaskPool | None,
                       world: World | None) -> list[Mission] | None:
        """``mission`` resolved into ``self.mission``. Given a list of missions (one per vehicle, all flying by
        the same rules), returns them resolved; else None."""
        each = [resolve_mission(x) for x in mission] if isinstance(mission, (list, tuple)) else None
        if each is not None and (len(each) != num_envs or tasks is not None or world is not None):
            raise TypeError(f"a list of missions needs one per vehicle ({num_envs}, got {len(each)}), and no "
                            "tasks= or world=")
        self.mission = m = each[0] if each else resolve_mission(mission)
        """The mission, or the batch's rules (with a list of missions, the first; with a task pool, its base)."""
        for other in each or ():
            if mission_rules(other) != mission_rules(m):
                raise ValueError(f"missions {m.name!r} and {other.name!r} fly by different rules "
                                 f"({mission_rules(m)} and {mission_rules(other)}): one batch has one set")
        return each

    def _init_worlds(self, num_envs: int, each: list[Mission] | None, world: World | None) -> None:
        """Each vehicle's mission and world (``world`` if given, else its mission's), and the primitives the
        kernels see; no traffic yet."""
        m = self.mission
        self._given = each or [m] * num_envs
        """Each vehicle's mission as given (with a task pool, its base): what ``randomise`` draws sensors for."""
        self.missions = list(self._given)
        """What each vehicle flies now: ``mission``, its own of a list, or with a task pool its episode's task."""
        self._worlds = ([load_mission_world(x) for x in each] if each
                        else [world if world is not None else load_mission_world(m)] * num_envs)
        self._fixed_worlds = list(self._worlds)
        """Each vehicle's world without its traffic (``_worlds`` has it, when the mission has any)."""
        self.world, self.world_span = (stack_worlds(self._worlds) if each else (self._worlds[0], None))
        """``world``: the primitives the kernels see -- the mission's world, or the vehicles' worlds stacked;
        ``world_span``: (N, 2) each vehicle's rows of it, or None when every vehicle sees all of it."""
        self.traffic: list = [None] * num_envs
        """Each vehicle's moving obstacles (``sim.traffic.TrafficPlan``) when its mission's ``traffic`` block has
        any."""

    def _init_components(self, num_envs: int, each: list[Mission] | None, loop: VelocityLoop | None,
                         noise: bool) -> None:
        """The batch's velocity loop, camera, noise, observer, action decoder and judge (with a list of missions,
        each vehicle's goal and fence its own), its wind (NED, m/s) and its best possible return."""
        m = self.mission
        self.loop = loop or VelocityLoop()
        self.camera = CameraModel(max_range_m=m.depth_max_m)
        self.noise = m.noise if noise else QUIET
        self.step_s = m.step_s
        self.observer = Observer(self.task, self.camera, m.geofence, num_envs, self.loop.MPC_XY_VEL_MAX)
        self.decoder = ActionDecoder(self.task.actions, num_envs, m.step_s, m.cruise_alt_m, self.loop)
        self.judge = Judge(m, num_envs)
        for i, own in enumerate(each or ()):
            self.judge.assign(i, own)
            self.observer.fence_ned[i] = own.geofence.box_ned()
        self.last_setpoint = self.decoder.current()
        """The setpoint the last step flew (``sim.dynamics.Setpoint``, mission frame)."""
        self.wind_ned = np.array([m.wind.north_mps, m.wind.east_mps, m.wind.down_mps])
        self.best_possible_return = (mission_best_return(m, self.task.actions, self.loop)
                                     if self.tasks is None and not each else math.nan)
        """The mission's ``sim.task.mission_best_return`` (nan with several: each has its own)."""

    def _init_state(self, n: int) -> None:
        """The ``n`` vehicles' state arrays (hovering at the origin until ``reset``), their generators, the depth
        buffer and the GNSS they know their positions from."""
        m = self.mission
        self.vehicle = VehicleState.hovering(np.zeros((n, 3)), np.zeros(n))
        self.episode_return = np.zeros(n, dtype=np.float64)
        self.prev_done = np.zeros(n, dtype=bool)
        self.motion_key = np.zeros(n, dtype=np.uint64)
        self.depth_key = np.zeros(n, dtype=np.uint64)
        self._rngs = [np.random.default_rng() for _ in range(n)]
        self._sensor_rngs = [np.random.default_rng() for _ in range(n)]
        """``randomise``'s draws: streams of their own, so a vehicle's tasks and starts are those of the same seed
        without it."""
        self._depth = np.zeros((n, self.camera.band_rows, self.camera.width), dtype=np.float32)
        self.retired = np.zeros(n, dtype=bool)
        """(N,) vehicles that fly no more episodes (``retire``): not reset, flown or rendered until ``reset``."""
        self.gnss = (GnssTrack(m.gnss, np.zeros(n, dtype=np.uint64), m.time_limit_steps * m.step_s + 60.0)
                     if m.gnss.active or self.randomise is not None else None)
        """The position the agents know (``sim.gnss``), when the mission's ``gnss`` block has errors (or may have:
        ``randomise``)."""
        self.known_pos_ned = self.vehicle.pos_ned.copy()
        """(N, 3) the positions the last observation was built from: the truth, or the GNSS fix."""
        self.known_fix = np.ones(n, dtype=bool)
        """(N,) whether each vehicle's GNSS had a fix at its last observation (False in an outage: the known
        position is the last fix's)."""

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
            self._sensor_rngs = [np.random.default_rng([seed + i, SENSOR_STREAM]) for i in range(self.num_envs)]
        mask = np.ones(self.num_envs, dtype=bool)
        if options and options.get("reset_mask") is not None:
            mask = np.asarray(options["reset_mask"], dtype=bool)
        self.retired &= ~mask
        self._reset_vehicles(mask)
        self._observe(mask, only=None if mask.all() else mask)  # the others' stacks stay: no time passed for them
        self.prev_done[mask] = False
        return self.observer.obs(), self._info(np.zeros(self.num_envs, dtype=np.int8),
                                               np.zeros(self.num_envs, dtype=bool))

    def _reset_vehicles(self, mask: np.ndarray) -> None:
        idx = np.flatnonzero(mask)
        if self.tasks is not None:
            self._draw_tasks(idx)
        if self.randomise is not None:
            for i in idx:
                base = self.missions[i] if self.tasks is not None else self._given[i]
                self.missions[i] = self.randomise.draw(base, self._sensor_rngs[i])
        start = draw_starts([self.missions[i] for i in idx], self.noise, [self._rngs[i] for i in idx])
        pos = np.column_stack([start.north_east_m, np.full(idx.size, -self.mission.cruise_alt_m)])
        self.motion_key[idx], self.depth_key[idx] = start.motion_key, start.depth_key
        if self.gnss is not None:
            self.gnss.reset(idx, gnss_keys(start.depth_key), [self.missions[i].gnss for i in idx])
        if any(self.missions[i].traffic.active or self.traffic[i] is not None for i in idx):
            for i, key in zip(idx, start.depth_key):
                busy = self.missions[i].traffic.active
                self.traffic[i] = (plan_traffic(self._fixed_worlds[i], self.missions[i].traffic, int(key)) if busy
                                   else None)
                self._worlds[i] = (with_traffic(self._fixed_worlds[i], self.traffic[i]) if busy
                                   else self._fixed_worlds[i])
            self.world, self.world_span = stack_worlds(self._worlds)  # each vehicle its own traffic
        self.vehicle.copy_from(VehicleState.hovering(pos, start.yaw_rad), mask)
        self.decoder.reset(mask, self.vehicle.yaw_rad)
        self.judge.reset(mask, self.vehicle.pos_ned)
        self.episode_return[mask] = 0.0

    def _draw_tasks(self, idx: np.ndarray) -> None:
        """A new task for each vehicle in ``idx`` from its generator, and its world into the stack."""
        for i in idx:
            task = self.missions[i] = self.tasks.draw(self.mission, self._rngs[i])
            self._worlds[i] = self._fixed_worlds[i] = load_mission_world(task)
            self.judge.assign(i, task)
            self.observer.fence_ned[i] = task.geofence.box_ned()
        self.world, self.world_span = stack_worlds(self._worlds)

    # ------------------------------------------------------------------ step
    def retire(self, mask: np.ndarray) -> None:
        """The vehicles in ``mask`` (N,) bool fly no more episodes: from the next step on they are not reset, flown
        or rendered, their observations stay those of their last step and their infos report no episode's end,
        until ``reset`` takes them again. An evaluation retires each vehicle whose one episode has ended, so that a
        batch renders only the episodes still running (a stereo camera's frame costs hundreds of ray-cast ones)."""
        self.retired |= np.asarray(mask, dtype=bool).reshape(self.num_envs)

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        if np.any((actions < 0) | (actions >= self.single_action_space.n)):
            raise ValueError(f"actions must be in [0, {self.single_action_space.n}), got {actions}")
        resetting = self.prev_done & ~self.retired
        if resetting.any():
            self._reset_vehicles(resetting)
        active = ~resetting & ~self.retired

        setpoint = self.last_setpoint = self.decoder.decode(actions, self.vehicle.yaw_rad, active)
        self._move_traffic(0.5)  # where the traffic is half way through the step, for its collisions
        event, _, _ = fly(self.vehicle, setpoint, self.step_s, self.loop, self.world, active=active,
                          wind_ned=self.wind_ned, radius_m=DRONE_RADIUS_M, fence_ned=self.judge.fence_ned,
                          goal_ne=self.judge.goal_ned[:, :2], goal_radius_m=self.mission.goal_radius_m,
                          noise_key=self.motion_key, noise_step=self.judge.steps, noise_std_mps2=self.noise.accel_mps2,
                          span=self.world_span)
        reward, terminated, truncated = self.judge.step(self.vehicle.pos_ned, event, active)
        self.episode_return += reward

        self._observe(resetting, only=None if not self.retired.any() else ~self.retired)
        self.prev_done = terminated | truncated  # (a retired vehicle is inactive: never done)
        return self.observer.obs(), reward, terminated, truncated, self._info(event, self.prev_done)

    # ------------------------------------------------------------------ observations
    def _move_traffic(self, steps_ahead: float = 0.0) -> None:
        """Each vehicle's traffic to its flight time (plus ``steps_ahead`` agent steps), in place."""
        for i, plan in enumerate(self.traffic):
            if plan is None:
                continue
            hi = int(self.world_span[i, 1])
            place_traffic(self.world, slice(hi - len(plan), hi), plan,
                          (self.judge.steps[i] + steps_ahead) * self.step_s)

    def _observe(self, fresh: np.ndarray, only: np.ndarray | None = None) -> None:
        """Render the cameras and push the new frame of every vehicle (of ``only``, if given); ``fresh``
        vehicles fill their whole stack with it."""
        self._move_traffic()
        keys = frame_keys(self.depth_key, self.judge.steps)
        cameras = [x.camera for x in self.missions] if self.randomise is not None else self.mission.camera
        if only is None or only.all():
            sense_depth(self.world, self.vehicle.pos_ned, self.vehicle.yaw_rad, self.camera, cameras, keys,
                        self.noise.depth_frac, out=self._depth, span=self.world_span)
        elif only.any():  # the others' frames are not wanted: not rendered
            rows = np.flatnonzero(only)
            self._depth[rows] = sense_depth(
                self.world, self.vehicle.pos_ned[rows], self.vehicle.yaw_rad[rows], self.camera,
                cameras if isinstance(cameras, Camera) else [cameras[i] for i in rows], keys[rows],
                self.noise.depth_frac, span=None if self.world_span is None else self.world_span[rows])
        known = self.vehicle.pos_ned
        self.known_fix = np.ones(self.num_envs, dtype=bool)
        if self.gnss is not None:  # north and east from the GNSS; the height is the barometer's (sim.gnss)
            measured, self.known_fix = self.gnss.measure(known, self.judge.steps * self.step_s)
            known = np.column_stack([measured[:, :2], known[:, 2]])
        self.known_pos_ned = known.copy()
        self.observer.push(self._depth, known, self.vehicle.yaw_rad, self.judge.goal_ned, fresh,
                           self.decoder.vel_sp_frd, mask=only)

    def _info(self, event: np.ndarray, done: np.ndarray) -> dict[str, Any]:
        every = np.ones(self.num_envs, dtype=bool)
        hit = event == EVENT_COLLISION
        return {
            "outcome": outcomes(event, done), "_outcome": done.copy(),
            "collided_with": self._what_was_hit(hit), "_collided_with": hit,
            "episode_return": self.episode_return.copy(), "_episode_return": done.copy(),
            "episode_steps": self.judge.steps.copy(), "_episode_steps": done.copy(),
            "pos_ned": self.vehicle.pos_ned.copy(), "_pos_ned": every,
            "yaw_rad": self.vehicle.yaw_rad.copy(), "_yaw_rad": every,
            "task": np.array([m.name for m in self.missions], dtype=object), "_task": every,
        }

    def _what_was_hit(self, hit: np.ndarray) -> np.ndarray:
        """(N,) object: for each vehicle in ``hit`` the label (``sim.world.LABELS``: house, pole, cable, car, ...) of
        the object nearest it in its world, traffic included ("ground" below all); "" for the others."""
        out = np.full(self.num_envs, "", dtype=object)
        for i in np.flatnonzero(hit):
            lo, hi = (0, self.world.size) if self.world_span is None else map(int, self.world_span[i])
            x, y, z = map(float, self.vehicle.pos_ned[i])
            _, k = nearest_obstacle(self.world.kind[lo:hi], self.world.params[lo:hi], x, y, z)
            out[i] = "ground" if k < 0 else LABELS[int(self.world.label[lo + k])]
        return out


class DeliveryEnv(gym.Env):
    """The single environment: ``DeliveryVecEnv`` with N = 1. Same arguments but ``num_envs``."""

    metadata = {"render_modes": []}

    def __init__(self, **kwargs):
        if "num_envs" in kwargs:
            raise TypeError("DeliveryEnv is the single environment; use gymnasium.make_vec for a batch")
        self.vec = DeliveryVecEnv(num_envs=1, **kwargs)
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space
        self.mission, self.best_possible_return = self.vec.mission, self.vec.best_possible_return

    @property
    def world(self) -> World:
        """The world the vehicle flies in (with a task pool, its episode's task's)."""
        return self.vec.world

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
