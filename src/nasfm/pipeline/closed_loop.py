"""The closed-loop stage of ``nasfm reproduce``: validation, choice, test, showcase episodes.

Per policy stage (AB, D, KL, Lab) and each environment type it is scored on:

1. **validation**: every learned row of
   :func:`~nasfm.evaluation.controllers.stage_controllers` (the thesis's method per
   model and the variants of the best one) flies the type's *validation*
   environments (:mod:`nasfm.world.splits`);
2. **choice**: per type, the learned row with the highest validation success
   rate, ties broken by the higher mean metric (:func:`choose`) — our best
   variant, chosen without looking at the test environments (of the policies that kept the
   thesis's protocol: a policy taught among a test type, beyond it, is chosen apart, on the
   types it was taught among, :func:`~nasfm.stages.among_variants`);
3. **test**: every row, baselines included, flies the *test* environments; the
   report scores the chosen row there;
4. **showcase**: the expert, the thesis's method (3-layer policy) and the chosen
   row fly the first test environment of the stage once more and are saved as
   episode files (``OUT/episodes/<env>-<row>.parquet``) for the report's
   top-down figures and replay pages — the report only reads them.

Every row is a piece of the stage runner (:class:`~nasfm.pipeline.runner.Runner`): cached,
keyed by its inputs, and flown first in worker processes where it is missing.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple

from ..episodes.store import save_episode
from ..evaluation.controllers import (
    ControllerSpec,
    cache_key,
    is_filtered,
    is_learned,
    stage_controllers,
    taught_among,
)
from ..evaluation.evaluate import ROW_FORMAT, episode_rows, evaluate, summarise
from ..io_utils import safe_child
from ..sim.conditions import IDEAL, Conditions
from ..sim.rollout import rollout
from ..stages import POLICY_STAGES, STAGES
from ..world.generate import generate, split_specs
from .cache import cached_json, is_cached
from .runner import Piece, Runner

__all__ = ["THESIS_METHOD_ROW", "Flight", "choose", "closed_loop", "ours", "row_slug", "run_rows"]

#: The row flown as the thesis's method: its best learned model on every type of Table 8.
THESIS_METHOD_ROW = "mlp3"


def row_slug(row: str) -> str:
    """A file-name form of a row name: ``"mlp5 + safety filter"`` -> ``"mlp5-safety-filter"``."""
    return re.sub(r"[^A-Za-z0-9]+", "-", row.replace("w/o", "without")).strip("-")


def choose(val_summary: Sequence[dict[str, Any]], learned: Callable[[str], bool]) -> dict:
    """Per environment type, the learned row with the best validation score.

    Score: success rate (higher first), then mean metric (higher first), then the
    row name (so that ties are broken the same way every run).

    Returns:
        ``{env_type: row name}``.
    """
    best: dict[str, tuple] = {}
    for s in val_summary:
        if not learned(s["controller"]):
            continue
        key = (s.get("success_rate", 0.0), s["mean_metric"], s["controller"])
        if s["env_type"] not in best or key > best[s["env_type"]]:
            best[s["env_type"]] = key
    return {t: k[2] for t, k in best.items()}


def ours(row: str) -> bool:
    """Whether a row is a candidate for "ours": a learned row whose policy kept the thesis's
    protocol (never taught among a test type, :func:`taught_among`)."""
    return is_learned(row) and not taught_among(row)


def _among(val_summary: Sequence[dict[str, Any]]) -> dict[str, str]:
    """Per test type, the best row without the filter of the policies taught among it."""
    best = choose(val_summary, lambda r: bool(taught_among(r)) and not is_filtered(r))
    return {t: r for t, r in best.items() if t in taught_among(r)}


def _row_key(key: dict, stage: str, part: str, name: str, spec: ControllerSpec,
             specs: list) -> dict[str, Any]:  # fmt: skip
    """The cache key of one row's episodes."""
    return {**key, "stage": stage, "part": part, "controller": name, "spec": cache_key(spec),
            "envs": [s.meta.name for s in specs], "rows": ROW_FORMAT}  # fmt: skip


def _cache_stage(stage: str, part: str) -> str:
    return f"evaluate-{stage}-{part}" if part != "test" else f"evaluate-{stage}"


class Flight(NamedTuple):
    """One closed-loop row as plain data: its controller on ``envs`` ((type, index) of each),
    cached under ``key`` in the entry of (``stage``, ``part``)."""

    stage: str
    part: str
    key: dict
    name: str
    spec: ControllerSpec
    envs: tuple[tuple[str, int], ...]

    @property
    def entry(self) -> str:
        return _cache_stage(self.stage, self.part)


def _row(cache: Path, row: Flight, seed: int, conditions: Conditions,
         log: Callable[[str], None]) -> list[dict[str, Any]]:  # fmt: skip
    """A piece of the closed loop: one row's episodes, flown and cached (top level, picklable:
    a worker process may run it)."""

    def fly() -> list[dict[str, Any]]:
        specs = [generate(t, i, seed) for t, i in row.envs]
        return evaluate(specs, {row.name: row.spec.build}, conditions=conditions)[0]

    rows, hit = cached_json(cache, row.entry, row.key, fly)
    log(f"evaluate {row.stage} {row.part}: {row.name} ({'cached' if hit else 'flown'})")
    return [r | {"stage": row.stage, "part": row.part} for r in rows]


def _fly_together(cache: Path, rows: tuple[Flight, ...], seed: int, conditions: Conditions,
                  log: Callable[[str], None]) -> None:  # fmt: skip
    """A piece of the closed loop: the rows of one baseline not yet cached (of several stages
    and parts) flown as one batch, each scored over its own episodes (as flown alone) and
    cached under its own key (top level, picklable: a worker process may run it)."""
    todo = [r for r in rows if not is_cached(cache, r.entry, r.key)]
    if not todo:
        return
    groups = [[generate(t, i, seed) for t, i in r.envs] for r in todo]
    episodes = rollout([s for g in groups for s in g], todo[0].spec.build, conditions=conditions)
    start = 0
    for row, group in zip(todo, groups, strict=True):
        flown = episode_rows(episodes[start : start + len(group)], row.name)
        start += len(group)
        cached_json(cache, row.entry, row.key, lambda flown=flown: flown)
        log(f"evaluate {row.stage} {row.part}: {row.name} (flown)")


def run_rows(runner: Runner, rows: Sequence[Flight], seed: int,
             conditions: Conditions) -> list[list[dict[str, Any]]]:  # fmt: skip
    """Every row's episode rows, in order. Those not yet cached fly first, in the runner's
    workers: a baseline's rows of every stage and part as one batch (its episodes are those
    each row flies alone: padding is masked, every plan and noise draw is its row's); a learned
    row alone (its networks run on at most :data:`~nasfm.learn.fastmlp.SMALL_BATCH` rows in one
    kernel, beyond through numpy's matmul: equal to rounding only)."""
    together: dict[tuple, list[Flight]] = {}
    for i, row in enumerate(rows):
        if runner.missing(Piece(row.entry, row.key, None)):
            alone = (i,) if is_learned(row.name) else ()
            together.setdefault((row.name, cache_key(row.spec), *alone), []).append(row)
    runner.run([Piece(group[0].entry, group[0].key,
                      partial(_fly_together, runner.cache, tuple(group), seed, conditions))
                for group in together.values()])  # fmt: skip
    return runner.run([Piece(row.entry, row.key, partial(_row, runner.cache, row, seed,
                                                         conditions)) for row in rows])  # fmt: skip


def _pieces(stage: str, part: str, specs: list, rows: dict[str, ControllerSpec],
            key: dict) -> list[Flight]:  # fmt: skip
    """Every row of one stage's environments of a split."""
    envs = tuple((s.env_type, s.meta.index) for s in specs)
    return [Flight(stage, part, _row_key(key, stage, part, name, spec, specs), name, spec, envs)
            for name, spec in rows.items()]  # fmt: skip


def _showcase(
    stage: str,
    spec: Any,
    rows: dict[str, ControllerSpec],
    episodes_dir: Path,
    key: dict,
    runner: Runner,
    conditions: Conditions,
) -> list[dict[str, Any]]:
    shown = []
    for row, controller in rows.items():
        name = f"{spec.meta.name}-{row_slug(row)}"
        path = safe_child(episodes_dir, name, f"{spec.meta.name}: episode", ".parquet")

        def fly(controller: ControllerSpec = controller, path: Path = path) -> str:
            (ep,) = rollout([spec], controller.build(), conditions=conditions)
            save_episode(ep, path)
            return str(path)

        k = {
            **key,
            "stage": stage,
            "row": row,
            "spec": cache_key(controller),
            "env": spec.meta.name,
        }
        file, hit = runner.cached(f"showcase-{stage}", k, fly)
        if hit and not Path(file).exists():
            file = fly()
        shown.append({"stage": stage, "row": row, "env": spec.meta.name, "file": file})
    return shown


def _stage_plan(seed: int, models_dir: Path, counts: tuple, key: dict) -> list[tuple]:
    """Per stage: (stage, rows, learned rows, its key, validation specs, test specs)."""
    plan = []
    for stage in POLICY_STAGES:
        types = STAGES[stage].eval_types
        rows = stage_controllers(stage, str(models_dir))
        learned = {n: s for n, s in rows.items() if is_learned(n)}
        stage_key = {**key, "models": str(key.get("models", {}).get(stage))}
        val_specs = split_specs(types, "val", seed, counts[0])
        test_specs = split_specs(types, "test", seed, counts[1])
        plan.append((stage, rows, learned, stage_key, val_specs, test_specs))
    return plan


def closed_loop(
    seed: int,
    models_dir: Path,
    episodes_dir: Path,
    counts: tuple[int | None, int | None],
    key: dict[str, Any],
    runner: Runner,
    conditions: Conditions = IDEAL,
) -> dict[str, Any]:
    """Validation, choice, test and showcase of every stage (see the module docstring).

    Args:
        seed: seed of the environment generators.
        models_dir: the folder of trained models (``policy-<stage>-<model>.npz`` ...).
        episodes_dir: where the showcase episodes are written.
        counts: (validation, test) environments per type; None: the thesis's split.
        key: what the results depend on besides the stage (settings, model files).
        runner: the cache, the worker processes (every row not yet cached flies first, in
            parallel, validation and test alike) and the log.
        conditions: the flight model, sensing and wind every row flies under (part of
            ``key`` where not ideal: the caller's).

    Returns:
        ``{"test": episode rows, "validation": episode rows, "chosen": {stage: {type: row}},
        "chosen_by": {stage: {"alone" | "filtered" | "among": {type: row}}},
        "showcase": [{"stage", "row", "env", "file"}], "specs": {stage: [env names]}}``;
        ``chosen_by`` holds our best learned row without and with the safety filter (of the
        policies that kept the thesis's protocol, :func:`ours`), and on the types a policy
        was taught among (:func:`~nasfm.stages.among_variants`), the best row of those alone.
    """
    out: dict[str, Any] = {"test": [], "validation": [], "chosen": {}, "chosen_by": {},
                           "showcase": [], "specs": {}}  # fmt: skip
    plan = _stage_plan(seed, models_dir, counts, key)
    pieces = []
    for stage, rows, learned, stage_key, val_specs, test_specs in plan:
        val = _pieces(stage, "val", val_specs, learned, stage_key)
        test = _pieces(stage, "test", test_specs, rows, stage_key)
        pieces.append((val, test))
    flown = iter(run_rows(runner, [p for val, test in pieces for p in (*val, *test)], seed,
                          conditions))  # fmt: skip
    for (stage, rows, _, stage_key, _, test_specs), (val_pieces, test_pieces) in zip(
        plan, pieces, strict=True
    ):
        val = [r for _ in val_pieces for r in next(flown)]
        test = [r for _ in test_pieces for r in next(flown)]
        val_summary = summarise(val)
        chosen = choose(val_summary, ours)
        out["chosen_by"][stage] = {
            "alone": choose(val_summary, lambda r: ours(r) and not is_filtered(r)),
            "filtered": choose(val_summary, lambda r: ours(r) and is_filtered(r)),
            "among": _among(val_summary),
        }
        out["validation"] += val
        out["test"] += test
        out["chosen"][stage] = chosen
        out["specs"][stage] = [s.meta.name for s in test_specs]
        if test_specs:
            first = chosen.get(test_specs[0].env_type)
            names = [n for n in ("expert", THESIS_METHOD_ROW, first) if n in rows]
            show = {n: rows[n] for n in dict.fromkeys(names)}
            out["showcase"] += _showcase(
                stage, test_specs[0], show, episodes_dir, stage_key, runner, conditions
            )
    return out
