"""The people's forces against the code before, side by side in one run, on one thread:
``python benchmarks/bench_crowd.py [--before REV] [--sizes 0,5,10,20,40,80] [--batch 1024]``.

``REV``'s package (default: the commit before ``src/nasfm/sim/people_grid.py`` came, i.e.
all pairs without a cut-off) is extracted with ``git archive`` into a temporary folder as
``nasfm_before``; both step the same batches (``nasfm bench sim``'s crowds beside mixed
environments), interleaved, on ONE numba thread, and the figure is the thread's CPU time
(best of 4 runs of 20 steps), so what else the machine runs counts little. Prints µs per
environment-step and the ratio. The first run compiles both (a few minutes).
"""

import argparse
import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

from nasfm._threads import limit
from nasfm.bench.sim import crowd_beside, mixed_env
from nasfm.sim.engine import step
from nasfm.sim.state import from_specs

ROOT = Path(__file__).resolve().parents[1]


def _git(*args: str) -> bytes:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True).stdout


def extract_before(rev: str, folder: Path) -> None:
    """``rev``'s ``src/nasfm`` as the importable package ``nasfm_before`` in ``folder`` (its
    imports are relative), extracted unless ``folder`` holds it already; the benchmarks that
    compare with the code before all take it from here."""
    if not (folder / "nasfm_before").is_dir():
        with tarfile.open(fileobj=io.BytesIO(_git("archive", rev, "src/nasfm"))) as tar:
            tar.extractall(folder, filter="data")
        (folder / "src" / "nasfm").rename(folder / "nasfm_before")
    sys.path.insert(0, str(folder))


def _before_package(rev: str, folder: Path):
    """``rev``'s package ``nasfm_before`` (:func:`extract_before`): its step and packer."""
    extract_before(rev, folder)
    importlib.import_module("nasfm_before._threads").limit(1)
    return (importlib.import_module("nasfm_before.sim.engine").step,
            importlib.import_module("nasfm_before.sim.state").from_specs)  # fmt: skip


def _cpu_per_env_step(step_fn, world, steps: int = 20, runs: int = 4) -> float:
    accel = np.zeros((world.batch_size, 3))
    w = step_fn(world, accel)  # compile / warm up
    best = np.inf
    for _ in range(runs):
        w = world
        t0 = time.thread_time()
        for _ in range(steps):
            w = step_fn(w, accel)
        best = min(best, (time.thread_time() - t0) / steps)
    return best / world.batch_size * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=None, help="the git revision to compare with")
    parser.add_argument("--sizes", default="0,5,10,20,40,80", help="bots per crowd")
    parser.add_argument("--batch", type=int, default=1024, help="environments")
    args = parser.parse_args()
    added = _git("log", "--diff-filter=A", "--format=%H", "--", "src/nasfm/sim/people_grid.py")
    rev = args.before or added.decode().split()[-1] + "~1"
    limit(1)  # every kernel on this thread: its CPU time is the figure
    with tempfile.TemporaryDirectory() as tmp:
        old_step, old_from_specs = _before_package(rev, Path(tmp))
        print(f"one thread, CPU µs per env-step, batch {args.batch}; before = {rev}")
        print("  bots     before        now   before/now")
        for n in (int(s) for s in args.sizes.split(",")):
            rng = np.random.default_rng(n)
            specs = [crowd_beside(mixed_env(i), n, rng) for i in range(args.batch)]
            old = _cpu_per_env_step(old_step, old_from_specs(specs))
            now = _cpu_per_env_step(step, from_specs(specs))
            print(f"  {n:>4} {old:>10.2f} {now:>10.2f}   {old / now:>6.2f}x", flush=True)


if __name__ == "__main__":
    main()
