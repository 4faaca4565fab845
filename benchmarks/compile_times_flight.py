"""Cold numba compile time of the step under the quadrotor and the AR.Drone:
``python benchmarks/compile_times_flight.py [--cpu]``.

``compile_times.py``'s listing for a workload of two steps of a small mixed batch under each
sub-stepped flight model, in a fresh process with an empty ``NUMBA_CACHE_DIR``. ``--cpu``
counts the compiling thread's CPU seconds instead of wall seconds (a busy machine inflates
wall time; compiling is one thread's work). To time the code before, run it with that
code first on the path (``PYTHONPATH=<git archive of REV>/src``).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

if __name__ == "__main__":
    os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="nasfm-numba-")
    if "--cpu" in sys.argv:
        time.perf_counter = time.thread_time  # what compile_times' listener reads

import numpy as np  # noqa: E402
from numba.core import event  # noqa: E402

from compile_times import _Timer, sum_top  # noqa: E402


def _workload() -> None:
    from nasfm.bench.sim import mixed_env
    from nasfm.sim.engine import step
    from nasfm.sim.flight import ARDroneFlight, QuadrotorFlight
    from nasfm.sim.state import from_specs

    specs = [mixed_env(i) for i in range(8)]
    for flight in (QuadrotorFlight(), ARDroneFlight()):
        world = from_specs(specs, flight=flight)
        for _ in range(2):
            world = step(world, np.zeros((len(specs), 3)), flight=flight)


def main() -> None:
    timer = _Timer()
    t0 = time.perf_counter()
    with event.install_listener("numba:compile", timer):
        _workload()
    print(f"cache {os.environ['NUMBA_CACHE_DIR']}; workload {time.perf_counter() - t0:.1f} s")
    print(f"{'function':60s} {'incl s':>8s} {'self s':>8s} {'compiles':>8s}")
    for name, (incl, own, n) in sorted(timer.rows.items(), key=lambda kv: -kv[1][0]):
        if incl >= 0.5:
            print(f"{name:60s} {incl:8.1f} {own:8.1f} {n:8d}")
    print(f"{'total (top-level compiles)':60s} {sum_top(timer):8.1f}")


if __name__ == "__main__":
    main()
