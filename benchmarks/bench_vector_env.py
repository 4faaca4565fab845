"""The Gymnasium vector environment: ``python benchmarks/bench_vector_env.py`` (same as
``nasfm bench vector-env``)."""

import json

from nasfm.bench.vector_env import bench_vector_env

if __name__ == "__main__":
    print(json.dumps(bench_vector_env(progress=print), indent=2))
