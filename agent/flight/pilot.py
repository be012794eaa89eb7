"""The Pilot: the agent's side of one delivery, observation -> decision, with no I/O."""

from __future__ import annotations

import numpy as np

from agent.navigator import Navigation, Navigator, guide, steered
from agent.policy import best_allowed, q_values
from agent.shield import CollisionPrevention, allowed_actions
from sim.camera import CameraModel
from sim.dynamics import EVENT_NONE, Setpoint, VelocityLoop
from sim.mission import Mission
from sim.observe import Observer
from sim.task import EVENT_OUTCOMES, ActionDecoder, Judge, TaskSpec


class Pilot:
    """The agent's side of one delivery, no I/O: telemetry -> ``Observer`` -> network -> ``ActionDecoder``,
    and the ``Judge`` keeping the return and saying when the episode ends -- the environment's own parts,
    so a flight decides and scores as a training episode does."""

    def __init__(self, mission: Mission, net, task: TaskSpec, loop: VelocityLoop = VelocityLoop(),
                 trained_loop: VelocityLoop = VelocityLoop(), prevention: CollisionPrevention | None = None,
                 navigation: Navigation | None = None):
        """``loop``: the autopilot's velocity limits; ``trained_loop``: those the network was trained with
        (they scale the observed setpoint); ``prevention``: the shield over the network's choice
        (``agent.shield``), or None; ``navigation``: the waypoints it is shown (``agent.navigator``), or None."""
        self.mission, self.net, self.task, self.prevention = mission, net, task, prevention
        self.refused = 0
        """Decisions whose network choice the shield refused."""
        self.navigated = 0
        """Decisions made toward a waypoint in place of the goal."""
        self.camera = camera = CameraModel(max_range_m=mission.depth_max_m)
        self.observer = Observer(task, camera, mission.geofence, 1, trained_loop.MPC_XY_VEL_MAX)
        self.decoder = ActionDecoder(task.actions, 1, mission.step_s, mission.cruise_alt_m, loop)
        self.judge = Judge(mission, 1)
        self.navigator = (None if navigation is None else
                          Navigator(self.observer.fence_ned[0], self.judge.goal_ned[0], camera, navigation,
                                    mission.world))
        self.steps = 0
        self.episode_return = 0.0
        self.setpoint = self.decoder.current()

    def engage(self, yaw_rad: float) -> Setpoint:
        """The agent takes control, heading ``yaw_rad``: the hover setpoint to fly until its first decision."""
        self.decoder.reset(np.ones(1, dtype=bool), np.array([yaw_rad]))
        self.setpoint = self.decoder.current()
        return self.setpoint

    def step_ended(self, pos_ned: np.ndarray) -> bool:
        """A step's time is up at ``pos_ned`` (3,) mission frame: score it (the first call starts the
        episode there); True when the time limit is reached."""
        if self.steps == 0:
            self.judge.reset(np.ones(1, dtype=bool), pos_ned[None])
            return self.judge.steps[0] >= self.mission.time_limit_steps
        verdict = self.judge.step(pos_ned[None], np.array([EVENT_NONE]), np.ones(1, dtype=bool))
        self.episode_return += float(verdict.reward[0])
        return bool(verdict.truncated[0])

    def decide(self, depth_m: np.ndarray, pos_ned: np.ndarray, yaw_rad: float) -> tuple[int, Setpoint]:
        """The depth frame (rows, W) m and the pose at it -> the action and the setpoint to fly."""
        pos_b, yaw_b = pos_ned[None], np.array([yaw_rad])
        self.observer.push(depth_m[None], pos_b, yaw_b, self.judge.goal_ned, np.array([self.steps == 0]),
                           self.decoder.vel_sp_frd)
        obs = shown = self.observer.obs()
        steer = None
        if self.navigator is not None:  # as agent.evaluate guides (no decision is made without a GNSS fix)
            shown, steer = guide(obs, self.task, self.camera, [self.navigator], pos_b, yaw_b, self.observer.fence_ned)
            self.navigated += int(self.navigator.waypoint_ne is not None)
        q = q_values(self.net, shown)
        action = int(best_allowed(q, steer)[0])
        if self.prevention is not None:  # the shield judges by the goal itself (agent.shield)
            allowed = allowed_actions(obs, self.task, self.camera, self.mission.goal_radius_m, self.prevention)
            if not allowed[0, action]:  # the network's choice refused: the best of what the shield allows
                self.refused += 1
                action = int(best_allowed(q, allowed if steer is None else steered(allowed, steer))[0])
        self.setpoint = self.decoder.decode(np.array([action]), yaw_b)
        self.steps += 1
        return action, self.setpoint

    def event_at(self, pos_ned: np.ndarray) -> str | None:
        """The task's outcome if ``pos_ned`` (3,) ends the episode (geofence or success), else None."""
        return EVENT_OUTCOMES.get(int(self.judge.events_at(pos_ned[None])[0]))

    def finish(self, outcome: str, pos_ned: np.ndarray) -> None:
        """The episode ended with ``outcome``: a task outcome's terminal reward replaces the step's progress,
        as in training (an autopilot failsafe or an error is not the task's and earns nothing)."""
        code = next((c for c, name in EVENT_OUTCOMES.items() if name == outcome), None)
        if code is not None:
            verdict = self.judge.step(pos_ned[None], np.array([code]), np.ones(1, dtype=bool))
            self.episode_return += float(verdict.reward[0])
