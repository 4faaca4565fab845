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
from ..world.generate import generate
from ..world.spec import EnvSpec
from .fastmlp import FastModel
from .models import Model
from .vector_env import KIND_NAMES, BatchedCompanionEnv

__all__ = ["EVAL_SEED", "compare_fresh", "evaluate"]

#: The generator seed of the fresh evaluation environments (no run trains at it).
EVAL_SEED = 911_911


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
        anything).
    """
    env = BatchedCompanionEnv(len(specs), specs=specs, layout=layout, sim_params=sim)
    obs, _ = env.reset(seed=0)
    a = env.sim_params.a_max
    open_ = np.ones(len(specs), dtype=bool)
    metric, contacts, person = (np.zeros(len(specs)) for _ in range(3))
    frames = touching = 0
    while open_.any():
        obs, _, te, tr, info = env.step(np.clip(act(obs), -a, a))
        frames += int(open_.sum())
        touching += int(np.count_nonzero(info["contact"][open_]))
        ended = open_ & (te | tr)
        stats = info["episode_stats"]
        metric[ended] = stats["metric"][ended]
        contacts[ended] = sum(stats[f"contacts_{k}"][ended] for k in KIND_NAMES)
        person[ended] = stats["contacts_person"][ended]
        open_ &= ~ended
    n = len(specs)
    return {"episodes": n, "with_contact": int((contacts > 0).sum()),
            "with_person": int((person > 0).sum()), "contact_rate": float((contacts > 0).mean()),
            "person_rate": float((person > 0).mean()), "metric": float(metric.mean()),
            "contact_frames": touching / max(frames, 1)}  # fmt: skip


def compare_fresh(
    base: Model,
    tuned: Model,
    types: Sequence[str],
    n: int = 100,
    seed: int = EVAL_SEED,
) -> dict[str, dict[str, Any]]:
    """Base and fine-tuned policy on the same ``n`` fresh environments of each type.

    Returns:
        type -> ``{"base": evaluate(...), "tuned": evaluate(...)}``, each with
        ``contact_ci`` and ``person_ci`` (95 % Wilson intervals).
    """
    out: dict[str, dict[str, Any]] = {}
    for t in types:
        specs = [generate(t, i, seed) for i in range(n)]
        row = {}
        for name, model in (("base", base), ("tuned", tuned)):
            r = evaluate(FastModel(model).predict, specs, model.layout)
            r["contact_ci"] = rate_interval(r["with_contact"], n)
            r["person_ci"] = rate_interval(r["with_person"], n)
            row[name] = r
        out[t] = row
    return out
