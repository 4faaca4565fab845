"""The Collision type: a free circle inside a dense column field, every direction blocked."""

from __future__ import annotations

import math

import numpy as np

from ..spec import (
    Trunk,
)
from .layout import COMPANION_SPEED, Layout, _Retry, _unit, _xy

_FIELD_OUTER = 13.0
_FIELD_GAP = 0.3  # least gap between two columns of the field, m
_FIELD_SHADE_MARGIN = 2e-3  # rad, overlap of neighbouring shades (see _uncovered)


def _first_hits(directions: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Distance along each ray from the origin to the first circle it meets (inf: none).

    Args:
        directions: (k, 2) unit vectors. centers: (m, 2) m. radii: (m,) m.

    Returns:
        (k,) m. The origin must lie outside every circle.
    """
    if len(radii) == 0:
        return np.full(len(directions), np.inf)
    along = directions @ centers.T  # (k, m)
    off2 = (centers**2).sum(axis=1)[None, :] - along**2
    inside = radii[None, :] ** 2 - off2
    hit = (inside >= 0.0) & (along > 0.0)
    dist = np.where(hit, along - np.sqrt(np.where(hit, inside, 0.0)), np.inf)
    return dist.min(axis=1)


def _uncovered(centers: np.ndarray, radii: np.ndarray) -> list[tuple[float, float]]:
    """Directions from the origin that no circle shades, as angle intervals (rad, in [0, 2π)).

    Each circle shades the directions within ``asin(r / |c|)`` of its centre's,
    less ``_FIELD_SHADE_MARGIN`` so that rounding in the files cannot open a slit.
    """
    if len(radii) == 0:
        return [(0.0, 2 * math.pi)]
    dist = np.linalg.norm(centers, axis=1)
    mid = np.mod(np.arctan2(centers[:, 1], centers[:, 0]), 2 * math.pi)
    half = np.arcsin(np.clip(radii / dist, 0.0, 1.0)) - _FIELD_SHADE_MARGIN
    keep = half > 0
    starts = np.mod(mid[keep] - half[keep], 2 * math.pi)
    ends = starts + 2 * half[keep]
    order = np.argsort(starts)
    reach = max(0.0, float((ends - 2 * math.pi).max()))  # what wraps past 2π covers from 0
    gaps = []
    for s, e in zip(starts[order], ends[order], strict=True):
        if s > reach:
            gaps.append((reach, float(s)))
        reach = max(reach, float(e))
    if reach < 2 * math.pi:
        gaps.append((reach, 2 * math.pi))
    return gaps


def gen_collision(rng: np.random.Generator) -> Layout:
    """Collision: the drone at the centre of a free disc, flying straight into a column field.

    Free radius 2–4 m (to the nearest column surface); beyond it, out to 13 m,
    columns of radius 0.2–0.6 m and height 3–6 m at 0.25–0.4 per m², 0.3 m apart or
    more, then more columns in every direction from the centre that none shades,
    so that every horizontal ray from the centre meets a column. The drone flies a
    random horizontal direction at 0.2–1.5 m/s, at 0.8–2.5 m height (below every column top), and
    the episode ends on contact; time limit: time to the first column + 20 s. The
    companion walks away from the field, 40 m from it, toward a goal it cannot
    reach in that time.
    """
    free = rng.uniform(2.0, 4.0)
    centers, radii = _column_field(rng, free)
    n = len(radii)

    heading = rng.uniform(-math.pi, math.pi)
    direction = _unit(heading)
    hit = _first_hits(direction[None], centers[:n], radii[:n])[0]
    speed = rng.uniform(0.2, 1.5)
    height = rng.uniform(0.8, 2.5)
    time_limit = hit / speed + 20.0
    trunks = [
        Trunk(center=_xy(c), radius=r, height=rng.uniform(3.0, 6.0))
        for c, r in zip(centers[:n], radii[:n], strict=True)
    ]
    away = _unit(rng.uniform(-math.pi, math.pi))
    start = (_FIELD_OUTER + 40.0) * away
    goal = start + (1.5 * COMPANION_SPEED * math.ceil(time_limit) + 20.0) * away
    return Layout(
        companion=_xy(start),
        goals=[_xy(goal)],
        drone=(0.0, 0.0, height),
        drone_velocity=(speed * direction[0], speed * direction[1], 0.0),
        trunks=trunks,
        time_limit=time_limit,
        end_on_contact=True,
        passages=False,
    )


class _Field:
    """Columns placed so far (preallocated arrays), outside a free disc, a gap apart."""

    def __init__(self, free: float, cap: int) -> None:
        self.free = free
        self.centers, self.radii, self.n = np.empty((cap, 2)), np.empty(cap), 0

    def fits(self, c: np.ndarray, r: float) -> bool:
        if math.hypot(c[0], c[1]) - r < self.free - 1e-9:
            return False
        if self.n == 0:
            return True
        gaps = np.hypot(*(self.centers[: self.n] - c).T) - self.radii[: self.n] - r
        return bool(gaps.min() >= _FIELD_GAP)

    def add(self, c: np.ndarray, r: float) -> None:
        self.centers[self.n], self.radii[self.n] = c, r
        self.n += 1


def _column_field(rng: np.random.Generator, free: float) -> tuple[np.ndarray, np.ndarray]:
    """Columns around a free disc of radius ``free`` that every ray from the centre meets.

    Returns:
        (centres (n, 2) m, radii (n,) m).
    """
    area = math.pi * (_FIELD_OUTER**2 - free**2)
    n_target = int(rng.uniform(0.25, 0.4) * area)
    field = _Field(free, 4 * n_target + 600)  # every column the loops below can add
    r = rng.uniform(0.2, 0.6)  # one column on the edge of the free disc: its radius is exact
    field.add((free + r) * _unit(rng.uniform(-math.pi, math.pi)), r)
    for _ in range(4 * n_target):
        if field.n >= n_target:
            break
        r = rng.uniform(0.2, 0.6)
        rho = math.sqrt(rng.uniform((free + r) ** 2, _FIELD_OUTER**2))
        c = rho * _unit(rng.uniform(-math.pi, math.pi))
        if field.fits(c, r):
            field.add(c, r)
    _plug_gaps(rng, field)
    return field.centers[: field.n], field.radii[: field.n]


def _plug_gaps(rng: np.random.Generator, field: _Field) -> None:
    """Add columns where a ray from the centre would pass the field (raises _Retry if stuck)."""
    free = field.free
    for _ in range(500):
        gaps = _uncovered(field.centers[: field.n], field.radii[: field.n])
        if not gaps:
            return
        # plug the widest gap with a column near enough to shade all of it, if one fits
        lo, hi = max(gaps, key=lambda g: g[1] - g[0])
        direction = _unit((lo + hi) / 2)
        r = rng.uniform(0.2, 0.6)
        shade = math.asin(min(1.0, r / (free + r)))  # widest angle a column of radius r shades
        half = min((hi - lo) / 2 + _FIELD_SHADE_MARGIN, shade)
        far = min(r / math.sin(half), _FIELD_OUTER - 2.0)
        for _try in range(30):
            c = rng.uniform(free + r, max(far, free + r)) * direction
            if field.fits(c, r):
                break
        field.add(c, r)  # where it fits, else (rarely) touching a neighbour
    raise _Retry


#: One generator per type: ``rng -> Layout`` in the local frame (dispatch table, SPEC §3).
