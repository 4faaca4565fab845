"""The proxemic performance metric (SPEC §8; thesis 5.3, eq. 5.8-5.9) and its ASFM variant (3.4.6).

Three concentric balls around the companion's centre point ``p_h`` (SPEC §5: ground position plus
chest height) split space into zones (eq. 5.8)::

    C = {x : |x - p_h| < d_C}              personal space, must not be entered
    B = {x : |x - p_h| < d_B} \\ C          where the drone should be
    A = {x : |x - p_h| < d_A} \\ (B u C)    social space, allowed but worse

The drone is a ball ``R`` of radius ``d_R`` around its position ``p_R``. The score of one frame is
(eq. 5.9)::

    rho = vol(R n B) / vol(R) + vol(R n A) / (2 vol(R))   in [0, 1]

so it is 1 when the whole drone is in B, 0.5 when it is wholly in A, and 0 when it is far away or
wholly inside C. Since the zones are differences of balls concentric with each other, every term is
a difference of ball-ball intersection volumes, computed here in closed form
(:func:`ball_intersection_volume`). The anisotropic zones of the original ASFM metric (thesis eq.
3.32-3.33) have no closed form and are integrated numerically (:func:`asfm_score`).

All lengths are metres, world frame, z up (SPEC §1). Geometry is float64 (DESIGN.md).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit
from pydantic import Field, model_validator

from ..config import Frozen

__all__ = [
    "AsfmMetricParams",
    "MetricParams",
    "asfm_score",
    "ball_intersection_volume",
    "ball_volume",
    "episode_score",
    "lens_volume",
    "proxemic_at",
    "proxemic_score",
]


def ball_volume(r: np.ndarray | float) -> np.ndarray:
    """Volume of a ball, ``4/3 pi r^3``.

    Args:
        r: (...) m, radius (any shape).

    Returns:
        (...) m^3, float64.
    """
    r = np.asarray(r, dtype=np.float64)
    return (4.0 / 3.0) * np.pi * r**3


def ball_intersection_volume(
    d: np.ndarray | float, r1: np.ndarray | float, r2: np.ndarray | float
) -> np.ndarray:
    """Volume of the intersection of two balls, in closed form.

    Three cases, element-wise:

    * disjoint or externally tangent (``d >= r1 + r2``): 0;
    * one ball inside the other (``d <= |r1 - r2|``): the volume of the smaller ball;
    * partial overlap: the lens, i.e. the sum of the two spherical caps cut by the radical plane,

      ``V = pi (r1 + r2 - d)^2 (d^2 + 2 d (r1 + r2) - 3 (r1 - r2)^2) / (12 d)``

      (expand the cap volumes ``pi h^2 (3 r - h) / 3`` with ``h1 = (r2 - r1 + d)(r2 + r1 - d) /
      (2 d)`` and the symmetric ``h2``; e.g. Weisstein, "Sphere-Sphere Intersection", MathWorld).

    Args:
        d: (...) m, distance between the centres, >= 0.
        r1: (...) m, radius of the first ball, >= 0.
        r2: (...) m, radius of the second ball, >= 0.
            The three arguments broadcast against each other.

    Returns:
        (...) m^3, float64, in ``[0, vol(smaller ball)]``.

    Raises:
        ValueError: if a distance or a radius is negative or not finite.
    """
    d, r1, r2 = np.broadcast_arrays(
        np.asarray(d, dtype=np.float64),
        np.asarray(r1, dtype=np.float64),
        np.asarray(r2, dtype=np.float64),
    )
    for name, a in (("d", d), ("r1", r1), ("r2", r2)):
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"{name} must be finite and >= 0 (distances and radii in metres)")

    r_small = np.minimum(r1, r2)
    disjoint = d >= r1 + r2
    contained = d <= np.abs(r1 - r2)
    lens = ~(disjoint | contained)  # here d > |r1 - r2| >= 0, so d > 0

    d_safe = np.where(lens, d, 1.0)
    s = r1 + r2 - d_safe
    v_lens = np.pi * s**2 * (d_safe**2 + 2.0 * d_safe * (r1 + r2) - 3.0 * (r1 - r2) ** 2)
    v_lens = v_lens / (12.0 * d_safe)
    v_small = ball_volume(r_small)
    # Round-off can push the lens a hair outside its bounds next to the tangent cases.
    v_lens = np.clip(v_lens, 0.0, v_small)
    return np.where(disjoint, 0.0, np.where(contained, v_small, v_lens))


class MetricParams(Frozen):
    """Radii of the proxemic zones and of the drone (SPEC §8; thesis 5.3, fitted to the experts)."""

    d_c: float = Field(0.81, gt=0, description="radius of C, personal space (2 % quantile), m")
    d_b: float = Field(1.6, gt=0, description="outer radius of B (80 % quantile), m")
    d_a: float = Field(3.1, gt=0, description="outer radius of A (d_b + 1.5, ~90 % quantile), m")
    d_r: float = Field(0.35, gt=0, description="radius of the drone's ball R, m")

    @model_validator(mode="after")
    def _check_order(self) -> MetricParams:
        if not self.d_c < self.d_b < self.d_a:
            raise ValueError(
                "the zone radii must satisfy d_c < d_b < d_a (personal space inside B inside A), "
                f"got d_c = {self.d_c}, d_b = {self.d_b}, d_a = {self.d_a} m; "
                "defaults are 0.81 < 1.6 < 3.1"
            )
        return self

    @property
    def drone_volume(self) -> float:
        """vol(R), m^3."""
        return float(ball_volume(self.d_r))


def _check_points(name: str, a: np.ndarray, last: tuple[int, ...] = (3,)) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim < 1 or a.shape[-1] not in last:
        raise ValueError(f"{name} must have shape (..., {'|'.join(map(str, last))}), got {a.shape}")
    return a


def proxemic_score(
    companion_centre: np.ndarray,
    drone_position: np.ndarray,
    params: MetricParams | None = None,
) -> np.ndarray:
    """Proxemic score of each frame, exact (SPEC §8; thesis eq. 5.9).

    With ``I(r) = vol(R n ball(p_h, r))`` = ``ball_intersection_volume(|p_R - p_h|, r, d_R)``::

        rho = (I(d_B) - I(d_C)) / vol(R) + (I(d_A) - I(d_B)) / (2 vol(R))

    Args:
        companion_centre: (..., 3) m, world frame, the companion's centre point ``p_h``.
        drone_position: (..., 3) m, world frame, the drone's centre ``p_R``. Broadcasts against
            ``companion_centre``.
        params: zone radii; defaults to :class:`MetricParams()`.

    Returns:
        (...) float64 in [0, 1], the broadcast batch shape.
    """
    p = params if params is not None else MetricParams()
    c = _check_points("companion_centre", companion_centre)
    x = _check_points("drone_position", drone_position)
    dist = np.linalg.norm(x - c, axis=-1)

    i_c = ball_intersection_volume(dist, p.d_c, p.d_r)
    i_b = ball_intersection_volume(dist, p.d_b, p.d_r)
    i_a = ball_intersection_volume(dist, p.d_a, p.d_r)
    v_r = ball_volume(p.d_r)
    rho = (i_b - i_c) / v_r + (i_a - i_b) / (2.0 * v_r)
    return np.clip(rho, 0.0, 1.0)


@njit(cache=True, error_model="numpy")
def lens_volume(d: float, r1: float, r2: float) -> float:
    """:func:`ball_intersection_volume` of one pair, for numba kernels (no checks: ``d``,
    ``r1``, ``r2`` >= 0)."""
    small = min(r1, r2)
    if d >= r1 + r2:
        return 0.0
    v_small = (4.0 / 3.0) * np.pi * small**3
    if d <= abs(r1 - r2):
        return v_small
    s = r1 + r2 - d
    v = np.pi * s * s * (d * d + 2.0 * d * (r1 + r2) - 3.0 * (r1 - r2) ** 2) / (12.0 * d)
    return min(max(v, 0.0), v_small)


@njit(cache=True, error_model="numpy")
def proxemic_at(dist: float, d_c: float, d_b: float, d_a: float, d_r: float) -> float:
    """:func:`proxemic_score` of one frame from the drone's distance to ``p_h``, for numba
    kernels (the expert scores every sampled point with it)."""
    v_r = (4.0 / 3.0) * np.pi * d_r**3
    i_c = lens_volume(dist, d_c, d_r)
    i_b = lens_volume(dist, d_b, d_r)
    i_a = lens_volume(dist, d_a, d_r)
    rho = (i_b - i_c) / v_r + (i_a - i_b) / (2.0 * v_r)
    return min(max(rho, 0.0), 1.0)


def episode_score(metric_per_frame: np.ndarray) -> float:
    """Score of an episode: the mean of its per-frame scores (SPEC §8).

    Args:
        metric_per_frame: (T,) per-frame scores in [0, 1].

    Returns:
        The mean over the T frames.

    Raises:
        ValueError: for an empty episode.
    """
    m = np.asarray(metric_per_frame, dtype=np.float64)
    if m.size == 0:
        raise ValueError("episode_score needs at least one frame")
    return float(m.mean())


# --------------------------------------------------------------------------------------------
# ASFM variant (thesis 3.4.6)


class AsfmMetricParams(Frozen):
    """Anisotropic zones of the original ASFM metric (thesis 3.4.6, eq. 3.26-3.27, 3.32).

    ``lam`` and ``xi`` default to the human's values of thesis Fig. 3.2 (top row). With ``h`` the
    body height (1.8 m, SPEC §2) the personal space C reaches 1.22 m at the sides (Hall's personal
    distance) and 0.47 m behind (Hall's intimate distance).
    """

    lam: float = Field(0.25, ge=0, le=1, description="lambda: weight behind the person (1 = none)")
    xi: float = Field(0.25, ge=0, description="xi: extra reach in front, multiplies omega, m")
    h: float = Field(1.8, gt=0, description="h: height of the pedestrian, m")
    b_factor: float = Field(3.0, gt=1, description="B reaches b_factor * psi (3 in eq. 3.32)")
    d_a: float = Field(3.0, gt=0, description="radius of A, Hall's social distance, m")
    d_r: float = Field(0.35, gt=0, description="radius of the drone's ball R, m")
    n_grid: int = Field(24, ge=4, le=128, description="quadrature cells per axis across R")

    def psi(self, cos_phi: np.ndarray, cos_theta: np.ndarray) -> np.ndarray:
        """Anisotropic factor ``psi = omega cos(theta) (h + xi omega)`` (eq. 3.26-3.27).

        Args:
            cos_phi: (...) cosine of the angle between the person's heading and the direction
                from the person to the point (eq. 3.28).
            cos_theta: (...) cosine of the elevation of that direction above the horizontal.

        Returns:
            (...) m, the radius of C in that direction.
        """
        omega = self.lam + (1.0 - self.lam) * 0.5 * (1.0 + cos_phi)
        return omega * cos_theta * (self.h + self.xi * omega)


@lru_cache(maxsize=8)
def _unit_ball_nodes(n: int) -> np.ndarray:
    """(m, 3) centres of the cells of an n^3 grid on [-1, 1]^3 that lie in the unit ball."""
    t = (np.arange(n, dtype=np.float64) + 0.5) * (2.0 / n) - 1.0
    g = np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)
    nodes = g[np.einsum("ij,ij->i", g, g) <= 1.0]
    nodes.setflags(write=False)
    return nodes


def _unit_heading(heading: np.ndarray) -> np.ndarray:
    """(..., 2|3) -> (..., 3) unit vectors; a zero heading stays zero (no preferred direction)."""
    e = heading
    if e.shape[-1] == 2:
        e = np.concatenate([e, np.zeros(e.shape[:-1] + (1,))], axis=-1)
    n = np.linalg.norm(e, axis=-1, keepdims=True)
    return np.divide(e, n, out=np.zeros_like(e), where=n > 0)


def _zone_radius(
    u: np.ndarray, e: np.ndarray, ap: AsfmMetricParams
) -> tuple[np.ndarray, np.ndarray]:
    """Distance and psi for offsets ``u`` (..., 3) from a person heading ``e`` (..., 3)."""
    dist = np.linalg.norm(u, axis=-1)
    safe = np.where(dist > 0, dist, 1.0)
    cos_phi = np.where(dist > 0, np.einsum("...k,...k->...", u, e) / safe, 0.0)
    cos_theta = np.where(dist > 0, np.linalg.norm(u[..., :2], axis=-1) / safe, 1.0)
    return dist, ap.psi(cos_phi, cos_theta)


def asfm_score(
    companion_centre: np.ndarray,
    drone_position: np.ndarray,
    companion_heading: np.ndarray,
    params: AsfmMetricParams | None = None,
    others_centre: np.ndarray | None = None,
    others_heading: np.ndarray | None = None,
) -> np.ndarray:
    """The anisotropic ASFM metric (thesis 3.4.6, eq. 3.32-3.33), by numerical quadrature.

    For a point x let ``u = x - p_i`` (``p_i`` the companion's centre), ``cos(phi) = u.e / |u|``
    with ``e`` the companion's heading (eq. 3.28, ``-n_Rj . e_pj``), ``theta`` the elevation of u
    above the horizontal, ``omega = lam + (1 - lam)(1 + cos phi) / 2`` (eq. 3.27) and
    ``psi = omega cos(theta) (h + xi omega)`` (eq. 3.26). The zones are (eq. 3.32)::

        C_j = {x : |x - p_j| < psi_j(x)}                  for the companion and every other person
        B   = {x not in C : |x - p_i| < 3 psi(x)}         the companion's field of view
        A   = {x not in B u C_j : |x - p_i| < 3}          social space

    and the score is (eq. 3.33)::

        rho = vol((B \\ u_j C_j) n R) / vol(R) + vol((A \\ u_j C_j) n R) / (2 vol(R))   in [0, 1]

    Our reading of points the thesis leaves open: the drone is the ball R of radius ``d_r`` of
    SPEC §8 (the thesis "represents the robot as psi" without giving its extent); theta is the
    elevation seen from the person's centre point, so the zones shrink to nothing straight above
    and below the person; a zero heading means no preferred direction (``cos phi = 0``).

    The volumes are integrated with the midpoint rule on the cells of an ``n_grid^3`` grid that
    fall inside R (about ``0.52 n_grid^3`` nodes), so a drone wholly inside one zone scores that
    zone's value exactly; otherwise the error is at most a few 1e-3 at the default
    ``n_grid = 24`` (about 7,200 nodes, ~2 ms per frame).
    Frames are processed in chunks to bound the memory.

    Args:
        companion_centre: (..., 3) m, world frame, the companion's centre point ``p_i``.
        drone_position: (..., 3) m, world frame, the drone's centre.
        companion_heading: (..., 2) or (..., 3), the companion's heading or velocity (any
            length; only its direction is used), world frame.
        params: zone parameters; defaults to :class:`AsfmMetricParams()`.
        others_centre: (..., K, 3) m, optional centre points of other people, whose personal
            spaces ``C_j`` score 0.
        others_heading: (..., K, 2|3), their headings; required with ``others_centre``.

    Returns:
        (...) float64 in [0, 1], the broadcast batch shape.
    """
    ap = params if params is not None else AsfmMetricParams()
    c = _check_points("companion_centre", companion_centre)
    x = _check_points("drone_position", drone_position)
    e = _unit_heading(_check_points("companion_heading", companion_heading, (2, 3)))
    if (others_centre is None) != (others_heading is None):
        raise ValueError("give both others_centre and others_heading, or neither")
    batch_shapes = [c.shape[:-1], x.shape[:-1], e.shape[:-1]]
    k = 0  # number of other people
    oc = oe = None
    if others_centre is not None:
        oc = _check_points("others_centre", others_centre)
        oe = _unit_heading(_check_points("others_heading", others_heading, (2, 3)))
        if oc.ndim < 2 or oe.ndim < 2:
            raise ValueError("others_centre and others_heading must have shape (..., K, 3|2)")
        k = np.broadcast_shapes(oc.shape[-2:-1], oe.shape[-2:-1])[0]
        batch_shapes += [oc.shape[:-2], oe.shape[:-2]]
    batch = np.broadcast_shapes(*batch_shapes)
    c = np.broadcast_to(c, batch + (3,)).reshape(-1, 3)
    x = np.broadcast_to(x, batch + (3,)).reshape(-1, 3)
    e = np.broadcast_to(e, batch + (3,)).reshape(-1, 3)
    if oc is not None:
        oc = np.broadcast_to(oc, batch + (k, 3)).reshape(-1, k, 3)
        oe = np.broadcast_to(oe, batch + (k, 3)).reshape(-1, k, 3)

    return _zone_scores(c, x, e, oc, oe, ap).reshape(batch)


def _zone_scores(c, x, e, oc, oe, ap: AsfmMetricParams) -> np.ndarray:
    """The score of each frame: the mean zone value over the nodes of the drone's ball R.

    Args:
        c, x, e: (n, 3) the companion's centre, the drone, the companion's unit heading.
        oc, oe: (n, K, 3) the other people's centres and headings, or None.
        ap: the zone parameters.

    Returns:
        (n,) in [0, 1]. Frames are processed in chunks to bound the memory.
    """
    k = 0 if oc is None else oc.shape[1]
    n_frames = c.shape[0]
    nodes = ap.d_r * _unit_ball_nodes(ap.n_grid)  # (m, 3) m, offsets inside R
    chunk = max(1, 2**20 // (nodes.shape[0] * (1 + k)))
    out = np.empty(n_frames, dtype=np.float64)
    for s in range(0, n_frames, chunk):
        sl = slice(s, s + chunk)
        pts = x[sl, None, :] + nodes[None, :, :]  # (n, m, 3)
        dist, psi = _zone_radius(pts - c[sl, None, :], e[sl, None, :], ap)
        in_c = dist < psi
        in_b = ~in_c & (dist < ap.b_factor * psi)
        in_a = ~in_c & ~in_b & (dist < ap.d_a)
        value = np.where(in_b, 1.0, np.where(in_a, 0.5, 0.0))
        if oc is not None:
            dist_j, psi_j = _zone_radius(
                pts[:, :, None, :] - oc[sl, None, :, :], oe[sl, None, :, :], ap
            )
            value = np.where(np.any(dist_j < psi_j, axis=-1), 0.0, value)
        out[sl] = value.mean(axis=-1)
    return out
