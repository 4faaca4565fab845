"""How a fine-tuned policy flies against its base: whole episodes in fresh environments.

:func:`evaluate` flies one episode in each of a list of environments with a policy's command
(the batched environment's view: features with the companion's path predicted at constant
velocity, the command clipped to ``a_max``, no collision override, no braking filter) and counts
the episodes with a contact. :func:`compare_fresh` flies a base policy and its fine-tuned model
on the same ``n`` fresh environments of each type, generated at a seed of their own (never a
training seed: :func:`nasfm.learn.rl.training_env` draws at its ``env_seed`` past
``RL_INDEX_START``), with the 95 % Wilson interval of each contact rate
(:func:`nasfm.intervals.rate_interval`, the one the report uses).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..config import SimParams
from ..intervals import rate_interval
from ..sim.conditions import Conditions
from ..world.generate import generate
from ..world.spec import EnvSpec
from .fastmlp import FastModel
from .models import Model
from .vector_env import KIND_NAMES, BatchedCompanionEnv

__all__ = ["EVAL_SEED", "compare_fresh", "evaluate"]

#: The generator seed of the fresh evaluation environments (no run trains at it).
EVAL_SEED = 911_911


def _fly(act: Callable[[np.ndarray], np.ndarray], specs: list[EnvSpec], layout: str,
         sim: SimParams | None,
         conditions: Conditions | None = None) -> dict[str, np.ndarray]:  # fmt: skip
    """One episode in each of ``specs`` in one batch (under ``conditions``, default the ideal
    simulator): per environment its mean metric, its contacts begun (any kind, with a person),
    its frames flown and touching anything."""
    env = BatchedCompanionEnv(len(specs), specs=specs, layout=layout, sim_params=sim,
                              conditions=conditions)  # fmt: skip
    obs, _ = env.reset(seed=0)
    a = env.sim_params.a_max
    n = len(specs)
    open_ = np.ones(n, dtype=bool)
    out = {k: np.zeros(n) for k in ("metric", "contacts", "person", "frames", "touching")}
    while open_.any():
        obs, _, te, tr, info = env.step(np.clip(act(obs), -a, a))
        out["frames"] += open_
        out["touching"] += open_ & (info["contact"] != 0)
        ended = open_ & (te | tr)
        stats = info["episode_stats"]
        out["metric"][ended] = stats["metric"][ended]
        out["contacts"][ended] = sum(stats[f"contacts_{k}"][ended] for k in KIND_NAMES)
        out["person"][ended] = stats["contacts_person"][ended]
        open_ &= ~ended
    return out


def _summary(flown: dict[str, np.ndarray], rows: slice = slice(None)) -> dict[str, Any]:
    f = {k: v[rows] for k, v in flown.items()}
    n = f["metric"].size
    k, p = int((f["contacts"] > 0).sum()), int((f["person"] > 0).sum())
    return {"episodes": n, "with_contact": k, "with_person": p, "contact_rate": k / n,
            "person_rate": p / n, "metric": float(f["metric"].mean()),
            "contact_frames": float(f["touching"].sum() / max(f["frames"].sum(), 1)),
            "contact_ci": rate_interval(k, n), "person_ci": rate_interval(p, n)}  # fmt: skip


def evaluate(
    act: Callable[[np.ndarray], np.ndarray],
    specs: list[EnvSpec],
    layout: str,
    sim: SimParams | None = None,
) -> dict[str, Any]:
    """Fly one episode in each of ``specs`` with ``act`` (features (N, F) -> (N, 3) m/s²).

    Returns:
        ``episodes``, ``with_contact`` and ``with_person`` (episodes with a contact of any kind
        / with a person), ``contact_rate``, ``person_rate``, ``metric`` (the mean of the
        episodes' mean proxemic scores), ``contact_frames`` (the fraction of frames touching
        anything), ``contact_ci`` and ``person_ci`` (95 % Wilson intervals).
    """
    return _summary(_fly(act, specs, layout, sim))


def compare_fresh(
    base: Model,
    tuned: Model,
    types: Sequence[str],
    n: int = 100,
    seed: int = EVAL_SEED,
    conditions: Conditions | None = None,
) -> dict[str, dict[str, Any]]:
    """Base and fine-tuned policy on the same ``n`` fresh environments of each type (all the
    types' environments flown in one batch per policy: batching changes no result), under
    ``conditions`` (default the ideal simulator).

    Returns:
        type -> ``{"base": evaluate(...), "tuned": evaluate(...)}``, each with
        ``contact_ci`` and ``person_ci`` (95 % Wilson intervals).
    """
    specs = [generate(t, i, seed) for t in types for i in range(n)]
    flown = {name: _fly(FastModel(model).predict, specs, model.layout, None, conditions)
             for name, model in (("base", base), ("tuned", tuned))}  # fmt: skip
    return {t: {name: _summary(f, slice(j * n, (j + 1) * n)) for name, f in flown.items()}
            for j, t in enumerate(types)}  # fmt: skip
