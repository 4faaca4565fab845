"""Which test samples a learning figure shows: consecutive frames of a dataset's test split.

A curve figure shows a few hundred consecutive test samples, trajectory after trajectory
(the dotted lines of the figures mark where the next one starts): :func:`policy_segment`
(the longest trajectories, of one environment type where there are some),
:func:`path_segment` (the path predictor's x-axis samples) and :func:`collision_segment`
(the window from a trajectory start holding the most collisions). Each returns the sample
indices and where each trajectory after the first starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["collision_segment", "path_segment", "policy_segment"]


def _runs(dataset: Any, part: str = "test") -> list[tuple[int, np.ndarray]]:
    """``(source, sample indices in frame order)`` of each episode of a split, in file order."""
    idx = np.flatnonzero(dataset.mask(part))
    if idx.size == 0:
        return []
    src = dataset.source[idx]
    _, first = np.unique(src, return_index=True)
    return [(int(src[i]), idx[src == src[i]]) for i in np.sort(first)]


def _concat(runs: Sequence[np.ndarray], length: int) -> tuple[np.ndarray, list[int]]:
    """The first ``length`` samples of the runs one after another, and where each run starts."""
    parts, starts, n = [], [], 0
    for run in runs:
        if n >= length:
            break
        if n:
            starts.append(n)
        parts.append(run[: length - n])
        n += parts[-1].size
    return (np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)), starts


def policy_segment(dataset: Any, env_type: str | None, length: int) -> tuple[np.ndarray, list]:
    """Test samples of the longest test trajectories (of ``env_type`` where there are some)."""
    runs = _runs(dataset)
    typed = [r for r in runs if env_type and dataset.sources[r[0]].env_type == env_type]
    chosen = sorted(typed or runs, key=lambda r: -r[1].size)
    return _concat([r[1] for r in chosen], length)


def path_segment(dataset: Any, length: int) -> tuple[np.ndarray, list]:
    """x-axis samples of the longest test trajectories (each holds x samples, then y samples)."""
    x_runs = [r[1][: r[1].size // 2] for r in _runs(dataset)]
    return _concat(sorted(x_runs, key=lambda r: -r.size), length)


def collision_segment(dataset: Any, length: int) -> tuple[np.ndarray, list]:
    """``length`` consecutive test frames from a trajectory start, holding the most collisions."""
    runs = [r[1] for r in _runs(dataset)]
    positive = [bool(np.any(dataset.Y[r, 0] > 0.5)) for r in runs]
    best, best_k = -1, 0
    for k in range(len(runs)):
        n, hits = 0, 0
        for run, pos in zip(runs[k:], positive[k:], strict=True):
            if n + run.size > length:
                break
            n += run.size
            hits += pos
        if hits > best:
            best, best_k = hits, k
    return _concat(runs[best_k:], length)
