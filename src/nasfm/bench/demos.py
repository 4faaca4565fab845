"""Throughput of demonstration recording (``python benchmarks/bench_demos.py``).

Two figures, printed, never asserted:

- per type, demonstrations per minute *per core*: a few environments flown in
  one worker process held to one thread (numba and BLAS), batched by ``chunk``
  as :func:`nasfm.episodes.record.record` does (the expert for every type, and the
  type's default controller where that is another one);
- the wall time of the whole thesis set (:func:`nasfm.episodes.record.thesis_jobs`,
  1270 episodes) recorded with ``workers`` processes into a temporary folder.

The machine's load average is reported beside them: on a shared machine the
figures are only as good as the quiet they were measured in.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..config import SimParams
from ..episodes.executor import LocalExecutor, default_workers
from ..episodes.record import (
    DEFAULT_CHUNK,
    FALLBACK_CONTROLLER,
    ChunkTask,
    default_controller,
    record_chunk,
    record_many,
    thesis_jobs,
)
from ..world.generate import DEFAULT_COUNTS, ENV_TYPE_NAMES
from .common import load_average

__all__ = ["bench_demos", "demos_per_minute"]


def _children_cpu() -> float:
    """CPU time of this process's ended children (the pool's workers), s."""
    t = os.times()
    return t.children_user + t.children_system


def demos_per_minute(
    env_type: str, controller: str, count: int = DEFAULT_CHUNK, chunk: int = DEFAULT_CHUNK
) -> dict[str, Any]:
    """Record ``count`` environments of a type in this process; the rate of demonstrations.

    This process's threads are used as they are: :func:`bench_demos` calls it in a
    worker held to one thread, for a figure per core.

    Args:
        env_type: the type (environments ``0 .. count - 1`` of seed 0).
        controller: the controller spec.
        count: environments flown.
        chunk: environments per batched rollout.

    Returns:
        ``episodes``, ``frames``, ``seconds`` (wall time, s), ``cpu_seconds`` (CPU time
        of this process, s), ``demos_per_min_per_core`` (by wall time),
        ``demos_per_cpu_min`` (by CPU time: what a quiet core gives), ``frames_per_s``,
        ``mean_episode_s`` (simulated time per episode, s), ``spec_count_min_per_core``
        and ``spec_count_cpu_min`` (minutes for the type's SPEC §3 count on one core, by
        wall and by CPU time).
    """
    with tempfile.TemporaryDirectory(prefix="nasfm-bench-") as tmp:
        record_chunk(ChunkTask(env_type, (0,), 0, controller, tmp))  # warm up
        seconds, cpu, frames = 0.0, 0.0, 0
        for lo in range(0, count, chunk):
            task = ChunkTask(env_type, tuple(range(lo, min(count, lo + chunk))), 0, controller, tmp)
            t0, c0 = time.perf_counter(), time.process_time()
            result = record_chunk(task)
            seconds += time.perf_counter() - t0
            cpu += time.process_time() - c0
            frames += sum(e["frames"] for e in result["episodes"])
    rate = count / seconds * 60.0
    return {
        "env_type": env_type,
        "controller": controller,
        "episodes": count,
        "frames": frames,
        "seconds": seconds,
        "cpu_seconds": cpu,
        "demos_per_min_per_core": rate,
        "demos_per_cpu_min": count / cpu * 60.0,
        "frames_per_s": frames / seconds,
        "mean_episode_s": frames / count * SimParams().dt,
        "spec_count_min_per_core": DEFAULT_COUNTS[env_type] / rate,
        "spec_count_cpu_min": DEFAULT_COUNTS[env_type] * cpu / count / 60.0,
    }


def _measure(task: tuple[str, str, int, int]) -> dict[str, Any]:
    """:func:`demos_per_minute` of ``(env_type, controller, count, chunk)`` (a worker function)."""
    return demos_per_minute(*task)


def bench_demos(
    types: Sequence[str] = ENV_TYPE_NAMES,
    count: int = DEFAULT_CHUNK,
    chunk: int = DEFAULT_CHUNK,
    full: bool = True,
    workers: int | None = None,
    say: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Per-type rates on one core, and the wall time of the whole thesis set.

    Args:
        types: types to measure the per-core rate of.
        count: environments per type for the rates.
        chunk: environments per batched rollout (rates and whole set).
        full: also record the whole thesis set (minutes) and time it.
        workers: processes for the whole set (default: every core).
        say: called with a line of progress.

    Returns:
        ``rates`` (one row per type and controller, see :func:`demos_per_minute`),
        ``estimated_set_min_per_core`` and ``estimated_set_cpu_min`` (the SPEC §3 counts
        at those rates, default controllers, by wall and by CPU time), ``whole_set``
        (absent unless ``full``: ``episodes``, ``frames``, ``wall_s``, ``workers_cpu_s``
        (CPU time of the worker processes), ``quiet_wall_estimate_s`` (that CPU time
        spread evenly over the workers: the wall time on an otherwise idle machine),
        ``workers``, ``chunk``, ``per_type_worker_s``) and the load averages.
    """
    say = say or (lambda msg: None)
    workers = workers or default_workers()
    out: dict[str, Any] = {"cores": default_workers(), "load_before": load_average(), "rates": []}
    measures = [(t, FALLBACK_CONTROLLER, count, chunk) for t in types]
    measures += [
        (t, default_controller(t), count, chunk)
        for t in types
        if default_controller(t) != FALLBACK_CONTROLLER
    ]
    one_core = LocalExecutor(1, threads_per_worker=1, in_process=False)
    for done in one_core.map(_measure, measures):
        row = done.result
        out["rates"].append(row)
        t, ctrl = row["env_type"], row["controller"]
        say(
            f"{t:>9} {ctrl:>8}: {row['demos_per_min_per_core']:8.1f} demos/min/core "
            f"({row['demos_per_cpu_min']:7.1f} per CPU-minute, "
            f"{row['frames_per_s']:6.0f} frames/s, {row['mean_episode_s']:4.1f} s episodes)"
        )
    default_rows = [r for r in out["rates"] if r["controller"] == default_controller(r["env_type"])]
    out["estimated_set_min_per_core"] = sum(r["spec_count_min_per_core"] for r in default_rows)
    out["estimated_set_cpu_min"] = sum(r["spec_count_cpu_min"] for r in default_rows)
    if full:
        say(f"whole thesis set with {workers} worker(s), chunk {chunk} ...")
        with tempfile.TemporaryDirectory(prefix="nasfm-bench-set-") as tmp:
            t0, c0 = time.perf_counter(), _children_cpu()
            summaries = record_many(
                thesis_jobs(Path(tmp), seed=0),
                executor=LocalExecutor(workers),
                chunk=chunk,
                progress=False,
            )
            wall = time.perf_counter() - t0
            cpu = _children_cpu() - c0
        out["whole_set"] = {
            "episodes": sum(s.recorded for s in summaries),
            "frames": sum(s.frames for s in summaries),
            "wall_s": wall,
            "workers_cpu_s": cpu,
            "quiet_wall_estimate_s": cpu / workers if workers > 1 else None,
            "workers": workers,
            "chunk": chunk,
            "per_type_worker_s": {s.env_type: s.worker_s for s in summaries},
        }
        say(
            f"whole thesis set: {out['whole_set']['episodes']} episodes in {wall / 60:.1f} min "
            f"(workers' CPU time {cpu / 60:.1f} min)"
        )
    out["load_after"] = load_average()
    return out
