"""Does DAgger among companions who stand teach the open field's policies to hold still?

    python experiments/standing.py RUN_FOLDER --out FOLDER [--models mlp3 mlp3-wide]
        [--count 8] [--seed 7] [--conditions ideal quadrotor+mocap ardrone+onboard]

``RUN_FOLDER`` is the output of a full ``nasfm reproduce --seed 7`` (its ``models/``,
``datasets/``). Stage AB's environments (A, B) never have the companion stand, yet the hold
test flies AB's policies round a companion who stands 12 s. Here each ``--models`` policy of
stage AB is taught by DAgger again from its behaviour-cloned start as the pipeline does, with
one change: of each iteration's fresh environments, every second one of A and of B has the
companion stand 3–12 s at each goal but the last (:func:`nasfm.world.generate.with_waits`,
through the pipeline's ``dagger_environments`` and ``Stage.dagger_waits``). The taught
policies go to ``FOLDER/standing`` (a copy of the run's models, the stage's DAgger files
replaced). Then the run's and the taught DAgger policies fly ``--count`` fresh hold episodes
(indices from ``DEV_START``) under each of ``--conditions`` (largest and mean wait drift, after
3 s to settle) and ``--count`` fresh A and B environments in the ideal simulator.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np
from dev_envs import DEV_START, dev_specs, print_rows

from nasfm.evaluation.evaluate import evaluate, summarise
from nasfm.evaluation.robustness import HOLD_SETTLE_S, flight_symptoms, hold_specs
from nasfm.learn.dagger import dagger
from nasfm.learn.datasets import load_dataset
from nasfm.learn.learned import LearnedSpec
from nasfm.learn.models import load_model, save_model
from nasfm.learn.modelset import load_path_predictor
from nasfm.pipeline.learning import dagger_environments, dagger_trainer, train_environments
from nasfm.pipeline.settings import ReproduceSettings
from nasfm.sim.conditions import PRESETS
from nasfm.stages import STAGES

STAGE = "AB"
DETECTOR = "collision-collision-mlp2-visited"


def _teach(run: Path, folder: Path, model: str, seed: int) -> None:
    settings = ReproduceSettings(seed=seed)
    base = load_dataset(run / "datasets" / f"policy-{STAGE}.npz")
    # the pipeline's own environments (every second fresh one of A and of B standing)
    waits = STAGES[STAGE].dagger_waits
    specs = dagger_environments(train_environments(base), seed, waits=waits)
    predictor = str(run / "models" / "predictor-paths-mlp5.npz")
    start = load_model(run / "models" / f"policy-{STAGE}-{model}.npz", kind="policy", stage=STAGE)
    name = settings.dagger_variant(model)
    policy, _, _ = dagger(
        base, specs, dagger_trainer(settings, base, model), lambda: load_path_predictor(predictor),
        settings.dagger_iterations_of(model), noise=settings.dart, seed=seed,
        conditions=settings.conditions, start=start, name=name,
    )  # fmt: skip
    save_model(policy, folder / f"policy-{STAGE}-{name}.npz")


def _rows(folders: dict[str, Path], models: list[str]) -> dict:
    rows = {}
    for label, folder in folders.items():
        for model in models:
            variant = ReproduceSettings().dagger_variant(model)
            name, policy = f"{variant} ({label})", f"policy-{STAGE}-{variant}"
            rows[name] = LearnedSpec(str(folder), policy, collision=DETECTOR, name=name).build
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--models", nargs="+", default=["mlp3", "mlp3-wide"])
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--seed", type=int, default=7)
    default = ["ideal", "quadrotor+mocap", "ardrone+onboard"]
    ap.add_argument("--conditions", nargs="+", default=default)
    ap.add_argument("--fly-only", action="store_true", help="the taught policies exist")
    args = ap.parse_args()
    folder = args.out / "standing"
    if not folder.exists():
        shutil.copytree(args.run / "models", folder)
    if not args.fly_only:
        for model in args.models:
            _teach(args.run, folder, model, args.seed)
    rows = _rows({"run": args.run / "models", "standing": folder}, args.models)
    hold = hold_specs(range(DEV_START, DEV_START + args.count), args.seed)
    for name in args.conditions:
        found, kept = evaluate(hold, rows, keep_episodes=True, conditions=PRESETS[name])
        for s in summarise(found):
            symptoms = flight_symptoms(kept[s["controller"]], settle_s=HOLD_SETTLE_S)
            drift = [x["wait_drift_m"] for x in symptoms]
            print(f"{name} hold {s['controller']}: metric {s['mean_metric']:.3f}, contact "
                  f"{s['episodes_with_contact']}, drift max {max(drift):.2f} "
                  f"mean {np.mean(drift):.2f}", flush=True)  # fmt: skip
    found, _ = evaluate(dev_specs(["A", "B"], args.count, args.seed), rows)
    print_rows(found, prefix="ideal ")


if __name__ == "__main__":
    main()
