"""One DAgger labelling round against the code before, side by side in one run, on one thread:
``python benchmarks/bench_dagger.py [--before REV] [--envs 80] [--seconds S] [--type D]
[--flight PRESET]``.

``REV``'s package (default: the commit before the batched DAgger, 81e36c3) is extracted with
``git archive`` as ``nasfm_before`` (``bench_crowd``'s way); both fly the same round: ``--envs``
environments of ``--type`` (whole episodes, ragged as DAgger flies them, or each cut to
``--seconds`` s), a linear learner with the expert mixed in
at one half and command noise, labelled by the expert (``dagger``, one iteration, no
retraining), in the ideal simulator or under ``--flight`` (a name of
``nasfm.sim.conditions.PRESETS``, e.g. ``ardrone+onboard``: the expert plans through the
vehicle flown). Interleaved, best of ``--runs``, each figure the thread's CPU time on ONE numba
thread (a DAgger run is one worker's work in ``nasfm reproduce``). Prints ms per labelled
state, the ratio, and whether both labelled the same states with the same labels.
The first run compiles both (minutes on a cold cache).
"""

import argparse
import importlib
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_crowd import extract_before
from nasfm._threads import limit

BEFORE = "81e36c3"


def _package(name: str):
    """The modules of one package (``nasfm`` or ``nasfm_before``) a round needs."""
    mod = {k: importlib.import_module(f"{name}.{k}") for k in (
        "learn.dagger", "learn.datasets", "learn.train", "control.expert",
        "perception.predictor", "sim.rollout", "sim.conditions", "world.generate",
        "_threads")}  # fmt: skip
    mod["_threads"].limit(1)
    return mod


def _round(mod, env_type: str, envs: int, seconds: float, flight: str):
    """A ``dagger`` of one iteration ready to fly: a call returns its dataset."""
    gen = mod["world.generate"].generate
    specs = [gen(env_type, i, 0) for i in range(envs)]
    if seconds is not None:
        specs = [s.model_copy(update={"time_limit": seconds}) for s in specs]
    expert = mod["control.expert"].ExpertController
    # the dataset's stage (a test type, e.g. C, flies with the KL stage's learner)
    stage = "D" if env_type == "D" else "KL"
    first = specs[:1] if env_type in ("D", "K", "L") else [gen("L", 0, 0)]
    demo = mod["sim.rollout"].rollout(first, expert(), max_steps=30)
    base = mod["learn.datasets"].build_policy_dataset(stage, demo)
    policy = mod["learn.train"].train_all("policy", base, models=["linear"], epochs=2)
    policy = policy.models["linear"]
    cv = mod["perception.predictor"].ConstantVelocityPredictor
    conditions = mod["sim.conditions"].PRESETS[flight]

    def fly():
        return mod["learn.dagger"].dagger(base, specs, lambda d, p: policy, cv, 1, noise=0.3,
                                          start=policy, log=lambda m: None,
                                          conditions=conditions)[1]  # fmt: skip

    return fly, base.samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=BEFORE, help="the git revision to compare with")
    parser.add_argument("--envs", type=int, default=80, help="environments (64 + 16: 2 batches)")
    parser.add_argument("--seconds", type=float, default=None, help="episodes cut to, s")
    parser.add_argument("--type", default="D", help="environment type")
    parser.add_argument("--runs", type=int, default=2, help="runs of each, best taken")
    parser.add_argument("--flight", default="ideal", help="a conditions preset to fly under")
    args = parser.parse_args()
    limit(1)
    with tempfile.TemporaryDirectory() as tmp:
        extract_before(args.before, Path(tmp))
        rounds = {k: _round(_package(k), args.type, args.envs, args.seconds, args.flight)
                  for k in ("nasfm_before", "nasfm")}  # fmt: skip
        best, data = {}, {}
        for _ in range(args.runs):
            for k, (fly, skip) in rounds.items():
                t0 = time.thread_time()
                out = fly()
                took = time.thread_time() - t0
                labelled = out.samples - skip
                best[k] = min(best.get(k, np.inf), took / labelled * 1e3)
                data[k] = out
        old, now = data["nasfm_before"], data["nasfm"]
        same = np.array_equal(old.X, now.X) and np.array_equal(old.Y, now.Y)
        length = "whole episodes" if args.seconds is None else f"{args.seconds} s each"
        print(f"one thread, CPU ms per labelled state, {args.envs} {args.type} environments "
              f"({length}, {args.flight}); before = {args.before}")  # fmt: skip
        print(
            f"  before {best['nasfm_before']:.3f}  now {best['nasfm']:.3f}  "
            f"before/now {best['nasfm_before'] / best['nasfm']:.2f}x  same labels: {same}"
        )


if __name__ == "__main__":
    main()
