"""Running recording jobs: claim the missing episodes, fly them in chunks, update the manifest."""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from ...control import make_controller
from ..executor import Executor, make_executor
from ..lock import Claim, folder_lock
from .jobs import RecordJob, RecordSummary
from .manifest import _chunks, _read_manifest, _scan, _update_manifest, _write_manifest
from .worker import DEFAULT_CHUNK, ChunkTask, record_chunk


def _progress(enabled: bool):
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("episodes"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
        disable=not enabled,
    )


def _summarise(
    job: RecordJob,
    rows: dict[int, dict],
    recorded: set[int],
    corrupt: int,
    wall_s: float,
    busy: float,
) -> RecordSummary:
    mine = [rows[i] for i in job.indices]
    metrics = [r["mean_metric"] for r in mine if r["mean_metric"] is not None]
    return RecordSummary(
        env_type=job.env_type,
        seed=job.seed,
        controller=job.controller_name,
        out_dir=str(job.out_dir),
        episodes=len(mine),
        recorded=len(recorded),
        skipped=len(mine) - len(recorded),
        corrupt=corrupt,
        frames=sum(r["frames"] for r in mine),
        frames_recorded=sum(rows[i]["frames"] for i in recorded),
        mean_metric=sum(metrics) / len(metrics) if metrics else None,
        contacts=sum(r["contacts"] for r in mine),
        outcomes=dict(sorted(Counter(r["outcome"] for r in mine).items())),
        wall_s=wall_s,
        worker_s=busy,
        conditions=job.conditions.label,
    )


def record_many(
    jobs: Sequence[RecordJob],
    workers: int | None = None,
    executor: str | Executor = "local",
    chunk: int = DEFAULT_CHUNK,
    progress: bool = True,
) -> list[RecordSummary]:
    """Record several jobs through one executor (their chunks share the workers).

    Args:
        jobs: the jobs; each has its own folder.
        workers: parallel workers (default: every core); ignored when ``executor`` is
            an :class:`~nasfm.episodes.executor.Executor`.
        executor: ``"local"``, ``"ray"`` or an executor.
        chunk: environments per batched rollout, ≥ 1.
        progress: draw a progress bar (stderr) per job.

    Returns:
        One :class:`RecordSummary` per job, in the order of ``jobs``.

    Raises:
        ValueError: a bad argument, an unknown controller, two jobs with one folder, a
            folder that holds another set (see :func:`record`), or a folder another live
            run records the same episodes into (:class:`~nasfm.episodes.lock.FolderBusyError`).
    """

    t0 = time.perf_counter()
    if chunk < 1:
        raise ValueError(f"chunk must be ≥ 1, got {chunk}")
    for j in jobs:
        if j.out_dir.exists() and not j.out_dir.is_dir():
            raise ValueError(f"{j.out_dir}: is a file, not a folder: give a folder for --out")
    folders = [j.out_dir.resolve() for j in jobs]
    if len(set(folders)) != len(folders):
        raise ValueError("two jobs write into the same folder: give each job its own --out")
    names = [make_controller(j.controller_name).name for j in jobs]  # checks the names

    claims: list[Claim] = []
    out: list[RecordSummary] = []
    try:
        for job in jobs:
            with folder_lock(job.out_dir):
                listed = _read_manifest(job)  # refuses a folder of another set
                claims.append(Claim(job.out_dir, job.env_type, job.indices))
                _write_manifest(job, listed)  # type, seed and controller at once
        _record_claimed(jobs, names, executor, workers, chunk, progress, t0, out)
    finally:
        for claim in claims:
            claim.release()
    return out


def _record_claimed(
    jobs: Sequence[RecordJob],
    names: list[str],
    executor: str | Executor,
    workers: int | None,
    chunk: int,
    progress: bool,
    t0: float,
    out: list[RecordSummary],
) -> None:
    """The body of :func:`record_many` once every job holds its claim; fills ``out``."""
    rows, mine, corrupt = _scan_jobs(jobs, names)
    tasks, owner = _chunk_tasks(jobs, mine, chunk)
    if isinstance(executor, str):
        executor = make_executor(executor, workers)
    recorded, busy = _fly(jobs, executor, tasks, owner, rows, mine, progress)
    for k, job in enumerate(jobs):
        if not recorded[k]:
            rows[k] = _update_manifest(job, mine[k])  # nothing flown: still list what is there
    wall = time.perf_counter() - t0
    out += [
        _summarise(job, rows[k], recorded[k], corrupt[k], wall, busy[k])
        for k, job in enumerate(jobs)
    ]


def _scan_jobs(
    jobs: Sequence[RecordJob], names: list[str]
) -> tuple[list[dict[int, dict]], list[dict[int, dict]], list[int]]:
    """Per job, what is on disk: the manifest's rows, the job's own episodes, the corrupt ones."""
    rows: list[dict[int, dict]] = []
    mine: list[dict[int, dict]] = []
    corrupt: list[int] = []
    for job, name in zip(jobs, names, strict=True):
        listed = _read_manifest(job)
        done, bad = _scan(job, name, listed)
        # episodes of other ranges listed before are kept; this range is what is on disk
        rows.append({i: e for i, e in listed.items() if i not in job.indices} | done)
        mine.append(dict(done))
        corrupt.append(bad)
    return rows, mine, corrupt


def _chunk_tasks(
    jobs: Sequence[RecordJob], mine: list[dict[int, dict]], chunk: int
) -> tuple[list[ChunkTask], list[int]]:
    """The worker tasks of the episodes still missing, and the job each one belongs to."""
    tasks: list[ChunkTask] = []
    owner: list[int] = []
    for k, job in enumerate(jobs):
        todo = [i for i in job.indices if i not in mine[k]]
        for part in _chunks(todo, chunk):
            tasks.append(
                ChunkTask(
                    job.env_type,
                    part,
                    job.seed,
                    job.controller_name,
                    str(job.out_dir),
                    job.conditions_data,
                )  # fmt: skip
            )
            owner.append(k)
    return tasks, owner


def _fly(
    jobs: Sequence[RecordJob],
    executor: Executor,
    tasks: list[ChunkTask],
    owner: list[int],
    rows: list[dict[int, dict]],
    mine: list[dict[int, dict]],
    progress: bool,
) -> tuple[list[set[int]], list[float]]:
    """Run the tasks, updating ``mine``, ``rows`` and the manifests as results arrive.

    Returns:
        per job, the indices recorded and the worker seconds spent.
    """
    recorded: list[set[int]] = [set() for _ in jobs]
    busy = [0.0] * len(jobs)
    reported = [0.0] * len(tasks)
    with _progress(progress) as bar:
        bars = _job_bars(bar, jobs, tasks, owner)
        closed: set[int] = set()  # tasks whose results arrived: late reports are dropped

        def on_progress(index: int, amount: float) -> None:
            if 0 <= index < len(tasks) and index not in closed:
                reported[index] += amount
                bar.advance(bars[owner[index]], amount)

        for done_task in executor.map(record_chunk, tasks, on_progress=on_progress):
            k = owner[done_task.index]
            result = done_task.result
            for row in result["episodes"]:
                mine[k][row["index"]] = row
                recorded[k].add(row["index"])
            busy[k] += result["seconds"]
            rows[k] = _update_manifest(jobs[k], mine[k])
            closed.add(done_task.index)
            left = len(result["episodes"]) - reported[done_task.index]
            bar.advance(bars[k], max(left, 0.0))
    return recorded, busy


def _job_bars(
    bar: Progress, jobs: Sequence[RecordJob], tasks: list[ChunkTask], owner: list[int]
) -> list[TaskID]:
    """One progress bar per job, starting at the episodes already on disk."""
    pending = [0] * len(jobs)
    for task, k in zip(tasks, owner, strict=True):
        pending[k] += len(task.indices)
    return [
        bar.add_task(
            f"{j.env_type} {j.start}-{j.start + j.count - 1}",
            total=j.count,
            completed=j.count - pending[k],
        )
        for k, j in enumerate(jobs)
    ]


def record(
    env_type: str,
    count: int,
    seed: int,
    controller: str | None,
    out_dir: str | os.PathLike[str],
    workers: int | None = None,
    executor: str | Executor = "local",
    start: int = 0,
    chunk: int = DEFAULT_CHUNK,
    progress: bool = True,
) -> RecordSummary:
    """Record episodes ``start .. start + count - 1`` of a type into ``out_dir``; resume if there.

    Args:
        env_type: one of :data:`~nasfm.world.generate.ENV_TYPE_NAMES`.
        count: environments, ≥ 1.
        seed: seed of the set (``generate(env_type, i, seed)``), ≥ 0.
        controller: controller spec (``NAME`` or ``NAME:ARGUMENT``); None for the type's
            default (:func:`default_controller`).
        out_dir: folder of the episode files and ``manifest.json`` (made if missing).
        workers: parallel workers (default: every core).
        executor: ``"local"``, ``"ray"`` or an :class:`~nasfm.episodes.executor.Executor`.
        start: index of the first environment, ≥ 0.
        chunk: environments per batched rollout (one worker task), ≥ 1.
        progress: draw a progress bar over episodes (stderr).

    Returns:
        the :class:`RecordSummary` of the job.

    Raises:
        ValueError: a bad argument or controller name, or an ``out_dir`` that holds
            episodes of another type, seed or controller.
    """
    job = RecordJob(env_type, count, seed, Path(out_dir), controller, start)
    (summary,) = record_many([job], workers, executor, chunk, progress)
    return summary
