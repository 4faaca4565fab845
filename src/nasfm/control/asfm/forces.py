"""ASFM social forces: goal attraction, person, body and object repulsion, speed zones."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...perception.features import obstacle_force
from ...sim.state import WorldBatch
from ...world.geometry import trunk_nearest
from .params import ASFMParams

# ----------------------------------------------------------------------------- forces


def omega(cos_phi: np.ndarray | float, lam: float) -> np.ndarray:
    """Anisotropy weight ``omega = lam + (1 - lam)(1 + cos phi) / 2`` (thesis eq. 3.27).

    Args:
        cos_phi: (...) cosine of the angle between a person's walking direction and the
            direction from the person to the drone (1 = in front, -1 = behind).
        lam: in [0, 1], the weight behind the person (1 = isotropic).

    Returns:
        (...) in [lam, 1].
    """
    return lam + (1.0 - lam) * 0.5 * (1.0 + np.asarray(cos_phi, dtype=np.float64))


def anisotropic_factor(
    cos_phi: np.ndarray | float, cos_theta: np.ndarray | float, lam: float, xi: float, h: float
) -> np.ndarray:
    """The 3-D anisotropic factor ``psi = omega(phi) cos(theta) (h + xi omega(phi))`` (eq. 3.26).

    Args:
        cos_phi: (...) see :func:`omega`.
        cos_theta: (...) cosine of the drone's elevation seen from the person's centre point
            (1 = level, 0 = straight above).
        lam, xi: anisotropy parameters; h: the person's height, m.

    Returns:
        (...) psi, broadcast shape.
    """
    w = omega(cos_phi, lam)
    return w * np.asarray(cos_theta, dtype=np.float64) * (h + xi * w)


def _person_geometry(world: WorldBatch, params: ASFMParams):
    """Per person: r (B, P, 3) person centre -> drone, d (B, P), cos phi, cos theta (B, P)."""
    centre = np.concatenate(
        [world.people_pos, np.full((*world.people_pos.shape[:2], 1), params.centre_height)], axis=2
    )
    r = world.drone_pos[:, None, :] - centre
    d = np.linalg.norm(r, axis=2)
    dh = np.linalg.norm(r[..., :2], axis=2)
    cos_theta = np.where(d > 1e-9, dh / np.maximum(d, 1e-12), 1.0)
    speed = np.linalg.norm(world.people_vel, axis=2)
    e = world.people_vel / np.maximum(speed, 1e-12)[..., None]
    toward_drone = r[..., :2] / np.maximum(dh, 1e-12)[..., None]
    cos_phi = np.einsum("bpi,bpi->bp", toward_drone, e)
    # standing still, or the drone right above: treat the person as facing the drone
    cos_phi = np.where((speed > 0.1) & (dh > 1e-9), cos_phi, 1.0)
    return r, d, cos_phi, cos_theta


def person_repulsion(world: WorldBatch, params: ASFMParams) -> np.ndarray:
    """Sum of the person repulsive forces ``f_Rj`` (thesis eq. 3.25), companion included.

    Returns:
        (B, 3) m/s², world frame. A drone exactly at a centre point is pushed straight up.
    """
    r, d, cos_phi, cos_theta = _person_geometry(world, params)
    psi = anisotropic_factor(cos_phi, cos_theta, params.lam, params.xi, params.h)
    mag = params.a * np.exp((params.d_r - d) / params.b) * psi
    mag = np.where(world.people_mask, mag, 0.0)
    unit = np.where(d[..., None] > 1e-9, r / np.maximum(d, 1e-12)[..., None], [0.0, 0.0, 1.0])
    # psi vanishes straight above a centre point; keep the upward push there
    mag = np.where(world.people_mask & (d <= 1e-9), params.a * np.exp(params.d_r / params.b), mag)
    return np.einsum("bp,bpi->bi", mag, unit)


def object_repulsion(world: WorldBatch, params: ASFMParams) -> np.ndarray:
    """Sum of the object repulsive forces ``f_Ro = -grad(U0 exp(-|r| / c))`` (eq. 3.23-3.24).

    Returns:
        (B, 3) m/s², world frame, pointing away from the obstacles (floor and bounds included).
    """
    return obstacle_force(world, params.object_features)


@njit(cache=True, error_model="numpy", inline="always")
def _body_normal(x, y, z, cx, cy, radius, height):
    """Signed distance from ``(x, y, z)`` to a person's body cylinder and the outward normal.

    Returns:
        (d, nx, ny, nz, ok): on the surface the normal points horizontally away from the axis;
        ``ok`` is False on the axis itself, where no direction is defined.
    """
    qx, qy, qz, d = trunk_nearest(x, y, z, cx, cy, radius, height)
    nx = x - qx
    ny = y - qy
    nz = z - qz
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    if n > 1e-9:
        s = 1.0 if d >= 0.0 else -1.0
        return d, s * nx / n, s * ny / n, s * nz / n, True
    nx = x - cx
    ny = y - cy
    n = math.sqrt(nx * nx + ny * ny)
    if n < 1e-12:
        return d, 0.0, 0.0, 0.0, False
    return d, nx / n, ny / n, 0.0, True


@njit(cache=True, error_model="numpy")
def _body_kernel(drone_pos, people_pos, people_mask, radius, height, strength, c, out):
    for b in range(drone_pos.shape[0]):
        x = drone_pos[b, 0]
        y = drone_pos[b, 1]
        z = drone_pos[b, 2]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for p in range(people_pos.shape[1]):
            if not people_mask[b, p]:
                continue
            d, nx, ny, nz, ok = _body_normal(x, y, z, people_pos[b, p, 0], people_pos[b, p, 1],
                                             radius, height)  # fmt: skip
            if not ok:
                continue
            mag = strength * math.exp(-max(d, -50.0 * c) / c)
            fx += mag * nx
            fy += mag * ny
            fz += mag * nz
        out[b, 0] = fx
        out[b, 1] = fy
        out[b, 2] = fz


@njit(cache=True, error_model="numpy")
def _brake_bodies_kernel(v_next, drone_pos, people_pos, people_vel, people_mask, radius, height,
                         gain, distance):  # fmt: skip
    """Limit the approach speed to every body in turn (v_next (B, 3) is changed in place)."""
    for b in range(drone_pos.shape[0]):
        x = drone_pos[b, 0]
        y = drone_pos[b, 1]
        z = drone_pos[b, 2]
        for p in range(people_pos.shape[1]):
            if not people_mask[b, p]:
                continue
            d, nx, ny, nz, ok = _body_normal(x, y, z, people_pos[b, p, 0], people_pos[b, p, 1],
                                             radius, height)  # fmt: skip
            if not ok:
                continue
            approach = -(
                (v_next[b, 0] - people_vel[b, p, 0]) * nx
                + (v_next[b, 1] - people_vel[b, p, 1]) * ny
                + v_next[b, 2] * nz
            )
            excess = approach - max(gain * (d - distance), 0.0)
            if excess > 0.0:
                v_next[b, 0] += excess * nx
                v_next[b, 1] += excess * ny
                v_next[b, 2] += excess * nz


def brake_bodies(world: WorldBatch, v_next: np.ndarray, params: ASFMParams) -> np.ndarray:
    """Limit the drone's approach speed to each person's body, relative to the person (ours).

    For each person in turn, the component of ``v_next - v_person`` toward the nearest point of
    the body cylinder is limited to ``brake_gain (d - brake_distance)``.

    Args:
        world: the batch.
        v_next: (B, 3) m/s, the velocity the command would lead to.
        params: the parameters.

    Returns:
        (B, 3) m/s, the limited velocity.
    """
    out = np.array(v_next, dtype=np.float64, order="C")
    _brake_bodies_kernel(
        out,
        np.ascontiguousarray(world.drone_pos, dtype=np.float64),
        np.ascontiguousarray(world.people_pos, dtype=np.float64),
        np.ascontiguousarray(world.people_vel, dtype=np.float64),
        np.ascontiguousarray(world.people_mask),
        params.body_radius, params.h, params.brake_gain, params.brake_distance,
    )  # fmt: skip
    return out


def _brake(v_next, d, n, gain, distance):
    """Limit the approach speed ``-v_next . n`` to ``gain (d - distance)``."""
    allow = np.maximum(gain * (d - distance), 0.0)
    excess = np.maximum(-np.einsum("bi,bi->b", v_next, n) - allow, 0.0)
    excess = np.where(np.isfinite(d), excess, 0.0)
    return v_next + excess[:, None] * n


def body_repulsion(world: WorldBatch, params: ASFMParams) -> np.ndarray:
    """Repulsion of the people's bodies as solid objects (ours): ``-grad(U0b exp(-d / cb))``.

    ``d`` is the signed distance from the drone to the nearest point of each person's body
    cylinder (radius ``body_radius``, height ``h``), the force ``(u0_body / c_body) exp(-d /
    c_body)`` along the outward normal there. Short-ranged, it keeps the drone off heads and
    shoulders where the social force of :func:`person_repulsion` is weak (over the head, behind).

    Returns:
        (B, 3) m/s², world frame.
    """
    out = np.empty((world.batch_size, 3))
    _body_kernel(
        np.ascontiguousarray(world.drone_pos, dtype=np.float64),
        np.ascontiguousarray(world.people_pos, dtype=np.float64),
        np.ascontiguousarray(world.people_mask),
        params.body_radius, params.h, params.u0_body / params.c_body, params.c_body, out,
    )  # fmt: skip
    return out


def zone_ratio(world: WorldBatch, params: ASFMParams) -> np.ndarray:
    """``min_j d_Rj / omega(phi_Rj)`` over the people of each environment (thesis eq. 3.31).

    Returns:
        (B,) m; +inf where an environment has no person.
    """
    _, d, cos_phi, _ = _person_geometry(world, params)
    ratio = np.where(world.people_mask, d / omega(cos_phi, params.lam), np.inf)
    return ratio.min(axis=1)


def speed_limit(world: WorldBatch, params: ASFMParams) -> np.ndarray:
    """The speed cap of each environment's zone: safety, cruise or free (thesis eq. 3.31).

    Returns:
        (B,) m/s.
    """
    mu = zone_ratio(world, params)
    return np.where(
        mu <= params.mu_safety,
        params.v_safety,
        np.where(mu <= params.mu_social, params.v_cruise, params.v_free),
    )


def goal_attraction(
    world: WorldBatch, target: np.ndarray, v_cap: np.ndarray, params: ASFMParams
) -> np.ndarray:
    """``f_goal = k (v0 e - v_R)`` toward ``target`` with ``v0 = min(v_cap, v_gain * dist)``.

    Args:
        world: the batch.
        target: (B, 3) m, world frame.
        v_cap: (B,) m/s, the zone speed.

    Returns:
        (B, 3) m/s².
    """
    delta = np.asarray(target, dtype=np.float64) - world.drone_pos
    dist = np.linalg.norm(delta, axis=1)
    v0 = np.minimum(v_cap, params.v_gain * dist)
    e = delta / np.maximum(dist, 1e-12)[:, None]
    return params.k * (v0[:, None] * e - world.drone_vel)
