"""The robustness stage of ``nasfm reproduce``: the report's Table 8.5 (beyond the thesis).

Per policy stage, the baselines, every learned policy (as the thesis flew it) and each
of them over the braking safety filter fly the first ``count`` test environments of each
type the stage is scored on, under every conditions of
:data:`~nasfm.sim.conditions.PRESETS` — the thesis's simulator (``ideal``), a quadrotor
with motion capture, the same in gusts, and the AR.Drone on drifting on-board odometry.
With ``quick``, only the thesis's method (``mlp3``) and the stage's best policy stand
for the learned ones. Every (stage, conditions, controller) is cached on its own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..evaluation.controllers import VARIANTS, best_policy, is_learned, stage_controllers
from ..evaluation.robustness import robustness, robustness_summary
from ..sim.conditions import PRESETS
from ..stages import POLICY_STAGES, STAGES
from ..world.generate import generate
from ..world.splits import split_indices
from .closed_loop import THESIS_METHOD_ROW, Cached

__all__ = ["SAFETY", "robustness_by_stage", "robustness_rows", "study_controllers"]

#: the row suffix of a policy over the braking safety filter (one of the variants)
SAFETY = " + safety filter"


def study_controllers(stage: str, models_dir: Path, quick: bool) -> dict[str, Any]:
    """Row name -> controller spec of the study (module docstring)."""
    rows = stage_controllers(stage, str(models_dir), ablations=False)
    policies = [n for n in rows if is_learned(n)]
    if quick and policies:
        best = best_policy(policies)
        policies = list(dict.fromkeys(p for p in (THESIS_METHOD_ROW, best) if p in policies))
    out = {n: s for n, s in rows.items() if not is_learned(n)}
    for p in policies:
        out[p] = rows[p]
        out[p + SAFETY] = dataclasses.replace(rows[p], name=p + SAFETY, **VARIANTS[SAFETY])
    return out


def robustness_rows(
    seed: int,
    models_dir: Path,
    count: int,
    quick: bool,
    key: dict[str, Any],
    cached: Cached,
    log: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    """Episode rows of the study, with ``stage`` and ``conditions``."""
    out: list[dict[str, Any]] = []
    for stage in POLICY_STAGES:
        types = STAGES[stage].eval_types
        specs = [generate(t, i, seed) for t in types for i in split_indices(t, "test", count)]
        stage_key = {**key, "models": str(key.get("models", {}).get(stage))}
        for label, cond in PRESETS.items():
            for name, spec in study_controllers(stage, models_dir, quick).items():
                k = {**stage_key, "stage": stage, "conditions": cond.model_dump(mode="json"),
                     "controller": name, "spec": spec.key,
                     "envs": [s.meta.name for s in specs]}  # fmt: skip

                def run(spec: Any = spec, name: str = name, label: str = label,
                        specs: list = specs) -> list:  # fmt: skip
                    return robustness(specs, {name: spec.build}, {label: PRESETS[label]})

                rows, hit = cached(f"robustness-{stage}", k, run)
                out += [r | {"stage": stage} for r in rows]
                log(f"robustness {stage} {label}: {name} ({'cached' if hit else 'flown'})")
    return out


def robustness_by_stage(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """:func:`~nasfm.evaluation.robustness.robustness_summary` per stage, with ``stage``."""
    out = []
    for stage in dict.fromkeys(r["stage"] for r in rows):
        out += [{"stage": stage, **s}
                for s in robustness_summary([r for r in rows if r["stage"] == stage])]  # fmt: skip
    return out
