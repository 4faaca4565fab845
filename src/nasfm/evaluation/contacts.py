"""Where the drone touches things: the contact events of recorded episodes, and their causes.

For every contact onset (a frame where the drone touches something it did not touch in the
frame before) :func:`contact_events` records what was touched and the state that led to it:
the drone's distance and bearing to the companion (bearing 0° = ahead of the companion's
walking direction, 90° = beside, 180° = behind; NaN while it stands), height, speed, and for a
person the closing speed toward that person and whether it was the companion or a bystander.

:func:`coverage` asks whether the demonstrations hold the states that preceded the contacts:
the distance, in standardised feature space, from each pre-contact feature vector to its
nearest training sample, against the same distance for frames far from any contact. A ratio
well above 1 says the policy flew where the expert never went (a coverage problem: DAgger and
noise injection help); near 1 says the states were covered and the policy's error is the
cause (capacity, loss weighting).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ..config import FeatureParams, PeopleParams
from ..sim.episode import Episode
from ..sim.state import CONTACT_KINDS, Contact

__all__ = ["KIND_NAMES", "contact_events", "contact_summary", "coverage"]

_KINDS = CONTACT_KINDS
#: What the drone can touch, by name, in the order the tables give them.
KIND_NAMES: tuple[str, ...] = tuple(name for _, name in _KINDS)


def _onsets(contact: np.ndarray) -> np.ndarray:
    """(n,) frames where a contact begins."""
    c = contact != 0
    prev = np.concatenate([[False], c[:-1]])
    return np.flatnonzero(c & ~prev)


def _bearing(rel: np.ndarray, heading: np.ndarray, min_speed: float) -> np.ndarray:
    """(n,) deg in [0, 180]: angle between ``rel`` and the walking direction; NaN if standing."""
    speed = np.linalg.norm(heading, axis=1)
    rn = np.linalg.norm(rel, axis=1)
    cos = np.einsum("ij,ij->i", rel, heading) / np.maximum(rn * speed, 1e-12)
    out = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return np.where(speed > min_speed, out, np.nan)


def contact_events(
    episodes: Iterable[Episode],
    people: PeopleParams = PeopleParams(),
    centre_height: float = FeatureParams().centre_height,
    min_speed: float = 0.3,
) -> list[dict[str, Any]]:
    """One row per contact onset of every episode.

    Args:
        episodes: recorded episodes.
        people: the people's bodies (radius, height) for telling whom the drone touched.
        centre_height: m, height of a person's centre point.
        min_speed: m/s, below this the companion has no walking direction.

    Returns:
        rows with ``env_name``, ``env_type``, ``controller``, ``frame``, ``kinds`` (what was
        touched, ``+``-joined), ``person`` (``"companion"``, ``"bystander"`` or ``""``),
        ``distance_m`` (drone to the companion's centre point), ``horizontal_m``,
        ``bearing_deg``, ``height_m``, ``speed_ms``, ``closing_ms`` (toward the touched
        person, m/s; NaN for other contacts), ``companion_speed_ms``.
    """
    rows: list[dict[str, Any]] = []
    for ep in episodes:
        t = _onsets(ep.contact)
        if t.size == 0:
            continue
        drone = ep.drone_pos[t]  # (n, 3)
        rel_xy = drone[:, None, :2] - ep.people_pos[t]  # (n, P, 2)
        gap = np.linalg.norm(rel_xy, axis=2) - people.radius  # horizontal gap to each body
        above = drone[:, 2:3] - people.height
        gap = np.where(above <= 0.0, gap, np.hypot(np.maximum(gap, 0.0), above))
        whom = np.argmin(gap, axis=1)  # (n,) nearest person
        idx = np.arange(t.size)
        toward = -rel_xy[idx, whom] / np.maximum(
            np.linalg.norm(rel_xy[idx, whom], axis=1, keepdims=True), 1e-12
        )
        closing = np.einsum("ij,ij->i", ep.drone_vel[t, :2] - ep.people_vel[t, whom], toward)
        centre = np.concatenate([ep.companion_pos[t], np.full((t.size, 1), centre_height)], 1)
        comp_rel = drone[:, :2] - ep.companion_pos[t]
        bearing = _bearing(comp_rel, ep.companion_vel[t], min_speed)
        for i, frame in enumerate(t):
            bits = int(ep.contact[frame])
            kinds = [name for bit, name in _KINDS if bits & bit]
            is_person = bool(bits & Contact.PERSON)
            rows.append(
                {
                    "env_name": ep.env.meta.name,
                    "env_type": ep.env.env_type,
                    "controller": ep.controller,
                    "frame": int(frame),
                    "kinds": "+".join(kinds),
                    "person": ("companion" if whom[i] == 0 else "bystander") if is_person else "",
                    "distance_m": float(np.linalg.norm(drone[i] - centre[i])),
                    "horizontal_m": float(np.linalg.norm(comp_rel[i])),
                    "bearing_deg": float(bearing[i]),
                    "height_m": float(drone[i, 2]),
                    "speed_ms": float(np.linalg.norm(ep.drone_vel[frame])),
                    "closing_ms": float(closing[i]) if is_person else float("nan"),
                    "companion_speed_ms": float(np.linalg.norm(ep.companion_vel[frame])),
                }
            )
    return rows


def contact_summary(rows: Sequence[dict[str, Any]], episodes: int) -> dict[str, Any]:
    """Counts by kind and by whom, and the median state at the onsets.

    Args:
        rows: from :func:`contact_events`.
        episodes: how many episodes the rows come from (for the shares).
    """
    per_episode: dict[str, set[str]] = {}
    for r in rows:
        for k in r["kinds"].split("+"):
            per_episode.setdefault(k, set()).add(r["env_name"])
    out: dict[str, Any] = {
        "episodes": episodes,
        "onsets": len(rows),
        "episodes_with": {k: len(v) for k, v in sorted(per_episode.items())},
        "person_onsets": {
            who: sum(1 for r in rows if r["person"] == who) for who in ("companion", "bystander")
        },
    }
    for key in ("distance_m", "bearing_deg", "height_m", "speed_ms", "closing_ms"):
        vals = np.array([r[key] for r in rows if r["person"]], dtype=float)
        vals = vals[np.isfinite(vals)]
        out[f"person_median_{key}"] = float(np.median(vals)) if vals.size else float("nan")
    return out


def coverage(
    before_contact: np.ndarray, elsewhere: np.ndarray, train: np.ndarray, std: np.ndarray
) -> dict[str, float]:
    """Do the demonstrations hold the states that preceded the contacts?

    Args:
        before_contact: (n, F) feature vectors a moment before each contact onset.
        elsewhere: (m, F) feature vectors of frames far from any contact (the reference).
        train: (N, F) the training samples of the policy's dataset.
        std: (F,) the dataset's standard deviations (distances are in standardised units).

    Returns:
        ``median_before_contact``, ``median_elsewhere`` (nearest-neighbour distances) and
        their ``ratio``.
    """
    if len(train) == 0:
        raise ValueError("coverage: the training set is empty")
    scale = np.where(std > 1e-12, std, 1.0)
    tree = cKDTree(train / scale)

    def median_nn(x: np.ndarray) -> float:
        if len(x) == 0:
            return float("nan")
        d, _ = tree.query(x / scale, k=1)
        return float(np.median(d))

    a, b = median_nn(before_contact), median_nn(elsewhere)
    return {"median_before_contact": a, "median_elsewhere": b, "ratio": a / b if b > 0 else np.nan}
