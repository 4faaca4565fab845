"""Simulator throughput: ``python benchmarks/bench_sim.py`` (same as ``nasfm bench sim``)."""

import json

from nasfm.bench.sim import bench_sim

if __name__ == "__main__":
    print(json.dumps(bench_sim(progress=print), indent=2))
