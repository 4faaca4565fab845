"""The top-down replay of an episode: one figure (matplotlib, Agg canvas; PNG, PDF or SVG).

:func:`top_down_png` draws the obstacle footprints, the goals, the paths, the drone's path
coloured by the proxemic score, start and end markers and the contacts, and, for an episode
flown under on-board sensing, what the drone sensed (:mod:`.replay_sensed`; see :mod:`.replay`
for what replays share).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Patch, Polygon, Rectangle

from ..io_utils import atomic_path
from ..sim.episode import Episode
from ..world.spec import EnvSpec
from .meshes import footprint
from .replay_sensed import draw_sensed_top_down
from .replay_shared import (
    BOT_COLOUR,
    COMPANION_COLOUR,
    CONTACT_COLOUR,
    DRONE_COLOUR,
    GOAL_COLOUR,
    PEOPLE,
    contact_frames,
    episode_metric,
    episode_title,
    extent,
)

__all__ = ["top_down_figure", "top_down_png"]


def _add_group(ax: Any, label: str, patches: Iterable[Patch]) -> None:
    """Add patches of one kind; only the first carries the label, so the legend shows it once."""
    for k, patch in enumerate(patches):
        patch.set_label(label if k == 0 else None)
        ax.add_patch(patch)


def _draw_obstacles(ax: Any, env: EnvSpec) -> None:
    """Wall footprints, canopies, trunks and the bounds."""
    _add_group(
        ax,
        "walls",
        (
            Polygon(
                footprint(w.center, w.size, w.yaw),
                closed=True,
                facecolor="#8c8c8c",
                edgecolor="#444444",
                zorder=2,
            )
            for w in env.walls
        ),
    )
    _add_group(
        ax,
        "canopies",
        (
            Circle(
                c.center[:2],
                c.radius,
                facecolor="#2ca02c",
                alpha=0.25,
                edgecolor="#2ca02c",
                zorder=1,
            )
            for c in env.canopies
        ),
    )
    _add_group(
        ax,
        "trunks",
        (
            Circle(t.center, t.radius, facecolor="#8c564b", edgecolor="#4d2f29", zorder=2)
            for t in env.trunks
        ),
    )
    if env.bounds is not None:
        lo, hi = env.bounds.min, env.bounds.max
        ax.add_patch(
            Rectangle(
                lo[:2],
                hi[0] - lo[0],
                hi[1] - lo[1],
                fill=False,
                linestyle="--",
                edgecolor="black",
                label="bounds",
            )
        )


def _draw_people(ax: Any, ep: Episode) -> None:
    """The bots' paths (start ○, end □ with the body), the companion's path and its goals."""
    for i in range(1, ep.people_pos.shape[1]):
        p = ep.people_pos[:, i]
        ax.plot(p[:, 0], p[:, 1], color=BOT_COLOUR, lw=1.2, label="bots" if i == 1 else None)
        if len(p):
            ax.plot(*p[0], "o", color=BOT_COLOUR, ms=5)
            ax.plot(*p[-1], "s", color=BOT_COLOUR, ms=5)
            ax.add_patch(Circle(p[-1], PEOPLE.radius, fill=False, edgecolor=BOT_COLOUR, lw=0.8))
    comp = ep.companion_pos
    ax.plot(comp[:, 0], comp[:, 1], color=COMPANION_COLOUR, lw=2.0, label="companion")
    goals = np.asarray(ep.env.companion.goals, dtype=np.float64)
    ax.plot(goals[:, 0], goals[:, 1], "*", color=GOAL_COLOUR, ms=14, mec="black", label="goals")
    for i, g in enumerate(goals):
        ax.annotate(str(i + 1), g, textcoords="offset points", xytext=(6, 6), fontsize=9)


def _draw_drone(fig: Figure, ax: Any, ep: Episode, metric: np.ndarray) -> None:
    """The drone's path coloured by the score, both ends of the companion's and the drone's
    paths, the contacts, and a legend proxy for the coloured path.
    """
    comp, drone = ep.companion_pos, ep.drone_pos[:, :2]
    if len(drone) > 1:
        segs = np.stack([drone[:-1], drone[1:]], axis=1)
        lines = LineCollection(segs, cmap="viridis", linewidths=2.5, zorder=4)
        lines.set_array(0.5 * (metric[:-1] + metric[1:]))
        lines.set_clim(0.0, 1.0)
        ax.add_collection(lines)
        fig.colorbar(lines, ax=ax, label="proxemic score", shrink=0.8)
    if len(drone):
        ax.plot(*comp[0], "o", color=COMPANION_COLOUR, ms=8, mec="black", zorder=5)
        ax.plot(*comp[-1], "s", color=COMPANION_COLOUR, ms=8, mec="black", zorder=5)
        ax.add_patch(Circle(comp[-1], PEOPLE.radius, fill=False, edgecolor=COMPANION_COLOUR))
        ax.plot(*drone[0], "o", color=DRONE_COLOUR, ms=8, mec="black", label="start", zorder=5)
        ax.plot(*drone[-1], "s", color=DRONE_COLOUR, ms=8, mec="black", label="end", zorder=5)
    hit = contact_frames(ep)
    if hit.size:
        ax.plot(
            drone[hit, 0],
            drone[hit, 1],
            "X",
            color=CONTACT_COLOUR,
            ms=9,
            mec="black",
            mew=0.6,
            linestyle="none",
            zorder=6,
            label=f"contact ({hit.size} frames)",
        )
    # the drone's trail is a collection: add a proxy so it shows in the legend
    ax.plot([], [], color=colormaps["viridis"](0.6), lw=2.5, label="drone")


def top_down_figure(ep: Episode) -> Figure:
    """The top-down figure of an episode (matplotlib, Agg canvas; see :func:`top_down_png`)."""
    metric = episode_metric(ep)
    fig = Figure(figsize=(8.0, 7.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    _draw_obstacles(ax, ep.env)
    _draw_people(ax, ep)
    draw_sensed_top_down(ax, ep)
    _draw_drone(fig, ax, ep, metric)
    x0, x1, y0, y1 = extent(ep, margin=0.8)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    ax.set_title(episode_title(ep, metric), fontsize=11)
    return fig


def top_down_png(ep: Episode, path: str | os.PathLike[str]) -> None:
    """Write a top-down figure of an episode (format from the extension: png, pdf or svg).

    Args:
        ep: the episode.
        path: the figure file to write, atomically.
    """
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".") or "png"
    fig = top_down_figure(ep)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=120)
