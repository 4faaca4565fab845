"""Replays of a recorded episode: an interactive 3-D page (plotly) and a top-down figure.

Both read a saved :class:`~nasfm.sim.episode.Episode` and never run the simulator
(rendering is a consumer, STYLE §12). Every file is written atomically.

- :func:`replay_html`: one self-contained HTML page (plotly.js embedded, opens with
  no network): the obstacles, the floor, the goals, the companion's and the bots'
  trails, the drone's trail coloured by the proxemic score, animated markers with
  a play button and a frame slider, and the score over time in a second panel.
- :func:`top_down_png`: a top-down figure (matplotlib, Agg canvas; PNG, PDF or
  SVG): obstacle footprints, goals, paths, the drone's path coloured by the score,
  start and end markers.
- :func:`write_replay`: picks one of them by the file's extension.

World frame, z up, metres.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import plotly.graph_objects as go
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon, Rectangle
from plotly.subplots import make_subplots

from ..config import PeopleParams
from ..io_utils import atomic_path
from ..sim.episode import Episode
from ..world.spec import EnvSpec

__all__ = [
    "MAX_ANIMATION_FRAMES",
    "MAX_TRAIL_POINTS",
    "REPLAY_FORMATS",
    "replay_figure",
    "replay_html",
    "replay_writer",
    "top_down_figure",
    "top_down_png",
    "write_replay",
]

#: At most this many animation frames in the HTML page (frames are subsampled evenly).
MAX_ANIMATION_FRAMES = 200
#: At most this many points per trail in the HTML page.
MAX_TRAIL_POINTS = 3000

_PEOPLE = PeopleParams()  # the bodies drawn
_METRIC_SCALE = "Viridis"
_COMPANION_COLOUR = "#1f77b4"
_BOT_COLOUR = "#ff7f0e"
_DRONE_COLOUR = "#d62728"
_GOAL_COLOUR = "#2ca02c"
_CONTACT_COLOUR = "#e377c2"
_PATH_LEGEND_COLOUR = "#21918c"  # viridis at 0.5


def _contact_frames(ep: Episode) -> np.ndarray:
    """Indices of the frames in which the drone touches anything."""
    return np.flatnonzero(np.asarray(ep.contact) != 0)


def _title(ep: Episode, metric: np.ndarray) -> str:
    mean = float(np.mean(metric)) if metric.size else float("nan")
    touched = _contact_frames(ep).size
    contacts = f"{ep.contacts} contacts ({touched} frames)" if touched else "no contact"
    return (
        f"{ep.env.env_type} · {ep.controller} · mean metric {mean:.3f} · {contacts} · "
        f"companion {ep.outcome.name.lower()} · {ep.frames * ep.dt:.1f} s"
    )


def _subsample(n: int, at_most: int) -> np.ndarray:
    """At most ``at_most`` indices spread evenly over ``0 .. n-1``, first and last included."""
    if n <= at_most:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, at_most).round().astype(np.int64))


# ----------------------------------------------------------------------------- meshes


def _box_mesh(center, size, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and triangles (12, 3) of a box yawed about z."""
    bits = np.array([[(i >> a) & 1 for a in range(3)] for i in range(8)], dtype=np.float64)
    local = (bits - 0.5) * np.asarray(size, dtype=np.float64)
    c, s = math.cos(yaw), math.sin(yaw)
    world = np.column_stack(
        [c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]]
    )
    quads = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    tris = [[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads]
    return world + np.asarray(center, dtype=np.float64), np.array(tris)


def _grid_triangles(rows: int, cols: int) -> np.ndarray:
    """Triangles of a (rows, cols) vertex grid that wraps around in the column direction."""
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols), indexing="ij")
    a = i * cols + j
    b = i * cols + (j + 1) % cols
    c = (i + 1) * cols + (j + 1) % cols
    d = (i + 1) * cols + j
    return np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )


def _cylinder_mesh(center, radius: float, height: float, n: int = 24):
    """A vertical cylinder on the floor, with a top cap: vertices (2n+1, 3), triangles."""
    ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    ring = np.column_stack([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang)])
    bottom = np.column_stack([ring, np.zeros(n)])
    top = np.column_stack([ring, np.full(n, height)])
    verts = np.concatenate([bottom, top, [[center[0], center[1], height]]])
    k = np.arange(n)
    cap = np.column_stack([np.full(n, 2 * n), n + k, n + (k + 1) % n])
    return verts, np.concatenate([_grid_triangles(2, n), cap])


def _sphere_mesh(center, radius: float, n_lat: int = 12, n_lon: int = 24):
    """A UV sphere: vertices ((n_lat+1) n_lon, 3), triangles."""
    theta = np.linspace(0.0, math.pi, n_lat + 1)[:, None]
    phi = np.linspace(0.0, 2 * math.pi, n_lon, endpoint=False)[None, :]
    xyz = np.stack(
        [
            np.sin(theta) * np.cos(phi),
            np.sin(theta) * np.sin(phi),
            np.cos(theta) * np.ones_like(phi),
        ],
        axis=-1,
    ).reshape(-1, 3)
    return radius * xyz + np.asarray(center, dtype=np.float64), _grid_triangles(n_lat + 1, n_lon)


def _merge(meshes) -> tuple[np.ndarray, np.ndarray]:
    verts, tris, offset = [], [], 0
    for v, t in meshes:
        verts.append(v)
        tris.append(t + offset)
        offset += len(v)
    return np.concatenate(verts), np.concatenate(tris)


def _mesh_trace(meshes, name: str, colour: str, opacity: float = 1.0) -> go.Mesh3d:
    v, t = _merge(meshes)
    return go.Mesh3d(
        x=v[:, 0],
        y=v[:, 1],
        z=v[:, 2],
        i=t[:, 0],
        j=t[:, 1],
        k=t[:, 2],
        name=name,
        color=colour,
        opacity=opacity,
        flatshading=True,
        showlegend=True,
        hoverinfo="name",
    )


def _extent(ep: Episode, margin: float = 1.0) -> tuple[float, float, float, float]:
    """Ground rectangle (x0, x1, y0, y1) holding every path, goal and obstacle footprint, m."""
    env = ep.env
    xs = [ep.drone_pos[:, 0], ep.people_pos[..., 0].ravel()]
    ys = [ep.drone_pos[:, 1], ep.people_pos[..., 1].ravel()]
    pts = [g for g in env.companion.goals] + [b.goal for b in env.bots]
    for w in env.walls:
        r = 0.5 * math.hypot(w.size[0], w.size[1])
        pts += [(w.center[0] - r, w.center[1] - r), (w.center[0] + r, w.center[1] + r)]
    for t in env.trunks:
        pts += [(t.center[0] - t.radius, t.center[1] - t.radius)]
        pts += [(t.center[0] + t.radius, t.center[1] + t.radius)]
    for c in env.canopies:
        pts += [(c.center[0] - c.radius, c.center[1] - c.radius)]
        pts += [(c.center[0] + c.radius, c.center[1] + c.radius)]
    if env.bounds is not None:
        pts += [env.bounds.min[:2], env.bounds.max[:2]]
    if pts:
        arr = np.asarray(pts, dtype=np.float64)
        xs.append(arr[:, 0])
        ys.append(arr[:, 1])
    x, y = np.concatenate(xs), np.concatenate(ys)
    return x.min() - margin, x.max() + margin, y.min() - margin, y.max() + margin


def _bounds_lines(env: EnvSpec) -> tuple[list, list, list]:
    lo, hi = env.bounds.min, env.bounds.max
    corners = [(x, y, z) for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    edges = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7)]
    edges += [(0, 4), (1, 5), (2, 6), (3, 7)]
    xs, ys, zs = [], [], []
    for a, b in edges:
        for p in (corners[a], corners[b], (None, None, None)):
            xs.append(p[0])
            ys.append(p[1])
            zs.append(p[2])
    return xs, ys, zs


def _bodies(xy: np.ndarray) -> tuple[list, list, list]:
    """Vertical segments 0 .. the person height at ground points ``xy (n, 2)``, None-separated."""
    xs, ys, zs = [], [], []
    for x, y in np.asarray(xy, dtype=np.float64):
        xs += [x, x, None]
        ys += [y, y, None]
        zs += [0.0, _PEOPLE.height, None]
    return xs, ys, zs


def _static_traces(ep: Episode) -> list:
    env = ep.env
    traces: list = []
    x0, x1, y0, y1 = _extent(ep)
    floor = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    traces.append(
        _mesh_trace([(floor, np.array([[0, 1, 2], [0, 2, 3]]))], "floor", "#cccccc", 0.35)
    )
    if env.walls:
        boxes = [_box_mesh(w.center, w.size, w.yaw) for w in env.walls]
        traces.append(_mesh_trace(boxes, "walls", "#8c8c8c"))
    if env.trunks:
        cyls = [_cylinder_mesh(t.center, t.radius, t.height) for t in env.trunks]
        traces.append(_mesh_trace(cyls, "trunks", "#8c564b"))
    if env.canopies:
        balls = [_sphere_mesh(c.center, c.radius) for c in env.canopies]
        traces.append(_mesh_trace(balls, "canopies", "#2ca02c", 0.6))
    if env.bounds is not None:
        bx, by, bz = _bounds_lines(env)
        traces.append(
            go.Scatter3d(
                x=bx, y=by, z=bz, mode="lines", name="bounds", line=dict(color="black", dash="dash")
            )
        )
    goals = np.asarray(env.companion.goals, dtype=np.float64)
    traces.append(
        go.Scatter3d(
            x=goals[:, 0],
            y=goals[:, 1],
            z=np.zeros(len(goals)),
            mode="markers+text",
            text=[f"goal {i + 1}" for i in range(len(goals))],
            name="goals",
            marker=dict(symbol="diamond", size=5, color=_GOAL_COLOUR),
        )
    )
    return traces


def _trail_traces(ep: Episode, metric: np.ndarray) -> list:
    idx = _subsample(ep.frames, MAX_TRAIL_POINTS)
    time = ep.time[idx]
    comp = ep.companion_pos[idx]
    traces: list = [
        go.Scatter3d(
            x=comp[:, 0],
            y=comp[:, 1],
            z=np.zeros(len(idx)),
            mode="lines",
            name="companion path",
            line=dict(color=_COMPANION_COLOUR, width=4),
            customdata=time,
            hovertemplate="companion<br>t = %{customdata:.2f} s<extra></extra>",
        )
    ]
    if ep.people_pos.shape[1] > 1:
        xs, ys = [], []
        for i in range(1, ep.people_pos.shape[1]):
            xs += list(ep.people_pos[idx, i, 0]) + [None]
            ys += list(ep.people_pos[idx, i, 1]) + [None]
        traces.append(
            go.Scatter3d(
                x=xs,
                y=ys,
                z=[None if v is None else 0.0 for v in xs],
                mode="lines",
                name="bot paths",
                line=dict(color=_BOT_COLOUR, width=2),
                hoverinfo="name",
            )
        )
    drone = ep.drone_pos[idx]
    traces.append(
        go.Scatter3d(
            x=drone[:, 0],
            y=drone[:, 1],
            z=drone[:, 2],
            mode="lines",
            name="drone path",
            line=dict(
                color=metric[idx],
                colorscale=_METRIC_SCALE,
                cmin=0.0,
                cmax=1.0,
                width=6,
                colorbar=dict(title="metric", x=1.0, y=0.62, len=0.7),
            ),
            customdata=np.column_stack([time, metric[idx]]),
            hovertemplate=(
                "drone<br>t = %{customdata[0]:.2f} s<br>metric = %{customdata[1]:.3f}"
                "<extra></extra>"
            ),
            legendgroup="drone path",
            showlegend=False,  # a legend swatch cannot take a colour array: the proxy below
        )
    )
    traces.append(
        go.Scatter3d(
            x=[None],
            y=[None],
            z=[None],
            mode="lines",
            name="drone path (colour: metric)",
            legendgroup="drone path",
            line=dict(color=_PATH_LEGEND_COLOUR, width=6),
        )
    )
    hit = _contact_frames(ep)
    if hit.size:
        at = ep.drone_pos[hit]
        traces.append(
            go.Scatter3d(
                x=at[:, 0],
                y=at[:, 1],
                z=at[:, 2],
                mode="markers",
                name=f"contact ({hit.size} frames)",
                marker=dict(symbol="x", size=5, color=_CONTACT_COLOUR),
                customdata=ep.time[hit],
                hovertemplate="contact<br>t = %{customdata:.2f} s<extra></extra>",
            )
        )
    return traces


def _moving_data(ep: Episode, metric: np.ndarray, t: int) -> list:
    """Coordinates of the moving traces at frame ``t``: drone, companion, bots, score cursor.

    Animation frames carry only these; the styles come from :func:`_moving_traces`.
    """
    d = ep.drone_pos[t]
    cx, cy, cz = _bodies(ep.people_pos[t, :1])
    bx, by, bz = _bodies(ep.people_pos[t, 1:])
    return [
        go.Scatter3d(x=[d[0]], y=[d[1]], z=[d[2]]),
        go.Scatter3d(x=cx, y=cy, z=cz),
        go.Scatter3d(x=bx, y=by, z=bz),
        go.Scatter(x=[t * ep.dt], y=[metric[t]]),
    ]


def _moving_traces(ep: Episode, metric: np.ndarray) -> list:
    """The moving traces, styled, at frame 0 (animation frames then update their coordinates)."""
    drone, comp, bots, cursor = _moving_data(ep, metric, 0)
    drone.update(mode="markers", name="drone", marker=dict(size=6, color=_DRONE_COLOUR))
    comp.update(mode="lines", name="companion", line=dict(color=_COMPANION_COLOUR, width=12))
    bots.update(mode="lines", name="bots", line=dict(color=_BOT_COLOUR, width=12))
    cursor.update(mode="markers", name="now", marker=dict(size=9, color=_DRONE_COLOUR))
    cursor.update(showlegend=False)
    return [drone, comp, bots, cursor]


def _animation_controls(ep: Episode, frames: np.ndarray) -> dict:
    """Layout of the play/pause buttons and the frame slider (below the score panel)."""
    stride = max(1, round(ep.frames / len(frames)))
    play = dict(
        frame=dict(duration=1000 * ep.dt * stride, redraw=True),
        fromcurrent=True,
        transition=dict(duration=0),
        mode="immediate",
    )
    jump = dict(frame=dict(duration=0, redraw=True), transition=dict(duration=0), mode="immediate")
    pause = dict(frame=dict(duration=0, redraw=False), mode="immediate")
    return dict(
        updatemenus=[
            dict(
                type="buttons",
                direction="left",
                x=0.0,
                y=-0.04,
                xanchor="left",
                yanchor="top",
                pad=dict(t=30),
                buttons=[
                    dict(label="▶ play", method="animate", args=[None, play]),
                    dict(label="❚❚ pause", method="animate", args=[[None], pause]),
                ],
            )
        ],
        sliders=[
            dict(
                active=0,
                x=0.14,
                y=-0.04,
                len=0.86,
                yanchor="top",
                pad=dict(t=20),
                currentvalue=dict(prefix="t = ", suffix=" s"),
                steps=[
                    dict(label=f"{t * ep.dt:.1f}", method="animate", args=[[str(t)], jump])
                    for t in frames.tolist()
                ],
            )
        ],
    )


def replay_figure(ep: Episode) -> go.Figure:
    """The interactive 3-D replay of an episode as a plotly figure (see :func:`replay_html`)."""
    metric = np.asarray(ep.metric, dtype=np.float64).reshape(ep.frames)
    fig = make_subplots(
        rows=2,
        cols=1,
        specs=[[{"type": "scene"}], [{"type": "xy"}]],
        row_heights=[0.78, 0.22],
        vertical_spacing=0.05,
        subplot_titles=("", "proxemic score of the drone"),
    )
    for tr in _static_traces(ep) + _trail_traces(ep, metric):
        fig.add_trace(tr, row=1, col=1)
    idx = _subsample(ep.frames, MAX_TRAIL_POINTS)
    fig.add_trace(
        go.Scatter(
            x=ep.time[idx],
            y=metric[idx],
            mode="lines",
            name="metric",
            line=dict(color="#444444"),
            showlegend=False,
        ),
        row=2,
        col=1,
    )
    if ep.frames:
        first = len(fig.data)
        drone, comp, bots, cursor = _moving_traces(ep, metric)
        for tr in (drone, comp, bots):
            fig.add_trace(tr, row=1, col=1)
        fig.add_trace(cursor, row=2, col=1)
        ids = list(range(first, first + 4))
        frames = _subsample(ep.frames, MAX_ANIMATION_FRAMES)
        fig.frames = [
            go.Frame(data=_moving_data(ep, metric, t), traces=ids, name=str(t))
            for t in frames.tolist()
        ]
        fig.update_layout(**_animation_controls(ep, frames))
    fig.update_layout(
        title=_title(ep, metric),
        height=950,
        template="plotly_white",
        legend=dict(x=0.0, y=0.98),
        scene=_scene(ep),
        margin=dict(l=20, r=20, t=60, b=110),
    )
    fig.update_xaxes(title_text="time [s]", row=2, col=1)
    fig.update_yaxes(range=[-0.02, 1.02], row=2, col=1)
    return fig


def _scene(ep: Episode) -> dict:
    """Axes spanning every path, goal and obstacle, and a camera far enough to see them all.

    The ground extent fixes the x and y ranges; the box keeps the data's proportions (the
    height at least a fifth of the longer side, so that flat scenes stay readable) and the
    camera looks from far enough along the diagonal that no corner leaves the view.
    """
    x0, x1, y0, y1 = _extent(ep)
    top = max(float(np.nanmax(ep.drone_pos[:, 2])) if ep.frames else 0.0, _PEOPLE.height) + 0.5
    for c in ep.env.canopies:
        top = max(top, c.center[2] + c.radius + 0.2)
    for t in ep.env.trunks:
        top = max(top, t.height + 0.2)
    sx, sy = x1 - x0, y1 - y0
    longest = max(sx, sy, 1e-9)
    ratio = dict(x=sx / longest, y=sy / longest, z=max(top / longest, 0.2))
    return dict(
        xaxis=dict(title="x [m]", range=[x0, x1]),
        yaxis=dict(title="y [m]", range=[y0, y1]),
        zaxis=dict(title="z [m]", range=[0.0, top]),
        aspectmode="manual",
        aspectratio=ratio,
        camera=dict(eye=dict(x=-1.1, y=-1.5, z=1.1), center=dict(x=0, y=0, z=-0.1)),
    )


def replay_html(ep: Episode, path: str | os.PathLike[str]) -> None:
    """Write a self-contained interactive 3-D replay page (plotly.js embedded, no network needed).

    The page animates at most :data:`MAX_ANIMATION_FRAMES` evenly spaced frames
    (play button and slider); trails keep at most :data:`MAX_TRAIL_POINTS` points.

    Args:
        ep: the episode.
        path: the HTML file to write, atomically.
    """
    fig = replay_figure(ep)
    with atomic_path(path) as tmp:
        fig.write_html(tmp, include_plotlyjs=True, full_html=True, auto_play=False)


# ----------------------------------------------------------------------------- top-down


def _footprint(center, size, yaw: float) -> np.ndarray:
    """Corners (4, 2) of a yawed box's footprint on the ground."""
    hx, hy = size[0] / 2, size[1] / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(center[:2], dtype=np.float64)


def top_down_figure(ep: Episode) -> Figure:
    """The top-down figure of an episode (matplotlib, Agg canvas; see :func:`top_down_png`)."""
    env = ep.env
    metric = np.asarray(ep.metric, dtype=np.float64).reshape(ep.frames)
    fig = Figure(figsize=(8.0, 7.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()

    for k, w in enumerate(env.walls):
        ax.add_patch(
            Polygon(
                _footprint(w.center, w.size, w.yaw),
                closed=True,
                facecolor="#8c8c8c",
                edgecolor="#444444",
                label="walls" if k == 0 else None,
                zorder=2,
            )
        )
    for k, c in enumerate(env.canopies):
        ax.add_patch(
            Circle(
                c.center[:2],
                c.radius,
                facecolor="#2ca02c",
                alpha=0.25,
                edgecolor="#2ca02c",
                label="canopies" if k == 0 else None,
                zorder=1,
            )
        )
    for k, t in enumerate(env.trunks):
        ax.add_patch(
            Circle(
                t.center,
                t.radius,
                facecolor="#8c564b",
                edgecolor="#4d2f29",
                label="trunks" if k == 0 else None,
                zorder=2,
            )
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

    for i in range(1, ep.people_pos.shape[1]):
        p = ep.people_pos[:, i]
        ax.plot(p[:, 0], p[:, 1], color=_BOT_COLOUR, lw=1.2, label="bots" if i == 1 else None)
        if len(p):
            ax.plot(*p[0], "o", color=_BOT_COLOUR, ms=5)
            ax.plot(*p[-1], "s", color=_BOT_COLOUR, ms=5)
            ax.add_patch(Circle(p[-1], _PEOPLE.radius, fill=False, edgecolor=_BOT_COLOUR, lw=0.8))
    comp = ep.companion_pos
    ax.plot(comp[:, 0], comp[:, 1], color=_COMPANION_COLOUR, lw=2.0, label="companion")
    goals = np.asarray(env.companion.goals, dtype=np.float64)
    ax.plot(goals[:, 0], goals[:, 1], "*", color=_GOAL_COLOUR, ms=14, mec="black", label="goals")
    for i, g in enumerate(goals):
        ax.annotate(str(i + 1), g, textcoords="offset points", xytext=(6, 6), fontsize=9)

    drone = ep.drone_pos[:, :2]
    if len(drone) > 1:
        segs = np.stack([drone[:-1], drone[1:]], axis=1)
        lines = LineCollection(segs, cmap="viridis", linewidths=2.5, zorder=4)
        lines.set_array(0.5 * (metric[:-1] + metric[1:]))
        lines.set_clim(0.0, 1.0)
        ax.add_collection(lines)
        fig.colorbar(lines, ax=ax, label="proxemic score", shrink=0.8)
    if len(drone):
        ax.plot(*comp[0], "o", color=_COMPANION_COLOUR, ms=8, mec="black", zorder=5)
        ax.plot(*comp[-1], "s", color=_COMPANION_COLOUR, ms=8, mec="black", zorder=5)
        ax.add_patch(Circle(comp[-1], _PEOPLE.radius, fill=False, edgecolor=_COMPANION_COLOUR))
        ax.plot(*drone[0], "o", color=_DRONE_COLOUR, ms=8, mec="black", label="start", zorder=5)
        ax.plot(*drone[-1], "s", color=_DRONE_COLOUR, ms=8, mec="black", label="end", zorder=5)
    hit = _contact_frames(ep)
    if hit.size:
        ax.plot(
            drone[hit, 0],
            drone[hit, 1],
            "X",
            color=_CONTACT_COLOUR,
            ms=9,
            mec="black",
            mew=0.6,
            linestyle="none",
            zorder=6,
            label=f"contact ({hit.size} frames)",
        )
    # the drone's trail is a collection: add a proxy so it shows in the legend
    ax.plot([], [], color=colormaps["viridis"](0.6), lw=2.5, label="drone")

    x0, x1, y0, y1 = _extent(ep, margin=0.8)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    ax.set_title(_title(ep, metric), fontsize=11)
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


#: Writer per file extension (lower case).
REPLAY_FORMATS: dict[str, Callable[[Episode, str | os.PathLike[str]], None]] = {
    ".html": replay_html,
    ".htm": replay_html,
    ".png": top_down_png,
    ".pdf": top_down_png,
    ".svg": top_down_png,
}


def replay_writer(
    path: str | os.PathLike[str],
) -> Callable[[Episode, str | os.PathLike[str]], None]:
    """The writer for the extension of ``path`` (see :data:`REPLAY_FORMATS`).

    Raises:
        ValueError: ``"<path>: ..."`` for an extension with no writer.
    """
    path = Path(path)
    writer = REPLAY_FORMATS.get(path.suffix.lower())
    if writer is None:
        ext = path.suffix or "(no extension)"
        raise ValueError(
            f"{path}: cannot write a replay as {ext!r} (use {', '.join(REPLAY_FORMATS)})"
        )
    return writer


def write_replay(ep: Episode, path: str | os.PathLike[str]) -> None:
    """Write a replay, chosen by the extension of ``path`` (see :data:`REPLAY_FORMATS`).

    Raises:
        ValueError: ``"<path>: ..."`` for an extension with no writer.
    """
    replay_writer(path)(ep, path)
