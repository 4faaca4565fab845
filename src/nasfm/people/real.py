"""``Real`` environments: episodes cut out of recorded scenes (real walkers, no drone).

One walker of a recording (:class:`~nasfm.people.tracks.Recording`) becomes the
companion and the people around it the bots; every one of them moves exactly along
its recording (:class:`~nasfm.world.spec.Track`), so nobody reacts to the drone — they
never saw one. Per recording, in piece order:

* a **companion** is a piece at least ``window_s`` long that walks (its path over the
  first ``window_s`` seconds averages at least ``min_speed``); the episode is that window;
* the **bots** are the other pieces recorded over the whole window (the simulator has no
  people who appear or vanish) that come within ``radius`` of the companion during it,
  the ``max_bots`` nearest;
* the **drone** starts ``DRONE_SIDE`` to the right of the companion's first heading, at
  ``DRONE_HEIGHT``;
* no obstacles and no bounds: the imported scenes carry no map.

The companion is home (the episode a success) when its recording ends. Positions are
rounded to the millimetre, which keeps a 20-second window with ten bots near 300 kB.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..world.spec import EnvSpec
from .tracks import RATE_HZ, Recording

__all__ = ["DRONE_HEIGHT", "DRONE_SIDE", "real_envs"]

#: m, the drone's start to the right of the companion
DRONE_SIDE = 1.6
#: m, the drone's start height
DRONE_HEIGHT = 2.3


def _track(xy: np.ndarray) -> dict:
    times = np.arange(len(xy)) / RATE_HZ  # not rounded: the frames fall on the samples
    return {"times": times.tolist(), "positions": np.round(xy, 3).tolist()}


def _drone_start(xy: np.ndarray) -> list[float]:
    ahead = xy[min(len(xy) - 1, int(RATE_HZ))] - xy[0]
    n = float(np.hypot(*ahead))
    heading = ahead / n if n > 1e-6 else np.array([1.0, 0.0])
    right = np.array([heading[1], -heading[0]])
    x, y = np.round(xy[0] + DRONE_SIDE * right, 3)
    return [float(x), float(y), DRONE_HEIGHT]


def real_envs(
    recordings: Sequence[Recording],
    window_s: float = 20.0,
    radius: float = 10.0,
    min_speed: float = 0.5,
    max_bots: int = 10,
    count: int | None = None,
) -> list[EnvSpec]:
    """The ``Real`` environments of some recordings (module docstring), at most ``count``.

    Raises:
        ValueError: a window, radius, speed or bot count out of range.
    """
    if not window_s > 1.0 or not radius > 0.0 or min_speed < 0.0 or max_bots < 0:
        raise ValueError(
            f"window_s {window_s} (> 1 s), radius {radius} (> 0), min_speed {min_speed} (≥ 0) "
            f"and max_bots {max_bots} (≥ 0) are out of range"
        )
    frames = int(round(window_s * RATE_HZ))
    out: list[EnvSpec] = []
    for rec in sorted(recordings, key=lambda r: r.name):
        bounds = rec.piece_bounds()
        starts, ends = rec.frame[bounds[:-1]], rec.frame[bounds[1:] - 1] + 1  # [start, end)
        for p in range(len(starts)):
            if count is not None and len(out) >= count:
                return out
            if ends[p] - starts[p] < frames:
                continue
            comp = rec.xy[bounds[p] : bounds[p] + frames]
            walked = float(np.linalg.norm(np.diff(comp, axis=0), axis=1).sum())
            if walked / window_s < min_speed:
                continue
            f0 = starts[p]
            others = [q for q in range(len(starts))
                      if q != p and starts[q] <= f0 and ends[q] >= f0 + frames]  # fmt: skip
            near = []
            for q in others:
                o = bounds[q] + (f0 - starts[q])
                xy = rec.xy[o : o + frames]
                d = float(np.linalg.norm(xy - comp, axis=1).min())
                if d <= radius:
                    near.append((d, q, xy))
            near.sort(key=lambda item: (item[0], item[1]))
            bots = [{"start": np.round(xy[0], 3).tolist(), "goal": np.round(xy[-1], 3).tolist(),
                     "track": _track(xy)} for _, _, xy in near[:max_bots]]  # fmt: skip
            i = len(out)
            start = np.round(comp[0], 3).tolist()
            spec = {
                "meta": {"type": "Real", "index": i, "name": f"Real-{rec.name}-{int(p):04d}"},
                "drone": {"position": _drone_start(comp)},
                "companion": {
                    "position": start,
                    "goals": [np.round(comp[-1], 3).tolist()],
                    "track": _track(comp),
                },  # fmt: skip
                "bots": bots,
                "time_limit": window_s,
            }
            try:
                out.append(EnvSpec.model_validate(spec))
            except ValueError:
                continue  # e.g. the drone's start inside a bystander: not this piece
    return out
