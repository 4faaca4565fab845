"""Tune the ASFM controller's parameters on validation environments (SPEC §11).

The objective of a parameter set is the closed-loop score of the ASFM in the validation
environments of one type (never the test ones)::

    objective = mean metric over the episodes - contact_penalty * contacts per episode

A seeded TPE sampler (optuna) searches the subset of parameters in :data:`SEARCH_SPACE`; the
starting parameters are trial 0, so the result scores at least as well as they do (it *is* them
when no trial beats them). Optuna is an optional dependency: ``pip install nasfm[tune]``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from pydantic import ValidationError

from ..control.asfm import ASFMController, ASFMParams
from ..episodes.store import episode_summary
from ..sim.rollout import rollout
from ..world.generate import generate
from ..world.spec import EnvSpec
from ..world.splits import split_indices

__all__ = ["CONTACT_PENALTY", "SEARCH_SPACE", "score_params", "tune_asfm", "validation_envs"]

#: Objective points lost per contact (per episode, on average): one contact costs as much as a
#: tenth of the metric's range.
CONTACT_PENALTY = 0.1

#: The tuned parameters: name -> (low, high, log scale). The others keep their starting value.
SEARCH_SPACE: dict[str, tuple[float, float, bool]] = {
    "k": (0.5, 6.0, True),
    "v_gain": (0.5, 5.0, True),
    "target_distance": (1.0, 1.45, False),
    "cruise_height": (1.9, 2.6, False),
    "u0": (0.5, 10.0, True),
    "c": (0.15, 0.8, False),
    "a": (0.2, 8.0, True),
    "b": (0.1, 0.8, False),
    "lam": (0.0, 1.0, False),
    "v_cruise": (1.0, 3.0, False),
}


def validation_envs(env_type: str, count: int | None = None, env_seed: int = 0) -> list[EnvSpec]:
    """The first ``count`` validation environments of a type (all of them by default).

    Raises:
        ValueError: an unknown type, or a type without validation environments.
    """
    idx = split_indices(env_type, "val", count)
    if not idx:
        raise ValueError(f"environment type {env_type!r} has no validation environments")
    return [generate(env_type, i, env_seed) for i in idx]


def score_params(
    params: ASFMParams, specs: Sequence[EnvSpec], contact_penalty: float = CONTACT_PENALTY
) -> dict[str, float]:
    """Fly the ASFM with ``params`` in ``specs`` (one batch) and score it.

    Returns:
        ``objective``, ``mean_metric`` (mean over episodes), ``contacts`` (total contact
        onsets), ``episodes``.
    """
    episodes = rollout(list(specs), lambda: ASFMController(params))
    rows = [episode_summary(ep) for ep in episodes]
    metric = float(np.mean([r["mean_metric"] for r in rows]))
    contacts = int(sum(r["contacts"] for r in rows))
    return {
        "objective": metric - contact_penalty * contacts / len(rows),
        "mean_metric": metric,
        "contacts": contacts,
        "episodes": len(rows),
    }


def _import_optuna():
    try:
        import optuna  # the tune extra: only `nasfm tune` needs it
    except ImportError:  # pragma: no cover - depends on the installation
        raise ImportError(
            "tuning needs optuna: install it with `pip install nasfm[tune]`"
        ) from None
    return optuna


def _search_space(
    base: ASFMParams, space: dict[str, tuple[float, float, bool]] | None
) -> tuple[dict[str, tuple[float, float, bool]], dict[str, float]]:
    """The searched ranges (widened to hold the starting point, trial 0) and that point."""
    space = dict(SEARCH_SPACE if space is None else space)
    for name in space:
        if not isinstance(getattr(base, name, None), float):
            raise ValueError(f"cannot tune {name!r}: not a float parameter of ASFMParams")
    start = {name: getattr(base, name) for name in space}
    widened = {
        name: (min(lo, start[name]), max(hi, start[name]), log)
        for name, (lo, hi, log) in space.items()
    }
    return widened, start


def tune_asfm(
    env_type: str,
    trials: int = 30,
    seed: int = 0,
    count: int | None = None,
    *,
    env_seed: int = 0,
    base: ASFMParams | None = None,
    space: dict[str, tuple[float, float, bool]] | None = None,
    contact_penalty: float = CONTACT_PENALTY,
    on_trial: Callable[[int, dict[str, Any]], None] | None = None,
) -> tuple[ASFMParams, dict[str, Any]]:
    """Tune the ASFM on validation environments with a seeded TPE search.

    Args:
        env_type: the environment type (its ``"val"`` split is used, never ``"test"``).
        trials: number of parameter sets to try, the starting one included (>= 1).
        seed: seed of the sampler (same seed, same trials, same result).
        count: use the first ``count`` validation environments (default all).
        env_seed: seed of the generated environment set.
        base: the starting parameters (trial 0) and the values of the untuned fields;
            default :class:`ASFMParams()`.
        space: the searched parameters (default :data:`SEARCH_SPACE`); each must be a float
            field of :class:`ASFMParams`.
        contact_penalty: objective lost per contact per episode.
        on_trial: called after each trial with (trial number, its scores and parameters).

    Returns:
        (the best parameters, a report: ``env_type``, ``val_indices``, ``env_seed``,
        ``trials``, ``seed``, ``contact_penalty``, ``searched`` (the space), ``default`` and
        ``best`` (scores as :func:`score_params`), ``best_trial``, ``best_values`` (the tuned
        fields), ``history`` (one row per trial)).

    Raises:
        ValueError: bad arguments or a type without validation environments.
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    optuna = _import_optuna()
    base = base or ASFMParams()
    space, start = _search_space(base, space)
    specs = validation_envs(env_type, count, env_seed)
    history: list[dict[str, Any]] = []

    def objective(trial) -> float:
        values = {
            name: trial.suggest_float(name, lo, hi, log=log)
            for name, (lo, hi, log) in space.items()
        }
        try:
            params = ASFMParams.model_validate(base.model_dump() | values)
        except ValidationError:
            raise optuna.TrialPruned() from None  # an inconsistent set (e.g. zone order)
        scores = score_params(params, specs, contact_penalty)
        row = {"trial": trial.number, **scores, "values": values}
        history.append(row)
        if on_trial is not None:
            on_trial(trial.number, row)
        return scores["objective"]

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed)
    study = optuna.create_study(direction="maximize", sampler=sampler)
    study.enqueue_trial(start)
    study.optimize(objective, n_trials=trials)

    best_row = max(history, key=lambda r: (r["objective"], -r["trial"]))
    best = base if best_row["trial"] == 0 else base.model_copy(update=best_row["values"])
    best = ASFMParams.model_validate(best.model_dump())
    report = _report(env_type, count, env_seed, trials, seed, contact_penalty, space, history,
                     best_row)  # fmt: skip
    return best, report


def _report(env_type, count, env_seed, trials, seed, contact_penalty, space, history, best_row):
    """The tuning report of :func:`tune_asfm` (see its Returns)."""
    default = history[0]
    keys = ("objective", "mean_metric", "contacts", "episodes")
    return {
        "env_type": env_type,
        "val_indices": split_indices(env_type, "val", count),
        "env_seed": env_seed,
        "trials": trials,
        "seed": seed,
        "contact_penalty": contact_penalty,
        "searched": {k: list(v) for k, v in space.items()},
        "default": {k: default[k] for k in keys},
        "best": {k: best_row[k] for k in keys},
        "best_trial": best_row["trial"],
        "best_values": best_row["values"],
        "history": history,
    }
