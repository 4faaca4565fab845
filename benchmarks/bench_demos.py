"""Demonstrations per minute per core, and the wall time of the whole thesis set.

python benchmarks/bench_demos.py                 # rates of every type + the whole set
python benchmarks/bench_demos.py --no-full       # rates only (about 3 minutes)
python benchmarks/bench_demos.py --json out.json # also write the figures as JSON
"""

import argparse

from nasfm.bench.common import print_load_and_save
from nasfm.bench.demos import bench_demos
from nasfm.episodes.record import DEFAULT_CHUNK
from nasfm.world.generate import ENV_TYPE_NAMES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--types", nargs="+", default=list(ENV_TYPE_NAMES), choices=ENV_TYPE_NAMES)
    parser.add_argument("--count", type=int, default=DEFAULT_CHUNK, help="environments per type")
    parser.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="batched rollout size")
    parser.add_argument("--workers", type=int, default=None, help="default: every core")
    parser.add_argument("--no-full", dest="full", action="store_false", help="skip the whole set")
    parser.add_argument("--json", default=None, help="write the figures to this file")
    args = parser.parse_args()
    result = bench_demos(args.types, args.count, args.chunk, args.full, args.workers, say=print)
    print(
        f"estimated whole set on one core: {result['estimated_set_min_per_core']:.1f} min "
        f"(by CPU time: {result['estimated_set_cpu_min']:.1f} min)"
    )
    print_load_and_save(result, args.json)


if __name__ == "__main__":
    main()
