"""Shortest collision-free paths at one altitude: the reference length of SPL (Anderson et al. 2018).

``occupancy`` rasterises the world's primitives at an altitude into a grid of ``cell_m`` cells over a
north/east box (the fence): a cell is blocked when its centre lies within ``radius_m`` (the drone's
radius) of an object, or outside the box. ``shortest_path`` runs A* over the 8-connected grid (octile
heuristic) from the start's cell to the goal's, then pulls the path taut: from each corner it goes
straight to the farthest later corner it can see (every cell along the segment free, sampled at a
quarter cell), which takes the grid's 45-degree zig-zags out of its length. So in open space the
length is the straight line's; around obstacles it is the grid's any-angle path, within a cell or so
of the true shortest path. Pure functions of the world (numba kernels, no Python objects).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from sim.geometry import signed_distance
from sim.kernels import JIT
from sim.world import World

CELL_M = 0.5
"""Grid resolution, metres."""


class Grid(NamedTuple):
    """A blocked/free raster at one altitude: ``blocked[i, j]`` is the cell centred at
    (north_min + (i + 0.5) cell, east_min + (j + 0.5) cell)."""

    blocked: np.ndarray  # (H, W) bool
    north_min_m: float
    east_min_m: float
    cell_m: float

    def cell_of(self, north_m: float, east_m: float) -> tuple[int, int]:
        return (int(math.floor((north_m - self.north_min_m) / self.cell_m)),
                int(math.floor((east_m - self.east_min_m) / self.cell_m)))

    def centre(self, i: int, j: int) -> tuple[float, float]:
        return self.north_min_m + (i + 0.5) * self.cell_m, self.east_min_m + (j + 0.5) * self.cell_m


@nb.njit(**JIT)
def _rasterise(kind, params, aabb, z, n0, e0, cell, radius, blocked):
    h, w = blocked.shape
    for p in range(kind.shape[0]):
        box = aabb[p]
        if z < box[2] - radius or z > box[5] + radius:
            continue
        i0 = max(int(math.floor((box[0] - radius - n0) / cell)), 0)
        i1 = min(int(math.ceil((box[3] + radius - n0) / cell)), h - 1)
        j0 = max(int(math.floor((box[1] - radius - e0) / cell)), 0)
        j1 = min(int(math.ceil((box[4] + radius - e0) / cell)), w - 1)
        for i in range(i0, i1 + 1):
            x = n0 + (i + 0.5) * cell
            for j in range(j0, j1 + 1):
                if not blocked[i, j] and signed_distance(kind[p], params[p], x, e0 + (j + 0.5) * cell, z) <= radius:
                    blocked[i, j] = True


def occupancy(world: World, alt_m: float, box_ne: tuple[float, float, float, float], radius_m: float,
              cell_m: float = CELL_M) -> Grid:
    """The grid over ``box_ne`` (north_min, east_min, north_max, east_max) at ``alt_m`` above the ground:
    cells within ``radius_m`` of an object blocked."""
    n0, e0, n1, e1 = box_ne
    h, w = max(int(math.ceil((n1 - n0) / cell_m)), 1), max(int(math.ceil((e1 - e0) / cell_m)), 1)
    blocked = np.zeros((h, w), dtype=np.bool_)
    _rasterise(world.kind, world.params, world.aabb, -float(alt_m), float(n0), float(e0), float(cell_m),
               float(radius_m), blocked)
    return Grid(blocked, float(n0), float(e0), float(cell_m))


@nb.njit(**JIT)
def astar_grid(blocked, si, sj, gi, gj, came):
    """A* on the 8-connected grid; ``came`` (H*W,) int64 filled with each cell's predecessor. Returns the cost
    in cells (inf if the goal is unreachable)."""
    h, w = blocked.shape
    size = h * w
    g = np.full(size, np.inf)
    closed = np.zeros(size, dtype=np.bool_)
    heap_f = np.empty(8 * size + 1)
    heap_c = np.empty(8 * size + 1, dtype=np.int64)  # a cell is pushed at most once per neighbour
    start, goal = si * w + sj, gi * w + gj
    g[start] = 0.0
    came[start] = -1
    heap_f[0] = 0.0
    heap_c[0] = start
    n = 1
    diag = math.sqrt(2.0)
    while n > 0:
        # pop the smallest f (binary heap of (f, cell); stale entries are skipped as closed)
        c = heap_c[0]
        n -= 1
        last_f, last_c = heap_f[n], heap_c[n]
        k = 0
        while True:
            child = 2 * k + 1
            if child >= n:
                break
            if child + 1 < n and heap_f[child + 1] < heap_f[child]:
                child += 1
            if heap_f[child] >= last_f:
                break
            heap_f[k], heap_c[k] = heap_f[child], heap_c[child]
            k = child
        if n > 0:
            heap_f[k], heap_c[k] = last_f, last_c
        if closed[c]:
            continue
        if c == goal:
            return g[c]
        closed[c] = True
        ci, cj = c // w, c % w
        for di in range(-1, 2):
            for dj in range(-1, 2):
                if di == 0 and dj == 0:
                    continue
                ni, nj = ci + di, cj + dj
                if ni < 0 or nj < 0 or ni >= h or nj >= w or blocked[ni, nj]:
                    continue
                if di != 0 and dj != 0 and (blocked[ci + di, cj] or blocked[ci, cj + dj]):
                    continue  # no corner cutting
                nc = ni * w + nj
                cost = g[c] + (diag if di != 0 and dj != 0 else 1.0)
                if cost < g[nc]:
                    g[nc] = cost
                    came[nc] = c
                    dx, dy = abs(ni - gi), abs(nj - gj)
                    f = cost + (dx + dy) + (diag - 2.0) * min(dx, dy)
                    # push
                    k = n
                    n += 1
                    while k > 0:
                        parent = (k - 1) // 2
                        if heap_f[parent] <= f:
                            break
                        heap_f[k], heap_c[k] = heap_f[parent], heap_c[parent]
                        k = parent
                    heap_f[k], heap_c[k] = f, nc
    return np.inf


@nb.njit(**JIT)
def grid_visible(blocked, a0, a1, b0, b1, step):
    """Whether every cell along the segment between cell centres a and b (in cell units) is free."""
    d = math.hypot(b0 - a0, b1 - a1)
    k = max(int(math.ceil(d / step)), 1)
    for s in range(k + 1):
        t = s / k
        i = int(math.floor(a0 + t * (b0 - a0) + 0.5))
        j = int(math.floor(a1 + t * (b1 - a1) + 0.5))
        if blocked[i, j]:
            return False
    return True


@nb.njit(**JIT)
def taut_corners(blocked, ci, cj):
    """Indices into the chain of cells (ci, cj) of its taut corners: from each corner, straight on to the
    last of the following cells still in sight."""
    keep = np.empty(ci.shape[0], dtype=np.int64)
    keep[0] = 0
    m = 1
    k = 0
    while k < ci.shape[0] - 1:
        far = k + 1
        for nxt in range(k + 2, ci.shape[0]):
            if not grid_visible(blocked, float(ci[k]), float(cj[k]), float(ci[nxt]), float(cj[nxt]), 0.25):
                break
            far = nxt
        keep[m] = far
        m += 1
        k = far
    return keep[:m]


class Path(NamedTuple):
    length_m: float
    """The path's length, metres (inf if there is none)."""
    points_ne: np.ndarray
    """(K, 2) its corners, north/east metres, from the start to the goal (empty if there is none)."""


def shortest_path(grid: Grid, start_ne, goal_ne) -> Path:
    """The taut shortest path on ``grid`` from ``start_ne`` to ``goal_ne`` (north, east metres; both on free
    cells, else ValueError). Its end points are the exact start and goal, in place of their cells' centres."""
    h, w = grid.blocked.shape
    cells = []
    for name, p in (("start", start_ne), ("goal", goal_ne)):
        i, j = grid.cell_of(*p)
        if not (0 <= i < h and 0 <= j < w):
            raise ValueError(f"the {name} {tuple(p)} lies outside the grid")
        if grid.blocked[i, j]:
            raise ValueError(f"the {name} {tuple(p)} lies in a blocked cell")
        cells.append((i, j))
    (si, sj), (gi, gj) = cells
    came = np.full(h * w, -1, dtype=np.int64)
    if not math.isfinite(astar_grid(grid.blocked, si, sj, gi, gj, came)):
        return Path(math.inf, np.zeros((0, 2)))
    chain = [gi * w + gj]
    while chain[-1] != si * w + sj:
        chain.append(int(came[chain[-1]]))
    chain = np.array(chain[::-1], dtype=np.int64)
    ci, cj = chain // w, chain % w
    corners = taut_corners(grid.blocked, ci, cj)[1:-1]
    inner = np.column_stack([grid.north_min_m + (ci[corners] + 0.5) * grid.cell_m,
                             grid.east_min_m + (cj[corners] + 0.5) * grid.cell_m])
    pts = np.vstack([np.asarray(start_ne, float)[None], inner.reshape(-1, 2), np.asarray(goal_ne, float)[None]])
    if si == gi and sj == gj:
        pts = pts[[0, -1]]
    return Path(float(np.sum(np.hypot(*np.diff(pts, axis=0).T))), pts)
