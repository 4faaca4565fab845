"""The robustness stage of ``nasfm reproduce``: the report's Table 8.5 (beyond the thesis).

Per policy stage, the baselines, every learned policy (as the thesis flew it) and each
of them over the braking safety filter fly the first ``count`` test environments of each
type the stage is scored on, under every conditions of
:data:`~nasfm.sim.conditions.STUDY_PRESETS` — the thesis's simulator (``ideal``), a quadrotor
with motion capture, the same in gusts, and the AR.Drone on drifting on-board odometry, and the
last two with the world sensed on board (``+seen``: obstacles from the range sensor, people
from the camera), where the expert that plans on the sensed world (``expert-sensed``) and the
variants taught on it (``mlp3-dagger-sensed``) fly too (there and in the ideal simulator
only: :func:`flies_sensed`). With ``quick``, only the thesis's method (``mlp3``), the stage's best
policy, the robust variant (``mlp3-dagger-robust``, where trained) and the sensed ones stand
for the learned ones. The DAgger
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
from functools import partial
from pathlib import Path
from typing import Any

from ..evaluation.controllers import (
    ROW_VARIANTS,
    SAFETY_SUFFIX,
    VISITED_SUFFIX,
    BaselineSpec,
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
from ..sim.conditions import PRESETS, STUDY_PRESETS, Conditions
from ..sim.rollout import PLAN_WITH
from ..stages import POLICY_STAGES, STAGES, VARIANTS, ModelKind, robust_variant, sensed_variants
from ..world.generate import split_specs
from ..world.splits import split_indices
from .cache import cached_json
from .closed_loop import THESIS_METHOD_ROW
from .runner import Piece, Runner

__all__ = ["flies_sensed", "robustness_by_stage", "robustness_rows", "study_controllers"]


#: The study's row of the expert on the sensed world, flown under the on-board presets and in
#: the ideal simulator (the reference of its ratio) only.
SENSED_EXPERT = "expert-sensed"


def flies_sensed(conditions: Conditions) -> bool:
    """Whether the sensed rows (the expert on the sensed world, the variants taught on it) fly
    under ``conditions``: where the world is sensed on board, and in the ideal simulator (the
    reference of their ratio)."""
    return conditions.sensing.on_board or conditions.is_ideal


def study_controllers(stage: str, models_dir: Path, quick: bool,
                      sensed: bool = True) -> dict[str, Any]:  # fmt: skip
    """Row name -> controller spec of the study (module docstring); ``sensed``: with the
    sensed rows (:data:`SENSED_EXPERT`, the variants taught on the sensed world, each over the
    filter too), for a table that flies them (:func:`flies_sensed`)."""
    rows = stage_controllers(stage, str(models_dir), ablations=False)
    taught = sensed_variants()
    policies = [n for n in rows if is_learned(n) and (sensed or n not in taught)]
    if quick and policies:
        best = best_policy(policies)
        kept = (THESIS_METHOD_ROW, best, robust_variant(), *taught)
        policies = list(dict.fromkeys(p for p in kept if p in policies))
    out = {n: s for n, s in rows.items() if not is_learned(n)}
    visited = has_model(models_dir, ModelKind.COLLISION, "collision", VISITED_DETECTOR)
    for p in policies:
        spec, base = rows[p], p
        if visited and VARIANTS[p].dagger:  # ours fly with the detector taught their states
            base = p + VISITED_SUFFIX
            spec = dataclasses.replace(spec, name=base, **ROW_VARIANTS[VISITED_SUFFIX])
        out[base] = spec
        name = base + SAFETY_SUFFIX
        out[name] = dataclasses.replace(spec, name=name, **ROW_VARIANTS[SAFETY_SUFFIX])
    if sensed:
        out[SENSED_EXPERT] = BaselineSpec(SENSED_EXPERT)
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


def _study_row(cache: Path, entry: str, key: dict, stage: str, label: str, name: str,
               models_dir: str, seed: int, count: int, quick: bool, test: str,
               log: Callable[[str], None]) -> list[dict[str, Any]]:  # fmt: skip
    """A piece of the study: one (test, conditions, controller) row, flown and cached (top
    level, picklable: a worker process may run it)."""

    def fly() -> list[dict[str, Any]]:
        spec = study_controllers(stage, Path(models_dir), quick)[name]
        return _flown(_specs_of(test, stage, seed, count), name, spec.build, label, test)

    rows, hit = cached_json(cache, entry, key, fly)
    shown = "" if test == STUDY else f" ({test} test)"
    log(f"robustness {stage} {label}{shown}: {name} ({'cached' if hit else 'flown'})")
    return [r | {"stage": stage} for r in rows]


def robustness_rows(
    seed: int,
    models_dir: Path,
    count: int,
    quick: bool,
    key: dict[str, Any],
    runner: Runner,
) -> list[dict[str, Any]]:
    """Episode rows of the study, with ``stage`` and ``conditions``; every row is a piece of
    ``runner`` (those not yet cached fly first, in its worker processes)."""
    pieces = []
    tests = [(st, STUDY) for st in POLICY_STAGES]
    if HOLD_STAGE in POLICY_STAGES:
        tests.append((HOLD_STAGE, HOLD))
    for stage, test in tests:
        names = [s.meta.name for s in _specs_of(test, stage, seed, count)]
        stage_key = {**key, "models": str(key.get("models", {}).get(stage))}
        if test == HOLD:  # (the stage's own test keeps the key it had)
            stage_key["test"] = {"name": HOLD, "walk_m": HOLD_WALK_M, "wait_s": HOLD_WAIT_S,
                                 "settle_s": HOLD_SETTLE_S}  # fmt: skip
        for label, cond in STUDY_PRESETS.items():
            controllers = study_controllers(stage, models_dir, quick, sensed=flies_sensed(cond))
            for name, spec in controllers.items():
                k = {**stage_key, "stage": stage, "conditions": cond.model_dump(mode="json"),
                     "controller": name, "spec": cache_key(spec), "envs": names,
                     "planning": PLAN_WITH}  # fmt: skip
                entry = f"robustness-{stage}"
                fly = partial(_study_row, runner.cache, entry, k, stage, label, name,
                              str(models_dir), seed, count, quick, test)  # fmt: skip
                pieces.append(Piece(entry, k, fly))
    return [r for rows in runner.run(pieces) for r in rows]


def robustness_by_stage(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """:func:`~nasfm.evaluation.robustness.robustness_summary` per stage, with ``stage``."""
    out = []
    for stage in dict.fromkeys(r["stage"] for r in rows):
        out += [{"stage": stage, **s}
                for s in robustness_summary([r for r in rows if r["stage"] == stage])]  # fmt: skip
    return out
