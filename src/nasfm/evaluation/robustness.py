"""The robustness study: every controller under realistic flight (the report's Table 8.5).

The thesis's policies looked good in its simulator and failed in Gazebo and on the real
AR.Drone (§8.2): slower, oscillating, a wrong height, a constant drift while the person
stood still, no obstacle avoided. :func:`robustness` flies the same controllers in the
same test environments under several :class:`~nasfm.sim.conditions.Conditions` and
:func:`robustness_summary` tabulates, per type, controller and conditions: the mean
metric with its 95 % interval, episodes with contact, time in the personal sphere, mean
distance, the ratio to the same controller under ``ideal`` — and the thesis's real-drone
symptoms as measured quantities (:func:`flight_symptoms`):

=====================  =====  ==========================================================
key                    unit   meaning
=====================  =====  ==========================================================
``height_error_m``     m      mean |z − cruise height| over the episode (the expert's
                              cruise height, :class:`~nasfm.control.expert.ExpertParams`)
``wait_drift_m``       m      the largest horizontal drift of the drone while the
                              companion waits (stands still ≥ ``min_wait_s``): after the
                              first ``settle_s`` of the wait (the drone may still take
                              its place), the largest distance from where it was then;
                              NaN when the companion never waits that long
``min_clearance_m``    m      the smallest distance of the drone to a solid or a wall
                              over the episode (the floor and the ceiling not counted)
=====================  =====  ==========================================================

The drift in the Lab waits mixes what the vehicle does with what the controller means to do:
the expert itself moves aside there for bots and walls (before its rest cost,
:class:`~nasfm.control.expert.ExpertParams` ``w_rest``, it also slid up to 1.9 m round a standing
person, along the ring where the metric is flat). The **hold test** (:func:`hold_specs`)
asks the plain question a user asks of a real drone: the companion walks
:data:`HOLD_WALK_M` in the open, stands :data:`HOLD_WAIT_S` and walks on, nobody else around;
its ``wait_drift_m`` (after :data:`HOLD_SETTLE_S`) is how far the drone wanders while the
person stands.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..config import SimParams
from ..control.expert import ExpertParams
from ..sim.conditions import Conditions
from ..sim.episode import Episode
from ..sim.rollout import Controller, rollout
from ..world.generate import generate
from ..world.geometry import clearance, solids_of
from ..world.spec import Companion, EnvSpec
from .evaluate import episode_rows, summarise

__all__ = [
    "MIN_WAIT_S",
    "SETTLE_S",
    "HOLD_SETTLE_S",
    "HOLD_TYPE",
    "HOLD_WAIT_S",
    "HOLD_WALK_M",
    "SYMPTOM_KEYS",
    "flight_symptoms",
    "hold_specs",
    "robustness",
    "robustness_batched",
    "robustness_summary",
    "wait_spans",
]

#: the per-episode symptom keys (module docstring)
SYMPTOM_KEYS = ("height_error_m", "wait_drift_m", "min_clearance_m")


#: s, a wait shorter than this does not count (:func:`wait_spans`)
MIN_WAIT_S = 3.0
#: s, the start of a wait in which the drone may still move to its place
SETTLE_S = 1.5
#: the hold test: m walked before and after the wait, s of the wait, s to settle into it
HOLD_WALK_M = 3.0
HOLD_WAIT_S = 12.0
HOLD_SETTLE_S = 3.0
#: the ``env_type`` of the hold test's rows (they make rows of their own in a summary)
HOLD_TYPE = "hold"


def hold_specs(indices: Sequence[int], seed: int) -> list[EnvSpec]:
    """The hold test's environments (module notes): open-field ``A`` environments ``indices``
    of ``seed``, the companion walking :data:`HOLD_WALK_M` towards its first goal, standing
    :data:`HOLD_WAIT_S` and walking on as far; no bots."""
    out = []
    for i in indices:
        spec = generate("A", i, seed)
        start = np.asarray(spec.companion.position, dtype=np.float64)
        heading = np.asarray(spec.companion.goals[0], dtype=np.float64) - start
        heading /= max(float(np.linalg.norm(heading)), 1e-9)
        stop, end = start + HOLD_WALK_M * heading, start + 2 * HOLD_WALK_M * heading
        companion = Companion(position=tuple(start), goals=[tuple(stop), tuple(end)],
                              wait=[HOLD_WAIT_S, 0.0], speed=spec.companion.speed)  # fmt: skip
        walk = 2 * HOLD_WALK_M / spec.companion.speed
        out.append(spec.model_copy(update={"companion": companion, "bots": [],
                                           "time_limit": 2.0 * walk + HOLD_WAIT_S}))  # fmt: skip
    return out


def wait_spans(speed: np.ndarray, dt: float, still: float = 0.05, min_wait_s: float = MIN_WAIT_S):
    """The frame spans ``[start, end)`` where the companion stands still long enough.

    Args:
        speed: (T,) m/s, the companion's speed per frame.
        dt: frame period, s.
        still: slower than this counts as standing, m/s.
        min_wait_s: a span shorter than this is not a wait, s.
    """
    standing = np.concatenate([[False], speed < still, [False]])
    edges = np.flatnonzero(np.diff(standing.astype(np.int8)))
    starts, ends = edges[0::2], edges[1::2]
    keep = (ends - starts) * dt >= min_wait_s
    return list(zip(starts[keep].tolist(), ends[keep].tolist(), strict=True))


def flight_symptoms(
    episodes: Sequence[Episode],
    cruise_height: float = ExpertParams().cruise_height,
    settle_s: float = SETTLE_S,
) -> list[dict[str, float]]:
    """The real-drone symptoms of each episode (module docstring)."""
    if not episodes:
        return []
    T = max(len(ep.drone_pos) for ep in episodes)
    pts = np.stack([np.pad(ep.drone_pos, ((0, T - len(ep.drone_pos)), (0, 0)), mode="edge")
                    for ep in episodes])  # fmt: skip
    clear = clearance(solids_of([ep.env for ep in episodes]), pts, vertical=False)
    out = []
    for b, ep in enumerate(episodes):
        n = len(ep.drone_pos)
        settle = round(settle_s / ep.dt)
        xy = ep.drone_pos[:, :2]
        drift = [
            float(np.linalg.norm(xy[s + settle : e] - xy[s + settle], axis=1).max())
            for s, e in wait_spans(np.linalg.norm(ep.companion_vel, axis=1), ep.dt)
            if e - s > settle
        ]
        out.append(
            {
                "height_error_m": float(np.abs(ep.drone_pos[:, 2] - cruise_height).mean()),
                "wait_drift_m": max(drift) if drift else float("nan"),
                "min_clearance_m": float(np.min(clear[b, :n])),
            }
        )
    return out


def robustness(
    specs: Sequence[EnvSpec],
    controllers: Mapping[str, Callable[[], Controller]],
    conditions: Mapping[str, Conditions],
    params: SimParams = SimParams(),
    on_done: Callable[[str, str], None] | None = None,
    settle_s: float = SETTLE_S,
) -> list[dict[str, Any]]:
    """Fly every controller in every environment under every named conditions (``settle_s``:
    the start of each wait the drift leaves out, :func:`flight_symptoms`).

    Returns:
        One row per episode (:func:`~nasfm.evaluation.evaluate.episode_rows`, the
        symptoms of :func:`flight_symptoms`, and ``conditions``: the name).
    """
    rows: list[dict[str, Any]] = []
    for label, cond in conditions.items():
        for name, factory in controllers.items():
            (flown,) = robustness_batched([specs], name, factory, label, cond, [settle_s], params)
            rows += flown
            if on_done is not None:
                on_done(label, name)
    return rows


def robustness_batched(
    groups: Sequence[Sequence[EnvSpec]],
    name: str,
    factory: Callable[[], Controller],
    label: str,
    conditions: Conditions,
    settle_s: Sequence[float],
    params: SimParams = SimParams(),
) -> list[list[dict[str, Any]]]:
    """:func:`robustness`'s rows of one controller under one conditions for several groups of
    environments, every group's environments flown in one batched rollout (an episode is the
    same flown in any batch: padding is masked, every noise draw is the environment's own,
    every plan its row's), then split back: per group its rows (scored over the group's
    episodes alone, as flown apart: a score over several episodes pads them), the symptoms with
    the group's own ``settle_s``."""
    flat = [spec for group in groups for spec in group]
    episodes = rollout(flat, factory, params=params, conditions=conditions) if flat else []
    out, start = [], 0
    for group, settle in zip(groups, settle_s, strict=True):
        mine = episodes[start : start + len(group)]
        rows, symptoms = episode_rows(mine, name), flight_symptoms(mine, settle_s=settle)
        out.append([r | sym | {"conditions": label} for r, sym in zip(rows, symptoms, strict=True)])
        start += len(group)
    return out


def robustness_summary(rows: Sequence[dict[str, Any]], baseline: str = "ideal") -> list[dict]:
    """Per (type, controller, conditions): :func:`summarise`'s figures, the symptoms' means
    (the drift: the largest over episodes) and ``ratio_to_ideal`` — the mean metric over
    the same controller's under ``baseline`` (NaN where that is missing or zero).
    """
    out = []
    labels = list(dict.fromkeys(r["conditions"] for r in rows))
    for label in labels:
        mine = [r for r in rows if r["conditions"] == label]
        for s in summarise(mine):
            key = (s["env_type"], s["controller"])
            group = [r for r in mine if (r["env_type"], r["controller"]) == key]
            drift = np.array([r["wait_drift_m"] for r in group], dtype=np.float64)
            drift = drift[~np.isnan(drift)]
            s = s | {
                "conditions": label,
                "height_error_m": float(np.mean([r["height_error_m"] for r in group])),
                "wait_drift_m": float(drift.max()) if drift.size else float("nan"),
                "min_clearance_m": float(np.min([r["min_clearance_m"] for r in group])),
            }
            out.append(s)
    ideal = {(s["env_type"], s["controller"]): s["mean_metric"]
             for s in out if s["conditions"] == baseline}  # fmt: skip
    for s in out:
        ref = ideal.get((s["env_type"], s["controller"]))
        s["ratio_to_ideal"] = s["mean_metric"] / ref if ref else float("nan")
    return out
