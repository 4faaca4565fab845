"""Learned controller speed: ``python benchmarks/bench_models.py [--models DIR] [--json FILE]``.

The same figures as ``nasfm bench models``: the median single-step latency of the whole learned
controller for one drone (µs; torch and numpy paths) and the batched policy throughput
(samples/s). Without ``--models`` the models are untrained ones of the thesis's architectures.
"""

import argparse

from nasfm.bench.common import print_load_and_save
from nasfm.bench.models import bench_models


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default=None, help="folder of saved models")
    parser.add_argument("--calls", type=int, default=2000, help="controller steps timed")
    parser.add_argument("--batch", type=int, default=65_536, help="samples per batched call")
    parser.add_argument("--json", default=None, help="write the figures to this file")
    args = parser.parse_args()
    result = bench_models(args.models, calls=args.calls, batch=args.batch, progress=print)
    print(f"controller step (numpy): {result['controller_step_us']:8.1f} µs")
    print(f"controller step (torch): {result['controller_step_us_torch']:8.1f} µs")
    print(f"batched policy (torch) : {result['batched_samples_per_s']:,.0f} samples/s")
    print(f"batched policy (numpy) : {result['batched_samples_per_s_numpy']:,.0f} samples/s")
    print_load_and_save(result, args.json)


if __name__ == "__main__":
    main()
