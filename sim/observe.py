"""States of the paper (Table 1) from depth and vehicle state, as pure array functions.

``cnn``   image (1, 30, 100): rows 0-19 the depth band / max range; rows 20-29 zero but for a 10x10
          block of ones centred on the column of the goal's relative bearing (clamped to the edge
          when the goal is out of view).
``jnn2d`` the same image and 9 scalars: px, py, dx, dy, dt, dxmin, dxmax, dymin, dymax.
``jnn3d`` image (1, 20, 100), the depth band only, and 10 scalars: dx, dy, dz, dt, dxmin, dxmax,
          dymin, dymax, dzmin, dzmax.

Definitions: px, py the position (north, east). dx, dy the goal's offset in the heading frame
(forward, right) -- the frame the actions are in; dz the goal's offset down (the goal sits at the
cruise altitude above the destination); dt the distance to the goal (horizontal for jnn2d, 3D for
jnn3d). dxmin = x - north_min, dxmax = north_max - x, dymin = y - east_min, dymax = east_max - y,
dzmin = alt - alt_min, dzmax = alt_max - alt (distances to the fence faces, positive inside).
Scaling: horizontal lengths / ``XY_SCALE_M`` (100 m), vertical lengths / ``Z_SCALE_M`` (10 m), so the
values of the paper's missions lie roughly in [-1.5, 1.5].

Options beyond the paper's states (appended to the scalars, in this order): ``observe_setpoint``, the
body velocity setpoint (forward, right, down) / MPC_XY_VEL_MAX; ``observe_bearing``, the goal's
relative bearing as (cos, sin) -- the direction to the goal at any range, where dx, dy / 100 m shrink
to hundredths near it (the 2D states carry the bearing in the image's goal block instead).
"""

from __future__ import annotations

import numpy as np

STATES = ("cnn", "jnn2d", "jnn3d")
XY_SCALE_M = 100.0
Z_SCALE_M = 10.0
GOAL_BLOCK_PX = 10
SCALAR_BOUND = 10.0
"""Scalars are clipped to [-SCALAR_BOUND, SCALAR_BOUND] (only reached far outside a fence)."""
SCALAR_NAMES = {
    "jnn2d": ("px", "py", "dx", "dy", "dt", "dxmin", "dxmax", "dymin", "dymax"),
    "jnn3d": ("dx", "dy", "dz", "dt", "dxmin", "dxmax", "dymin", "dymax", "dzmin", "dzmax"),
}


def image_shape(state: str, band_rows: int = 20, width: int = 100) -> tuple[int, int]:
    return (band_rows + GOAL_BLOCK_PX, width) if state in ("cnn", "jnn2d") else (band_rows, width)


def relative_bearing(pos_ned: np.ndarray, yaw_rad: np.ndarray, goal_ne: np.ndarray) -> np.ndarray:
    """Bearing of the goal relative to the heading, (N,) radians in [-pi, pi), positive to the right."""
    b = np.arctan2(goal_ne[:, 1] - pos_ned[:, 1], goal_ne[:, 0] - pos_ned[:, 0]) - yaw_rad
    return (b + np.pi) % (2 * np.pi) - np.pi


def build_image(state: str, depth_m: np.ndarray, max_range_m: float, goal_column: np.ndarray,
                out: np.ndarray) -> np.ndarray:
    """Write the image of ``state`` into ``out`` (N, C, H, W) at channel -1 (the newest frame).

    depth_m: (N, band_rows, W) metres; goal_column: (N,) float column of the goal bearing.
    """
    n, rows, width = depth_m.shape
    img = out[:, -1]
    np.multiply(depth_m, 1.0 / max_range_m, out=img[:, :rows])
    if state in ("cnn", "jnn2d"):
        img[:, rows:] = 0.0
        left = np.clip(np.floor(goal_column - GOAL_BLOCK_PX / 2 + 0.5).astype(np.int64), 0, width - GOAL_BLOCK_PX)
        cols = left[:, None] + np.arange(GOAL_BLOCK_PX)[None, :]  # [N, 10]
        img[np.arange(n)[:, None], rows:, cols] = 1.0  # broadcasting: rows x 10 columns per env
    return out


def newest_depth_m(obs: dict[str, np.ndarray], max_range_m: float, band_rows: int,
                   dtype=np.float32) -> np.ndarray:
    """The depth bands (N, band_rows, W) metres of the newest frames of a batched observation (``build_image``'s
    rows, back in metres), as ``dtype``."""
    return obs["image"][:, -1, :band_rows].astype(dtype) * max_range_m


def build_scalars(state: str, pos_ned: np.ndarray, yaw_rad: np.ndarray, goal_ned: np.ndarray,
                  fence_ned: np.ndarray) -> np.ndarray:
    """Scalars of ``state`` (N, 9 or 10) float32; ``goal_ned`` (N, 3); ``fence_ned`` the fence box, (6,) or each
    vehicle's (N, 6): north_min, east_min, z_min, north_max, east_max, z_max, NED (``Geofence.box_ned``)."""
    off = goal_ned - pos_ned
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    fwd = c * off[:, 0] + s * off[:, 1]
    right = -s * off[:, 0] + c * off[:, 1]
    x, y, alt = pos_ned[:, 0], pos_ned[:, 1], -pos_ned[:, 2]
    f = np.broadcast_to(fence_ned, (pos_ned.shape[0], 6))
    fences = [x - f[:, 0], f[:, 3] - x, y - f[:, 1], f[:, 4] - y]
    if state == "jnn2d":
        cols = [x, y, fwd, right, np.hypot(off[:, 0], off[:, 1])] + fences
        out = np.stack(cols, axis=1) / XY_SCALE_M
    elif state == "jnn3d":
        xy = np.stack([fwd, right], axis=1) / XY_SCALE_M
        dz = off[:, 2:3] / Z_SCALE_M
        dt = np.linalg.norm(off, axis=1, keepdims=True) / XY_SCALE_M
        f_xy = np.stack(fences, axis=1) / XY_SCALE_M
        f_z = np.stack([alt + f[:, 5], -f[:, 2] - alt], axis=1) / Z_SCALE_M
        out = np.concatenate([xy, dz, dt, f_xy, f_z], axis=1)
    else:
        raise ValueError(f"state {state!r} has no scalars")
    return np.clip(out, -SCALAR_BOUND, SCALAR_BOUND).astype(np.float32)


class Observer:
    """The observation of N vehicles from their depth frames and poses, with the frame stack.

    The one place observations are made: the environments call it after rendering, and
    ``agent.fly`` calls it with the depth frame and telemetry it receives over MAVLink. ``task`` is a
    ``sim.task.TaskSpec`` (the state, the frame stack and the observation options).
    """

    def __init__(self, task, camera, fence, num: int = 1, xy_max_mps: float = 5.0):
        """``fence``: the ``Geofence`` of every vehicle (``fence_ned`` holds each one's box, to change per vehicle)."""
        self.task, self.camera, self.xy_max_mps = task, camera, xy_max_mps
        self.fence_ned = np.tile(fence.box_ned(), (num, 1))
        """(N, 6) each vehicle's fence box, NED (``Geofence.box_ned``)."""
        self.image = np.zeros((num, *task.image_shape(camera.band_rows, camera.width)), dtype=np.float32)
        self.scalars = np.zeros((num, task.n_scalars), dtype=np.float32) if task.n_scalars else None

    def push(self, depth_m: np.ndarray, pos_ned: np.ndarray, yaw_rad: np.ndarray, goal_ned: np.ndarray,
             fresh: np.ndarray, vel_sp_frd: np.ndarray | None = None, mask: np.ndarray | None = None) -> None:
        """Add the newest frame of the vehicles in ``mask`` (N,) bool (default all): depth (N, rows, W) m,
        poses (N, 3) NED / (N,) rad, goals (N, 3), the body velocity setpoints (N, 3) FRD. ``fresh`` vehicles
        (a new episode) fill their whole stack with it; the others' stacks shift by one frame."""
        task = self.task
        rows = slice(None) if mask is None else np.flatnonzero(mask)
        depth_m, pos_ned, yaw_rad, goal_ned, fresh = (depth_m[rows], pos_ned[rows], yaw_rad[rows], goal_ned[rows],
                                                      fresh[rows])
        image = self.image if mask is None else self.image[rows]  # fancy indexing copies: written back below
        if task.frame_stack > 1:
            image[:, :-1] = image[:, 1:]
        bearing = relative_bearing(pos_ned, yaw_rad, goal_ned[:, :2])
        build_image(task.state, depth_m, self.camera.max_range_m, self.camera.column_of_bearing(bearing), image)
        if task.frame_stack > 1 and fresh.any():
            image[fresh] = image[fresh, -1:]
        if mask is not None:
            self.image[rows] = image
        if task.state in SCALAR_NAMES:
            parts = [build_scalars(task.state, pos_ned, yaw_rad, goal_ned, self.fence_ned[rows])]
            if task.observe_setpoint:
                parts.append((vel_sp_frd[rows] / self.xy_max_mps).astype(np.float32))
            if task.observe_bearing:
                parts.append(np.stack([np.cos(bearing), np.sin(bearing)], axis=1).astype(np.float32))
            self.scalars[rows] = np.concatenate(parts, axis=1)

    def obs(self) -> dict[str, np.ndarray]:
        out = {"image": self.image.copy()}
        if self.scalars is not None:
            out["scalars"] = self.scalars.copy()
        return out
