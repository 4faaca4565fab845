"""One interface for parallel work: local processes by default, Ray for more than one machine.

An :class:`Executor` maps a function over a list of tasks and yields each
result as soon as it is ready, in any order, as a :class:`Completed` that names
its task (position and value). Functions and tasks must be picklable: a
function defined at the top level of an importable module, and plain data
(numbers, strings, tuples, lists, dicts) as tasks. Workers start fresh, so a
task carries everything needed to redo its work (e.g. a seed and an index, not
a prepared object).

- :class:`LocalExecutor` runs the tasks in ``workers`` processes of this
  machine (a ``spawn`` process pool: numba and threads do not survive
  ``fork``). ``workers=1`` runs them one after the other in this process, with
  no pool: for tests, debugging and profiling.
- :class:`RayExecutor` runs them as Ray tasks (one CPU each), on a local Ray
  instance or on the cluster at ``address``. Ray is an optional extra
  (``pip install 'nasfm[ray]'``). Results travel back through Ray; files a task
  writes land on the worker's disk, so on a cluster write to a shared folder.

Workers of :class:`LocalExecutor` die with their parent: on Linux each asks the
kernel for ``SIGKILL`` when its parent ends (``prctl(PR_SET_PDEATHSIG)``), and a
watchdog thread in each worker ends it when its parent's pid changes (other
systems, and a parent killed before the ``prctl``). So a ``record`` killed with
``SIGKILL`` or ``SIGTERM`` leaves no worker behind.

A task may report progress from inside a worker with :func:`report_progress`
(e.g. episodes finished within a batched rollout); ``map(..., on_progress=f)``
calls ``f(index, amount)`` in the parent as the reports arrive (local processes
and in-process runs; Ray tasks report only when they end).

Each worker limits the threads of numba (and of the BLAS libraries, where they
read the usual variables) to its share of the machine's cores, so that
``workers`` processes do not each start a thread per core.

The package: :mod:`.base` (the interface and what both executors share),
:mod:`.in_worker` (what runs inside a worker: threads, progress, dying with the parent),
:mod:`.processes` (:class:`LocalExecutor`), :mod:`.ray_tasks` (:class:`RayExecutor`),
:mod:`.kinds` (executors by name).
"""

from .base import Completed, Executor, default_workers
from .in_worker import report_progress
from .kinds import EXECUTORS, ExecutorKind, make_executor
from .processes import LocalExecutor
from .ray_tasks import RayExecutor

__all__ = [
    "EXECUTORS",
    "Completed",
    "Executor",
    "ExecutorKind",
    "LocalExecutor",
    "RayExecutor",
    "default_workers",
    "make_executor",
    "report_progress",
]
