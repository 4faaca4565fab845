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

from .jobs import RecordJob, RecordSummary, thesis_jobs
from .run import record, record_many
from .worker import (
    DEFAULT_CHUNK,
    DEFAULT_CONTROLLERS,
    FALLBACK_CONTROLLER,
    MANIFEST_NAME,
    MANIFEST_VERSION,
    ChunkTask,
    default_controller,
    episode_path,
    record_chunk,
)

__all__ = [
    "DEFAULT_CHUNK",
    "DEFAULT_CONTROLLERS",
    "FALLBACK_CONTROLLER",
    "MANIFEST_NAME",
    "MANIFEST_VERSION",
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
