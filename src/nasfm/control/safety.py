"""A braking safety filter under any controller (ours; the thesis's chapter 10 proposes a
hybrid low-level controller).

For every drone, the nearest surface — obstacles, floor, bounds, and the bodies of
people — gives a clearance ``d`` (beyond the contact radius) and an outward normal
``n``. If the drone approaches at ``v_n = -v·n > 0``, stopping needs ``v_n² / (2 a)``;
when that (plus the travel over one step and over the vehicle's lag — its
response time, which the rollout passes in with ``plan_with`` or
:attr:`SafetyParams.lag` sets — and a margin) reaches the clearance, the filter
raises the command's normal component to the deceleration that stops the drone
at the margin. Inside the margin it pushes out. Otherwise the command
passes unchanged, so a good policy is never disturbed.

A person walks, so the nearest point's normal overstates the danger: someone walking past
the drone closes in along that normal while their paths never meet. With
:attr:`SafetyParams.pass_by` (the default) a person counts only when the drone is on a
collision course with their body: under the present relative velocity, the drone comes
within the contact radius plus the margin of it within the time braking could still need
(the relative speed over :attr:`SafetyParams.decel`, plus the travel ahead, plus
:attr:`SafetyParams.slack`), or is within that already. The distance to a cylinder along a
straight line is convex in time, so its least value over the horizon is found by a golden
section search, exactly to within millimetres.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from pydantic import Field

from .._threads import threads_for
from ..config import Frozen, SimParams
from ..sim.flight import FlightModel
from ..sim.state import WorldBatch
from ..world.geometry import (
    env_bounds_nearest,
    floor_nearest,
    solid_nearest,
    surface_normal,
    trunk_nearest,
)

__all__ = ["SafetyFilter", "SafetyParams", "most_demanding_surface"]


class SafetyParams(Frozen):
    """Settings of the braking filter."""

    margin: float = Field(0.2, ge=0, description="clearance kept beyond the contact radius, m")
    decel: float = Field(2.0, gt=0, description="deceleration the filter plans with, m/s²")
    push: float = Field(1.5, ge=0, description="outward acceleration inside the margin, m/s²")
    pass_by: bool = Field(
        True,
        description="brake for a person only on a collision course with them under the "
        "present relative velocity (module docstring); False: for every approached person",
    )
    slack: float = Field(
        0.3, ge=0, description="s, added to the horizon of the collision-course test"
    )
    lag: float | None = Field(
        None,
        ge=0,
        description="time before a commanded deceleration acts, s (the vehicle's response): "
        "the filter brakes as much earlier; None: the response time of the flight model the "
        "rollout flies (0 for the ideal point mass)",
    )


@njit(cache=True, error_model="numpy", inline="always")
def _surface(x, y, z, q):
    """Outward unit normal and signed distance from the nearest-point tuple ``q``."""
    nx, ny, nz, ok = surface_normal(x, y, z, q[0], q[1], q[2], q[3])
    if ok:
        return nx, ny, nz, q[3]
    return 0.0, 0.0, 1.0, q[3]


@njit(cache=True, error_model="numpy", inline="always")
def _need(nx, ny, nz, vx, vy, vz, d, rc, margin, push, dt, ahead):
    """Acceleration along the normal needed to stop at the margin (push out inside it), after
    ``ahead`` s of travel at the current speed (one step plus the vehicle's lag)."""
    v_n = -(vx * nx + vy * ny + vz * nz)
    clear = d - rc - margin
    if clear <= 1e-3:
        return push + max(v_n, 0.0) / dt
    if v_n <= 0.0:
        return 0.0
    return v_n * v_n / (2.0 * max(clear - v_n * ahead, 1e-3))


#: golden-section steps of the collision-course search (the bracket shrinks 0.618× a step)
_GOLDEN_STEPS = 24
_INV_PHI = 0.6180339887498949


@njit(cache=True, error_model="numpy", inline="always")
def _body_distance_at(t, x, y, z, vx, vy, vz, cx, cy, pr, ph):
    """Distance to the body of the person at (cx, cy) of the drone ``t`` s along its line."""
    return trunk_nearest(x + vx * t, y + vy * t, z + vz * t, cx, cy, pr, ph)[3]


@njit(cache=True, error_model="numpy", inline="always")
def _on_course(x, y, z, vx, vy, vz, cx, cy, pr, ph, reach, horizon):
    """Whether the drone at (x, y, z), moving at (vx, vy, vz) relative to the person standing
    at (cx, cy), comes within ``reach`` of their body within ``horizon`` s (module docstring)."""
    if _body_distance_at(0.0, x, y, z, vx, vy, vz, cx, cy, pr, ph) <= reach:
        return True
    lo = 0.0
    hi = horizon
    a = hi - _INV_PHI * (hi - lo)
    c = lo + _INV_PHI * (hi - lo)
    fa = _body_distance_at(a, x, y, z, vx, vy, vz, cx, cy, pr, ph)
    fc = _body_distance_at(c, x, y, z, vx, vy, vz, cx, cy, pr, ph)
    for _ in range(_GOLDEN_STEPS):
        if fa < fc:  # the least lies in [lo, c]
            hi = c
            c = a
            fc = fa
            a = hi - _INV_PHI * (hi - lo)
            fa = _body_distance_at(a, x, y, z, vx, vy, vz, cx, cy, pr, ph)
        else:  # in [a, hi]
            lo = a
            a = c
            fa = fc
            c = lo + _INV_PHI * (hi - lo)
            fc = _body_distance_at(c, x, y, z, vx, vy, vz, cx, cy, pr, ph)
    end = _body_distance_at(horizon, x, y, z, vx, vy, vz, cx, cy, pr, ph)
    return min(fa, fc, end) <= reach


@njit(cache=True, error_model="numpy", parallel=True)
def _constraint_kernel(pos, vel, people_pos, people_vel, people_mask, solids, pr, ph, rc, margin,
                       push, dt, ahead, course, out):  # fmt: skip
    """Per drone, the most demanding surface: (normal (3), needed accel, its distance).
    ``course`` = (decel, slack) for the people's collision-course test, decel ≤ 0: none."""
    P = people_pos.shape[1]
    for b in prange(pos.shape[0]):
        x = pos[b, 0]
        y = pos[b, 1]
        z = pos[b, 2]
        n_solids = solids[2][b]
        best_need = -1.0
        bx = 0.0
        by = 0.0
        bz = 1.0
        bd = 1e30
        # surfaces: -1 the floor, 0 the bounds, 1 .. n_solids the solids, then the people
        for k in range(-1, n_solids + P + 1):
            ux = 0.0  # velocity of the surface (people walk)
            uy = 0.0
            if k == -1:
                q = floor_nearest(x, y, z)
            elif k == 0:
                if not solids[4][b]:
                    continue
                q = env_bounds_nearest(solids, b, x, y, z)
            elif k <= n_solids:
                q = solid_nearest(solids, b, k - 1, x, y, z)
            else:
                j = k - 1 - n_solids
                if not people_mask[b, j]:
                    continue
                q = trunk_nearest(x, y, z, people_pos[b, j, 0], people_pos[b, j, 1], pr, ph)
                ux = people_vel[b, j, 0]
                uy = people_vel[b, j, 1]
            nx, ny, nz, d = _surface(x, y, z, q)
            vx = vel[b, 0] - ux
            vy = vel[b, 1] - uy
            if k > n_solids and course[0] > 0.0:
                speed = math.sqrt(vx * vx + vy * vy + vel[b, 2] * vel[b, 2])
                horizon = speed / course[0] + ahead + course[1]
                if not _on_course(x, y, z, vx, vy, vel[b, 2], people_pos[b, j, 0],
                                  people_pos[b, j, 1], pr, ph, rc + margin, horizon):  # fmt: skip
                    continue
            need = _need(nx, ny, nz, vx, vy, vel[b, 2], d, rc, margin, push, dt, ahead)
            if need > best_need:
                best_need = need
                bx = nx
                by = ny
                bz = nz
                bd = d
        out[b, 0] = bx
        out[b, 1] = by
        out[b, 2] = bz
        out[b, 3] = best_need
        out[b, 4] = bd


def most_demanding_surface(
    world: WorldBatch, params: SafetyParams, sim: SimParams = SimParams(), lag: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per drone, the surface that asks for the hardest braking.

    Surfaces: floor, bounds, walls, trunks, canopies and the people's bodies. ``lag``: s
    before a deceleration acts (``params.lag`` where that is set).

    Returns:
        (outward normal (B, 3), acceleration needed along it (B,) m/s², its distance (B,) m).
    """
    w = world
    out = np.empty((w.batch_size, 5))
    threads_for(w.batch_size)
    _constraint_kernel(
        w.drone_pos, w.drone_vel, w.people_pos, w.people_vel, w.people_mask, w.solids.arrays,
        sim.people.radius, sim.people.height, sim.collision_radius,
        params.margin, params.push, sim.dt, sim.dt + (lag if params.lag is None else params.lag),
        np.array([params.decel if params.pass_by else 0.0, params.slack]), out,
    )  # fmt: skip
    return out[:, :3], out[:, 3], out[:, 4]


class SafetyFilter:
    """Wraps a controller: its command, with the braking constraint of the module docstring."""

    def __init__(self, inner, params: SafetyParams | None = None, sim: SimParams | None = None):
        self.inner = inner
        self.params = params or SafetyParams()
        self.sim = sim or SimParams()
        self.name = f"{inner.name}+safety"
        self.interventions = 0
        self.braking: np.ndarray | None = None  # (B,) m/s², the last step's raise
        self.lag = 0.0  # s, the response time of the flight model flown (params.lag if set)

    def plan_with(self, flight: FlightModel) -> None:
        """The rollout's flight model: its response time is the lag braked ahead of (unless
        ``params.lag`` is set); the wrapped controller is told too, if it plans."""
        self.lag = flight.response_time
        inner = getattr(self.inner, "plan_with", None)
        if inner is not None:
            inner(flight)

    def reset(self, world: WorldBatch) -> None:
        self.inner.reset(world)
        self.interventions = 0
        self.braking = None

    def act(self, world: WorldBatch) -> np.ndarray:
        accel = np.asarray(self.inner.act(world), dtype=np.float64)
        return self.filter(world, accel)

    def filter(self, world: WorldBatch, accel: np.ndarray) -> np.ndarray:
        """The command ``accel (B, 3)`` m/s² made safe for the world's drones."""
        p, sim = self.params, self.sim
        n, need, d = most_demanding_surface(world, p, sim, self.lag)
        a_n = np.einsum("ij,ij->i", accel, n)
        inside = d - sim.collision_radius - p.margin <= 1e-3
        active = (need > 0.5 * p.decel) | inside
        need = np.minimum(need, np.sqrt(3.0) * sim.a_max)
        raise_by = np.where(active, np.maximum(need - a_n, 0.0), 0.0)
        self.interventions += int(np.count_nonzero(raise_by > 0))
        self.braking = raise_by  # the rollout records it per frame (Episode.braking)
        return accel + raise_by[:, None] * n
