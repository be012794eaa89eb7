"""Pictures: the world from above (obstacles, fence, start, destinations, trajectories) and depth images.

One drawing code for the simulator's map, evaluation trajectories and flight logs. Matplotlib, Agg
backend (no screen needed). Top view axes: east to the right, north up.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import patches  # noqa: E402

from sim.world import (  # noqa: E402
    BOX,
    CAPSULE,
    CYLINDER,
    ELLIPSOID,
    LABEL_ID,
    LABELS,
    OBOX,
    TRIPRISM,
    World,
    footprint_corners_ne,
)

COLORS = {"house": "#b5651d", "roof": "#8b3a0e", "trunk": "#5b3a1a", "canopy": "#3c8d2f", "pole": "#444444",
          "cable": "#111111", "car": "#3b6fb6", "fence": "#9a8f7a",
          "person": "#d67a1a"}
OUTCOME_COLORS = {"success": "#1a9e1a", "collision": "#d62728", "geofence": "#d62728", "timeout": "#e6b800",
                  None: "#1f77b4"}
OTHER_OUTCOME_COLOR = "#7f7f7f"
"""A flight's outcomes that are not the task's (failsafe, error, interrupted: ``agent.fly``)."""


def draw_world(ax, world: World, fence=None, alt_m: float | None = None) -> None:
    """Top view of the primitives (NED -> east right, north up); optionally only those spanning ``alt_m``."""
    for street in world.spec.streets:  # the carriageways under everything (they are no obstacle)
        a, b = np.asarray(street.from_m, float), np.asarray(street.to_m, float)
        along = (b - a) / np.linalg.norm(b - a)
        side = np.array([-along[1], along[0]]) * street.width_m / 2
        band = np.array([a + side, b + side, b - side, a - side])
        ax.add_patch(patches.Polygon(band[:, ::-1], closed=True, color="#e4e4e4", lw=0, zorder=0))
    order = np.argsort([0 if world.label[i] == LABEL_ID["canopy"] else 1 for i in range(world.size)], kind="stable")
    for i in order:
        k, p = world.kind[i], world.params[i]
        name = LABELS[world.label[i]]
        if alt_m is not None and not (world.aabb[i, 2] <= -alt_m <= world.aabb[i, 5]):
            continue
        color = COLORS[name]
        if k == BOX:
            ax.add_patch(patches.Rectangle((p[1], p[0]), p[4] - p[1], p[3] - p[0], color=color, lw=0,
                                           alpha=0.9 if name != "roof" else 0.6))
        elif k == OBOX:
            corners = footprint_corners_ne((p[0], p[1]), p[3], p[4], math.degrees(p[6]))
            ax.add_patch(patches.Polygon(corners[:, ::-1], closed=True, color=color, lw=0,
                                         alpha=0.9 if name != "roof" else 0.6))
        elif k == CYLINDER:
            ax.add_patch(patches.Circle((p[1], p[0]), max(p[2], 0.3), color=color, lw=0))
        elif k == ELLIPSOID:
            ax.add_patch(patches.Ellipse((p[1], p[0]), 2 * p[4], 2 * p[3], color=color, alpha=0.55, lw=0))
        elif k == CAPSULE:
            ax.plot([p[1], p[4]], [p[0], p[3]], color=color, lw=0.8)
        elif k == TRIPRISM:  # a piece of a building: filled, its edge in its own colour (no seams between the
            # pieces), the outline drawn below
            ax.add_patch(patches.Polygon(np.array([[p[1], p[0]], [p[3], p[2]], [p[5], p[4]]]), closed=True,
                                         fc=color, ec=color, lw=0.3))
    for b in world.spec.buildings:  # their outlines (a footprint's triangles are not walls)
        if alt_m is None or b.min_height_m <= alt_m <= b.height_m:
            outline = np.asarray(b.footprint_m, float)[:, ::-1]
            ax.add_patch(patches.Polygon(outline, closed=True, fill=False, ec=COLORS["roof"], lw=0.8))
    if fence is not None:
        ax.add_patch(patches.Rectangle((fence.east_min_m, fence.north_min_m), fence.east_max_m - fence.east_min_m,
                                       fence.north_max_m - fence.north_min_m, fill=False, ec="#22aa22", lw=2,
                                       ls="--", label="geofence"))
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")


def draw_points(ax, points: dict[str, tuple[float, float]], goal_radius_m: float = 3.0) -> None:
    """Named north/east points: 'start' as a triangle, others as goal discs."""
    for name, (n, e) in points.items():
        if name == "start":
            ax.plot(e, n, marker="^", color="k", ms=9)
        else:
            ax.add_patch(patches.Circle((e, n), goal_radius_m, fill=False, ec="#cc00cc", lw=1.5))
            ax.plot(e, n, marker="*", color="#cc00cc", ms=10)
        ax.annotate(name, (e, n), xytext=(4, 4), textcoords="offset points", fontsize=9, weight="bold")


def draw_addresses(ax, addresses) -> None:
    """The world's delivery points (``sim.addresses.Address``): a dot each, labelled with its number."""
    for a in addresses:
        ax.plot(a.east_m, a.north_m, marker="o", color="#1f5fbf", ms=3.5)
        ax.annotate(a.name.split(" ", 1)[0], (a.east_m, a.north_m), xytext=(2, -7), textcoords="offset points",
                    fontsize=6, color="#1f5fbf")


def draw_trajectories(ax, paths: Iterable[np.ndarray], outcomes: Sequence[str | None] | None = None,
                      alpha: float = 0.8) -> None:
    """Paths (each (T, 2+) north, east[, down]) coloured by outcome."""
    paths = list(paths)
    outcomes = list(outcomes) if outcomes is not None else [None] * len(paths)
    for path, outcome in zip(paths, outcomes):
        path = np.asarray(path)
        ax.plot(path[:, 1], path[:, 0], color=OUTCOME_COLORS.get(outcome, OTHER_OUTCOME_COLOR), lw=1.2, alpha=alpha)
        ax.plot(path[-1, 1], path[-1, 0], marker="o", ms=3, color=OUTCOME_COLORS.get(outcome, OTHER_OUTCOME_COLOR))


def draw_depth(ax, image: np.ndarray, title: str = "", vmax: float | None = None) -> None:
    """A depth image (H, W), near = bright."""
    im = ax.imshow(image, cmap="magma_r", vmin=0.0, vmax=vmax if vmax is not None else float(image.max() or 1.0),
                   interpolation="nearest", aspect="equal")
    ax.set_title(title, fontsize=9)
    ax.set_xticks([0, image.shape[1] // 2, image.shape[1] - 1])
    ax.set_yticks([0, image.shape[0] - 1])
    plt.colorbar(im, ax=ax, fraction=0.025, pad=0.01, label="m" if vmax else "")


def map_figure(world: World, mission=None, points=None, paths=(), outcomes=None, depth: np.ndarray | None = None,
               title: str | None = None, addresses=()):
    """The standard map: top view with fence, addresses, points and paths; the depth band below if given."""
    rows = 2 if depth is not None else 1
    fig = plt.figure(figsize=(9, 11 if rows == 2 else 9.5))
    grid = fig.add_gridspec(rows, 1, height_ratios=[5, 1] if rows == 2 else [1])
    ax = fig.add_subplot(grid[0])
    draw_world(ax, world, mission.geofence if mission is not None else None)
    draw_addresses(ax, addresses)
    if points:
        draw_points(ax, points, mission.goal_radius_m if mission is not None else 3.0)
    draw_trajectories(ax, paths, outcomes)
    if mission is not None:
        f = mission.geofence
        ax.set_xlim(f.east_min_m - 8, f.east_max_m + 8)
        ax.set_ylim(f.north_min_m - 8, f.north_max_m + 8)
    ax.set_title(title or (f"{world.name}" + (f" - mission {mission.name}" if mission is not None else "")))
    handles = [patches.Patch(color=c, label=n) for n, c in COLORS.items() if n != "roof"]
    handles.append(patches.Patch(fill=False, ec="#22aa22", ls="--", label="geofence"))
    if addresses:
        handles.append(plt.Line2D([], [], marker="o", color="#1f5fbf", ls="", ms=3.5, label="address (number)"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    if world.spec.source:  # a real place's map says whose it is (OpenStreetMap's licence asks it)
        ax.annotate(world.spec.source, (1.0, 0.0), xycoords="axes fraction", xytext=(-3, 3),
                    textcoords="offset points", ha="right", va="bottom", fontsize=7, color="#333333",
                    bbox={"boxstyle": "square,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.8})
    if depth is not None:
        draw_depth(fig.add_subplot(grid[1]), depth, "depth at the start pose (m)",
                   vmax=mission.depth_max_m if mission is not None else None)
    fig.tight_layout()
    return fig


def save(fig, out: str | Path) -> Path:
    """Save atomically (write a temporary file, then rename)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    fig.savefig(tmp, dpi=110, format=out.suffix.lstrip(".") or "png")
    plt.close(fig)
    tmp.replace(out)
    return out
