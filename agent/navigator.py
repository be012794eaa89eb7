"""Waypoints round what the drone has seen: a map built from its own depth frames, and A* over it.

A policy that steers by the goal's bearing stalls where the straight way to the goal is walled in -- a back
garden between two streets, houses, fences and trees ahead: under collision prevention (``agent.shield``)
every forward step is refused, and each turn away from the wall turns back toward the goal a few steps
later (the frame stack remembers 4 s). The navigator is the agent's memory. Each decision it marks, on a
grid over the fence box (``cell_m``), the points its newest depth frame shows at flight level (within
``band_m`` of the drone's altitude, nearer than ``range_m``), and keeps them for the flight. Until the drone
stalls -- no ``progress_m`` nearer the goal in ``patience_steps`` decisions -- the policy sees the goal, as
without the navigator. From then on, wherever the marked cells (grown by ``inflate_m``) stand across the
straight line to the goal, A* over the grid (``sim.planner``'s, 8-connected, pulled taut) finds the
shortest way round what was seen -- the cells not seen count as free, so the way leads on into the
unknown, where new frames may close it and the next plan goes round that too -- and the policy is shown a
waypoint in place of the goal: on the way's first leg, at least ``lead_m`` ahead. While the waypoint lies
more than ``turn_deg`` off the heading the drone only turns, toward it (PX4 too yaws to face its next
waypoint). The plan keeps ``fence_margin_m`` inside the fence where a way does. Where the line to the goal is
clear of what was seen, or no way is left, the goal is shown. A cell is marked once ``confirm_frames`` frames
have shown it; with a stereo camera (``STEREO``) two, nearer than 10 m: its depth errs by metres far off.

In a real place (a world read from a map, ``sim.osm``) the drone has one more thing a real delivery drone
has: the map. With ``use_map`` the navigator starts the flight with the map's buildings marked -- their
footprints at flight level, the part of an OpenStreetMap extract that is mapped nearly everywhere; trees,
poles, lines and fences are left to the camera, as a map holds them patchily -- and plans from the first
decision: a real street plan's way round a block is long, and found by waiting for a stall only after the
time it takes. There the drone turns to face its waypoint past ``map_turn_deg`` and, once it makes no
progress (``map_press_steps``), flies forward toward a waypoint it faces where the shield lets it: with the
way known, a network that turns away from what it sees ahead only stalls (docs/RESULTS.md, "Real places").
In a drawn world nothing changes.

It reads only what a real drone has: its depth frames, its own position and heading, the goal and the
fence (and a real place's map), so ``agent.evaluation`` (in-process and the suite) and
``agent.flight.pilot.Pilot`` (over MAVLink) show the same waypoints; nothing of it is asked of the
autopilot. The settings were chosen on validation worlds (procedural:5000-5099 and town:5000-5099, never
trained on, not in the held-out suites; the map on the validation places, ``bench/places/validation``;
docs/RESULTS.md).
The goal's offset lives
in the scalars of ``jnn3d`` alone (``jnn2d`` and ``cnn`` draw the bearing into every stacked image), and
the turns are the horizontal actions', so it guides ``jnn3d`` policies with the horizontal actions (the
generalist). Moving traffic leaves marks where it was seen.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from sim.actions import HORIZONTAL_ACTION_NAMES
from sim.camera import CameraModel
from sim.observe import SCALAR_NAMES, build_scalars, newest_depth_m, relative_bearing
from sim.planner import astar_grid, grid_visible, occupancy, taut_corners
from sim.task import TaskSpec

LEFT, RIGHT = HORIZONTAL_ACTION_NAMES.index("left"), HORIZONTAL_ACTION_NAMES.index("right")
FORWARD = HORIZONTAL_ACTION_NAMES.index("forward")


@dataclass(frozen=True)
class Navigation:
    """The navigator's settings (module docstring). Valid on construction."""

    cell_m: float = 1.0
    """The map's cells."""
    band_m: float = 1.0
    """Points within this much of the drone's altitude, above or below, are at flight level."""
    range_m: float = 15.0
    """Points nearer than this are marked: a ray that meets nothing reads the camera's range (20 m) with its noise,
    down to 19.7 m, and is no obstacle."""
    inflate_m: float = 1.0
    """A marked cell blocks the plan within this distance (the drone's 0.4 m radius and a margin)."""
    lead_m: float = 6.0
    """The waypoint shown lies at least this far ahead."""
    fence_margin_m: float = 3.0
    """The plan keeps this far inside the fence (the coast after a step is 2.6 m)."""
    turn_deg: float = 60.0
    """While the waypoint lies more than this off the heading the drone only turns, toward it (as PX4 yaws to face
    its next waypoint; 180: the policy chooses)."""
    confirm_frames: int = 1
    """A cell is marked once this many frames have shown something at flight level in it (1: the first)."""
    patience_steps: int = 10
    """The navigator takes over once the drone has come no nearer the goal by ``progress_m`` in this many decisions
    (0: from the first); until then the policy sees the goal."""
    progress_m: float = 2.0
    """... metres nearer the goal than the drone has been before."""
    use_map: bool = True
    """In a real place, start with its map's buildings marked and plan from the first decision (module docstring)."""
    map_turn_deg: float = 30.0
    """``turn_deg`` in a flight that started with a map: the way is planned from take-off, and the drone turns to
    face its waypoint sooner (chosen on the validation places)."""
    map_press_steps: int = 1
    """In a flight that started with a map, after this many decisions without progress the drone flies forward
    while its waypoint lies within ``map_turn_deg`` of its heading, where the shield lets it (0: never; chosen on
    the validation places: with the way known, a network that turns away from what it sees ahead stalls)."""
    map_drawn: bool = False
    """``use_map`` in a drawn world too (the neighbourhood, procedural and town worlds): its houses are the map."""

    def __post_init__(self) -> None:
        for name in ("cell_m", "band_m", "range_m", "lead_m", "turn_deg", "map_turn_deg"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0 (got {getattr(self, name)})")
        if not (isinstance(self.confirm_frames, int) and 1 <= self.confirm_frames <= 255):
            raise ValueError(f"confirm_frames must be an integer in [1, 255] (got {self.confirm_frames!r})")
        if not (isinstance(self.map_press_steps, int) and self.map_press_steps >= 0):
            raise ValueError(f"map_press_steps must be an integer >= 0 (got {self.map_press_steps!r})")
        if not (isinstance(self.patience_steps, int) and self.patience_steps >= 0):
            raise ValueError(f"patience_steps must be an integer >= 0 (got {self.patience_steps!r})")
        if not self.progress_m >= 0.0:
            raise ValueError(f"progress_m must be >= 0 (got {self.progress_m})")
        if not self.fence_margin_m >= 0.0:
            raise ValueError(f"fence_margin_m must be >= 0 (got {self.fence_margin_m})")
        if not self.inflate_m >= 0.0:
            raise ValueError(f"inflate_m must be >= 0 (got {self.inflate_m})")


def supports(task: TaskSpec) -> bool:
    """Whether the navigator can guide ``task``'s policy: a state whose goal lies in its scalars alone (jnn3d)."""
    return task.state == "jnn3d" and task.actions == "horizontal"


def unsupported(task: TaskSpec) -> str:
    return (f"needs a policy whose goal is in its scalars alone (state jnn3d) and the horizontal actions, not state "
            f"{task.state} with {task.actions} actions")


def as_record(navigation: Navigation | None) -> dict | None:
    """What an evaluation's record says of the navigator it flew with (None: none)."""
    return None if navigation is None else dataclasses.asdict(navigation)


class Navigator:
    """One drone's map and plan for one episode: each decision ``update`` gives the goal to show the policy, and
    ``allowed`` the actions the navigator lets it take."""

    def __init__(self, fence_ned: np.ndarray, goal_ned: np.ndarray, camera: CameraModel,
                 navigation: Navigation = Navigation(), world: str | None = None):
        """``fence_ned`` (6,) the fence box (``Geofence.box_ned``); ``goal_ned`` (3,) the goal (at cruise altitude);
        ``world`` the mission's world entry (a real place's map is read from it where ``use_map``)."""
        self.nav, self.camera = navigation, camera
        self.goal_ned = np.asarray(goal_ned, dtype=np.float64).copy()
        f = np.asarray(fence_ned, dtype=np.float64)
        self.n0, self.e0, cell = float(f[0]), float(f[1]), navigation.cell_m
        self.shape = (max(int(math.ceil((f[3] - f[0]) / cell)), 1), max(int(math.ceil((f[4] - f[1]) / cell)), 1))
        self.seen = np.zeros(self.shape, dtype=bool)
        """Cells where a depth frame showed something at flight level."""
        self.hits = np.zeros(self.shape, dtype=np.uint8)
        """Frames that have shown something in each cell not yet ``seen`` (``confirm_frames``)."""
        self.blocked = np.zeros(self.shape, dtype=bool)
        """``seen`` grown by ``inflate_m``: where the plan may not go."""
        self.edge = np.zeros(self.shape, dtype=bool)
        """The cells whose centres lie within ``fence_margin_m`` of the fence: where the plan would rather not go."""
        k = int(math.ceil(navigation.fence_margin_m / cell - 0.5))
        if k > 0:
            self.edge[:k], self.edge[-k:], self.edge[:, :k], self.edge[:, -k:] = True, True, True, True
        r = navigation.inflate_m / cell
        k = int(math.ceil(r))
        di, dj = np.mgrid[-k:k + 1, -k:k + 1]
        keep = np.hypot(di, dj) <= r + 0.5
        self._disc = (di[keep], dj[keep])
        u, v = camera.ray_offsets()
        self._u, self._v = u, v
        self.best_m, self.since_best = math.inf, 0
        self.engaged = navigation.patience_steps == 0
        """Whether the navigator has taken over (it keeps it for the episode)."""
        self.mapped = False
        """Whether the flight started with a real place's map (``use_map``)."""
        if navigation.use_map and world is not None:
            self._start_with_map(world, -float(self.goal_ned[2]))
        self.waypoint_ne: np.ndarray | None = None
        """The waypoint shown at the last update, north/east m (None: the goal itself)."""
        self.turn: int | None = None
        """The action the drone is held to at the last update (``sim.actions.HORIZONTAL_ACTION_NAMES``: a turn, or
        forward when it presses on, ``map_press_steps``), or None."""

    def _start_with_map(self, world: str, alt_m: float) -> None:
        """Mark the buildings of the real place ``world`` at ``alt_m`` and take over from the first decision (nothing
        for a world that is not a real place)."""
        known = map_cells(world, alt_m, self.n0, self.e0, self.shape, self.nav.cell_m, self.nav.map_drawn)
        if known is None:
            return
        i, j = np.nonzero(known)
        self.seen[i, j] = True
        self._grow(i, j)
        self.engaged = self.mapped = True

    def _grow(self, i: np.ndarray, j: np.ndarray) -> None:
        """Block the cells within ``inflate_m`` of the cells (i, j)."""
        gi = (i[:, None] + self._disc[0][None, :]).ravel()
        gj = (j[:, None] + self._disc[1][None, :]).ravel()
        ok = (gi >= 0) & (gj >= 0) & (gi < self.shape[0]) & (gj < self.shape[1])
        self.blocked[gi[ok], gj[ok]] = True

    def cell(self, north_m: float, east_m: float) -> tuple[int, int]:
        c = self.nav.cell_m
        i = min(max(int(math.floor((north_m - self.n0) / c)), 0), self.shape[0] - 1)
        j = min(max(int(math.floor((east_m - self.e0) / c)), 0), self.shape[1] - 1)
        return i, j

    def mark(self, depth_m: np.ndarray, pos_ned: np.ndarray, yaw_rad: float) -> None:
        """Add the flight-level points of the depth band ``depth_m`` (rows, W) planar m seen at the pose."""
        d = np.asarray(depth_m, dtype=np.float64)
        hit = (d < min(self.nav.range_m, self.camera.max_range_m)) & (np.abs(d * self._v[:, None]) < self.nav.band_m)
        if not hit.any():
            return
        fwd = d[hit]
        right = fwd * np.broadcast_to(self._u[None, :], d.shape)[hit]
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        north = pos_ned[0] + c * fwd - s * right
        east = pos_ned[1] + s * fwd + c * right
        cell = self.nav.cell_m
        i = np.floor((north - self.n0) / cell).astype(np.int64)
        j = np.floor((east - self.e0) / cell).astype(np.int64)
        inside = (i >= 0) & (j >= 0) & (i < self.shape[0]) & (j < self.shape[1])
        i, j = i[inside], j[inside]
        new = ~self.seen[i, j]
        if not new.any():
            return
        i, j = i[new], j[new]
        if self.nav.confirm_frames > 1:  # a cell counts once that many frames have shown something in it
            flat = np.unique(i * self.shape[1] + j)
            i, j = flat // self.shape[1], flat % self.shape[1]
            self.hits[i, j] += 1
            sure = self.hits[i, j] >= self.nav.confirm_frames
            i, j = i[sure], j[sure]
            if i.size == 0:
                return
        self.seen[i, j] = True
        self._grow(i, j)

    def plan(self, pos_ned: np.ndarray) -> np.ndarray | None:
        """The waypoint to show from ``pos_ned`` (3,), north/east m, or None for the goal itself. The fence's margin is
        kept where a way round what was seen keeps it (not when the drone or the goal lies in it)."""
        (si, sj), (gi, gj) = self.cell(pos_ned[0], pos_ned[1]), self.cell(self.goal_ned[0], self.goal_ned[1])
        for blocked in (self.blocked | self.edge, self.blocked):
            if blocked[si, sj] or blocked[gi, gj]:
                # the goal's cell is never a wall; nor, near the drone, what is only a margin (round what it saw,
                # or the fence's): it may leave a margin it stands in
                blocked = blocked.copy()
                blocked[gi, gj] = False
                di, dj = self._disc
                ci, cj = si + di, sj + dj
                ok = (ci >= 0) & (cj >= 0) & (ci < self.shape[0]) & (cj < self.shape[1])
                ci, cj = ci[ok], cj[ok]
                blocked[ci, cj] = self.seen[ci, cj]
                blocked[si, sj] = False
            if grid_visible(blocked, float(si), float(sj), float(gi), float(gj), 0.25):
                return None
            corner = self._first_corner(blocked, si, sj, gi, gj)
            if corner is not None:
                leg = corner - pos_ned[:2]
                dist = float(np.hypot(*leg))
                return None if dist < 1e-6 else pos_ned[:2] + leg * (max(dist, self.nav.lead_m) / dist)
        return None

    def _first_corner(self, blocked: np.ndarray, si: int, sj: int, gi: int, gj: int) -> np.ndarray | None:
        """The first corner (north/east m) of the taut A* way over ``blocked`` from cell (si, sj) to (gi, gj); None
        if there is none."""
        w = self.shape[1]
        came = np.full(self.shape[0] * w, -1, dtype=np.int64)
        if not math.isfinite(astar_grid(blocked, si, sj, gi, gj, came)):
            return None
        chain = [gi * w + gj]
        while chain[-1] != si * w + sj:
            chain.append(int(came[chain[-1]]))
        chain = np.array(chain[::-1], dtype=np.int64)
        ci, cj = chain // w, chain % w
        corners = taut_corners(blocked, ci, cj)
        k = corners[1] if corners.shape[0] > 1 else corners[0]
        return np.array([self.n0 + (ci[k] + 0.5) * self.nav.cell_m, self.e0 + (cj[k] + 0.5) * self.nav.cell_m])

    def allowed(self) -> np.ndarray:
        """(3,) bool: the actions the navigator lets the drone take after the last update (all, or the one it is held
        to); combined with the shield's by ``steered``."""
        out = np.ones(len(HORIZONTAL_ACTION_NAMES), dtype=bool)
        if self.turn is not None:
            out[:] = False
            out[self.turn] = True
        return out

    def update(self, depth_m: np.ndarray, pos_ned: np.ndarray, yaw_rad: float, fix: bool = True) -> np.ndarray:
        """Mark the newest frame (not without a GNSS ``fix``: the position is the last fix's, and the points would
        land off where they are) and plan: the goal to show the policy, (3,) NED."""
        pos = np.asarray(pos_ned, dtype=np.float64)
        if fix:
            self.mark(depth_m, pos, float(yaw_rad))
        dist = float(np.hypot(*(self.goal_ned[:2] - pos[:2])))
        if dist < self.best_m - self.nav.progress_m or not math.isfinite(self.best_m):
            self.best_m, self.since_best = dist, 0
        else:
            self.since_best += 1
        self.engaged = self.engaged or self.since_best >= self.nav.patience_steps
        self.waypoint_ne = self.plan(pos) if self.engaged else None
        self.turn = None
        if self.waypoint_ne is None:
            return self.goal_ned
        bearing = float(relative_bearing(pos[None], np.array([yaw_rad]), self.waypoint_ne[None])[0])
        if abs(bearing) > math.radians(self.nav.map_turn_deg if self.mapped else self.nav.turn_deg):
            self.turn = RIGHT if bearing > 0 else LEFT
        elif self.mapped and 0 < self.nav.map_press_steps <= self.since_best:
            self.turn = FORWARD  # stalled with the way known: press on toward the waypoint
        return np.array([self.waypoint_ne[0], self.waypoint_ne[1], self.goal_ned[2]])


def steered(shield_allowed: np.ndarray | None, steer: np.ndarray) -> np.ndarray:
    """(N, 3) bool: the actions both the shield (``shield_allowed``, or None: all) and the navigators (``steer``)
    allow; where they share none (the navigator holds a drone to forward and the shield refuses it), the
    shield's."""
    if shield_allowed is None:
        return steer
    both = shield_allowed & steer
    none = ~both.any(axis=1)
    both[none] = shield_allowed[none]
    return both


@functools.lru_cache(maxsize=256)
def map_cells(world: str, alt_m: float, n0: float, e0: float, shape: tuple[int, int], cell_m: float,
              drawn: bool = False) -> np.ndarray | None:
    """(H, W) bool, read-only: the cells of the grid at (``n0``, ``e0``) that the buildings of the real place
    ``world`` (``osm:EXTRACT``) cover at ``alt_m`` (a cell whose centre lies within half its diagonal of a wall);
    with ``drawn`` the houses of a drawn world too; None for any other world. Made once per world and grid."""
    from sim.world import WorldSpec, compile_world
    from sim.world_loader import load_world, osm_ref
    if osm_ref(world) is None and not drawn:
        return None
    spec = load_world(world).spec
    buildings = compile_world(WorldSpec(name=f"{spec.name} buildings", buildings=spec.buildings,
                                        houses=spec.houses))
    box = (n0, e0, n0 + shape[0] * cell_m, e0 + shape[1] * cell_m)
    grid = occupancy(buildings, alt_m, box, cell_m * math.sqrt(0.5), cell_m).blocked[:shape[0], :shape[1]]
    grid.flags.writeable = False
    return grid


STEREO = Navigation(range_m=10.0, confirm_frames=2)
"""The settings for a stereo camera (``sim.stereo``'s SGBM pair, or ``stereo_fit``): its depth errs by metres at
10-20 m and speckles, and points marked from one frame walled in the way (docs/RESULTS.md, "Navigation")."""


def navigation_for(task: TaskSpec, wanted: bool | None, camera_model: str = "raycast") -> Navigation | None:
    """The command lines' ``--navigation`` (True), ``--no-navigation`` (False) or neither (None: on where the policy
    supports it) -> the navigation to fly with, or None: the defaults for the ray-cast camera, ``STEREO`` for a
    stereo one (``camera_model``, ``sim.mission.Camera.model``). ValueError when asked for a policy it cannot
    guide."""
    if wanted is not None and wanted and not supports(task):
        raise ValueError(f"--navigation {unsupported(task)}")
    if wanted is False or (wanted is None and not supports(task)):
        return None
    return Navigation() if camera_model == "raycast" else STEREO


def add_flag(parser) -> None:
    """``--navigation`` / ``--no-navigation`` on an argparse parser (dest ``navigation``)."""
    import argparse
    parser.add_argument("--navigation", action=argparse.BooleanOptionalAction, default=None,
                        help="waypoints round what the camera has seen, shown to the network in place of the goal once "
                             "it makes no progress (agent.navigator); default: on for jnn3d policies (the generalist)")


def guide(obs: dict[str, np.ndarray], task: TaskSpec, camera: CameraModel, navigators: list[Navigator],
          pos_ned: np.ndarray, yaw_rad: np.ndarray, fence_ned: np.ndarray, fix: np.ndarray | None = None,
          running: np.ndarray | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The navigators of a batch updated from its observation ``obs`` (made at ``pos_ned`` (N, 3), ``yaw_rad`` (N,),
    each drone's GNSS ``fix`` (N,) bool, default all): (the observation with each goal replaced by what its
    navigator shows, (N, 3) bool the actions they allow). Only the ``running`` (N,) bool drones (default all) are
    updated. The one way both ``agent.evaluation`` and ``agent.flight.pilot.Pilot`` guide their policy."""
    depth = newest_depth_m(obs, camera.max_range_m, camera.band_rows, np.float64)
    goals = np.array([nav.goal_ned for nav in navigators])
    allowed = np.ones((len(navigators), len(HORIZONTAL_ACTION_NAMES)), dtype=bool)
    for i in range(len(navigators)) if running is None else np.flatnonzero(running):
        goals[i] = navigators[i].update(depth[i], pos_ned[i], float(yaw_rad[i]), True if fix is None else bool(fix[i]))
        allowed[i] = navigators[i].allowed()
    return retarget(obs, task, pos_ned, yaw_rad, goals, fence_ned), allowed


def retarget(obs: dict[str, np.ndarray], task: TaskSpec, pos_ned: np.ndarray, yaw_rad: np.ndarray,
             shown_goal_ned: np.ndarray, fence_ned: np.ndarray) -> dict[str, np.ndarray]:
    """The batched observation ``obs`` with the goal's scalars made for ``shown_goal_ned`` (N, 3) in place of the
    goal it was made for; ``pos_ned`` (N, 3) the positions it was made at, ``yaw_rad`` (N,), ``fence_ned`` (6,) or
    (N, 6). The depth frames are shared, the scalars copied."""
    if not supports(task):
        raise ValueError(f"navigation {unsupported(task)}")
    scalars = obs["scalars"].copy()
    n = len(SCALAR_NAMES[task.state])
    scalars[:, :n] = build_scalars(task.state, pos_ned, yaw_rad, shown_goal_ned, fence_ned)
    if task.observe_bearing:
        b = relative_bearing(pos_ned, yaw_rad, shown_goal_ned[:, :2])
        col = n + (3 if task.observe_setpoint else 0)
        scalars[:, col], scalars[:, col + 1] = np.cos(b), np.sin(b)
    return {**obs, "scalars": scalars}
