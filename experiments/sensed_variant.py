"""The policy taught on what the drone senses (``mlp3-dagger-sensed``) against DAgger on the map.

    python experiments/sensed_variant.py [--stage KL] [--train 8] [--iterations 2]
        [--epochs 30] [--count 10] [--seed 11] [--time-limit 30] [--run OUT]

A small run of one stage's learning (the quick run's sizes by default): the expert's
demonstrations on ``--train`` train environments of each of the stage's train types (and one
validation one each), the 3-layer policy cloned from them, then DAgger from it twice with the
pipeline's trainer and environments — on the map in the ideal simulator (``mlp3-dagger``), and
with the learner flying and seeing the world sensed on board under
:data:`~nasfm.pipeline.learning.SENSED_CONDITIONS` in turn while the privileged expert labels
from the truth (``mlp3-dagger-sensed``). Every flight is cut to ``--time-limit`` s. Both then
fly ``--count`` fresh environments of each of the stage's test types (the experiments' own,
``dev_envs.dev_specs``), with constant velocity as their path predictor and no collision
override (the same for both), ideal and under the on-board presets; one line per row: the mean
proxemic metric, its ratio to the same policy's ideal metric, episodes with any contact, with
an obstacle and with a person, and the seconds it took.

With ``--run OUT`` (the output folder of a ``nasfm reproduce`` run, e.g. ``--quick``; it is not
written to: its models and datasets are copied to ``OUT-sensed``) the sensed variant is taught
instead by the pipeline's own DAgger stage (``pipeline.learning.dagger_stage``: the run's
settings, ``--iterations`` rounds, from the run's cloned policy, with its path predictor), and
the rows are the study's: ``mlp3-dagger`` taught again as many rounds and the new one, with the
run's path predictor and the collision detector taught the visited states where the run has it,
and each without its collision override (``… w/o collision override``). With ``--teacher
sensed`` too, a third row ``mlp3-dagger-sensed-by-sensed``: the same DAgger (same rounds,
conditions, environments, trainer) but labelled by the expert on the sensed world
(``expert-sensed``) instead of the privileged expert on the truth.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path

from dev_envs import dev_specs, episode_counts

from nasfm.control import make_controller
from nasfm.control.expert import ExpertController
from nasfm.control.nasfm import NASFMController
from nasfm.control.sensed import SensedExpertController
from nasfm.learn.dagger import dagger
from nasfm.learn.datasets import build_policy_dataset, load_dataset
from nasfm.learn.fastmlp import FastModel
from nasfm.learn.learned import LearnedSpec
from nasfm.learn.models import load_model, model_filename, save_model
from nasfm.learn.modelset import load_path_predictor
from nasfm.learn.options import VISITED_DETECTOR
from nasfm.learn.train import train_all
from nasfm.perception.predictor import ConstantVelocityPredictor
from nasfm.pipeline.learning import (
    SENSED_CONDITIONS,
    Place,
    dagger_environments,
    dagger_stage,
    dagger_trainer,
    train_environments,
)
from nasfm.pipeline.robustness import study_controllers
from nasfm.pipeline.settings import ReproduceSettings
from nasfm.sim.conditions import IDEAL, PRESETS
from nasfm.sim.rollout import rollout
from nasfm.stages import STAGES, VARIANTS
from nasfm.world.generate import generate
from nasfm.world.splits import split_indices

#: row -> the presets it flies, the first its ideal reference
ROWS = {
    "mlp3-dagger": ("ideal", "ardrone+onboard", "ardrone+onboard+seen"),
    "mlp3-dagger-sensed": ("ideal", "ardrone+onboard+seen", "quadrotor+mocap+gusts+seen"),
    "expert-sensed": ("ideal", "ardrone+onboard+seen"),
}
#: the row of the sensed variant taught by the expert on the sensed world (``--teacher sensed``)
BY_SENSED = "mlp3-dagger-sensed-by-sensed"
ROWS[BY_SENSED] = ROWS["mlp3-dagger-sensed"]


def _cut(spec, limit: float):
    return spec.model_copy(update={"time_limit": min(spec.time_limit, limit)})


def _taught(args: argparse.Namespace) -> dict[str, object]:
    """The two DAgger policies of the stage, from one cloned policy."""
    stage = STAGES[args.stage]
    envs = [(t, i) for t in stage.train_types for i in split_indices(t, "train", args.train)]
    envs += [(t, split_indices(t, "val", 1)[0]) for t in stage.train_types]
    t0 = time.perf_counter()
    demos = rollout([_cut(generate(t, i, args.seed), args.time_limit) for t, i in envs],
                    ExpertController())  # fmt: skip
    base = build_policy_dataset(args.stage, demos)
    settings = ReproduceSettings(quick=True, epochs=args.epochs, seed=args.seed)
    cloned = train_all("policy", base, epochs=args.epochs, seed=args.seed, models=["mlp3"])
    print(f"demonstrations and cloning: {time.perf_counter() - t0:.0f} s", flush=True)
    train_envs = sorted({(t, i) for t, i in envs[: len(envs) - len(stage.train_types)]})
    fresh = dagger_environments(train_envs, args.seed, waits=stage.dagger_waits)

    def specs(i: int) -> list:
        return [_cut(s, args.time_limit) for s in fresh(i)]

    out = {}
    runs = (("mlp3-dagger", [IDEAL], False), ("mlp3-dagger-sensed", SENSED_CONDITIONS, True))
    for name, conditions, sensed in runs:
        t0 = time.perf_counter()
        out[name], _, history = dagger(
            base, specs, dagger_trainer(settings, base, "mlp3"), ConstantVelocityPredictor,
            args.iterations, log=lambda _m: None, seed=args.seed, conditions=conditions,
            start=cloned.models["mlp3"], name=name, sensed=sensed,
        )  # fmt: skip
        flown = "; ".join(f"{h['conditions']}: {h['contacts']} contacts" for h in history)
        print(f"{name}: {time.perf_counter() - t0:.0f} s ({flown})", flush=True)
    return out


def _by_sensed_teacher(settings, copy: Path, stage: str, pred: Path, start: str) -> LearnedSpec:
    """:data:`BY_SENSED`, taught as the DAgger stage teaches the sensed variant (the same
    rounds, conditions, environments and trainer) but labelled by the sensed expert."""
    base = load_dataset(copy / "datasets" / f"policy-{stage}.npz")
    specs = dagger_environments(train_environments(base), settings.seed,
                                waits=STAGES[stage].dagger_waits)  # fmt: skip
    t0 = time.perf_counter()
    policy, _, history = dagger(
        base, specs, dagger_trainer(settings, base, "mlp3"), lambda: load_path_predictor(pred),
        settings.dagger_iterations_of("mlp3"), log=print, noise=settings.dart,
        seed=settings.seed, conditions=SENSED_CONDITIONS, name=BY_SENSED,
        start=load_model(start, kind="policy", stage=stage), expert=SensedExpertController,
    )  # fmt: skip
    save_model(policy, copy / "models" / model_filename("policy", stage, BY_SENSED))
    flown = "; ".join(f"{h['conditions']}: {h['contacts']} contacts" for h in history)
    print(f"{BY_SENSED}: {time.perf_counter() - t0:.0f} s ({flown})", flush=True)
    return LearnedSpec(str(copy / "models"), policy=f"policy-{stage}-{BY_SENSED}", name=BY_SENSED,
                       collision=VISITED_DETECTOR)  # fmt: skip


def _from_run(args: argparse.Namespace) -> dict[str, object]:
    """Row -> controller factory: ``mlp3-dagger`` and the sensed variant taught by the
    pipeline's DAgger stage on a copy of the run ``args.run`` (as many rounds each), as the study
    flies them."""
    run, copy = Path(args.run), Path(str(args.run).rstrip("/") + "-sensed")
    for part in ("models", "datasets"):
        if not (copy / part).exists():  # (a copy taught before keeps what it was taught)
            shutil.copytree(run / part, copy / part)
    given = json.loads((run / "results.json").read_text())["settings"]
    settings = ReproduceSettings(quick=given["quick"], seed=given["seed"], epochs=given["epochs"],
                                 dagger=args.iterations, out=copy)  # fmt: skip
    models, stage = copy / "models", args.stage
    pred = models / "predictor-paths-mlp5.npz"
    start = str(models / f"policy-{stage}-mlp3.npz")
    key = {"experiment": "sensed_variant", "rounds": args.iterations}
    for name in ("mlp3-dagger", "mlp3-dagger-sensed"):
        t0 = time.perf_counter()
        place = Place(settings, copy / "cache", models, print)
        path = str(pred) if pred.exists() else None
        out = dagger_stage(place, stage, path, key, VARIANTS[name], start)
        flown = "; ".join(f"{h['conditions']}: {h['contacts']} contacts" for h in out["history"])
        print(f"{name}: {time.perf_counter() - t0:.0f} s ({flown})", flush=True)
    rows = study_controllers(stage, models, quick=False)
    picked = {n.partition(" ")[0]: rows[n] for n in rows
              if n.partition(" ")[0] in ("mlp3-dagger", "mlp3-dagger-sensed")
              and " + " not in n}  # fmt: skip
    if args.teacher == "sensed":
        picked[BY_SENSED] = _by_sensed_teacher(settings, copy, stage, pred, start)
    print("rows: " + ", ".join(spec.name for spec in picked.values()), flush=True)
    off = {f"{n} w/o collision override": dataclasses.replace(s, collision="off")
           for n, s in picked.items()}  # fmt: skip
    return {name: spec.build for name, spec in (picked | off).items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stage", default="KL")
    ap.add_argument("--train", type=int, default=8, help="train environments per type")
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=30)
    ap.add_argument("--count", type=int, default=10, help="fresh environments per test type")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--time-limit", type=float, default=30.0)
    ap.add_argument("--run", help="a reproduce run's output folder (read only; see above)")
    ap.add_argument(
        "--teacher",
        choices=("truth", "sensed"),
        default="truth",
        help="with --run, sensed: also the row taught by the sensed expert",
    )
    args = ap.parse_args()
    built = _from_run(args) if args.run else None
    policies = {} if built else _taught(args)
    specs = [_cut(s, args.time_limit)
             for s in dev_specs(STAGES[args.stage].eval_types, args.count, args.seed)]  # fmt: skip

    def controller(name: str):
        if built and name in built:
            return built[name]()
        if name not in policies:
            return make_controller(name)
        return NASFMController(FastModel(policies[name]), ConstantVelocityPredictor(), name=name)

    names = list(built) if built else []
    names += [n for n in ROWS if n not in names]
    for name in names:
        presets = ROWS[name.partition(" ")[0]]
        reference = None
        for preset in presets:
            t0 = time.perf_counter()
            eps = rollout(specs, lambda n=name: controller(n), conditions=PRESETS[preset])
            metric, touched, obstacle, person = episode_counts(eps)
            reference = metric if reference is None else reference
            print(f"{name + '@' + preset:42s} metric {metric:.3f} ({metric / reference:.2f}x "
                  f"ideal) contact {touched}/{len(eps)} obstacle {obstacle} person {person} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
