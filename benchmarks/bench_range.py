"""On-board sensing cost: ``python benchmarks/bench_range.py`` (same as ``nasfm bench range``)."""

import json

from nasfm.bench.range import bench_range

if __name__ == "__main__":
    print(json.dumps(bench_range(progress=print), indent=2))
