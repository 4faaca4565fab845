"""The pipeline's learning stages: record jobs, then datasets and models, each cached.

``train_stage`` builds one dataset and trains every model of a kind on it; ``dagger_stage``
runs DAgger for one of a stage's MLP policies (the 3-layer one, or the wide one). Both store
their models under ``OUT/models/`` as ``<kind>-<stage>-<model>.npz`` and are reused while
their files are intact (:func:`.cache.cached_files`). The learning stack (torch,
scikit-learn) comes with the ``learn`` extra, which every pipeline stage needs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple

from ..control.nasfm import NASFMController
from ..episodes.record import RecordJob
from ..learn.dagger import dagger
from ..learn.datasets import build_policy_dataset, load_dataset, save_dataset, with_visited_states
from ..learn.fastmlp import FastModel
from ..learn.models import load_model, model_filename, save_model
from ..learn.modelset import load_path_predictor
from ..learn.options import VISITED_DETECTOR
from ..learn.train import train_all
from ..perception.predictor import ConstantVelocityPredictor
from ..sim.conditions import PRESETS, parse_conditions
from ..sim.rollout import rollout
from ..stages import STAGES, Variant
from ..world.generate import generate, with_waits
from ..world.splits import SPLITS
from .cache import cached_files
from .runner import Log, Piece, Runner
from .settings import PARTS, STAGE_TYPES, ReproduceSettings, same_steps

__all__ = [
    "ROBUST_CONDITIONS",
    "SENSED_CONDITIONS",
    "DaggerJob",
    "Place",
    "ALSO_START",
    "dagger_environments",
    "dagger_stage",
    "dagger_trainer",
    "dagger_stages",
    "policy_stages",
    "episode_files",
    "record_jobs",
    "train_environments",
    "train_stage",
    "visited_detector_stage",
]


def record_jobs(settings: ReproduceSettings, demos: Path) -> list[Any]:
    """Record jobs: every split of every type (quick: the first few of each split)."""
    types = ("A", "B", "D", "K", "L", "Lab", "Paths", "Collision")
    jobs = []
    for t in types:
        split = SPLITS[t]
        for part, n in zip(PARTS, settings.per_split, strict=True):
            lo, hi = getattr(split, part)
            if hi <= lo:
                continue
            count = hi - lo
            if settings.quick:
                count = min(count, n * (6 if t == "Collision" else 1))
            jobs.append(RecordJob(t, count, settings.seed, demos / t / part, start=lo,
                                  conditions=settings.conditions))  # fmt: skip
    return jobs


def episode_files(demos: Path, types: tuple[str, ...]) -> list[Path]:
    files: list[Path] = []
    for t in types:
        files += sorted((demos / t).glob("*/*.parquet"))
    return files


@dataclass(frozen=True)
class Place:
    """Where a run's learning stages read and write, and how they log.

    Attributes:
        settings: the run's settings.
        cache: the stage cache folder (``OUT/cache``; datasets go beside it).
        models: the model folder (``OUT/models``).
        log: one line per event.
    """

    settings: ReproduceSettings
    cache: Path
    models: Path
    log: Callable[[str], None]


def train_stage(
    at: Place, kind: str, stage: str, dataset_fn: Callable[[], Any], key: Any
) -> dict[str, Any]:
    """Build a dataset and train every model of a kind on it (cached)."""
    settings, cache, models_dir = at.settings, at.cache, at.models

    def compute() -> dict[str, Any]:
        t0 = time.perf_counter()
        dataset = dataset_fn()
        save_dataset(dataset, cache.parent / "datasets" / f"{kind}-{stage}.npz")
        built = time.perf_counter() - t0
        result = train_all(kind, dataset, epochs=settings.train_epochs, seed=settings.seed)
        files = {}
        for name, model in result.models.items():
            path = save_model(model, models_dir / model_filename(kind, stage, name))
            files[name] = str(path)
        seconds = {
            name: float(m.metadata.get("training", {}).get("wall_time_s", float("nan")))
            for name, m in result.models.items()
        }
        return {
            "metrics": result.metrics,
            "files": files,
            "samples": dataset.counts(),
            "dataset_seconds": built,
            "train_seconds": seconds,
        }

    out, hit = cached_files(
        cache, f"train-{kind}-{stage}", key, compute, lambda o: o["files"].values()
    )
    at.log(f"{kind} {stage}: {len(out['files'])} models ({'cached' if hit else 'trained'})")
    return out


def train_environments(dataset: Any) -> list[tuple[str, int]]:
    """(type, index) of every environment in a dataset's train split, sorted."""
    return sorted({(s.env_type, s.index) for s in dataset.sources if s.split == "train"})


#: The first index of the fresh environments of a type a stage does not train on
#: (:func:`dagger_environments`'s ``also``): past every thesis set, below the 20000 from which
#: the experiments draw their own fresh environments.
ALSO_START = 1000


def dagger_environments(
    train_envs: list[tuple[str, int]],
    seed: int,
    passers_by: Sequence[str] = (),
    also: Mapping[str, int] | None = None,
    waits: Sequence[str] = (),
) -> Callable[[int], list[Any]]:
    """The environments DAgger's iteration ``i`` flies: the stage's train environments first,
    then as many fresh ones of each type per iteration, numbered past the type's thesis sets
    (:data:`~nasfm.world.splits.SPLITS` ``count``), so none is a validation or test one. Of a
    type in ``passers_by``, every second fresh environment is one with passers-by crossing the
    companion's path (:func:`~nasfm.world.generate.generate`'s ``passers_by``). ``also`` adds,
    from iteration 2 on, ``n`` fresh environments per iteration of each type it names (types
    the stage does not train on, e.g. ``{"C": 35}``: trees and passers-by for stage KL),
    numbered from :data:`ALSO_START`. Of a type in ``waits``, every second fresh environment
    has the companion stand at its goals (:func:`~nasfm.world.generate.with_waits`)."""
    per: dict[str, int] = {}
    for t, _ in train_envs:
        per[t] = per.get(t, 0) + 1
    crowded, standing = set(passers_by), set(waits)
    extra = dict(also or {})
    for t in extra:
        if SPLITS[t].count > ALSO_START:
            raise ValueError(f"type {t}: its thesis sets reach past index {ALSO_START}")

    def fresh(t: str, index: int, second: bool) -> Any:
        spec = generate(t, index, seed, passers_by=second and t in crowded)
        return with_waits(spec) if second and t in standing else spec

    def envs(i: int) -> list[Any]:
        if i == 1:
            return [generate(t, k, seed) for t, k in train_envs]
        first = {t: SPLITS[t].count + (i - 2) * n for t, n in per.items()}
        out = [fresh(t, first[t] + j, j % 2 == 1) for t, n in per.items() for j in range(n)]
        return out + [generate(t, ALSO_START + (i - 2) * n + j, seed)
                      for t, n in extra.items() for j in range(n)]  # fmt: skip

    return envs


#: What the robust variant's DAgger iterations fly under, in turn (one entry per iteration).
ROBUST_CONDITIONS = ("quadrotor+mocap+gusts", "ardrone+onboard")

#: What the sensed variant's DAgger iterations fly under, in turn (one entry per iteration):
#: the world sensed on board on the thesis's point mass with its exact state (``exact+seen``),
#: then the study's on-board presets (drifting odometry on the AR.Drone; mocap in gusts).
SENSED_CONDITIONS = (parse_conditions(sensing="exact+seen"), PRESETS["ardrone+onboard+seen"],
                     PRESETS["quadrotor+mocap+gusts+seen"])  # fmt: skip


def _policy_dataset(demos: Path, stage: str, pred_path: str | None) -> Any:
    """A stage's policy dataset, the goal feature from the learned predictor (if any)."""
    predictor = load_path_predictor(pred_path, numpy=False) if pred_path else None
    return build_policy_dataset(stage, episode_files(demos, STAGE_TYPES[stage]), predictor)


def _trained_policies(at: Place, demos: str, stage: str, pred_path: str | None, key: Any,
                      log: Log) -> dict[str, Any]:  # fmt: skip
    """A piece of :func:`policy_stages`: one stage's policies, trained and cached."""
    at = replace(at, log=log)
    return train_stage(at, "policy", stage, lambda: _policy_dataset(Path(demos), stage, pred_path),
                       key)  # fmt: skip


def policy_stages(
    at: Place, demos: Path, pred_path: str | None, keys: dict[str, Any], runner: Runner
) -> dict[str, dict[str, Any]]:
    """Every stage's policies (:func:`train_stage`), the stages not yet cached first in the
    ``runner``'s worker processes (a stage's training is one core's work)."""
    bare = replace(at, log=print)
    pieces = [Piece(f"train-policy-{st}", k, partial(_trained_policies, bare, str(demos), st,
                                                     pred_path, k))
              for st, k in keys.items()]  # fmt: skip
    return dict(zip(keys, runner.run(pieces), strict=True))


def _dagger_cache(stage: str, variant: Variant) -> str:
    return f"dagger-{variant.name}-{stage}"


class DaggerJob(NamedTuple):
    """One DAgger run of :func:`dagger_stages` (:func:`dagger_stage`'s arguments after the
    place and the predictor)."""

    stage: str
    key: Any
    variant: Variant
    start: str | None


def _dagger_piece(at: Place, job: DaggerJob, pred_path: str | None, log: Log) -> dict[str, Any]:
    """A piece of :func:`dagger_stages`: one DAgger run, flown, trained and cached."""
    return dagger_stage(replace(at, log=log), job.stage, pred_path, job.key, job.variant,
                        job.start)  # fmt: skip


def dagger_stages(
    at: Place, jobs: list[DaggerJob], pred_path: str | None, runner: Runner
) -> list[dict[str, Any]]:
    """Every DAgger run of the pipeline (per stage; the robust variants too), the ones not
    yet cached first in the ``runner``'s worker processes (each run is one core's work:
    one-thread training and small-batch flights), the longest first, so that no worker idles
    at the end: those taught among more types, then the larger network (it trains longest),
    then the 3-layer ones that fly realistic flight or the sensed world (the robust and sensed
    variants took 2-5 times a plain run's time in the seed-13 run). Returns
    :func:`dagger_stage`'s outputs."""
    bare = replace(at, log=print)

    def longest_first(i: int) -> tuple[bool, bool, bool]:
        v = jobs[i].variant
        return (not v.among, v.network == "mlp3", not (v.robust or v.sensed))

    order = sorted(range(len(jobs)), key=longest_first)
    pieces = [Piece(_dagger_cache(jobs[i].stage, jobs[i].variant), jobs[i].key,
                    partial(_dagger_piece, bare, jobs[i], pred_path)) for i in order]  # fmt: skip
    done = dict(zip(order, runner.run(pieces), strict=True))
    return [done[i] for i in range(len(jobs))]


def dagger_trainer(settings: ReproduceSettings, base: Any, model: str) -> Callable[[Any, Any], Any]:
    """DAgger's ``train(dataset, previous)`` for the policy ``model``: the run's epochs from
    scratch, then fine-tunings of the same gradient steps each, however large the aggregate
    grows past the demonstrations ``base`` (:meth:`ReproduceSettings.finetune_epochs`)."""
    base_train = base.counts()["train"]

    def train(data: Any, previous: Any) -> Any:
        epochs = settings.train_epochs
        if previous is not None:
            epochs = settings.finetune_epochs(base_train, data.counts()["train"])
        init = None if previous is None else {model: previous}
        result = train_all("policy", data, epochs=epochs, seed=settings.seed,
                           models=[model], init=init)  # fmt: skip
        return result.models[model]

    return train


def dagger_stage(
    at: Place,
    stage: str,
    pred_path: str | None,
    key: Any,
    variant: Variant,
    start: str | None = None,
) -> dict[str, Any]:
    """DAgger for the policy ``variant`` of a stage (a DAgger row of the variant table) on
    its train environments (cached): from the stage's behaviour-cloned ``variant.network``
    (``start``: its file, trained on the same dataset with the same settings, begun from
    instead of training it again); a robust variant flown under :data:`ROBUST_CONDITIONS`,
    each batch on its own randomised vehicle and latency (:mod:`nasfm.sim.randomise`); a
    sensed one under :data:`SENSED_CONDITIONS`, its learner seeing the sensed world, the
    expert labelling from the truth (:func:`~nasfm.learn.dagger.dagger`'s ``sensed``); one
    taught among test types also flies :meth:`ReproduceSettings.among_count` fresh
    environments of each per iteration. The iterations:
    :meth:`ReproduceSettings.dagger_iterations_of` its network."""
    settings, cache, models_dir, log = at.settings, at.cache, at.models, at.log
    if not variant.dagger or not variant.of_stage(stage):
        raise ValueError(f"{variant.name} is not a DAgger variant of stage {stage}")
    name, model, robust = variant.name, variant.network, variant.robust
    also = settings.among_counts(variant) if variant.among else None

    def compute() -> dict[str, Any]:
        base = load_dataset(cache.parent / "datasets" / f"policy-{stage}.npz")
        train_envs = train_environments(base)
        waits = STAGES[stage].dagger_waits
        specs = dagger_environments(train_envs, settings.seed, also=also, waits=waits)

        def predictor() -> Any:
            if pred_path is None:
                return ConstantVelocityPredictor()
            return load_path_predictor(pred_path)

        train = dagger_trainer(settings, base, model)
        t0 = time.perf_counter()
        conditions = [PRESETS[c] for c in ROBUST_CONDITIONS] if robust else settings.conditions
        if variant.sensed:
            conditions = list(SENSED_CONDITIONS)
        first = None if start is None else load_model(start, kind="policy", stage=stage)
        policy, data, history = dagger(
            base, specs, train, predictor, settings.dagger_iterations_of(model), log=log,
            noise=settings.dart, seed=settings.seed, conditions=conditions, start=first,
            randomise=robust, name=name, sensed=variant.sensed,
        )  # fmt: skip
        policy.metadata["variant"] = name
        policy.metadata["dagger"] = history
        path = save_model(policy, models_dir / model_filename("policy", stage, name))
        return {"variant": name, "file": str(path), "history": history,
                "metrics": policy.metadata["metrics"],
                "samples": data.counts(), "seconds": time.perf_counter() - t0}  # fmt: skip

    out, hit = cached_files(cache, _dagger_cache(stage, variant), key, compute,
                            lambda o: [o["file"]])  # fmt: skip
    log(f"{name} {stage}: {len(out['history'])} iterations ({'cached' if hit else 'flown'})")
    return out


def _visited(at: Place, daggers: dict[str, str], pred_path: str | None) -> Iterator[Any]:
    """The episodes each stage's DAgger policy flies alone (learned predictor, no collision
    override, no filter) on the environments of DAgger's first two iterations, 64 at a time."""
    settings = at.settings
    for stage, file in daggers.items():
        base = load_dataset(at.cache.parent / "datasets" / f"policy-{stage}.npz")
        train_envs = train_environments(base)
        envs = dagger_environments(train_envs, settings.seed)
        specs = envs(1) + envs(2)
        policy = FastModel(load_model(file, kind="policy", stage=stage))

        def fly(policy: Any = policy) -> NASFMController:
            pred = None if pred_path is None else load_path_predictor(pred_path)
            return NASFMController(policy, pred)

        for k in range(0, len(specs), 64):
            yield from rollout(specs[k : k + 64], fly, batch_size=64,
                               conditions=settings.conditions)  # fmt: skip


def visited_detector_stage(
    at: Place, daggers: dict[str, str], pred_path: str | None, key: Any
) -> dict[str, Any]:
    """The collision detector :data:`VISITED_DETECTOR` (cached): the thesis's detector
    (``mlp2``) trained on the collision demonstrations plus the states the DAgger policies
    (``daggers``: stage -> model file) visit flying alone
    (:func:`~nasfm.learn.datasets.with_visited_states`), for as many gradient steps as the
    thesis's detector took on the demonstrations alone."""
    settings, cache, log = at.settings, at.cache, at.log

    def compute() -> dict[str, Any]:
        t0 = time.perf_counter()
        base = load_dataset(cache.parent / "datasets" / "collision-collision.npz")
        data = with_visited_states(base, _visited(at, daggers, pred_path))
        epochs = same_steps(settings.train_epochs, base.counts()["train"], data.counts()["train"])
        result = train_all("collision", data, epochs=epochs, seed=settings.seed, models=["mlp2"])
        model = result.models["mlp2"]
        model.metadata["variant"] = VISITED_DETECTOR
        model.metadata["visited"] = data.info["visited"]
        path = save_model(model, at.models / model_filename("collision", "collision",
                                                            VISITED_DETECTOR))  # fmt: skip
        return {"files": {VISITED_DETECTOR: str(path)},
                "metrics": {VISITED_DETECTOR: result.metrics["mlp2"]},
                "visited": data.info["visited"], "samples": data.counts(), "epochs": epochs,
                "seconds": time.perf_counter() - t0}  # fmt: skip

    out, hit = cached_files(cache, "collision-visited", key, compute,
                            lambda o: o["files"].values())  # fmt: skip
    v = out["visited"]
    log(f"collision {VISITED_DETECTOR}: {v['samples']} visited states, {v['positives']} "
        f"before a contact ({'cached' if hit else 'trained'})")  # fmt: skip
    return out
