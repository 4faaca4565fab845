"""The robustness stage of ``nasfm reproduce``: the report's Table 8.5 (beyond the thesis).

Per policy stage, the baselines, every learned policy (as the thesis flew it) and each
of them over the braking safety filter fly the first ``count`` test environments of each
type the stage is scored on, under every conditions of
:data:`~nasfm.sim.conditions.PRESETS` — the thesis's simulator (``ideal``), a quadrotor
with motion capture, the same in gusts, and the AR.Drone on drifting on-board odometry.
With ``quick``, only the thesis's method (``mlp3``), the stage's best policy and the
robust variant (``mlp3-dagger-robust``, where trained) stand for the learned ones. The DAgger
policies fly with the collision detector taught the states they visit, where the run trained
it (rows ``… w/ visited-state detector``; the thesis's detector takes over falsely in open
space). Every (stage, conditions, controller) is cached on its own; the rows not yet cached fly in
parallel worker processes when more than one worker is given (each row is a small batch,
so its time is mostly per-step Python work on one core). The controllers of stage AB (the open
field's) also fly the hold test (:func:`~nasfm.evaluation.robustness.hold_specs`: the companion
stands 12 s in the open), rows of type ``hold``: how far the drone wanders while its person
stands.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..evaluation.controllers import (
    SAFETY_SUFFIX,
    VARIANTS,
    VISITED_SUFFIX,
    best_policy,
    cache_key,
    has_model,
    is_learned,
    stage_controllers,
)
from ..evaluation.robustness import (
    HOLD_SETTLE_S,
    HOLD_TYPE,
    HOLD_WAIT_S,
    HOLD_WALK_M,
    SETTLE_S,
    hold_specs,
    robustness,
    robustness_summary,
)
from ..learn.options import VISITED_DETECTOR
from ..sim.conditions import PRESETS
from ..sim.rollout import PLAN_WITH
from ..stages import POLICY_STAGES, STAGES, ModelKind
from ..world.generate import split_specs
from ..world.splits import split_indices
from .closed_loop import THESIS_METHOD_ROW, Cached
from .learning import ROBUST_VARIANT
from .workers import in_workers

__all__ = ["robustness_by_stage", "robustness_rows", "study_controllers"]


def study_controllers(stage: str, models_dir: Path, quick: bool) -> dict[str, Any]:
    """Row name -> controller spec of the study (module docstring)."""
    rows = stage_controllers(stage, str(models_dir), ablations=False)
    policies = [n for n in rows if is_learned(n)]
    if quick and policies:
        best = best_policy(policies)
        kept = (THESIS_METHOD_ROW, best, ROBUST_VARIANT)
        policies = list(dict.fromkeys(p for p in kept if p in policies))
    out = {n: s for n, s in rows.items() if not is_learned(n)}
    visited = has_model(models_dir, ModelKind.COLLISION, "collision", VISITED_DETECTOR)
    for p in policies:
        spec, base = rows[p], p
        if visited and "dagger" in p:  # ours fly with the detector taught their states
            base = p + VISITED_SUFFIX
            spec = dataclasses.replace(spec, name=base, **VARIANTS[VISITED_SUFFIX])
        out[base] = spec
        name = base + SAFETY_SUFFIX
        out[name] = dataclasses.replace(spec, name=name, **VARIANTS[SAFETY_SUFFIX])
    return out


def _study_specs(stage: str, seed: int, count: int) -> list:
    """The first ``count`` test environments of each type the stage is scored on."""
    types = STAGES[stage].eval_types
    return split_specs(types, "test", seed, count)


#: The study's two tests: its stage's test environments, and the hold test (a row per test).
STUDY, HOLD = "study", HOLD_TYPE
#: Hold-test environments per row (open-field test environments of type A).
HOLD_COUNT = 4
#: The stage whose controllers fly the hold test: the one trained and scored on the open field
#: (types A and B); the others' policies never saw it.
HOLD_STAGE = "AB"


def _specs_of(test: str, stage: str, seed: int, count: int) -> list:
    if test == HOLD:
        return hold_specs(split_indices("A", "test", min(count, HOLD_COUNT)), seed)
    return _study_specs(stage, seed, count)


def _flown(specs: list, name: str, build: Any, label: str, test: str) -> list[dict[str, Any]]:
    """The episode rows of one (test, conditions, controller); the hold test's rows have
    ``env_type`` ``"hold"`` (so they make rows of their own) and its longer settling time."""
    settle = HOLD_SETTLE_S if test == HOLD else SETTLE_S
    rows = robustness(specs, {name: build}, {label: PRESETS[label]}, settle_s=settle)
    return [r | {"env_type": HOLD} for r in rows] if test == HOLD else rows


def _fly_row(task: tuple) -> list[dict[str, Any]]:
    """One row of the study, from plain data (a worker function: top level, picklable)."""
    stage, label, name, models_dir, seed, count, quick, test = task
    spec = study_controllers(stage, Path(models_dir), quick)[name]
    return _flown(_specs_of(test, stage, seed, count), name, spec.build, label, test)


def robustness_rows(
    seed: int,
    models_dir: Path,
    count: int,
    quick: bool,
    key: dict[str, Any],
    cached: Cached,
    log: Callable[[str], None] = print,
    missing: Callable[[str, Any], bool] | None = None,
    workers: int = 1,
) -> list[dict[str, Any]]:
    """Episode rows of the study, with ``stage`` and ``conditions``.

    Args:
        missing: ``missing(stage, key)`` is True where ``cached`` does not hold a row yet;
            with ``workers > 1`` those rows are flown first, in parallel processes.
        workers: processes for the rows not yet cached (1: each flies in this process).
    """
    jobs = []  # (cache stage, cache key, worker task, what this process flies it with)
    tests = [(st, STUDY) for st in POLICY_STAGES]
    if HOLD_STAGE in POLICY_STAGES:
        tests.append((HOLD_STAGE, HOLD))
    for stage, test in tests:
        specs = _specs_of(test, stage, seed, count)
        names = [s.meta.name for s in specs]
        stage_key = {**key, "models": str(key.get("models", {}).get(stage))}
        if test == HOLD:  # (the stage's own test keeps the key it had)
            stage_key["test"] = {"name": HOLD, "walk_m": HOLD_WALK_M, "wait_s": HOLD_WAIT_S,
                                 "settle_s": HOLD_SETTLE_S}  # fmt: skip
        controllers = study_controllers(stage, models_dir, quick)
        for label, cond in PRESETS.items():
            for name, spec in controllers.items():
                k = {**stage_key, "stage": stage, "conditions": cond.model_dump(mode="json"),
                     "controller": name, "spec": cache_key(spec), "envs": names,
                     "planning": PLAN_WITH}  # fmt: skip
                task = (stage, label, name, str(models_dir), seed, count, quick, test)
                jobs.append((f"robustness-{stage}", k, task, (specs, spec)))
    flown: dict[int, list] = {}
    if missing is not None:
        todo = [i for i, (st, k, _, _) in enumerate(jobs) if missing(st, k)]
        done = in_workers(_fly_row, [jobs[i][2] for i in todo], workers)
        flown = {todo[i]: rows for i, rows in done.items()}
    out: list[dict[str, Any]] = []
    for i, (st, k, task, (specs, spec)) in enumerate(jobs):

        def here(task: tuple = task, specs: list = specs, spec: Any = spec):
            return _flown(specs, task[2], spec.build, task[1], task[7])

        rows, hit = cached(st, k, (lambda i=i: flown[i]) if i in flown else here)
        stage, label, name = task[:3]
        out += [r | {"stage": stage} for r in rows]
        test = "" if task[7] == STUDY else f" ({task[7]} test)"
        log(f"robustness {stage} {label}{test}: {name} ({'cached' if hit else 'flown'})")
    return out


def robustness_by_stage(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """:func:`~nasfm.evaluation.robustness.robustness_summary` per stage, with ``stage``."""
    out = []
    for stage in dict.fromkeys(r["stage"] for r in rows):
        out += [{"stage": stage, **s}
                for s in robustness_summary([r for r in rows if r["stage"] == stage])]  # fmt: skip
    return out
