"""The compile stage against every worker compiling what it calls, side by side, cold caches:
``python benchmarks/bench_warmup.py [--workers 2]``.

Both ways start ``--workers`` fresh processes on an empty ``NUMBA_CACHE_DIR`` of their own and
end when every worker can run every group of :data:`nasfm.warmup.GROUPS` from memory:

- ``each compiles``: every worker runs every group, as the stages did before the compile stage
  (workers starting their pieces together compile the same kernels side by side);
- ``warm_kernels``: the groups spread over the workers (:func:`nasfm.warmup.warm_kernels`),
  then every worker runs every group again, loading from the cache what another compiled.

With ``--before REV`` the compile stage of the code at ``REV`` runs too, the same way (its
package extracted by :func:`bench_crowd.extract_before`), and the two compile stages' ratio is
printed beside.

Prints the wall seconds of each and their ratio (a figure, never asserted).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_crowd import extract_before

_EACH = """
from nasfm.warmup import GROUPS, warm
for name in GROUPS:
    warm(name)
"""

_SPREAD = """
from {package}.episodes.executor import LocalExecutor
from {package}.warmup import GROUPS, warm, warm_kernels
with LocalExecutor({workers}, keep_pool=True) as ex:
    seconds = warm_kernels(ex, progress=False)
    print("  groups (s):", ", ".join(f"{{n}} {{v:.0f}}" for n, v in seconds.items()), flush=True)
    list(ex.map(warm, [n for n in GROUPS for _ in range({workers})]))
"""


def _each(workers: int) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="nasfm-bench-each-")}
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-c", _EACH], env=env) for _ in range(workers)]
    if any(p.wait() for p in procs):
        raise SystemExit("a worker failed")
    return time.perf_counter() - t0


def _spread(workers: int, package: str = "nasfm", path: tuple[str, ...] = ()) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="nasfm-bench-spread-")}
    if path:
        env["PYTHONPATH"] = os.pathsep.join([*path, env.get("PYTHONPATH", "")])
    script = _SPREAD.format(workers=workers, package=package)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", script], env=env, check=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--before", metavar="REV", help="also the compile stage of the code at REV")
    ap.add_argument("--skip-each", action="store_true", help="skip 'each compiles'")
    args = ap.parse_args()
    if args.before:
        folder = Path(tempfile.mkdtemp(prefix="nasfm-bench-before-"))
        extract_before(args.before, folder)
        before = _spread(args.workers, "nasfm_before", (str(folder),))
        print(f"{args.workers} workers, cold cache: the compile stage at {args.before} "
              f"{before:.0f} s", flush=True)  # fmt: skip
    spread = _spread(args.workers)
    if args.before:
        print(f"  now {spread:.0f} s ({before / spread:.2f}x faster)", flush=True)
    else:
        print(f"{args.workers} workers, cold cache: the compile stage {spread:.0f} s", flush=True)
    if not args.skip_each:
        each = _each(args.workers)
        print(f"{args.workers} workers, cold cache: each compiles {each:.0f} s, "
              f"warm_kernels {spread:.0f} s ({spread / each:.2f}x)")  # fmt: skip


if __name__ == "__main__":
    main()
