"""Per-episode figures (SPEC §8) as flat plain values, JSON- and table-ready."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...sim.episode import Episode
from ...sim.state import Contact, Outcome
from ...world.metric import MetricParams


def episode_summary(ep: Episode, personal_space_m: float | None = None) -> dict[str, Any]:
    """Per-episode figures (SPEC §8), as flat plain Python values (JSON- and table-ready).

    Each frame stands for one step of ``ep.dt``, so durations are frame counts times ``dt``.

    Args:
        ep: the episode.
        personal_space_m: radius of the companion's personal space, m; default the
            metric's ``d_c`` (0.81 m, :class:`~nasfm.world.metric.MetricParams`).

    Returns:
        ``frames`` (int); ``duration_s`` (``frames * dt``, s); ``mean_metric`` (mean
        proxemic score, NaN without frames); ``contacts`` (contact onsets);
        ``contact_frames`` (frames in contact); ``contact_frames_obstacle``,
        ``_floor``, ``_person``, ``_bounds`` (frames touching each :class:`Contact`
        kind); ``outcome`` (name); ``controller``; ``env_type``;
        ``seed``; ``people`` (companion included); ``mean_distance_m`` and
        ``min_distance_m`` (drone to the companion's centre point, m);
        ``time_in_personal_space_s`` (time with that distance below
        ``personal_space_m``, s). Flown over a safety filter (``ep.braking``):
        ``braked_frames`` (frames whose command it raised) and ``braking_sum`` (the raises
        summed, m/s² · frames).
    """
    if personal_space_m is None:
        personal_space_m = MetricParams().d_c
    T = ep.frames
    dist = np.linalg.norm(ep.drone_pos - ep.companion_centre, axis=1)
    contact = np.asarray(ep.contact).astype(np.int64)
    kinds = [k for k in Contact if k.value != 0]
    nan = float("nan")
    return {
        "frames": int(T),
        "duration_s": float(T * ep.dt),
        "mean_metric": float(np.mean(ep.metric)) if T else nan,
        "contacts": int(ep.contacts),
        "contact_frames": int(np.count_nonzero(contact)),
        **{f"contact_frames_{k.name.lower()}": int(np.count_nonzero(contact & k)) for k in kinds},
        "outcome": Outcome(ep.outcome).name,
        "controller": ep.controller,
        "env_type": ep.env.env_type,
        "seed": ep.seed,
        "people": int(ep.people_pos.shape[1]),
        "mean_distance_m": float(dist.mean()) if T else nan,
        "min_distance_m": float(dist.min()) if T else nan,
        "time_in_personal_space_s": float(np.count_nonzero(dist < personal_space_m) * ep.dt),
        **_braking_summary(ep),
    }


def _braking_summary(ep: Episode) -> dict[str, Any]:
    if ep.braking is None:
        return {}
    return {
        "braked_frames": int(np.count_nonzero(ep.braking > 0)),
        "braking_sum": float(np.sum(ep.braking)),
    }
