"""How the KL policies carry over to the types they never trained on (M, C: trees and
passers-by), on fresh environments that are neither validation nor test ones.

    python experiments/kl_generalisation.py RUN_FOLDER --out FOLDER [--train dart robust]
        [--dart 0.5] [--among 35] [--iterations 8] [--types C M L] [--count 30] [--model mlp3-wide]
        [--rows mlp3-wide-dagger mlp3-dagger-robust ...]

``RUN_FOLDER`` is the output of a full ``nasfm reproduce --seed 7`` (its ``models/``,
``datasets/``); ``--out`` gets a copy of its models. ``--train`` teaches the wide KL policy by
DAgger again from its behaviour-cloned start, as the pipeline does, with one change each:
``dart`` flies its rollouts with command noise (``--dart`` m/s² per axis), ``robust`` under
the robust variant's conditions on randomised vehicles, ``passers`` with every second fresh
K and L environment one with passers-by (``dagger_environments``'s ``passers_by``),
``canopies`` with fresh C environments (trees and passers-by, the type the KL policies are
tested on unseen) beside the fresh K and L ones, as many as the pipeline's own such row,
``mlp3-wide-dagger-canopies`` (a row of :data:`nasfm.stages.VARIANTS`; ``dagger_environments``'s
``also``: from index 1000, past C's thesis sets, below the flown 20000: a run's own row of
that name can be flown with ``--rows``; ``--among`` sets how many per iteration); each is
saved in a folder of its own (``FOLDER/dart``, ...) as ``policy-KL-<model>-dagger-dart.npz``,
a DAgger name the model loader accepts (``--model``: the network taught, ``mlp3-wide`` or
``mlp3``). Then every row flies
``--count`` environments of each type with indices from 20000 on (the splits stop far below):
one line per (type, row) with the mean metric and the episodes with contact, with a person,
with an obstacle. A row is a policy model name; ``@nooverride`` flies it without the collision
override.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from dev_envs import dev_specs, print_rows

from nasfm.evaluation.evaluate import evaluate
from nasfm.learn.dagger import dagger
from nasfm.learn.datasets import load_dataset
from nasfm.learn.learned import OFF, LearnedSpec
from nasfm.learn.models import load_model, save_model
from nasfm.learn.modelset import load_path_predictor
from nasfm.pipeline.learning import (
    ROBUST_CONDITIONS,
    dagger_environments,
    dagger_trainer,
    train_environments,
)
from nasfm.pipeline.settings import ReproduceSettings
from nasfm.sim.conditions import PRESETS
from nasfm.stages import VARIANTS

WIDE = "mlp3-wide"


def _teach(run: Path, out: Path, kind: str, args: argparse.Namespace) -> None:
    """The KL policy ``args.model`` taught again by DAgger with one change (module docstring)."""
    seed, model = args.seed, args.model
    settings = ReproduceSettings(seed=seed)
    base = load_dataset(run / "datasets" / "policy-KL.npz")
    crowded = ("K", "L") if kind == "passers" else ()
    train_envs = train_environments(base)
    # trees and passers-by: as many fresh C environments per iteration as the pipeline's row
    also = dict(VARIANTS["mlp3-wide-dagger-canopies"].among) if kind == "canopies" else None
    if also is not None and args.among is not None:
        also = {"C": args.among}
    specs = dagger_environments(train_envs, seed, passers_by=crowded, also=also)
    predictor = str(run / "models" / "predictor-paths-mlp5.npz")
    train = dagger_trainer(settings, base, model)
    robust = kind == "robust"
    name = f"{model}-{kind}"
    conditions = [PRESETS[c] for c in ROBUST_CONDITIONS] if robust else settings.conditions
    start = load_model(run / "models" / f"policy-KL-{model}.npz", kind="policy", stage="KL")
    policy, _, _ = dagger(
        base, specs, train, lambda: load_path_predictor(predictor), args.iterations,
        noise=args.dart if kind == "dart" else 0.0, seed=seed, conditions=conditions,
        start=start, randomise=robust, name=name,
    )  # fmt: skip
    # a file named for another network is refused on loading (the robust name is mlp3's)
    folder = out / kind
    if not folder.exists():
        shutil.copytree(out / "models", folder)
    save_model(policy, folder / f"policy-KL-{model}-dagger-dart.npz")


def _fly(folder: Path, rows: list[str], types: list[str], count: int, seed: int) -> None:
    specs = dev_specs(types, count, seed)
    controllers = {}
    for row in rows:
        model, _, option = row.partition("@")
        options = {"collision": OFF} if option == "nooverride" else {}
        spec = LearnedSpec(str(folder), policy=f"policy-KL-{model}", name=row, **options)
        controllers[row] = spec.build
    found, _ = evaluate(specs, controllers)
    print_rows(found, prefix=f"{folder.name} ")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument(
        "--train", nargs="*", default=[], choices=["dart", "robust", "passers", "canopies"]
    )
    ap.add_argument("--dart", type=float, default=0.5)
    ap.add_argument("--among", type=int, help="fresh C environments per iteration (canopies)")
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--types", nargs="+", default=["C", "M", "L"])
    ap.add_argument("--count", type=int, default=30)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--model", default=WIDE, choices=[WIDE, "mlp3"])
    rows = ["mlp3-wide-dagger", "mlp3-wide-dagger@nooverride", "mlp3-dagger",
            "mlp3-dagger-robust"]  # fmt: skip
    ap.add_argument("--rows", nargs="+", default=rows)
    args = ap.parse_args()
    if not (args.out / "models").exists():
        shutil.copytree(args.run / "models", args.out / "models")
    for kind in args.train:
        _teach(args.run, args.out, kind, args)
    _fly(args.out / "models", args.rows, args.types, args.count, args.seed)
    for kind in args.train:
        taught = [f"{args.model}-dagger-dart", f"{args.model}-dagger-dart@nooverride"]
        _fly(args.out / kind, taught, args.types, args.count, args.seed)


if __name__ == "__main__":
    main()
