"""What the two replays of an episode share: colours, the title, the ground extent, sampling.

Used by the interactive 3-D page (:mod:`.replay_3d`) and the top-down figure
(:mod:`.replay_top_down`), so that both draw the same episode the same way.
World frame, z up, metres.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import PeopleParams
from ..sim.episode import Episode

__all__ = [
    "BOT_COLOUR",
    "COMPANION_COLOUR",
    "CONTACT_COLOUR",
    "DETECTION_COLOUR",
    "DRONE_COLOUR",
    "GOAL_COLOUR",
    "HIT_COLOUR",
    "PEOPLE",
    "TRACK_COLOUR",
    "contact_frames",
    "episode_metric",
    "episode_title",
    "extent",
    "subsample",
]

PEOPLE = PeopleParams()  # the bodies drawn
COMPANION_COLOUR = "#1f77b4"
BOT_COLOUR = "#ff7f0e"
DRONE_COLOUR = "#d62728"
GOAL_COLOUR = "#2ca02c"
CONTACT_COLOUR = "#e377c2"
# the sensed layer (.replay_sensed): range returns, the camera's detections, the tracks
HIT_COLOUR = "#9467bd"
DETECTION_COLOUR = "#17becf"
TRACK_COLOUR = "#bcbd22"


def episode_metric(ep: Episode) -> np.ndarray:
    """The proxemic score of every frame, (frames,) float64."""
    return np.asarray(ep.metric, dtype=np.float64).reshape(ep.frames)


def contact_frames(ep: Episode) -> np.ndarray:
    """Indices of the frames in which the drone touches anything."""
    return np.flatnonzero(np.asarray(ep.contact) != 0)


def episode_title(ep: Episode, metric: np.ndarray) -> str:
    """One line: type, controller, mean metric, contacts, the companion's outcome, duration."""
    mean = float(np.mean(metric)) if metric.size else float("nan")
    touched = contact_frames(ep).size
    contacts = f"{ep.contacts} contacts ({touched} frames)" if touched else "no contact"
    return (
        f"{ep.env.env_type} · {ep.controller} · mean metric {mean:.3f} · {contacts} · "
        f"companion {ep.outcome.name.lower()} · {ep.frames * ep.dt:.1f} s"
    )


def subsample(n: int, at_most: int) -> np.ndarray:
    """At most ``at_most`` indices spread evenly over ``0 .. n-1``, first and last included."""
    if n <= at_most:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, at_most).round().astype(np.int64))


def extent(ep: Episode, margin: float = 1.0) -> tuple[float, float, float, float]:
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
