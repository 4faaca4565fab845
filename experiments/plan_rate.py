"""The expert under an AR.Drone preset, planning through the AR.Drone at a given sub-step rate.

    python experiments/plan_rate.py RATE [--preset ardrone+onboard] [--count 10] [--seed 13]
        [--types A C L M Lab D]

The expert (its default parameters) flies ``--count`` fresh environments of each type
(:func:`dev_envs.dev_specs`: neither validation nor test ones) under ``--preset``, its sampled
plans flown through the AR.Drone's on-board loop at ``RATE`` Hz sub-steps
(:attr:`nasfm.sim.flight.ardrone.ARDroneFlight.plan_rate`; the simulator flies 240 Hz). One
line per type (mean metric, episodes touching something), then the whole.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from dev_envs import dev_specs

from nasfm.control.expert import ExpertController
from nasfm.sim.conditions import PRESETS
from nasfm.sim.flight import ardrone
from nasfm.sim.rollout import rollout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rate", type=float)
    ap.add_argument("--preset", default="ardrone+onboard")
    ap.add_argument("--count", type=int, default=10)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--types", nargs="+", default=["A", "C", "L", "M", "Lab", "D"])
    args = ap.parse_args()
    # every ARDroneFlight() the conditions build takes plan_rate's default: set it to RATE
    # (PLAN_RATE_ARDRONE itself was read when the class was defined)
    defaults = list(ardrone.ARDroneFlight.__init__.__defaults__)
    defaults[-1] = args.rate
    ardrone.ARDroneFlight.__init__.__defaults__ = tuple(defaults)
    t0, metrics, touched = time.perf_counter(), [], 0
    for typ in args.types:
        specs = dev_specs([typ], args.count, args.seed)
        eps = rollout(specs, ExpertController(), batch_size=len(specs),
                      conditions=PRESETS[args.preset])  # fmt: skip
        m = [float(e.metric.mean()) for e in eps]
        n = sum(int(e.contacts > 0) for e in eps)
        metrics += m
        touched += n
        print(f"{typ}: metric {np.mean(m):.3f}, {n}/{len(eps)} touching something", flush=True)
    print(
        f"{args.rate:g} Hz, {args.preset}: metric {np.mean(metrics):.3f}, {touched}/"
        f"{len(metrics)} touching something, {time.perf_counter() - t0:.1f} s"
    )


if __name__ == "__main__":
    main()
