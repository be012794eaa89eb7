"""Collision prevention: no forward step into what the depth band shows ahead (a shield over the policy).

The horizontal actions' forward step flies 4 m/s for a step; a turn hovers, so the drone coasts to a stop:
from cruise a forward step and the stop after it cover about 4.2 + 2.6 m (``sim.dynamics``' velocity loop,
PX4's limits). Most of the generalist's failures in worlds it never saw
were such steps: a forward step with a house corner or a tree 3-5 m ahead, and the collision in the coast
after it. As PX4's collision prevention (``CP_DIST``) refuses velocity setpoints toward an obstacle its
distance sensors see, this refuses the forward action when the newest depth frame shows something in the
drone's corridor (``half_width_m`` either side of its path, ``half_height_m`` above and below) nearer than
``clear_m``, what a step and the stop after it need at cruise speed (one distance whatever the drone did
before: a turn's coast leaves it moving too, and it is what was measured best on the validation worlds
with a distance from a hover beside it). It lets the step be when the goal lies in the corridor nearer than
the obstacle (the delivery
ends on entering the goal radius). The greedy action is then the better of the two turns.

It reads the observation alone -- the newest depth frame and the goal's offset in the heading frame (the
``dx, dy`` scalars of ``jnn2d`` and ``jnn3d``) -- so a flight over MAVLink
(``agent.flight.pilot.Pilot``) and an episode in-process (``agent.evaluation``) refuse the same steps. It needs the
horizontal actions and a state with the goal's offset. Agent-side: nothing of it is asked of the autopilot.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from sim.actions import HORIZONTAL_ACTION_NAMES
from sim.camera import CameraModel
from sim.observe import SCALAR_NAMES, XY_SCALE_M, newest_depth_m
from sim.task import TaskSpec

FORWARD = HORIZONTAL_ACTION_NAMES.index("forward")


@dataclass(frozen=True)
class CollisionPrevention:
    """The shield's distances (module docstring), metres. Valid on construction."""

    clear_m: float = 7.5
    """Clearance a forward step needs: 4.2 m of step and 2.6 m of stop at cruise speed, and margin."""
    half_width_m: float = 0.6
    """The corridor, either side of the path: the drone's 0.4 m radius and 0.2 m."""
    half_height_m: float = 0.6
    """... above and below it."""
    goal_margin_m: float = 0.5
    """The step is let be when the goal radius begins this much nearer than the obstacle."""

    def __post_init__(self) -> None:
        for name in ("clear_m", "half_width_m", "half_height_m", "goal_margin_m"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0 (got {getattr(self, name)})")


def supports(task: TaskSpec) -> bool:
    """Whether the shield can guard ``task``'s policy: the horizontal actions and the goal's offset observed."""
    return task.actions == "horizontal" and task.state in SCALAR_NAMES


def unsupported(task: TaskSpec) -> str:
    """Why the shield cannot guard ``task``'s policy, in words (for the errors that refuse it)."""
    return (f"needs the horizontal actions and a state with the goal's offset (jnn2d, jnn3d), not {task.actions} "
            f"actions and state {task.state}")


def as_record(shield: CollisionPrevention | None) -> dict | None:
    """What an evaluation's record says of the shield it flew with (None: the bare network)."""
    return None if shield is None else dataclasses.asdict(shield)


def corridor_clearance_m(depth_m: np.ndarray, camera: CameraModel, half_width_m: float,
                         half_height_m: float) -> np.ndarray:
    """(N,) metres ahead to the nearest point of the depth bands ``depth_m`` (N, rows, W) planar metres inside
    the corridor (inf where none: what reads the camera's range is nothing seen)."""
    u, v = camera.ray_offsets()
    lateral = depth_m * np.asarray(u)[None, None, :]
    vertical = depth_m * np.asarray(v)[None, :, None]
    inside = (np.abs(lateral) < half_width_m) & (np.abs(vertical) < half_height_m) & (depth_m < camera.max_range_m)
    return np.where(inside, depth_m, np.inf).min(axis=(1, 2))


def allowed_actions(obs: dict[str, np.ndarray], task: TaskSpec, camera: CameraModel, goal_radius_m: float,
                    shield: CollisionPrevention) -> np.ndarray:
    """(N, 3) bool: the actions the shield lets the N drones of the batched observation ``obs`` take."""
    if not supports(task):
        raise ValueError(f"collision prevention {unsupported(task)}")
    depth = newest_depth_m(obs, camera.max_range_m, camera.band_rows)
    clear = corridor_clearance_m(depth, camera, shield.half_width_m, shield.half_height_m)
    names = SCALAR_NAMES[task.state]
    gx = obs["scalars"][:, names.index("dx")].astype(np.float64) * XY_SCALE_M
    gy = obs["scalars"][:, names.index("dy")].astype(np.float64) * XY_SCALE_M
    reach = np.sqrt(np.maximum(goal_radius_m ** 2 - gy ** 2, 0.0))
    enters = np.where((gx > 0.0) & (np.abs(gy) < goal_radius_m), gx - reach, np.inf)
    allowed = np.ones((depth.shape[0], 3), dtype=bool)
    allowed[:, FORWARD] = (clear > shield.clear_m) | (enters + shield.goal_margin_m < clear)
    return allowed


def shield_for(task: TaskSpec, wanted: bool | None) -> CollisionPrevention | None:
    """The command lines' ``--collision-prevention`` (True), ``--no-collision-prevention`` (False) or neither (None:
    on where the policy supports it) -> the shield to fly with, or None. ValueError when asked for a policy it
    cannot guard."""
    if wanted is None:
        return CollisionPrevention() if supports(task) else None
    if wanted and not supports(task):
        raise ValueError(f"--collision-prevention {unsupported(task)}")
    return CollisionPrevention() if wanted else None


def add_flag(parser) -> None:
    """``--collision-prevention`` / ``--no-collision-prevention`` on an argparse parser
    (dest ``collision_prevention``)."""
    import argparse
    parser.add_argument("--collision-prevention", action=argparse.BooleanOptionalAction, default=None,
                        help="the shield over the network (agent.shield: no forward step into what the camera shows "
                             "ahead); default: on for policies with the horizontal actions and the goal's offset "
                             "(the generalist), off for the others")
