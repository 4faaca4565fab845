"""Closed-loop evaluation: fly controllers in test environments and tabulate the results.

Per episode: the figures of :func:`nasfm.episodes.store.episode_summary`, the
behaviour figures of :func:`behaviour` and the standard social-navigation metrics
of :func:`nasfm.evaluation.social.social_metrics`. Per environment type and
controller (:func:`summarise`): mean metric with a 95 % confidence interval
(Student t over episodes, clipped to [0, 1]), episodes with any contact, contacts
per minute, fraction of time in the personal sphere C, mean drone-companion
distance, mean jerk, the fraction of walking time spent behind vs beside the
companion, the success rate and the means of the social-navigation metrics.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np
from scipy import stats

from ..config import SimParams
from ..episodes.store import episode_summary
from ..intervals import rate_interval
from ..sim.conditions import IDEAL, Conditions
from ..sim.episode import Episode
from ..sim.rollout import Controller, rollout
from ..world.spec import EnvSpec
from .contacts import contact_events
from .social import SOCIAL_KEYS, social_metrics

__all__ = ["ROW_FORMAT", "behaviour", "episode_rows", "evaluate", "rate_interval", "summarise"]


def behaviour(ep: Episode, min_speed: float = 0.3) -> dict[str, float]:
    """How the drone flew relative to the companion.

    Args:
        ep: the episode.
        min_speed: frames where the companion walks slower than this (m/s) have no heading
            and count neither as behind nor beside.

    Returns:
        ``mean_jerk`` (m/s³, mean norm of the change of acceleration),
        ``frac_behind`` / ``frac_beside`` / ``frac_ahead``: of walking frames, the drone's
        horizontal bearing from the companion relative to its walking direction lies
        beyond 135° / within 45°–135° / within 45°.
    """
    acc = ep.drone_acc[:-1]
    jerk = np.linalg.norm(np.diff(acc, axis=0), axis=1) / ep.dt if len(acc) > 1 else np.zeros(1)
    v = ep.companion_vel
    speed = np.linalg.norm(v, axis=1)
    walking = speed > min_speed
    rel = ep.drone_pos[:, :2] - ep.companion_pos
    rn = np.linalg.norm(rel, axis=1)
    cos = np.einsum("ij,ij->i", rel, v) / np.maximum(rn * speed, 1e-12)
    n = max(int(walking.sum()), 1)
    return {
        "mean_jerk": float(jerk.mean()),
        "frac_behind": float(np.count_nonzero(walking & (cos < -math.sqrt(0.5))) / n),
        "frac_beside": float(np.count_nonzero(walking & (np.abs(cos) <= math.sqrt(0.5))) / n),
        "frac_ahead": float(np.count_nonzero(walking & (cos > math.sqrt(0.5))) / n),
    }


#: The version of :func:`episode_rows`' fields: part of every cache key of stored rows, so rows
#: stored before a field was added are flown again (2: ``contact_onsets``).
ROW_FORMAT = 2

#: The fields of :func:`~nasfm.evaluation.contacts.contact_events` an episode row keeps.
ONSET_KEYS = ("frame", "kinds", "person", "distance_m", "horizontal_m", "bearing_deg",
              "height_m", "speed_ms", "closing_ms")  # fmt: skip


def episode_rows(episodes: Sequence[Episode], controller: str) -> list[dict[str, Any]]:
    """One row per episode: summary + behaviour + social metrics, ``env_name``, and
    ``contact_onsets``: per contact onset, what was touched and the state that led to it
    (:data:`ONSET_KEYS` of :func:`~nasfm.evaluation.contacts.contact_events`).

    ``controller`` is the row name given; ``controller_name`` the flown controller's own.
    """
    rows = []
    for ep, social in zip(episodes, social_metrics(episodes), strict=True):
        row = episode_summary(ep) | behaviour(ep) | social
        row["controller_name"] = row["controller"]
        row["controller"] = controller
        row["env_name"] = ep.env.meta.name
        row["contact_onsets"] = [{k: e[k] for k in ONSET_KEYS} for e in contact_events([ep])]
        rows.append(row)
    return rows


def evaluate(
    specs: Sequence[EnvSpec],
    controllers: dict[str, Callable[[], Controller]],
    params: SimParams = SimParams(),
    keep_episodes: bool = False,
    on_done: Callable[[str], None] | None = None,
    on_step: Callable[[str, Any], None] | None = None,
    conditions: Conditions = IDEAL,
) -> tuple[list[dict[str, Any]], dict[str, list[Episode]]]:
    """Fly every controller in every environment (batched per controller).

    ``on_done(name)`` is called when a controller's episodes are flown, ``on_step(name,
    world)`` after every step of its batched rollout (e.g. to count finished episodes).
    ``conditions``: the flight model, sensing and wind flown under (default: the thesis's
    ideal simulator).

    Returns:
        (one row per episode: summary + behaviour + ``controller``, episodes per controller
        if ``keep_episodes`` else an empty dict).
    """
    rows: list[dict[str, Any]] = []
    kept: dict[str, list[Episode]] = {}
    for name, factory in controllers.items():
        step = None if on_step is None else (lambda _t, world, name=name: on_step(name, world))
        episodes = rollout(specs, factory, params=params, on_step=step, conditions=conditions)
        rows += episode_rows(episodes, name)
        if keep_episodes:
            kept[name] = episodes
        if on_done is not None:
            on_done(name)
    return rows, kept


def _ci95(x: np.ndarray) -> float:
    if len(x) < 2:
        return float("nan")
    return float(stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))


def summarise(rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Aggregate episode rows per (environment type, controller).

    Returns:
        rows with ``env_type``, ``controller``, ``episodes``, ``mean_metric``, ``ci95``
        (half width), ``ci_low`` / ``ci_high`` (the interval clipped to [0, 1]; all three
        NaN for one episode), ``episodes_with_contact``, ``contacts_per_min``,
        ``frac_in_personal_space``, ``mean_distance_m``, ``mean_jerk``, ``frac_behind``,
        ``frac_beside``; where the episode rows have them, ``success_rate`` and the mean
        over episodes of every other key of :data:`~nasfm.evaluation.social.SOCIAL_KEYS`
        (contact counts summed instead, and ``episodes_with_person`` / ``_obstacle`` /
        ``_floor`` / ``_bounds``: the episodes with such a contact); for a controller over a
        safety filter, ``frac_braked`` and ``mean_braking`` (how often and how hard it overrode).
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[(r["env_type"], r["controller"])].append(r)
    out = []
    for (env_type, controller), rs in groups.items():
        metric = np.array([r["mean_metric"] for r in rs])
        minutes = sum(r["duration_s"] for r in rs) / 60.0
        ci, mean = _ci95(metric), float(metric.mean())
        out.append(
            {
                "env_type": env_type,
                "controller": controller,
                "episodes": len(rs),
                "mean_metric": float(metric.mean()),
                "ci95": ci,
                "ci_low": max(0.0, mean - ci) if ci == ci else float("nan"),
                "ci_high": min(1.0, mean + ci) if ci == ci else float("nan"),
                "episodes_with_contact": sum(1 for r in rs if r["contacts"] > 0),
                "contacts_per_min": sum(r["contacts"] for r in rs) / max(minutes, 1e-12),
                "frac_in_personal_space": sum(r["time_in_personal_space_s"] for r in rs)
                / max(minutes * 60.0, 1e-12),
                "mean_distance_m": float(np.mean([r["mean_distance_m"] for r in rs])),
                "mean_jerk": float(np.mean([r["mean_jerk"] for r in rs])),
                "frac_behind": float(np.mean([r["frac_behind"] for r in rs])),
                "frac_beside": float(np.mean([r["frac_beside"] for r in rs])),
                **_social_summary(rs),
                **_braking_summary(rs),
            }
        )
    return out


def _braking_summary(rs: list[dict[str, Any]]) -> dict[str, float]:
    """Over a safety filter: ``frac_braked`` (share of frames whose command it raised) and
    ``mean_braking`` (m/s², its raise averaged over every frame)."""
    if not rs or not all("braked_frames" in r for r in rs):
        return {}
    frames = max(sum(r["frames"] for r in rs), 1)
    return {
        "frac_braked": sum(r["braked_frames"] for r in rs) / frames,
        "mean_braking": sum(r["braking_sum"] for r in rs) / frames,
    }


def _social_summary(rs: list[dict[str, Any]]) -> dict[str, float]:
    """Success rate, contacts per kind (summed) and means of the other social metrics."""
    if not all("success" in r for r in rs):
        return {}
    out: dict[str, float] = {"success_rate": float(np.mean([r["success"] for r in rs]))}
    for key in SOCIAL_KEYS[1:]:
        values = np.array([r[key] for r in rs], dtype=np.float64)
        if key.startswith("contacts_"):
            out[key] = float(values.sum())
            out["episodes_with_" + key.removeprefix("contacts_")] = int(np.count_nonzero(values))
        else:
            finite = values[~np.isnan(values)]
            out[key] = float(finite.mean()) if finite.size else float("nan")
    return out
