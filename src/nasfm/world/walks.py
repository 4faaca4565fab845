"""What a person can walk: recorded walks checked against the person model's limits.

A recorded walk (an environment file's :class:`~nasfm.world.spec.Track`, the samples of an
imported recording) is positions at increasing times, linear in between. It is refused where
no person could have walked it, against :class:`~nasfm.config.PeopleParams`:

* **a step**: between two consecutive samples a person covers at most
  ``run_speed × max(Δt, dt) + track_noise`` (``dt`` the simulator's step): a jump inside one
  frame counts as made in one frame, and the tracking noise of a position is allowed for;
* **speed**: the mean velocity over each window of ``accel_window`` s is at most
  ``run_speed`` (noise averages away over a window);
* **acceleration**: the mean velocities over consecutive windows differ by at most
  ``max_accel × accel_window``. A smooth walk whose acceleration never exceeds ``max_accel``
  always passes (the difference is a weighted mean of its acceleration), while tracking noise
  of a few centimetres is averaged away.
* **goals**: a goal said to lie on a walk is within ``goal_radius`` of it
  (:func:`goals_off_walk`).

Everything is batched over many walks at once (``new_run`` marks where one starts): no Python
loop over samples.
"""

from __future__ import annotations

import numpy as np

from ..config import PeopleParams, SimParams

__all__ = ["goals_off_walk", "impossible_step"]

_PEOPLE = PeopleParams()
_DT = SimParams().dt


def _first(mask: np.ndarray) -> int | None:
    hit = np.flatnonzero(mask)
    return int(hit[0]) if hit.size else None


def impossible_step(
    t: np.ndarray,
    xy: np.ndarray,
    new_run: np.ndarray | None = None,
    people: PeopleParams = _PEOPLE,
    dt: float = _DT,
) -> tuple[int, str] | None:
    """The first sample no person could have reached in time, and why (module notes).

    Args:
        t: (N,) s, increasing within each walk.
        xy: (N, 2) m, finite ground positions.
        new_run: (N,) bool, sample ``i`` starts a new walk (another person, or after a gap);
            default: one walk.
        people: the limits (``run_speed``, ``max_accel``, ``accel_window``, ``track_noise``).
        dt: s, the shortest time a step counts as taking (the simulator's step).

    Returns:
        ``(i, reason)``: ``i`` the sample that ends the impossible step (or the window the
        acceleration is measured over), ``reason`` one line; None when every step is possible.
    """
    t = np.asarray(t, dtype=np.float64)
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = t.size
    if n < 2:
        return None
    start = np.zeros(n, dtype=bool) if new_run is None else np.asarray(new_run, dtype=bool).copy()
    start[0] = True
    same = ~start[1:]
    step = np.hypot(*np.diff(xy, axis=0).T)
    took = np.diff(t)
    far = step > people.run_speed * np.maximum(took, dt) + people.track_noise
    i = _first(same & far)
    if i is not None:
        return i + 1, (
            f"moves {step[i]:.4g} m in {took[i]:.4g} s (from {t[i]:g} s), "
            f"{step[i] / max(took[i], dt):.4g} m/s: faster than any person runs "
            f"({people.run_speed:g} m/s, give or take {people.track_noise:g} m of tracking noise)"
        )
    return _impossible_windows(t, xy, start, people)


def _impossible_windows(
    t: np.ndarray, xy: np.ndarray, start: np.ndarray, people: PeopleParams
) -> tuple[int, str] | None:
    """The windowed speed and acceleration tests of :func:`impossible_step` (batched)."""
    w = people.accel_window
    run = np.cumsum(start) - 1
    first = np.flatnonzero(start)
    last = np.r_[first[1:], t.size] - 1
    t0 = t[first]
    points = np.floor((t[last] - t0) / w + 1e-9).astype(np.int64) + 1  # grid t0 + k w
    points[points < 2] = 0  # one window at least
    total = int(points.sum())
    if total == 0:
        return None
    rows = np.repeat(np.arange(first.size), points)
    offset = np.r_[0, np.cumsum(points)[:-1]]
    k = np.arange(total) - offset[rows]
    # one increasing key over all walks: walk r lives in [r * span, r * span + its duration]
    span = float((t[last] - t0).max()) + w + 1.0
    key = run * span + (t - t0[run])
    keyq = rows * span + k * w
    grid = np.stack([np.interp(keyq, key, xy[:, 0]), np.interp(keyq, key, xy[:, 1])], axis=1)
    v = np.diff(grid, axis=0) / w  # (total - 1,) mean velocity over window [k, k + 1]

    def sample(j: int, ahead: int) -> tuple[int, float]:
        """The sample at (or after) grid point j + ahead, and the time of grid point j."""
        r = rows[j]
        return min(int(np.searchsorted(key, keyq[j + ahead])), int(last[r])), t0[r] + k[j] * w

    speed = np.hypot(*v.T)
    j = _first((rows[1:] == rows[:-1]) & (speed > people.run_speed))
    if j is not None:
        i, tk = sample(j, 1)
        return i, (
            f"moves at {speed[j]:.4g} m/s over the {w:g} s from {tk:g} s: faster than any "
            f"person runs ({people.run_speed:g} m/s)"
        )
    dv = np.hypot(*np.diff(v, axis=0).T)  # between windows [k, k + 1] and [k + 1, k + 2]
    j = _first((rows[2:] == rows[:-2]) & (dv > people.max_accel * w))
    if j is None:
        return None
    i, tk = sample(j, 2)
    return i, (
        f"changes velocity by {dv[j]:.4g} m/s between the {w:g}-s windows from {tk:g} s: "
        f"{dv[j] / w:.4g} m/s², more than any person accelerates ({people.max_accel:g} m/s²)"
    )


def goals_off_walk(
    goals: list, positions: np.ndarray, radius: float = _PEOPLE.goal_radius
) -> tuple[int, str] | None:
    """The first goal of a recorded walk that is not on it, and why; None if all are.

    A walked person's goals lie on its walk (within ``radius`` of a segment), the last one at
    its end: the walk ends there, whatever the goals say, so a goal elsewhere would be
    reported reached without ever being visited.

    Args:
        goals: (G, 2) m, in order.
        positions: (T, 2) m, the walk's samples (linear in between).
        radius: m, how near counts as on it.
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    g = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
    end = np.hypot(*(g[-1] - p[-1]))
    if end > radius:
        return len(g) - 1, (
            f"{tuple(g[-1].tolist())} is {end:.4g} m from where the track ends "
            f"{tuple(p[-1].tolist())}: a tracked person's last goal is its end "
            f"(within {radius:g} m)"
        )
    a, ab = p[:-1], np.diff(p, axis=0)  # (T - 1, 2) segments
    den = np.maximum((ab * ab).sum(axis=1), 1e-300)
    for i, goal in enumerate(g):  # G goals, each against all segments at once
        s = np.clip(((goal - a) * ab).sum(axis=1) / den, 0.0, 1.0)
        d = float(np.hypot(*(a + s[:, None] * ab - goal).T).min())
        if d > radius:
            return i, (
                f"{tuple(goal.tolist())} is {d:.4g} m from the track: a tracked person's goals "
                f"lie on it (within {radius:g} m)"
            )
    return None
