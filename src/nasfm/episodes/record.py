"""Record demonstrations: fly a controller in generated environments, one episode file each.

A *job* is a range of environments of one type, ``generate(env_type, i, seed)``
for ``i`` in ``[start, start + count)``, flown by one controller into one
folder: ``<out_dir>/<TYPE>-<iiii>.parquet`` per episode (:mod:`nasfm.episodes.store`)
and ``<out_dir>/manifest.json``. Every file is written to a temporary name and
renamed when whole, so an interrupted job leaves only whole files, and running
the same job again resumes it: every episode whose file exists and loads is
skipped; a missing, partial or corrupted one is recorded again.

The environments still to record are cut into chunks of ``chunk``
consecutive indices; each chunk is one batched :func:`~nasfm.sim.rollout.rollout`
in a worker of an :class:`~nasfm.episodes.executor.Executor`. A worker gets plain data
(type, indices, seed, controller name, folder), regenerates the environments
itself and writes the episode files; the parent collects the summaries.

Determinism: an episode is a function of its environment, the controller and
the chunk it was flown in. The automatic expert draws its sampling noise for
the whole batch from one generator, so an expert episode depends on which
other environments share its chunk: the same job run twice (same ``start``,
``count`` and ``chunk``) gives bit-identical files, whatever the number of
workers or the executor; an episode recorded again on resume, in a different
chunk, is a valid demonstration but not the same bits.

Default controllers (SPEC §3, §12): ``straight`` for Collision (the straight
flight until contact), ``follow`` for Paths (only the companion's path is
used), ``expert`` for every other type.

Manifest (``manifest.json``, UTF-8 JSON): ``manifest_version`` (1),
``env_type``, ``seed``, ``controller`` (as given, e.g. ``"expert"``),
``nasfm_version``, ``indices`` (sorted, every episode of the folder) and
``episodes``: one object per episode, sorted by index, with ``index``, ``file``
(relative to the folder), ``batch`` (the indices flown in the same batched
rollout, which an expert episode depends on; null if unknown) and the figures
of :func:`~nasfm.episodes.store.episode_summary` (``frames``, ``mean_metric``,
``contacts``, ``outcome``, ...).

Several runs and one folder (:mod:`nasfm.episodes.lock`): a run claims its indices
under the folder's lock and writes the manifest's type, seed and controller at once,
so a second run of another seed, type or controller into the folder stops with one
line, and so does a run whose range overlaps a live run's; runs of disjoint ranges
may record at once, each manifest update being a read-modify-write under the lock.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from .. import __version__
from ..io_utils import atomic_write_text
from ..world.generate import DEFAULT_COUNTS, ENV_TYPE_NAMES, env_name, generate
from .executor import Executor, make_executor, report_progress
from .lock import Claim, folder_lock
from .store import StoreError, episode_summary, load_episode, save_episode

__all__ = [
    "DEFAULT_CONTROLLERS",
    "MANIFEST_NAME",
    "ChunkTask",
    "RecordJob",
    "RecordSummary",
    "default_controller",
    "episode_path",
    "record",
    "record_chunk",
    "record_many",
    "thesis_jobs",
]

#: Controller of each type when none is given; every other type gets :data:`FALLBACK_CONTROLLER`.
DEFAULT_CONTROLLERS: dict[str, str] = {"Collision": "straight", "Paths": "follow"}
FALLBACK_CONTROLLER = "expert"
MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1
#: Environments per batched rollout (and per worker task) unless the caller says otherwise.
DEFAULT_CHUNK = 16


def default_controller(env_type: str) -> str:
    """The controller that records a type's demonstrations by default (module docstring)."""
    return DEFAULT_CONTROLLERS.get(env_type, FALLBACK_CONTROLLER)


def episode_path(out_dir: str | os.PathLike[str], env_type: str, index: int) -> Path:
    """``<out_dir>/<TYPE>-<iiii>.parquet``: where a job writes an episode."""
    return Path(out_dir) / f"{env_name(env_type, index)}.parquet"


# ----------------------------------------------------------------------------- worker side


class ChunkTask(NamedTuple):
    """What a worker needs to record one chunk: plain, picklable data only."""

    env_type: str
    indices: tuple[int, ...]
    seed: int
    controller: str
    out_dir: str


def _plain(value: Any) -> Any:
    """A JSON-safe copy of a summary value: NaN and infinities become None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _summary(ep, index: int, path: Path, batch: Sequence[int] | None) -> dict[str, Any]:
    """A manifest entry: index, file, the indices flown in the same rollout, the figures."""
    figures = {k: _plain(v) for k, v in episode_summary(ep).items()}
    batch = None if batch is None else [int(i) for i in batch]
    return {"index": int(index), "file": path.name, "batch": batch, **figures}


def record_chunk(task: ChunkTask) -> dict[str, Any]:
    """Record the episodes of one chunk (a worker function: top level, plain data in and out).

    Regenerates the environments, flies them in one batched rollout with a fresh
    controller, saves each episode atomically and returns
    ``{"env_type", "out_dir", "seconds", "episodes": [summary, ...]}`` where
    ``seconds`` is the wall time of this chunk in its worker.
    """
    from ..control import make_controller
    from ..sim.rollout import rollout

    t0 = time.perf_counter()
    env_type, indices, seed, controller, out_dir = task
    specs = [generate(env_type, i, seed) for i in indices]
    finished = [0]

    def on_step(_steps: int, world) -> None:  # episodes that ended, for the progress bar
        n = int(world.done.sum())
        if n > finished[0]:
            report_progress(n - finished[0])
            finished[0] = n

    episodes = rollout(
        specs, make_controller(controller), batch_size=max(1, len(specs)), on_step=on_step
    )
    rows = []
    for index, ep in zip(indices, episodes, strict=True):
        path = episode_path(out_dir, env_type, index)
        save_episode(ep, path)
        rows.append(_summary(ep, index, path, indices))
    return {
        "env_type": env_type,
        "out_dir": str(out_dir),
        "seconds": time.perf_counter() - t0,
        "episodes": rows,
    }


# ----------------------------------------------------------------------------- jobs


@dataclass(frozen=True)
class RecordJob:
    """Environments ``start .. start + count - 1`` of a type, flown by a controller into a folder.

    ``controller`` None means the type's default (:func:`default_controller`).
    """

    env_type: str
    count: int
    seed: int
    out_dir: Path
    controller: str | None = None
    start: int = 0

    def __post_init__(self) -> None:
        if self.env_type not in ENV_TYPE_NAMES:
            known = ", ".join(ENV_TYPE_NAMES)
            raise ValueError(f"unknown environment type {self.env_type!r}: use one of {known}")
        if self.count < 1:
            raise ValueError(f"count must be ≥ 1, got {self.count}")
        if self.start < 0 or self.seed < 0:
            raise ValueError(f"start ({self.start}) and seed ({self.seed}) must be ≥ 0")
        object.__setattr__(self, "out_dir", Path(self.out_dir))

    @property
    def controller_name(self) -> str:
        """The controller spec used: the one given or the type's default."""
        return self.controller or default_controller(self.env_type)

    @property
    def indices(self) -> range:
        return range(self.start, self.start + self.count)


@dataclass(frozen=True)
class RecordSummary:
    """What a job did, and figures over every episode of the job (recorded now or before).

    Attributes:
        env_type, seed, controller, out_dir: the job.
        episodes: episodes of the job, ``recorded + skipped``.
        recorded: episodes flown by this run (``corrupt`` of them replaced bad files).
        skipped: episodes whose file existed and loaded.
        corrupt: files that existed but did not load, recorded again.
        frames: frames of all the job's episodes; ``frames_recorded``: of those flown now.
        mean_metric: mean over episodes of each episode's mean proxemic score (SPEC §8).
        contacts: contact onsets, summed over episodes.
        outcomes: episodes per outcome name.
        wall_s: wall time of the whole call, s (shared by every job of one call).
        worker_s: wall time the workers spent on this job's chunks, s (sum over chunks).
    """

    env_type: str
    seed: int
    controller: str
    out_dir: str
    episodes: int
    recorded: int
    skipped: int
    corrupt: int
    frames: int
    frames_recorded: int
    mean_metric: float | None
    contacts: int
    outcomes: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    worker_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def thesis_jobs(
    out_dir: str | os.PathLike[str], seed: int, count: int | None = None
) -> list[RecordJob]:
    """The whole thesis set (SPEC §3): every type into ``<out_dir>/<TYPE>``, default controllers.

    Args:
        out_dir: the parent folder.
        seed: seed of every type's set.
        count: at most this many environments of each type (default: the SPEC §3 counts).
    """
    out = Path(out_dir)
    return [
        RecordJob(t, n if count is None else min(n, count), seed, out / t)
        for t, n in DEFAULT_COUNTS.items()
    ]


def _check_episode(path: Path, ep, job: RecordJob, index: int, controller_name: str) -> None:
    """Refuse an episode file that belongs to another job (other seed, type or controller)."""
    meta = ep.env.meta
    if (meta.type, meta.index, meta.seed, ep.controller) != (
        job.env_type,
        index,
        job.seed,
        controller_name,
    ):
        raise ValueError(
            f"{path}: holds {meta.type} #{meta.index} of seed {meta.seed} flown by "
            f"{ep.controller!r}, not {job.env_type} #{index} of seed {job.seed} by "
            f"{controller_name!r}: record into another folder, or delete the file"
        )


def _scan(
    job: RecordJob, controller_name: str, listed: dict[int, dict]
) -> tuple[dict[int, dict], int]:
    """Summaries of the job's episodes already on disk, and how many files did not load.

    ``listed`` (the manifest's entries) gives each file's ``batch``, which the file lacks.
    """
    done: dict[int, dict] = {}
    corrupt = 0
    for i in job.indices:
        path = episode_path(job.out_dir, job.env_type, i)
        if not path.exists():
            continue
        try:
            ep = load_episode(path)
        except StoreError:
            corrupt += 1
            continue
        _check_episode(path, ep, job, i, controller_name)
        done[i] = _summary(ep, i, path, listed.get(i, {}).get("batch"))
    return done, corrupt


def _read_manifest(job: RecordJob) -> dict[int, dict]:
    """Episodes listed by an existing manifest of the same set whose files still exist.

    Raises:
        ValueError: the folder's manifest is of another type, seed or controller.
    """
    path = job.out_dir / MANIFEST_NAME
    try:
        data = json.loads(path.read_text())
        head = (data["env_type"], data["seed"], data["controller"])
        entries = {int(e["index"]): e for e in data["episodes"]}
    except (OSError, ValueError, KeyError, TypeError):
        return {}  # absent or unreadable: rebuilt from this job
    if head != (job.env_type, job.seed, job.controller_name):
        raise ValueError(
            f"{path}: the folder holds {head[0]} of seed {head[1]} by {head[2]!r}, not "
            f"{job.env_type} of seed {job.seed} by {job.controller_name!r}: "
            "record into another folder"
        )
    return {i: e for i, e in entries.items() if (job.out_dir / str(e.get("file", ""))).exists()}


def _update_manifest(job: RecordJob, mine: dict[int, dict]) -> dict[int, dict]:
    """Merge ``mine`` into the manifest on disk under the folder lock; return the merged entries.

    Entries other runs wrote meanwhile (other ranges) are kept; ``mine`` wins for its indices.
    """
    with folder_lock(job.out_dir):
        merged = _read_manifest(job) | mine
        _write_manifest(job, merged)
    return merged


def _write_manifest(job: RecordJob, episodes: dict[int, dict]) -> None:
    indices = sorted(episodes)
    data = {
        "manifest_version": MANIFEST_VERSION,
        "nasfm_version": __version__,
        "env_type": job.env_type,
        "seed": job.seed,
        "controller": job.controller_name,
        "indices": indices,
        "episodes": [episodes[i] for i in indices],
    }
    atomic_write_text(job.out_dir / MANIFEST_NAME, json.dumps(data, indent=1, allow_nan=False))


def _chunks(indices: Sequence[int], size: int) -> list[tuple[int, ...]]:
    return [tuple(indices[k : k + size]) for k in range(0, len(indices), size)]


def _progress(enabled: bool):
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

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
    from ..control import make_controller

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
    rows: list[dict[int, dict]] = []
    mine: list[dict[int, dict]] = []
    corrupt: list[int] = []
    tasks: list[ChunkTask] = []
    owner: list[int] = []
    for k, (job, name) in enumerate(zip(jobs, names, strict=True)):
        listed = _read_manifest(job)
        done, bad = _scan(job, name, listed)
        # episodes of other ranges listed before are kept; this range is what is on disk
        rows.append({i: e for i, e in listed.items() if i not in job.indices} | done)
        mine.append(dict(done))
        corrupt.append(bad)
        todo = [i for i in job.indices if i not in done]
        for part in _chunks(todo, chunk):
            tasks.append(
                ChunkTask(job.env_type, part, job.seed, job.controller_name, str(job.out_dir))
            )
            owner.append(k)

    recorded: list[set[int]] = [set() for _ in jobs]
    busy = [0.0] * len(jobs)
    if isinstance(executor, str):
        executor = make_executor(executor, workers)
    pending = [0] * len(jobs)
    for task, k in zip(tasks, owner, strict=True):
        pending[k] += len(task.indices)
    reported = [0.0] * len(tasks)
    with _progress(progress) as bar:
        bars = [
            bar.add_task(
                f"{j.env_type} {j.start}-{j.start + j.count - 1}",
                total=j.count,
                completed=j.count - pending[k],
            )
            for k, j in enumerate(jobs)
        ]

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
    for k, job in enumerate(jobs):
        if not recorded[k]:
            rows[k] = _update_manifest(job, mine[k])  # nothing flown: still list what is there
    wall = time.perf_counter() - t0
    out += [
        _summarise(job, rows[k], recorded[k], corrupt[k], wall, busy[k])
        for k, job in enumerate(jobs)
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
