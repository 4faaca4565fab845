"""Cold numba compile time of each kernel: ``python benchmarks/compile_times.py``.

Runs the simulator's step, the expert's plan and the feature vector once on a small mixed
batch in a fresh process with an empty ``NUMBA_CACHE_DIR`` (a fresh clone's first run), and
prints, for every function numba compiled, its compile time (inclusive of what it inlines
or calls and compiles on the way; ``self`` less those nested compiles) and its signature
count. ``--warm DIR`` reuses ``DIR`` as the cache instead (then the figures are load times).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

if __name__ == "__main__":
    _warm = sys.argv[sys.argv.index("--warm") + 1] if "--warm" in sys.argv else None
    os.environ["NUMBA_CACHE_DIR"] = _warm or tempfile.mkdtemp(prefix="nasfm-numba-")

import numpy as np  # noqa: E402
from numba.core import event  # noqa: E402


class _Timer(event.Listener):
    """Compile time per dispatcher, inclusive and exclusive of nested compiles."""

    def __init__(self) -> None:
        self.stack: list[list] = []
        self.rows: dict[str, list[float]] = {}

    def on_start(self, ev) -> None:
        self.stack.append([ev.data["dispatcher"], time.perf_counter(), 0.0])

    def on_end(self, ev) -> None:
        disp, t0, nested = self.stack.pop()
        dt = time.perf_counter() - t0
        if self.stack:
            self.stack[-1][2] += dt
        name = f"{disp.py_func.__module__.removeprefix('nasfm.')}.{disp.py_func.__name__}"
        row = self.rows.setdefault(name, [0.0, 0.0, 0])
        row[0] += dt
        row[1] += dt - nested
        row[2] += 1


def _workload() -> None:
    from nasfm.bench.sim import MIXED_TYPES
    from nasfm.control.expert import ExpertController
    from nasfm.perception.features import feature_vector
    from nasfm.sim.engine import step
    from nasfm.sim.state import from_specs
    from nasfm.world.generate import generate

    specs = [generate(t, 0, seed=3) for t in MIXED_TYPES]
    world = from_specs(specs)
    expert = ExpertController()
    expert.reset(world)
    for _ in range(2):
        accel = expert.act(world)
        feature_vector(world, world.people_pos[:, 0] if world.people_pos.shape[1] else
                       np.zeros((world.batch_size, 2)))  # fmt: skip
        world = step(world, accel)


def main() -> None:
    timer = _Timer()
    t0 = time.perf_counter()
    with event.install_listener("numba:compile", timer):
        _workload()
    wall = time.perf_counter() - t0
    print(f"cache {os.environ['NUMBA_CACHE_DIR']}; workload {wall:.1f} s wall")
    print(f"{'function':60s} {'incl s':>8s} {'self s':>8s} {'compiles':>8s}")
    for name, (incl, own, n) in sorted(timer.rows.items(), key=lambda kv: -kv[1][0]):
        if incl >= 0.5:
            print(f"{name:60s} {incl:8.1f} {own:8.1f} {n:8d}")
    print(f"{'total (top-level compiles)':60s} {sum_top(timer):8.1f}")


def sum_top(timer: _Timer) -> float:
    return sum(r[1] for r in timer.rows.values())


if __name__ == "__main__":
    main()
