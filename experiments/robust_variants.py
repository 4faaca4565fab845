"""Which robust training helps: DAgger under realistic flight, with or without domain
randomisation, with or without the drone's velocity among the features.

    python experiments/robust_variants.py RUN_FOLDER [--stage KL] [--val 3]
        [--variants plain randomised no-velocity]

``RUN_FOLDER`` is the output of ``nasfm reproduce`` (it reads the stage's policy dataset, its
cloned ``mlp3`` and the path predictor from it). Each variant runs the robust DAgger of the
pipeline (4 iterations, quadrotor + mocap + gusts and AR.Drone + on-board odometry in turn, the
expert planning through the vehicle flown) and flies the result on the stage's validation
environments, alone and over the braking safety filter, under the four conditions of Table 8.5
and under vehicles off their documented parameters (held-out draws of ``nasfm.sim.randomise``).
It prints one line per (variant, conditions, filter): mean metric and episodes with contact
per type. Minutes per variant on two cores.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nasfm.control.nasfm import NASFMController
from nasfm.control.safety import SafetyFilter
from nasfm.learn.dagger import dagger
from nasfm.learn.datasets import load_dataset, with_layout
from nasfm.learn.fastmlp import FastModel
from nasfm.learn.models import load_model
from nasfm.learn.modelset import ModelSet, load_path_predictor
from nasfm.learn.train import train_all
from nasfm.perception.features import WITHOUT_VELOCITY
from nasfm.pipeline.learning import ROBUST_CONDITIONS, dagger_environments
from nasfm.sim.conditions import PRESETS
from nasfm.sim.randomise import randomised
from nasfm.sim.rollout import rollout
from nasfm.stages import STAGES
from nasfm.world.generate import split_specs

VARIANTS = ("plain", "randomised", "no-velocity")


def train_variant(run: str, stage: str, variant: str, epochs: int) -> object:
    """The robust DAgger policy of ``variant``, from the run's dataset and cloned policy."""
    base = load_dataset(f"{run}/datasets/policy-{stage}.npz")
    start = load_model(f"{run}/models/policy-{stage}-mlp3.npz", kind="policy", stage=stage)
    if variant == "no-velocity":  # the cloned policy reads v_R: train the first one again
        base, start = with_layout(base, WITHOUT_VELOCITY[base.layout]), None

    def train(data, previous):
        init = None if previous is None else {"mlp3": previous}
        n = epochs if previous is None else max(1, epochs // 4)
        return train_all("policy", data, epochs=n, models=["mlp3"], init=init).models["mlp3"]

    envs = sorted({(s.env_type, s.index) for s in base.sources if s.split == "train"})
    pred = f"{run}/models/predictor-paths-mlp5.npz"
    policy, _, _ = dagger(
        base, dagger_environments(envs, 0), train, lambda: load_path_predictor(pred, numpy=False),
        4, log=print, conditions=[PRESETS[c] for c in ROBUST_CONDITIONS], start=start,
        randomise=variant == "randomised",
    )  # fmt: skip
    return policy


def fly(run: str, stage: str, policy, specs: list, conditions, safety: bool) -> dict:
    """Per type: (mean metric, episodes with contact, episodes). ``conditions``: one, or a
    list flown one environment each (the off-nominal vehicles)."""
    detector = ModelSet.load(f"{run}/models", f"policy-{stage}-mlp3").detector
    pred = f"{run}/models/predictor-paths-mlp5.npz"

    def controller():
        c = NASFMController(FastModel(policy), load_path_predictor(pred), detector)
        return SafetyFilter(c) if safety else c

    if isinstance(conditions, list):
        episodes = [rollout([s], controller(), conditions=conditions[j % len(conditions)])[0]
                    for j, s in enumerate(specs)]  # fmt: skip
    else:
        episodes = rollout(specs, controller, batch_size=64, conditions=conditions)
    out = {}
    for t in dict.fromkeys(s.env_type for s in specs):
        mine = [e for e in episodes if e.env.meta.type == t]
        metric = float(np.mean([e.metric.mean() for e in mine]))
        out[t] = (round(metric, 3), sum(int(e.contacts > 0) for e in mine), len(mine))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a nasfm reproduce output folder")
    parser.add_argument("--stage", default="KL", choices=["AB", "D", "KL", "Lab"])
    parser.add_argument("--val", type=int, default=3, help="validation environments per type")
    parser.add_argument("--epochs", type=int, default=30, help="first training's epochs")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    args = parser.parse_args()
    types = STAGES[args.stage].eval_types
    specs = split_specs(types, "val", 0, args.val)
    conditions: dict = dict(PRESETS)
    for c in ROBUST_CONDITIONS:  # vehicles none of the training draws flew (seeds 1000+)
        draws = [randomised(PRESETS[c], np.random.default_rng(1000 + j)) for j in range(3)]
        conditions[c + " off-nominal"] = draws
    for variant in args.variants:
        t0 = time.perf_counter()
        policy = train_variant(args.run, args.stage, variant, args.epochs)
        print(f"{variant}: trained in {time.perf_counter() - t0:.0f} s", flush=True)
        for name, cond in conditions.items():
            for safety in (False, True):
                row = fly(args.run, args.stage, policy, specs, cond, safety)
                print(variant, name, "+ safety filter" if safety else "alone", row, flush=True)


if __name__ == "__main__":
    main()
