"""The interactive 3-D replay of an episode: one self-contained HTML page (plotly).

:func:`replay_html` writes the page (plotly.js embedded, opens with no network): the
obstacles, the floor, the goals, the companion's and the bots' trails, the drone's trail
coloured by the proxemic score, animated markers with a play button and a frame slider,
and the score over time in a second panel; for an episode flown under on-board sensing, what
the drone sensed, animated, with a button to hide it (:mod:`.replay_sensed`; see :mod:`.replay`
for what replays share).
"""

from __future__ import annotations

import os

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ..io_utils import atomic_path
from ..sim.episode import Episode
from ..world.spec import EnvSpec
from .meshes import box_mesh, cylinder_mesh, merge, sphere_mesh
from .replay_sensed import add_sensed_traces, sensed_data, sensed_toggle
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
    subsample,
)

__all__ = ["MAX_ANIMATION_FRAMES", "MAX_TRAIL_POINTS", "replay_figure", "replay_html"]

#: At most this many animation frames in the HTML page (frames are subsampled evenly).
MAX_ANIMATION_FRAMES = 200
#: At most this many points per trail in the HTML page.
MAX_TRAIL_POINTS = 3000

_METRIC_SCALE = "Viridis"
_PATH_LEGEND_COLOUR = "#21918c"  # viridis at 0.5


def _mesh_trace(meshes, name: str, colour: str, opacity: float = 1.0) -> go.Mesh3d:
    v, t = merge(meshes)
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
        zs += [0.0, PEOPLE.height, None]
    return xs, ys, zs


def _static_traces(ep: Episode) -> list:
    env = ep.env
    traces: list = []
    x0, x1, y0, y1 = extent(ep)
    floor = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    traces.append(
        _mesh_trace([(floor, np.array([[0, 1, 2], [0, 2, 3]]))], "floor", "#cccccc", 0.35)
    )
    if env.walls:
        boxes = [box_mesh(w.center, w.size, w.yaw) for w in env.walls]
        traces.append(_mesh_trace(boxes, "walls", "#8c8c8c"))
    if env.trunks:
        cyls = [cylinder_mesh(t.center, t.radius, t.height) for t in env.trunks]
        traces.append(_mesh_trace(cyls, "trunks", "#8c564b"))
    if env.canopies:
        balls = [sphere_mesh(c.center, c.radius) for c in env.canopies]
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
            marker=dict(symbol="diamond", size=5, color=GOAL_COLOUR),
        )
    )
    return traces


def _companion_trail(ep: Episode, idx: np.ndarray) -> go.Scatter3d:
    """The companion's path on the floor, hovering the time."""
    comp = ep.companion_pos[idx]
    return go.Scatter3d(
        x=comp[:, 0],
        y=comp[:, 1],
        z=np.zeros(len(idx)),
        mode="lines",
        name="companion path",
        line=dict(color=COMPANION_COLOUR, width=4),
        customdata=ep.time[idx],
        hovertemplate="companion<br>t = %{customdata:.2f} s<extra></extra>",
    )


def _bot_trails(ep: Episode, idx: np.ndarray) -> list:
    """The bots' paths on the floor as one None-separated trace (none without bots)."""
    if ep.people_pos.shape[1] <= 1:
        return []
    xs, ys = [], []
    for i in range(1, ep.people_pos.shape[1]):
        xs += list(ep.people_pos[idx, i, 0]) + [None]
        ys += list(ep.people_pos[idx, i, 1]) + [None]
    return [
        go.Scatter3d(
            x=xs,
            y=ys,
            z=[None if v is None else 0.0 for v in xs],
            mode="lines",
            name="bot paths",
            line=dict(color=BOT_COLOUR, width=2),
            hoverinfo="name",
        )
    ]


def _drone_trail(ep: Episode, metric: np.ndarray, idx: np.ndarray) -> list:
    """The drone's path coloured by the score, and its legend entry (a proxy of one colour)."""
    drone = ep.drone_pos[idx]
    path = go.Scatter3d(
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
        customdata=np.column_stack([ep.time[idx], metric[idx]]),
        hovertemplate=(
            "drone<br>t = %{customdata[0]:.2f} s<br>metric = %{customdata[1]:.3f}<extra></extra>"
        ),
        legendgroup="drone path",
        showlegend=False,  # a legend swatch cannot take a colour array: the proxy below
    )
    proxy = go.Scatter3d(
        x=[None],
        y=[None],
        z=[None],
        mode="lines",
        name="drone path (colour: metric)",
        legendgroup="drone path",
        line=dict(color=_PATH_LEGEND_COLOUR, width=6),
    )
    return [path, proxy]


def _contact_markers(ep: Episode) -> list:
    """A cross where the drone touches anything (none without contact)."""
    hit = contact_frames(ep)
    if not hit.size:
        return []
    at = ep.drone_pos[hit]
    return [
        go.Scatter3d(
            x=at[:, 0],
            y=at[:, 1],
            z=at[:, 2],
            mode="markers",
            name=f"contact ({hit.size} frames)",
            marker=dict(symbol="x", size=5, color=CONTACT_COLOUR),
            customdata=ep.time[hit],
            hovertemplate="contact<br>t = %{customdata:.2f} s<extra></extra>",
        )
    ]


def _trail_traces(ep: Episode, metric: np.ndarray) -> list:
    """The paths of the companion, the bots and the drone (at most MAX_TRAIL_POINTS each)."""
    idx = subsample(ep.frames, MAX_TRAIL_POINTS)
    return (
        [_companion_trail(ep, idx)]
        + _bot_trails(ep, idx)
        + _drone_trail(ep, metric, idx)
        + _contact_markers(ep)
    )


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
        *sensed_data(ep, t),  # the sensed layer, where the episode has one
    ]


def _moving_traces(ep: Episode, metric: np.ndarray) -> list:
    """The moving traces, styled, at frame 0 (animation frames then update their coordinates)."""
    drone, comp, bots, cursor = _moving_data(ep, metric, 0)[:4]
    drone.update(mode="markers", name="drone", marker=dict(size=6, color=DRONE_COLOUR))
    comp.update(mode="lines", name="companion", line=dict(color=COMPANION_COLOUR, width=12))
    bots.update(mode="lines", name="bots", line=dict(color=BOT_COLOUR, width=12))
    cursor.update(mode="markers", name="now", marker=dict(size=9, color=DRONE_COLOUR))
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
    metric = episode_metric(ep)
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
    idx = subsample(ep.frames, MAX_TRAIL_POINTS)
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
        sensed = add_sensed_traces(fig, ep)  # the sensed layer's, where the episode has one
        ids = list(range(first, first + 4 + sensed))
        frames = subsample(ep.frames, MAX_ANIMATION_FRAMES)
        fig.frames = [
            go.Frame(data=_moving_data(ep, metric, t), traces=ids, name=str(t))
            for t in frames.tolist()
        ]
        fig.update_layout(**_animation_controls(ep, frames))
        if sensed:
            fig.update_layout(updatemenus=[*fig.layout.updatemenus, sensed_toggle(ids[4:])])
    fig.update_layout(
        title=episode_title(ep, metric),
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
    x0, x1, y0, y1 = extent(ep)
    top = max(float(np.nanmax(ep.drone_pos[:, 2])) if ep.frames else 0.0, PEOPLE.height) + 0.5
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
