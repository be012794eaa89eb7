"""The Pilot beside the environment, in lockstep: the flight code's decisions (``agent.flight.pilot.Pilot``) fed
the environment's own poses and depth frames, decision by decision, next to the in-process policy's for the same
observation (tests)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from sim.camera import render_depth

if TYPE_CHECKING:
    from agent.flight.pilot import Pilot
    from sim.env import DeliveryVecEnv


def pilot_beside_env(env: DeliveryVecEnv, pilot: Pilot, seed: int, steps: int,
                     policy: Callable[[DeliveryVecEnv, dict, dict], int]) -> tuple[list[int], list[int]]:
    """Reset the one-vehicle ``env`` with ``seed`` and engage ``pilot`` at its heading; then, for up to ``steps``
    decisions or until the episode ends: score the step's end with the Pilot, ask ``policy(env, obs, info)`` for the
    in-process action, let the Pilot decide from the depth frame rendered at the environment's pose, and step the
    environment with the Pilot's action. Returns (the Pilot's actions, the policy's), one of each per decision; they
    part at the first disagreement, which is the last decision."""
    obs, info = env.reset(seed=seed)
    pilot.engage(float(info["yaw_rad"][0]))
    flown: list[int] = []
    expected: list[int] = []
    for _ in range(steps):
        pos, yaw = info["pos_ned"][0], float(info["yaw_rad"][0])
        pilot.step_ended(pos)
        expected.append(int(policy(env, obs, info)))
        depth = render_depth(env.world, pos[None], np.array([yaw]), env.camera)[0]
        action, _ = pilot.decide(depth, pos, yaw)
        flown.append(action)
        if action != expected[-1]:
            break
        obs, _, term, trunc, info = env.step(np.array([action]))
        if term[0] or trunc[0]:
            break
    return flown, expected


def guided_greedy(net, task, shield, navigators) -> Callable[[DeliveryVecEnv, dict, dict], int]:
    """The in-process policy of ``agent.evaluate`` for ``pilot_beside_env``: greedy over what the ``shield``
    (``agent.shield.CollisionPrevention``) and the ``navigators`` (one ``agent.navigator.Navigator``, updated here
    each decision) allow, the network shown the navigator's goal."""
    from agent.evaluation import guided
    from agent.navigator import steered
    from agent.policy import greedy_actions
    from agent.shield import allowed_actions

    def policy(env: DeliveryVecEnv, obs: dict, info: dict) -> int:
        allowed = allowed_actions(obs, task, env.camera, env.mission.goal_radius_m, shield)
        shown, steer = guided(obs, task, env, navigators, info["yaw_rad"], np.zeros(1, dtype=bool))
        return int(greedy_actions(net, shown, steered(allowed, steer))[0])
    return policy
