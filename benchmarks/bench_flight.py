"""Flight models and RotorPy: ``python benchmarks/bench_flight.py`` (same as ``nasfm bench
flight``)."""

from nasfm.sim.flight.bench import main

if __name__ == "__main__":
    main()
