"""The ideal point mass (``ideal``, SPEC §2): the drone flies its command exactly, within limits.

Per control step of ``dt``: the command is clipped to ``a_max`` per axis, the new velocity
``v + a dt`` to the speed ``v_max``, and the position moves by the new velocity (semi-implicit
Euler). No sub-steps, no state beyond position and velocity.

:func:`ideal_step` is the scalar kernel of one environment: the engine's fused step inlines
it, and :meth:`IdealFlight.integrate` runs it over a batch, so both fly the same code; so does
:meth:`IdealFlight.fly_plan`, the planner's fused rollout of many candidate plans.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np
from numba import njit, prange

from ..._threads import threads_for
from ...config import A_MAX, V_MAX
from .base import FlightModel, FlightState

__all__ = ["IdealFlight", "ideal_step"]


@njit(cache=True, error_model="numpy", inline="always")
def ideal_step(px, py, pz, vx0, vy0, vz0, cx, cy, cz, dt, a_max, v_max):
    """One step of the point mass from position ``p`` and velocity ``v0`` under command ``c``.

    Args:
        px, py, pz: m; vx0, vy0, vz0: m/s; cx, cy, cz: m/s², the command; dt: s;
        a_max: m/s², per axis; v_max: m/s.

    Returns:
        (x, y, z, vx, vy, vz, ax, ay, az): the new position (m), velocity (m/s) and the
        realised acceleration ``(v - v0) / dt`` (m/s²).
    """
    ax = min(max(cx, -a_max), a_max)
    ay = min(max(cy, -a_max), a_max)
    az = min(max(cz, -a_max), a_max)
    vx = vx0 + ax * dt
    vy = vy0 + ay * dt
    vz = vz0 + az * dt
    sp = math.sqrt(vx * vx + vy * vy + vz * vz)
    if sp > v_max:
        vx *= v_max / sp
        vy *= v_max / sp
        vz *= v_max / sp
    return (
        px + vx * dt, py + vy * dt, pz + vz * dt, vx, vy, vz,
        (vx - vx0) / dt, (vy - vy0) / dt, (vz - vz0) / dt,
    )  # fmt: skip


@njit(cache=True, error_model="numpy", parallel=True)
def _integrate_kernel(pos, vel, acc, command, active, dt, a_max, v_max, o_pos, o_vel, o_acc):
    for b in prange(pos.shape[0]):
        if not active[b]:
            for i in range(3):
                o_pos[b, i] = pos[b, i]
                o_vel[b, i] = vel[b, i]
                o_acc[b, i] = acc[b, i]
            continue
        x, y, z, vx, vy, vz, ax, ay, az = ideal_step(
            pos[b, 0], pos[b, 1], pos[b, 2], vel[b, 0], vel[b, 1], vel[b, 2],
            command[b, 0], command[b, 1], command[b, 2], dt, a_max, v_max,
        )  # fmt: skip
        o_pos[b, 0], o_pos[b, 1], o_pos[b, 2] = x, y, z
        o_vel[b, 0], o_vel[b, 1], o_vel[b, 2] = vx, vy, vz
        o_acc[b, 0], o_acc[b, 1], o_acc[b, 2] = ax, ay, az


@njit(cache=True, error_model="numpy", inline="always")
def low_pass(sm, ax, ay, az, plans, m, k):
    """One frame of a planner's command low-pass toward knot ``k`` of plan ``m``."""
    keep = 1.0 - sm
    return (sm * ax + keep * plans[m, k, 0], sm * ay + keep * plans[m, k, 1],
            sm * az + keep * plans[m, k, 2])  # fmt: skip


@njit(cache=True, error_model="numpy", parallel=True)
def _plan_kernel(pos, vel, hold, plans, sm, frames, dt, a_max, v_max, out):
    """:meth:`FlightModel.fly_plan` of the point mass, every plan in one pass."""
    for m in prange(pos.shape[0]):
        x, y, z = pos[m, 0], pos[m, 1], pos[m, 2]
        vx, vy, vz = vel[m, 0], vel[m, 1], vel[m, 2]
        ax, ay, az = hold[m, 0], hold[m, 1], hold[m, 2]
        for k in range(plans.shape[1]):
            for _ in range(frames):
                ax, ay, az = low_pass(sm, ax, ay, az, plans, m, k)
                x, y, z, vx, vy, vz, _, _, _ = ideal_step(x, y, z, vx, vy, vz, ax, ay, az, dt,
                                                          a_max, v_max)  # fmt: skip
            out[m, k, 0], out[m, k, 1], out[m, k, 2] = x, y, z


@dataclasses.dataclass(frozen=True)
class IdealFlight(FlightModel):
    """The ideal point mass (see the module docstring).

    Its limits are those of :class:`~nasfm.config.SimParams`: build it with :meth:`of`.
    """

    a_max: float = A_MAX  # m/s², per axis
    v_max: float = V_MAX  # m/s

    name: ClassVar[str] = "ideal"

    @classmethod
    def of(cls, params) -> IdealFlight:
        """The point mass with the limits of a :class:`~nasfm.config.SimParams`."""
        return cls(a_max=params.a_max, v_max=params.v_max)

    def initial(self, pos: np.ndarray, vel: np.ndarray) -> FlightState:
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        return FlightState(pos=pos, vel=np.ascontiguousarray(vel, dtype=np.float64),
                           acc=np.zeros_like(pos))  # fmt: skip

    def integrate(
        self,
        state: FlightState,
        command: np.ndarray,
        dt: float,
        active: np.ndarray,
        wind: np.ndarray | None = None,
    ) -> FlightState:
        """Fly one step (``wind`` has no effect on the ideal point mass)."""
        pos = np.ascontiguousarray(state.pos, dtype=np.float64)
        vel = np.ascontiguousarray(state.vel, dtype=np.float64)
        acc = np.ascontiguousarray(state.acc, dtype=np.float64)
        cmd = np.ascontiguousarray(command, dtype=np.float64)
        out = [np.empty_like(pos) for _ in range(3)]
        threads_for(pos.shape[0])
        _integrate_kernel(pos, vel, acc, cmd, np.ascontiguousarray(active, dtype=np.bool_),
                          float(dt), self.a_max, self.v_max, *out)  # fmt: skip
        return FlightState(pos=out[0], vel=out[1], acc=out[2])

    def fly_plan(
        self,
        state: FlightState,
        plans: np.ndarray,
        hold: np.ndarray,
        smoothing: float,
        frames_per_knot: int,
        dt: float,
    ) -> np.ndarray:
        """:meth:`FlightModel.fly_plan` in one fused kernel (the same numbers, ~60x fewer calls)."""
        f64 = np.float64
        plans = np.ascontiguousarray(plans, f64)
        out = np.empty((plans.shape[0], plans.shape[1], 3))
        threads_for(plans.shape[0])
        _plan_kernel(np.ascontiguousarray(state.pos, f64), np.ascontiguousarray(state.vel, f64),
                     np.ascontiguousarray(hold, f64), plans, float(smoothing),
                     int(frames_per_knot), float(dt), self.a_max, self.v_max, out)  # fmt: skip
        return out
