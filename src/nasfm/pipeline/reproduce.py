"""``nasfm reproduce``: the whole thesis from one command, stage by stage, cached.

Stages (each caches its outputs under ``OUT/``, keyed by its inputs and settings,
so a second run reuses them and an interrupted run resumes where it stopped):

0. ``compile``   the numba kernels, each compiled once in one of the workers
                 (:mod:`nasfm.warmup`);
1. ``demos``     record the demonstration sets (expert; Paths: companion only;
                 Collision: straight flights) — episode files resume one by one;
2. ``predictor`` path dataset -> human path predictors (Table 5.1);
3. ``collision`` collision dataset -> collision detectors (Table 5.2);
4. ``policies``  per stage AB, D, KL, Lab: dataset (goal feature from the learned
                 predictor) -> naive, linear, 3- and 5-layer policies (Tables 6.1-6.4),
                 and the wide 3-layer one (beyond the thesis's sizes);
   ``dagger``    per stage, DAgger for the 3-layer policy (and its robust variant) and
                 for the wide one;
   ``visited detector`` the collision detector taught the states the DAgger policies
                 visit flying alone (``collision-collision-mlp2-visited``);
5. ``evaluate``  every policy in closed loop with predictor and collision override,
                 the expert, ASFM and follow-me, plus variants of the best policy, on
                 each stage's test environments (Tables 8.1-8.4); the learned rows also
                 on the validation environments, where our best variant per type is
                 chosen; showcase episodes for the figures (:mod:`.closed_loop`);
6. ``report``    ``OUT/results.json``, then ``OUT/REPORT.md`` and ``OUT/index.html``
                 written from it (:func:`nasfm.report.reproduce.write_report`).

Models are kept under ``OUT/models/`` with the names ``<kind>-<stage>-<model>``. The settings
are in :mod:`.settings`, the cache in :mod:`.cache`, the learning stages in :mod:`.learning`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ..episodes.executor import default_workers
from ..episodes.record import record_many
from ..evaluation.evaluate import summarise
from ..io_utils import atomic_write_text
from ..learn.datasets import VISITED_EVERY, build_collision_dataset, build_path_dataset
from ..learn.models import MODELS
from ..learn.train import TrainConfig
from ..report.reproduce import write_report
from ..report.results import Results, RunInfo, save_results
from ..sim.rollout import PLAN_WITH
from ..stages import POLICY_STAGES, STAGES, VARIANTS, Variant, best_order
from ..warmup import warm_kernels
from ..world.generate import WAIT_RANGE
from .cache import file_digest
from .closed_loop import closed_loop
from .fresh import fresh_rows
from .learning import (
    ALSO_START,
    SENSED_CONDITIONS,
    DaggerJob,
    Place,
    dagger_stages,
    episode_files,
    policy_stages,
    record_jobs,
    train_stage,
    visited_detector_stage,
)
from .real import real_people
from .rl import rl_stage
from .robustness import robustness_by_stage, robustness_rows
from .runner import Runner
from .settings import STAGE_TYPES, ReproduceSettings

__all__ = ["ReproduceSettings", "reproduce", "summarise_by_stage"]

Log = Callable[[str], None]


class _Run:
    """One ``reproduce`` run: its folders, keys and timings, shared by the stages."""

    def __init__(self, settings: ReproduceSettings, log: Log):
        out = settings.out
        self.place = Place(settings, out / "cache", out / "models", log)
        self.runner = Runner(out / "cache", settings.workers or default_workers(), log,
                             settings.executor)  # fmt: skip
        self.demos = out / "demos"
        self.timings: dict[str, float] = {}
        base_key = {"seed": settings.seed, "quick": settings.quick,
                    "per_split": settings.per_split}  # fmt: skip
        if not settings.conditions.is_ideal:  # (ideal runs keep their keys)
            base_key["conditions"] = settings.conditions.model_dump(mode="json")
            base_key["planning"] = PLAN_WITH  # the expert plans through the vehicle flown
        self.learn_key = {**base_key, "epochs": settings.train_epochs,
                          "trainer": TrainConfig().engine}  # fmt: skip
        self.learned: dict[tuple[str, str], dict[str, Any]] = {}

    @property
    def settings(self) -> ReproduceSettings:
        return self.place.settings

    @property
    def cache(self) -> Path:
        return self.place.cache

    @property
    def models(self) -> Path:
        return self.place.models

    @property
    def log(self) -> Log:
        return self.place.log

    def timed(self, name: str, stage: Callable[[], Any]) -> Any:
        """Run a stage and keep its wall time under ``name``."""
        t0 = time.perf_counter()
        value = stage()
        self.timings[name] = time.perf_counter() - t0
        return value

    def files_key(self, types: tuple[str, ...]) -> list[str]:
        return [f.name for f in episode_files(self.demos, types)]

    def model_keys(self) -> dict[str, dict[str, Any]]:
        """Per policy stage, the files of every model it flies with and their contents' digests
        (the evaluation's key: a model trained again to the same file flies again)."""

        def digested(files: dict[str, str]) -> dict[str, str]:
            return {name: f"{path}@{file_digest(path)[:16]}" for name, path in files.items()}

        keys = {}
        for stage in POLICY_STAGES:
            key = {f"{k[0]}-{k[1]}": digested(v["files"]) for k, v in self.learned.items()
                   if k[0] != "policy"}  # fmt: skip
            key["policy"] = digested(self.learned[("policy", stage)]["files"])
            for extra in dict.fromkeys(v.key for v in VARIANTS.values() if v.staged):
                file = self.learned[("policy", stage)].get(extra, {}).get("file")
                key[extra] = None if file is None else digested({extra: file})[extra]
            keys[stage] = key
        return keys

    def dagger_files(self) -> dict[str, str]:
        """Stage -> its best DAgger policy's file (the wide one where trained; the stages that
        have one)."""
        entries = [VARIANTS[n].key for n in best_order() if VARIANTS[n].dagger]
        out = {}
        for stage in STAGE_TYPES:
            learned = self.learned[("policy", stage)]
            entry = next((e for e in entries if e in learned), None)
            if entry is not None:
                out[stage] = learned[entry]["file"]
        return out


def _local_pool(run: _Run) -> bool:
    """Whether the run's pieces go to two or more worker processes of this machine."""
    return run.settings.executor == "local" and run.runner.workers >= 2


def _compile(run: _Run) -> None:
    """Stage 0: every kernel compiled once, spread over the run's workers
    (:mod:`nasfm.warmup`; with one worker or on Ray each compiles where first called)."""
    if _local_pool(run):
        warm_kernels(run.runner.pool(), run.log)


def _demonstrations(run: _Run) -> list[dict[str, Any]]:
    """Stage 1: record the demonstration sets (episode files resume one by one), in the
    run's kept workers where it has them."""
    jobs = record_jobs(run.settings, run.demos)
    executor = run.runner.pool() if _local_pool(run) else run.settings.executor
    summaries = record_many(jobs, workers=run.settings.workers, executor=executor)
    recorded = sum(s.recorded for s in summaries)
    run.log(f"demos: {sum(s.episodes for s in summaries)} episodes ({recorded} recorded now)")
    return [s.as_dict() for s in summaries]


def _detector_stage(run: _Run, kind: str, stage: str, types: tuple[str, ...],
                    build: Callable) -> None:  # fmt: skip
    """Stages 2-3: the path predictors or the collision detectors from their demonstrations."""
    run.learned[(kind, stage)] = train_stage(
        run.place, kind, stage, lambda: build(episode_files(run.demos, types)),
        {**run.learn_key, "files": run.files_key(types)},
    )  # fmt: skip


def _policies(run: _Run, pred_path: str | None) -> None:
    """Stage 4: per stage, the policies, with the goal feature from the learned predictor;
    the stages train in parallel processes."""
    keys = {stage: {**run.learn_key, "files": run.files_key(types), "stage": stage,
                    "models": list(MODELS["policy"])}
            for stage, types in STAGE_TYPES.items()}  # fmt: skip
    for stage, out in policy_stages(run.place, run.demos, pred_path, keys, run.runner).items():
        run.learned[("policy", stage)] = out


def _dagger_key(run: _Run, stage: str, variant: Variant) -> dict[str, Any]:
    """The cache key of one DAgger run: what its policy depends on."""
    settings, model = run.settings, variant.network
    key = {**run.learn_key, "files": run.files_key(STAGE_TYPES[stage]), "stage": stage,
           "dagger": settings.dagger_iterations_of(model), "dart": settings.dart,
           "dagger_plan": "beta 0.5 then alone, fresh environments, warm start",
           "dagger_steps": f"{settings.dagger_epochs} demonstration epochs"}  # fmt: skip
    if model != "mlp3":
        key["model"] = model
    if STAGES[stage].dagger_waits:  # every second fresh one with its companion standing
        key["waits"] = {"types": list(STAGES[stage].dagger_waits), "s": list(WAIT_RANGE)}
    if variant.robust:  # its labels come from the expert planning through each model
        key |= {"planning": PLAN_WITH, "randomised": True}
    if variant.among:
        key |= {"among": settings.among_counts(variant), "from": ALSO_START}
    if variant.sensed:  # its learner flies and sees the sensed world; the expert the truth
        key |= {"sensed": [c.model_dump(mode="json") for c in SENSED_CONDITIONS],
                "teacher": "expert on the truth", "planning": PLAN_WITH}  # fmt: skip
    return key


def _dagger(run: _Run, pred_path: str | None) -> None:
    """Stage 4b (beyond the thesis): the DAgger rows of the variant table
    (:meth:`ReproduceSettings.dagger_variants`) fly, the expert labels their states; the runs
    train in parallel processes."""
    settings = run.settings
    jobs = [
        DaggerJob(
            stage,
            _dagger_key(run, stage, v),
            v,
            run.learned[("policy", stage)]["files"].get(v.network),
        )  # fmt: skip
        for stage in STAGE_TYPES
        for v in settings.dagger_variants(stage)
    ]
    done = dagger_stages(run.place, jobs, pred_path, run.runner)
    for job, out in zip(jobs, done, strict=True):
        run.learned[("policy", job.stage)][job.variant.key] = out


def _visited_detector(run: _Run, pred_path: str | None) -> None:
    """Stage 4c (beyond the thesis): the collision detector taught the states the DAgger
    policies visit (it flies beside the thesis's in the variants of the closed loop)."""
    daggers = run.dagger_files()
    if not daggers:
        return
    key = {**run.learn_key, "files": run.files_key(("Collision",)),
           "daggers": {st: file_digest(f) for st, f in daggers.items()},
           "predictor": pred_path and file_digest(pred_path), "every": VISITED_EVERY}  # fmt: skip
    run.learned[("collision", "visited")] = visited_detector_stage(run.place, daggers, pred_path,
                                                                   key)  # fmt: skip


def _robustness(run: _Run, model_keys: dict[str, Any]) -> list[dict[str, Any]]:
    """Stage 5b (beyond the thesis): every controller under realistic flight (Table 8.5)."""
    settings = run.settings
    if settings.robustness_count == 0:
        return []
    rows = robustness_rows(settings.seed, run.models, settings.robustness_count, settings.quick,
                           {**run.learn_key, "models": model_keys}, run.runner)  # fmt: skip
    return robustness_by_stage(rows)


def _real(run: _Run, model_keys: dict[str, Any]) -> dict[str, Any] | None:
    """Stage 5c (beyond the thesis): the predictor on real walkers, Table 8.6."""
    settings = run.settings
    if settings.people is None:
        run.log("people: no --people PATH given: the real-people stages are skipped")
        return None
    count = settings.real_environments
    key = {**run.learn_key, "models": str(model_keys.get("KL"))}
    return run.timed("people", lambda: real_people(
        settings.people, settings.out, run.models, count, settings.quick, settings.seed, key,
        run.runner,
    ))  # fmt: skip


def _write(run: _Run, demo_stats, loop, robust, real, fresh) -> None:
    """Stage 6: ``results.json`` (:class:`~nasfm.report.results.Results`), then the report
    written from it alone."""
    settings, out = run.settings, run.settings.out
    results = Results(
        settings=RunInfo(quick=settings.quick, seed=settings.seed, epochs=settings.train_epochs,
                         replays=settings.replays, conditions=settings.conditions.label),
        summary=summarise_by_stage(loop["test"], summarise),
        validation=summarise_by_stage(loop["validation"], summarise),
        chosen=loop["chosen"], chosen_by=loop["chosen_by"], showcase=loop["showcase"],
        test_envs=loop["specs"], episodes=loop["test"], demos=demo_stats, robustness=robust,
        fresh=summarise_by_stage(fresh, summarise), real=real,
        learning={f"{k[0]}-{k[1]}": v for k, v in run.learned.items()},
        timings_s=run.timings,
    )  # fmt: skip
    save_results(results, out / "results.json")
    write_report(out)


def reproduce(settings: ReproduceSettings, log: Log = print) -> dict[str, Any]:
    """Run the pipeline and write the report. Returns what was done, with timings. The stage
    runner's worker processes, kept for the whole run, end with it."""
    run = _Run(settings, log)
    try:
        return _stages(run)
    finally:
        run.runner.close()


def _stages(run: _Run) -> dict[str, Any]:
    """Every stage in order, then the report (:func:`reproduce`)."""
    settings = run.settings
    run.timed("compile", lambda: _compile(run))
    demo_stats = run.timed("demos", lambda: _demonstrations(run))
    paths = ("predictor", "paths", ("Paths",), build_path_dataset)
    run.timed("predictor", lambda: _detector_stage(run, *paths))
    collision = ("collision", "collision", ("Collision",), build_collision_dataset)
    run.timed("collision", lambda: _detector_stage(run, *collision))
    pred_path = run.learned[("predictor", "paths")]["files"].get("mlp5")
    run.timed("policies", lambda: _policies(run, pred_path))
    run.timed("dagger", lambda: _dagger(run, pred_path))
    run.timed("rl", lambda: rl_stage(run.place, run.learned, run.runner))
    run.timed("visited detector", lambda: _visited_detector(run, pred_path))
    model_keys = run.model_keys()
    loop = run.timed("evaluate", lambda: closed_loop(
        settings.seed, run.models, settings.out / "episodes",
        (settings.val_count(), settings.test_count()),
        {**run.learn_key, "models": model_keys}, run.runner, conditions=settings.conditions,
    ))  # fmt: skip
    fresh = run.timed("fresh", lambda: fresh_rows(
        settings.seed, settings.fresh_count, run.models, loop["chosen_by"],
        {**run.learn_key, "models": model_keys}, run.runner, settings.conditions,
    ))  # fmt: skip
    robust = run.timed("robustness", lambda: _robustness(run, model_keys))
    real = _real(run, model_keys)
    run.timed("report", lambda: _write(run, demo_stats, loop, robust, real, fresh))
    atomic_write_text(settings.out / "timings.json", json.dumps(run.timings, indent=1))
    run.log(f"report: {settings.out / 'REPORT.md'} and {settings.out / 'index.html'}")
    return {
        "episodes": len(loop["test"]),
        "timings_s": run.timings,
        "settings": asdict(settings) | {"conditions": settings.conditions.label},
    }


def summarise_by_stage(rows: list[dict[str, Any]], summarise: Callable) -> list[dict[str, Any]]:
    """Summary rows per (stage, environment type, controller)."""
    out = []
    for stage in sorted({r["stage"] for r in rows}):
        for s in summarise([r for r in rows if r["stage"] == stage]):
            out.append({"stage": stage, **s})
    return out
