"""Import speed of real walkers: ``python benchmarks/bench_people.py [--sdd DIR] [--out DIR]``.

Imports every video of the Stanford Drone Dataset folder (default ``../shared/data/
pedestrians-sdd`` beside the repository) the way ``nasfm people import --format sdd`` does,
pedestrians only, and prints the wall time, the rows read and the 30 Hz ticks and pieces kept,
and the load average (the figure depends on what else the machine runs). Without the data it
says so and measures nothing.
"""

import argparse
import tempfile
import time
from pathlib import Path

from nasfm.bench.common import load_average, print_load_and_save
from nasfm.people.importers import find_sdd_files, read_sdd
from nasfm.people.tracks import save_recording

DEFAULT_SDD = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "pedestrians-sdd"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sdd", type=Path, default=DEFAULT_SDD, help="the SDD folder")
    parser.add_argument("--out", type=Path, default=None, help="keep the Parquet files here")
    parser.add_argument("--json", default=None, help="write the figures to this file")
    args = parser.parse_args()
    if not args.sdd.is_dir():
        print(f"no SDD data at {args.sdd}: nothing measured (give --sdd DIR)")
        return
    load_before = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        t0 = time.perf_counter()
        recs = [read_sdd(f) for f in find_sdd_files([args.sdd])]
        t_read = time.perf_counter() - t0
        for r in recs:
            save_recording(r, out / f"{r.name}.parquet")
        t_all = time.perf_counter() - t0
    result = {
        "sdd": str(args.sdd),
        "videos": len(recs),
        "scenes": len({r.scene for r in recs}),
        "rows_read": sum(r.info["rows_read"] for r in recs),
        "ticks": sum(int(r.piece.size) for r in recs),
        "pieces": sum(r.pieces for r in recs),
        "read_s": t_read,
        "import_s": t_all,
        "load_before": load_before,
        "load_after": load_average(),
    }
    print(f"SDD at {args.sdd}: {result['videos']} videos, {result['scenes']} scenes")
    print(f"rows read {result['rows_read']:,}; kept {result['ticks']:,} ticks in "
          f"{result['pieces']} pieces")  # fmt: skip
    print(f"import (read + resample + write): {t_all:.2f} s (read + resample {t_read:.2f} s)")
    print_load_and_save(result, args.json)


if __name__ == "__main__":
    main()
