"""The whole step under each flight model against the code before, side by side in one run:
``python benchmarks/bench_quad_step.py [--before REV] [--batch 1024] [--steps 20] [--runs 4]``.

``REV``'s package (default: the commit before the sub-stepped models' fused step, 586a13a) is
extracted with ``git archive`` as ``nasfm_before`` (``bench_crowd``'s way) into a folder of the
temporary directory that is kept, so its numba cache serves the next run; both step the same
batch of ``--batch`` mixed environments (``nasfm bench sim``'s) under the ideal point mass,
the quadrotor and the AR.Drone, interleaved, on ONE numba thread; each figure is the thread's
CPU time per environment-step (best of ``--runs`` runs of ``--steps`` steps), so what else the
machine runs counts little. Prints µs per environment-step, the speed-up (before's time over
now's) and each model's speed as a fraction of the ideal step's of the same code. Also checks
that both give the same batch after the steps, bit for bit. The first run compiles both
(minutes on a cold cache).
"""

import argparse
import dataclasses
import importlib
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_crowd import _git, extract_before
from nasfm._threads import limit

BEFORE = "586a13a"
FLIGHTS = ("ideal", "quadrotor", "ardrone")


def _package(name: str):
    mod = {k: importlib.import_module(f"{name}.{k}")
           for k in ("sim.engine", "sim.state", "sim.flight", "bench.sim", "_threads")}  # fmt: skip
    mod["_threads"].limit(1)
    return mod


def _case(mod, flight: str, batch: int):
    """A step function under ``flight`` and its start batch, of ``mod``'s code."""
    model = None if flight == "ideal" else mod["sim.flight"].FLIGHT_MODELS[flight]()
    specs = [mod["bench.sim"].mixed_env(i) for i in range(batch)]
    world = mod["sim.state"].from_specs(specs, flight=model)
    engine_step = mod["sim.engine"].step

    def step(w, accel):
        return engine_step(w, accel, flight=model)

    return step, world


def _run(step, world, steps: int) -> tuple[float, object]:
    """Thread CPU seconds of ``steps`` steps from ``world`` (a hover command), and the batch."""
    accel = np.zeros((world.batch_size, 3))
    t0 = time.thread_time()
    for _ in range(steps):
        world = step(world, accel)
    return time.thread_time() - t0, world


def _same(a, b) -> bool:
    """Whether two states (dataclasses of arrays, nested) hold the same numbers."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        same = _same(x, y) if dataclasses.is_dataclass(x) else np.array_equal(x, y)
        if not same:
            return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=BEFORE, help="the git revision to compare with")
    parser.add_argument("--batch", type=int, default=1024, help="mixed environments")
    parser.add_argument("--steps", type=int, default=20, help="steps per run")
    parser.add_argument("--runs", type=int, default=4, help="runs of each, best taken")
    args = parser.parse_args()
    limit(1)
    rev = _git("rev-parse", "--short", args.before).decode().strip()
    folder = Path(tempfile.gettempdir()) / f"nasfm_before_{rev}"
    extract_before(rev, folder)
    codes = {"before": _package("nasfm_before"), "now": _package("nasfm")}
    cases = {(c, f): _case(mod, f, args.batch) for c, mod in codes.items() for f in FLIGHTS}
    print(f"compiling / warming up ({len(cases)} cases)", flush=True)
    ends = {k: _run(step, world, args.steps)[1] for k, (step, world) in cases.items()}
    best = dict.fromkeys(cases, np.inf)
    for _ in range(args.runs):
        for k, (step, world) in cases.items():
            best[k] = min(best[k], _run(step, world, args.steps)[0])
    us = {k: v / args.steps / args.batch * 1e6 for k, v in best.items()}
    print(f"{args.batch} mixed environments, one numba thread, µs of CPU per env-step")
    print(f"{'flight':10s} {'before':>8s} {'now':>8s} {'speed-up':>10s} "
          f"{'before x ideal':>14s} {'now x ideal':>12s}  same batch")  # fmt: skip
    for f in FLIGHTS:
        b, n = us[("before", f)], us[("now", f)]
        same = _same(ends[("before", f)].state, ends[("now", f)].state)
        print(f"{f:10s} {b:8.3f} {n:8.3f} {b / n:9.2f}x {us[('before', 'ideal')] / b:13.2f}x "
              f"{us[('now', 'ideal')] / n:11.2f}x  {same}")  # fmt: skip


if __name__ == "__main__":
    main()
