"""The sensed layer of a replay: what the drone sensed on board, over the true world.

An episode flown under on-board sensing (``--sensing ...+seen``) carries
:class:`~nasfm.sim.episode.SensedLayer`: the range sensor's returns, the camera's detections and
the tracks the controller was shown, in the odometry frame (where the drone's own estimate put
them: under on-board odometry they drift off the true obstacles and people with the estimate,
as the controller saw them). Both replays draw it over the true world; an episode without
it draws nothing more.

- the top-down figure (:func:`draw_sensed_top_down`): every recorded return below the room's
  ceiling (a ceiling's returns would hide the floor plan), the detections and the tracks, beside
  the true people's paths;
- the 3-D page (:func:`add_sensed_traces`, :func:`sensed_data`, :func:`sensed_toggle`): animated
  with the drone, the latest recorded scan's hit points, the frame's detections on the ground
  and its tracks at chest height; a button shows or hides the layer (as does the legend).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import plotly.graph_objects as go

from ..sim.episode import Episode
from .replay_shared import DETECTION_COLOUR, HIT_COLOUR, PEOPLE, TRACK_COLOUR, subsample

__all__ = [
    "MAX_SCAN_POINTS",
    "MAX_TOP_DOWN_HITS",
    "add_sensed_traces",
    "draw_sensed_top_down",
    "sensed_data",
    "sensed_toggle",
    "sensed_traces",
]

#: At most this many hit points of one scan in a frame of the 3-D page.
MAX_SCAN_POINTS = 400
#: At most this many hit points in the top-down figure.
MAX_TOP_DOWN_HITS = 20_000
#: m: returns this close below the room's ceiling are left out of the top-down figure
CEILING_MARGIN = 0.1

HITS_NAME = "range returns (odometry frame)"
DETECTIONS_NAME = "detections"
TRACKS_NAME = "tracks shown to the controller"
TOGGLE_LABELS = ("sensed: show", "sensed: hide")


def top_down_hits(ep: Episode) -> np.ndarray:
    """(n, 3) m: the recorded returns drawn from above (below the ceiling, subsampled)."""
    hits = ep.sensed.hits.values
    if ep.env.bounds is not None:
        hits = hits[hits[:, 2] < ep.env.bounds.max[2] - CEILING_MARGIN]
    return hits[subsample(len(hits), MAX_TOP_DOWN_HITS)]


def draw_sensed_top_down(ax: Any, ep: Episode) -> None:
    """The sensed layer on a top-down axes (nothing for an episode without one)."""
    if ep.sensed is None:
        return
    hits = top_down_hits(ep)
    ax.scatter(hits[:, 0], hits[:, 1], s=1.5, color=HIT_COLOUR, alpha=0.5, linewidths=0,
               zorder=1.5)  # fmt: skip
    ax.scatter([], [], s=12, color=HIT_COLOUR, label=HITS_NAME)  # a legend swatch one can see
    det, trk = ep.sensed.detections.values, ep.sensed.tracks.values
    ax.scatter(det[:, 0], det[:, 1], s=10, marker="x", color=DETECTION_COLOUR, linewidths=0.7,
               zorder=3, label=DETECTIONS_NAME)  # fmt: skip
    ax.scatter(trk[:, 0], trk[:, 1], s=6, marker="o", color=TRACK_COLOUR, linewidths=0,
               zorder=3.5, label=TRACKS_NAME)  # fmt: skip


def _latest_scan(ep: Episode, t: int) -> np.ndarray:
    """(n, 3) m: the hit points of the last recorded scan at or before frame ``t``."""
    scanned = np.flatnonzero(ep.sensed.scanned)
    k = int(np.searchsorted(scanned, t, side="right")) - 1
    if k < 0:
        return np.empty((0, 3), np.float32)
    hits = ep.sensed.hits.row(int(scanned[k]))
    return hits[subsample(len(hits), MAX_SCAN_POINTS)]


def sensed_data(ep: Episode, t: int) -> list:
    """Coordinates of the sensed layer's moving traces at frame ``t``: the latest scan's hits,
    the detections, the tracks ([] for an episode without the layer)."""
    if ep.sensed is None:
        return []
    hits = _latest_scan(ep, t)
    det, trk = ep.sensed.detections.row(t), ep.sensed.tracks.row(t)
    return [
        go.Scatter3d(x=hits[:, 0], y=hits[:, 1], z=hits[:, 2]),
        go.Scatter3d(x=det[:, 0], y=det[:, 1], z=np.full(len(det), 0.02)),
        go.Scatter3d(x=trk[:, 0], y=trk[:, 1], z=np.full(len(trk), 0.5 * PEOPLE.height)),
    ]


def sensed_traces(ep: Episode) -> list:
    """The sensed layer's moving traces, styled, at frame 0 ([] without the layer)."""
    traces = sensed_data(ep, 0)
    if not traces:
        return []
    hits, det, trk = traces
    hits.update(mode="markers", name=HITS_NAME, marker=dict(size=2.5, color=HIT_COLOUR))
    det.update(mode="markers", name=DETECTIONS_NAME,
               marker=dict(size=4, symbol="x", color=DETECTION_COLOUR))  # fmt: skip
    trk.update(mode="markers", name=TRACKS_NAME,
               marker=dict(size=5, symbol="diamond", color=TRACK_COLOUR))  # fmt: skip
    for tr in traces:
        tr.update(legendgroup="sensed", hoverinfo="name")
    return traces


def add_sensed_traces(fig: go.Figure, ep: Episode) -> int:
    """Add :func:`sensed_traces` to the 3-D scene (row 1) of ``fig``; how many were added."""
    traces = sensed_traces(ep)
    for tr in traces:
        fig.add_trace(tr, row=1, col=1)
    return len(traces)


def sensed_toggle(ids: list[int]) -> dict:
    """A layout button pair that shows or hides the traces ``ids`` (the sensed layer)."""
    show, hide = TOGGLE_LABELS
    return dict(
        type="buttons",
        direction="left",
        x=1.0,
        y=1.0,
        xanchor="right",
        yanchor="bottom",
        buttons=[
            dict(label=show, method="restyle", args=[{"visible": True}, ids]),
            dict(label=hide, method="restyle", args=[{"visible": False}, ids]),
        ],
    )
