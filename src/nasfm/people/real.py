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

Environment ``i`` is the ``i``-th companion that can be cut, in recording and piece order or,
given a seed, in an order drawn with it (:func:`companions`); :func:`iter_real_envs` yields
them one at a time from any ``start``, so that a caller can write each as it is built.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from ..world.spec import EnvSpec
from .tracks import RATE_HZ, Recording

__all__ = ["DRONE_HEIGHT", "DRONE_SIDE", "companions", "iter_real_envs", "real_envs", "real_name"]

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


def _cut(
    rec: Recording,
    p: int,
    window_s: float,
    index: int,
    radius: float,
    max_bots: int,
    meta: dict[str, Any],
) -> EnvSpec | None:
    """Piece ``p`` of ``rec`` as the companion of environment ``index`` (None: it cannot be)."""
    frames = int(round(window_s * RATE_HZ))
    bounds = rec.piece_bounds()
    starts, ends = rec.frame[bounds[:-1]], rec.frame[bounds[1:] - 1] + 1  # [start, end)
    comp = rec.xy[bounds[p] : bounds[p] + frames]
    f0 = starts[p]
    others = np.flatnonzero((starts <= f0) & (ends >= f0 + frames))
    near = []
    for q in others[others != p]:
        o = bounds[q] + (f0 - starts[q])
        xy = rec.xy[o : o + frames]
        d = float(np.linalg.norm(xy - comp, axis=1).min())
        if d <= radius:
            near.append((d, int(q), xy))
    near.sort(key=lambda item: (item[0], item[1]))
    bots = [{"start": np.round(xy[0], 3).tolist(), "goal": np.round(xy[-1], 3).tolist(),
             "track": _track(xy)} for _, _, xy in near[:max_bots]]  # fmt: skip
    spec = {
        "meta": {"type": "Real", "index": index, "name": real_name(rec, p), **meta},
        "drone": {"position": _drone_start(comp)},
        "companion": {
            "position": np.round(comp[0], 3).tolist(),
            "goals": [np.round(comp[-1], 3).tolist()],
            "track": _track(comp),
        },  # fmt: skip
        "bots": bots,
        "time_limit": window_s,
    }
    try:
        return EnvSpec.model_validate(spec)
    except ValueError:
        return None  # e.g. the drone's start inside a bystander: not this piece


def real_name(rec: Recording, piece: int) -> str:
    """``Real-<recording>-<piece>``: the name (and file stem) of the environment of a piece."""
    return f"Real-{rec.name}-{int(piece):04d}"


def companions(
    recordings: Sequence[Recording],
    window_s: float = 20.0,
    min_speed: float = 0.5,
    seed: int | None = None,
) -> list[tuple[Recording, int]]:
    """The pieces that can be a companion, in the order environments are cut from them.

    Args:
        recordings: the recordings (taken in the order of their names).
        window_s: s, the episode's length: a companion is recorded that long without a gap.
        min_speed: m/s, the least mean speed of its walk over the window.
        seed: None: in recording and piece order; else a permutation drawn with this seed.

    Returns:
        ``(recording, piece)`` pairs.
    """
    frames = int(round(window_s * RATE_HZ))
    found: list[tuple[Recording, int]] = []
    for rec in sorted(recordings, key=lambda r: r.name):
        bounds = rec.piece_bounds()
        for p in np.flatnonzero(np.diff(bounds) >= frames):  # pieces of ticks enough
            comp = rec.xy[bounds[p] : bounds[p] + frames]
            walked = float(np.linalg.norm(np.diff(comp, axis=0), axis=1).sum())
            if walked / window_s >= min_speed:
                found.append((rec, int(p)))
    if seed is not None:
        found = [found[i] for i in np.random.default_rng(seed).permutation(len(found))]
    return found


def iter_real_envs(
    recordings: Sequence[Recording],
    window_s: float = 20.0,
    radius: float = 10.0,
    min_speed: float = 0.5,
    max_bots: int = 10,
    start: int = 0,
    seed: int | None = None,
    pieces: Sequence[tuple[Recording, int]] | None = None,
) -> Iterator[EnvSpec]:
    """The ``Real`` environments START, START + 1, ... of some recordings, one at a time.

    Environment ``i`` is the ``i``-th companion of :func:`companions` that can be cut (a
    piece whose drone start lies inside a bystander cannot); ``seed`` is recorded in its
    ``meta.seed``.

    Args:
        pieces: the :func:`companions` of these arguments, when already known.

    Raises:
        ValueError: a window, radius, speed, bot count or start out of range.
    """
    if not window_s > 1.0 or not radius > 0.0 or min_speed < 0.0 or max_bots < 0 or start < 0:
        raise ValueError(
            f"window_s {window_s} (> 1 s), radius {radius} (> 0), min_speed {min_speed} (≥ 0), "
            f"max_bots {max_bots} (≥ 0) and start {start} (≥ 0) are out of range"
        )
    if pieces is None:
        pieces = companions(recordings, window_s, min_speed, seed)
    meta = {} if seed is None else {"seed": seed}
    index = 0
    for rec, p in pieces:
        spec = _cut(rec, p, window_s, index, radius, max_bots, meta)
        if spec is None:
            continue  # not an environment: the numbering goes on without it
        if index >= start:
            yield spec
        index += 1


def real_envs(
    recordings: Sequence[Recording],
    window_s: float = 20.0,
    radius: float = 10.0,
    min_speed: float = 0.5,
    max_bots: int = 10,
    count: int | None = None,
    start: int = 0,
    seed: int | None = None,
) -> list[EnvSpec]:
    """The ``Real`` environments of some recordings (module docstring), at most ``count``
    (:func:`iter_real_envs`)."""
    envs = iter_real_envs(recordings, window_s, radius, min_speed, max_bots, start, seed)
    return list(itertools.islice(envs, count))
