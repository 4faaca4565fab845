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
space). Every (stage, conditions, controller) is cached on its own; the rows not yet cached fly
in parallel worker processes when more than one worker is given, those of one (conditions,
baseline) as one batch (its rows of every stage and test): a row is a small batch whose time
is mostly per-step Python work, which a batch pays once per step for all its environments.
The controllers of stage AB (the open field's) also fly the hold test
(:func:`~nasfm.evaluation.robustness.hold_specs`: the companion stands 12 s in the open), rows
of type ``hold``: how far the drone wanders while its person stands.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple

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
    robustness_batched,
    robustness_summary,
)
from ..learn.options import VISITED_DETECTOR
from ..sim.conditions import PRESETS, STUDY_PRESETS, Conditions
from ..sim.rollout import PLAN_WITH
from ..stages import POLICY_STAGES, STAGES, VARIANTS, ModelKind, robust_variant, sensed_variants
from ..world.generate import split_specs
from ..world.splits import split_indices
from .cache import cached_json, is_cached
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


def _flown(groups: list[list], name: str, build: Any, label: str,
           tests: list[str]) -> list[list[dict[str, Any]]]:  # fmt: skip
    """The episode rows of one (conditions, controller) in several tests (one group of
    environments each), flown as one batch; the hold test's rows have ``env_type`` ``"hold"``
    (so they make rows of their own) and its longer settling time."""
    settle = [HOLD_SETTLE_S if test == HOLD else SETTLE_S for test in tests]
    flown = robustness_batched(groups, name, build, label, PRESETS[label], settle)
    return [[r | {"env_type": HOLD} for r in rows] if test == HOLD else rows
            for rows, test in zip(flown, tests, strict=True)]  # fmt: skip


class _Row(NamedTuple):
    """One row of the study, a (test, stage, conditions, controller), as plain data: its cache
    entry and key, and what it flies."""

    entry: str
    key: dict
    stage: str
    test: str
    label: str
    name: str


def _log_row(log: Callable[[str], None], row: _Row, hit: bool) -> None:
    shown = "" if row.test == STUDY else f" ({row.test} test)"
    log(f"robustness {row.stage} {row.label}{shown}: {row.name} ({'cached' if hit else 'flown'})")


def _fly_together(cache: Path, rows: tuple[_Row, ...], models_dir: str, seed: int, count: int,
                  quick: bool, log: Callable[[str], None]) -> None:  # fmt: skip
    """A piece of the study: the rows of one (conditions, controller) not yet cached — the same
    controller in several stages' tests — flown as one batch, each cached under its own key
    (top level, picklable: a worker process may run it)."""
    todo = [r for r in rows if not is_cached(cache, r.entry, r.key)]
    if not todo:
        return
    spec = study_controllers(todo[0].stage, Path(models_dir), quick)[todo[0].name]
    groups = [_specs_of(r.test, r.stage, seed, count) for r in todo]
    flown = _flown(groups, todo[0].name, spec.build, todo[0].label, [r.test for r in todo])
    for row, episodes in zip(todo, flown, strict=True):
        cached_json(cache, row.entry, row.key, lambda episodes=episodes: episodes)
        _log_row(log, row, hit=False)


def _study_row(cache: Path, row: _Row, models_dir: str, seed: int, count: int, quick: bool,
               log: Callable[[str], None]) -> list[dict[str, Any]]:  # fmt: skip
    """One row's episodes, read back from the cache (flown alone where missing)."""

    def fly() -> list[dict[str, Any]]:
        spec = study_controllers(row.stage, Path(models_dir), quick)[row.name]
        groups = [_specs_of(row.test, row.stage, seed, count)]
        return _flown(groups, row.name, spec.build, row.label, [row.test])[0]

    episodes, hit = cached_json(cache, row.entry, row.key, fly)
    _log_row(log, row, hit)
    return [r | {"stage": row.stage} for r in episodes]


def _study_plan(seed: int, models_dir: Path, count: int, quick: bool,
                key: dict[str, Any]) -> list[tuple[_Row, str]]:  # fmt: skip
    """Every row of the study with what it flies (its controller spec's cache key)."""
    plan = []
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
                plan.append((_Row(f"robustness-{stage}", k, stage, test, label, name),
                             cache_key(spec)))  # fmt: skip
    return plan


def robustness_rows(
    seed: int,
    models_dir: Path,
    count: int,
    quick: bool,
    key: dict[str, Any],
    runner: Runner,
) -> list[dict[str, Any]]:
    """Episode rows of the study, with ``stage`` and ``conditions``; each row cached on its own.

    The rows not yet cached are flown first as pieces of ``runner`` (in its worker processes),
    one piece per (conditions, baseline): a baseline's rows of every stage and test fly as one
    batch, whose episodes are those each row flies alone. A learned row flies alone (its
    networks run on at most :data:`~nasfm.learn.fastmlp.SMALL_BATCH` rows in one kernel, on
    more through numpy's matmul: equal to rounding only). Then every row is read back in
    order."""
    plan = _study_plan(seed, models_dir, count, quick, key)
    together: dict[tuple, list[_Row]] = {}
    for row, flies in plan:
        if runner.missing(Piece(row.entry, row.key, None)):
            alone = (row.stage, row.test) if is_learned(row.name) else ()
            together.setdefault((row.label, row.name, flies, *alone), []).append(row)
    args = (str(models_dir), seed, count, quick)
    runner.run([Piece(rows[0].entry, rows[0].key,
                      partial(_fly_together, runner.cache, tuple(rows), *args))
                for rows in together.values()])  # fmt: skip
    pieces = [Piece(row.entry, row.key, partial(_study_row, runner.cache, row, *args))
              for row, _ in plan]  # fmt: skip
    return [r for rows in runner.run(pieces) for r in rows]


def robustness_by_stage(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """:func:`~nasfm.evaluation.robustness.robustness_summary` per stage, with ``stage``."""
    out = []
    for stage in dict.fromkeys(r["stage"] for r in rows):
        out += [{"stage": stage, **s}
                for s in robustness_summary([r for r in rows if r["stage"] == stage])]  # fmt: skip
    return out
