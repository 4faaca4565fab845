"""The standard social-navigation metrics of an episode (SPEC §14), from its recorded arrays.

The figures SocNavBench, HuNavSim, CrowdNav and the guidelines of Francis et al.
(2023) report, beside the thesis's proxemic score. Every distance is from the
drone to a person's centre point (ground position, 1.2 m up: the point the
proxemic metric uses), in metres; times in seconds. Per episode:

=========================  ======  ==========================================================
key                        unit    meaning
=========================  ======  ==========================================================
``success``                –       1 if the companion reached its last goal, the drone touched
                                   nothing in any frame, and it ended within the social zone
                                   (< ``social_m``) of the companion; else 0
``contacts_<kind>``        –       contact onsets per :class:`~nasfm.sim.state.Contact` kind:
                                   ``person``, ``obstacle``, ``floor``, ``bounds``
``min/mean_companion_m``   m       distance to the companion, minimum / mean over frames
``min/mean_bystander_m``   m       distance to the nearest bystander (bot), minimum / mean
                                   over frames; NaN without bystanders
``frac_intimate``          –       share of frames with the companion closer than
                                   ``intimate_m`` (0.45 m)
``frac_personal``          –       … within [``intimate_m``, ``personal_m``) (0.45–1.2 m)
``frac_social``            –       … within [``personal_m``, ``social_m``) (1.2–3.6 m)
``bystander_frac_intimate``  –     share of frames with the nearest bystander < 0.45 m
``bystander_frac_personal``  –     share of frames with the nearest bystander in 0.45–1.2 m
``path_length_m``          m       length of the drone's path
``mean_jerk_m_s3``         m/s³    mean norm of the change of the commanded acceleration per s
``min_ttc_s``              s       minimum time to collision with any person (see below),
                                   capped at ``ttc_horizon_s`` (the cap: never on a course
                                   to touch anyone within that time)
=========================  ======  ==========================================================

Time to collision, per frame and person: the drone and the person keep their
velocities (horizontal plane); the time until their horizontal distance falls
to ``drone_radius + person_radius`` (0 if already that close). Counted only
while the drone is below the top of a person (``person height + drone radius``).

Everything is computed for a whole list of episodes at once, padded to the
longest one (frames) and the most people.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from pydantic import Field

from ..config import FeatureParams, Frozen, PeopleParams, SimParams
from ..sim.episode import Episode
from ..sim.state import Contact, Outcome

__all__ = ["SOCIAL_KEYS", "SocialParams", "social_metrics"]


class SocialParams(Frozen):
    """Radii and horizons of the social-navigation metrics.

    The bodies (the drone's contact radius, the people's cylinders) and the centre height come
    from :class:`~nasfm.config.SimParams`, :class:`~nasfm.config.PeopleParams` and
    :class:`~nasfm.config.FeatureParams`.
    """

    intimate_m: float = Field(0.45, gt=0, description="outer radius of the intimate zone, m")
    personal_m: float = Field(1.2, gt=0, description="outer radius of the personal zone, m")
    social_m: float = Field(3.6, gt=0, description="outer radius of the social zone, m")
    ttc_horizon_s: float = Field(10.0, gt=0, description="time-to-collision cap, s")


_SIM = SimParams()  # the drone's contact radius
_PEOPLE = PeopleParams()  # the people's bodies

#: The per-episode keys of :func:`social_metrics`, in table order.
SOCIAL_KEYS: tuple[str, ...] = (
    "success",
    *(f"contacts_{k.name.lower()}" for k in Contact if k.value),
    "min_companion_m",
    "mean_companion_m",
    "min_bystander_m",
    "mean_bystander_m",
    "frac_intimate",
    "frac_personal",
    "frac_social",
    "bystander_frac_intimate",
    "bystander_frac_personal",
    "path_length_m",
    "mean_jerk_m_s3",
    "min_ttc_s",
)


def _pad(arrays: Sequence[np.ndarray], shape: tuple[int, ...], fill: float) -> np.ndarray:
    out = np.full((len(arrays), *shape), fill, dtype=np.float64)
    for e, a in enumerate(arrays):  # one copy per episode: padding, not per-frame work
        out[(e, *(slice(0, n) for n in a.shape))] = a
    return out


def _time_to_collision(rel: np.ndarray, vel: np.ndarray, radius: float) -> np.ndarray:
    """Time until ``|rel + vel t| = radius`` (0 if already inside, inf if never), any shape."""
    a = np.einsum("...i,...i->...", vel, vel)
    b = 2.0 * np.einsum("...i,...i->...", rel, vel)
    c = np.einsum("...i,...i->...", rel, rel) - radius * radius
    disc = b * b - 4.0 * a * c
    closing = (b < 0.0) & (disc >= 0.0) & (a > 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(np.where(closing, disc, 0.0))) / (2.0 * np.where(closing, a, 1.0))
    t = np.where(closing, t, np.inf)
    return np.where(c <= 0.0, 0.0, t)


def _share(mask: np.ndarray, valid: np.ndarray, frames: np.ndarray) -> np.ndarray:
    return np.count_nonzero(mask & valid, axis=1) / np.maximum(frames, 1)


def social_metrics(
    episodes: Sequence[Episode], params: SocialParams = SocialParams()
) -> list[dict[str, Any]]:
    """The metrics of the module docstring, one dict per episode (plain Python values)."""
    if not episodes:
        return []
    E = len(episodes)
    frames = np.array([ep.frames for ep in episodes])
    T, P = int(frames.max()), max(ep.people_pos.shape[1] for ep in episodes)
    valid = np.arange(T)[None, :] < frames[:, None]  # (E, T)
    drone = _pad([ep.drone_pos for ep in episodes], (T, 3), np.nan)
    dvel = _pad([ep.drone_vel for ep in episodes], (T, 3), np.nan)
    acc = _pad([ep.drone_acc for ep in episodes], (T, 3), np.nan)
    ppos = _pad([ep.people_pos for ep in episodes], (T, P, 2), np.nan)  # (E, T, P, 2)
    pvel = _pad([ep.people_vel for ep in episodes], (T, P, 2), np.nan)
    contact = _pad([ep.contact.astype(np.float64) for ep in episodes], (T,), 0.0).astype(np.int64)

    centre = np.concatenate([ppos, np.full((E, T, P, 1), FeatureParams().centre_height)], axis=3)
    dist = np.linalg.norm(drone[:, :, None, :] - centre, axis=3)  # (E, T, P), NaN where padded
    comp = dist[:, :, 0]
    bys = np.where(np.isnan(dist[:, :, 1:]), np.inf, dist[:, :, 1:]).min(axis=2, initial=np.inf)
    bys = np.where(np.isfinite(bys), bys, np.nan)  # (E, T) nearest bystander
    has_bys = ~np.isnan(bys).all(axis=1)
    with np.errstate(invalid="ignore"):
        zone_c = [
            comp < params.intimate_m,
            (comp >= params.intimate_m) & (comp < params.personal_m),
            (comp >= params.personal_m) & (comp < params.social_m),
        ]
        zone_b = [bys < params.intimate_m, (bys >= params.intimate_m) & (bys < params.personal_m)]

    path, mean_jerk = _path_and_jerk(episodes, drone, acc, valid, frames)
    min_ttc = _min_ttc(drone, dvel, ppos, pvel, params)

    kinds = {k.name.lower(): k.value for k in Contact if k.value}
    onsets = {}
    for name, bit in kinds.items():  # four kinds, each over the whole batch
        touch = (contact & bit) != 0
        onsets[name] = np.count_nonzero(touch[:, 1:] & ~touch[:, :-1], axis=1) + touch[:, 0]
    outcome = np.array([int(ep.outcome) for ep in episodes])
    last = comp[np.arange(E), np.maximum(frames - 1, 0)]
    success = (outcome == Outcome.REACHED) & ~(contact != 0).any(axis=1)
    success &= last < params.social_m

    nan = np.full(E, np.nan)
    bys0 = np.where(has_bys[:, None], bys, 0.0)  # rows without bystanders: no all-NaN slices
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # episodes of zero frames give NaN
        cols: dict[str, np.ndarray] = {
            "success": success.astype(np.int64),
            **{f"contacts_{n}": v for n, v in onsets.items()},
            "min_companion_m": np.nanmin(comp, axis=1),
            "mean_companion_m": np.nanmean(comp, axis=1),
            "min_bystander_m": np.where(has_bys, np.nanmin(bys0, axis=1), nan),
            "mean_bystander_m": np.where(has_bys, np.nanmean(bys0, axis=1), nan),
            "frac_intimate": _share(zone_c[0], valid, frames),
            "frac_personal": _share(zone_c[1], valid, frames),
            "frac_social": _share(zone_c[2], valid, frames),
            "bystander_frac_intimate": np.where(has_bys, _share(zone_b[0], valid, frames), nan),
            "bystander_frac_personal": np.where(has_bys, _share(zone_b[1], valid, frames), nan),
            "path_length_m": path,
            "mean_jerk_m_s3": mean_jerk,
            "min_ttc_s": min_ttc,
        }
    return [
        {k: (int(v[e]) if v.dtype.kind in "iub" else float(v[e])) for k, v in cols.items()}
        for e in range(E)
    ]


def _path_and_jerk(episodes, drone, acc, valid, frames):
    """Per episode: the path length, m, and the mean jerk, m/s³ (padded frames left out)."""
    T = drone.shape[1]
    step = np.linalg.norm(np.diff(drone, axis=1), axis=2)  # (E, T-1), NaN past the end
    path = np.nansum(step, axis=1)
    # the last frame's acceleration is 0 by convention (nothing was commanded): left out
    dt = np.array([ep.dt for ep in episodes])[:, None]  # (E, 1) s
    jerk = np.linalg.norm(np.diff(acc, axis=1), axis=2) / dt  # (E, T-1)
    jerk_ok = valid[:, 1:] & (np.arange(1, T)[None, :] < frames[:, None] - 1)
    mean_jerk = np.where(jerk_ok, np.nan_to_num(jerk), 0.0).sum(1) / np.maximum(jerk_ok.sum(1), 1)
    return path, mean_jerk


def _min_ttc(drone, dvel, ppos, pvel, params: SocialParams) -> np.ndarray:
    """Per episode: the least time to collision with any person, s, capped at the horizon."""
    rel = drone[:, :, None, :2] - ppos  # (E, T, P, 2)
    ttc = _time_to_collision(
        rel, dvel[:, :, None, :2] - pvel, _SIM.collision_radius + _PEOPLE.radius
    )
    low = drone[:, :, 2] < _PEOPLE.height + _SIM.collision_radius  # (E, T)
    ttc = np.where(low[:, :, None] & ~np.isnan(ttc), ttc, np.inf)
    return np.minimum(ttc.min(axis=(1, 2)), params.ttc_horizon_s)
