"""Does the KL policy keep clear of passers-by in C when it sees where they are going?

    python experiments/bystanders.py RUN_FOLDER --out FOLDER [--iterations 8] [--count 30]

``RUN_FOLDER`` is the output of a full ``nasfm reproduce --seed 7`` (its ``demos/``,
``models/``). The thesis's features see people only as where they are, in one sum over the
companion and everyone else (``F_h``); in C the wide KL policy touches passers-by at their own
height (``experiments/c_contacts.py``). This builds the KL dataset again in the layout
``full+bystanders`` (the thesis's 15 values and ``F_b``: the bots' force, each where it will be
1 s ahead), clones the wide policy on it and teaches it by DAgger as the pipeline does, with
every second fresh K and L environment one with passers-by (``F_b`` is zero without them). It is
saved as ``FOLDER/policy-KL-mlp3-wide-dagger-bystanders.npz``. Then it and the run's
``mlp3-wide-dagger`` fly ``--count`` fresh C and M environments each (indices from 20000), with
the run's path predictor and collision detector: one line per (type, policy) with the mean
metric and the episodes with contact, with a person, with an obstacle.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dev_envs import dev_specs, print_rows

from nasfm.control.nasfm import NASFMController
from nasfm.evaluation.evaluate import evaluate
from nasfm.learn.dagger import dagger
from nasfm.learn.datasets import build_policy_dataset
from nasfm.learn.fastmlp import FastModel
from nasfm.learn.models import load_model, save_model
from nasfm.learn.modelset import ModelSet, load_path_predictor
from nasfm.learn.train import train_all
from nasfm.pipeline.learning import (
    dagger_environments,
    dagger_trainer,
    episode_files,
    train_environments,
)
from nasfm.pipeline.settings import STAGE_TYPES, ReproduceSettings

WIDE = "mlp3-wide"
LAYOUT = "full+bystanders"


def _teach(run: Path, out: Path, iterations: int, seed: int) -> Path:
    settings = ReproduceSettings(seed=seed)
    pred = str(run / "models" / "predictor-paths-mlp5.npz")
    t0 = time.perf_counter()
    files = episode_files(run / "demos", STAGE_TYPES["KL"])
    base = build_policy_dataset("KL", files, load_path_predictor(pred, numpy=False), layout=LAYOUT)
    print(f"dataset: {base.samples} samples, {base.X.shape[1]} features, "
          f"{time.perf_counter() - t0:.0f} s", flush=True)  # fmt: skip
    cloned = train_all("policy", base, epochs=settings.train_epochs, seed=seed, models=[WIDE])
    print(f"cloned: {cloned.models[WIDE].metadata['metrics']}", flush=True)
    specs = dagger_environments(train_environments(base), seed, passers_by=("K", "L"))
    policy, _, _ = dagger(
        base, specs, dagger_trainer(settings, base, WIDE), lambda: load_path_predictor(pred),
        iterations, log=lambda m: print(m, flush=True), seed=seed, start=cloned.models[WIDE],
        name="mlp3-wide-dagger-bystanders",
    )  # fmt: skip
    policy.metadata["variant"] = "mlp3-wide-dagger-bystanders"
    return save_model(policy, out / "policy-KL-mlp3-wide-dagger-bystanders.npz")


def _fly(run: Path, taught: Path, count: int, seed: int) -> None:
    models = ModelSet.load(run / "models", "policy-KL-mlp3-wide-dagger")
    pred = str(run / "models" / "predictor-paths-mlp5.npz")
    mine = FastModel(load_model(taught, kind="policy"))
    policies = {"mlp3-wide-dagger": models.policy, "mlp3-wide-dagger-bystanders": mine}

    def factory(policy):
        return lambda: NASFMController(policy, load_path_predictor(pred), models.detector)

    found, _ = evaluate(dev_specs(("C", "M"), count, seed),
                        {name: factory(p) for name, p in policies.items()})  # fmt: skip
    print_rows(found)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--count", type=int, default=30)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    taught = args.out / "policy-KL-mlp3-wide-dagger-bystanders.npz"
    if not taught.exists():
        taught = _teach(args.run, args.out, args.iterations, args.seed)
    _fly(args.run, taught, args.count, args.seed)


if __name__ == "__main__":
    main()
