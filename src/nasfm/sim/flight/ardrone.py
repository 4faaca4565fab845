"""The thesis's AR.Drone 2.0 behind its velocity-command interface (flight model ``ardrone``).

The thesis's ROS node did not hand the controller's acceleration to the drone:
it integrated it into a velocity command, ``v_cmd += a dt`` each control step
(``a`` clipped per axis to ``a_max``), clipped to the vehicle's limits (the
horizontal norm to ``v_max``, the vertical part to ``vz_max``), and sent
that. The drone's on-board velocity loop then follows ``v_cmd`` sluggishly.
This model reproduces that chain at sub-steps of ``1 / sub_rate`` s (default
240 Hz):

* horizontally, per axis (the two axes play the parts of pitch and roll with
  the heading fixed along x): desired tilt
  ``atan((v_cmd - v) / (tau_velocity g))`` clipped to ``±tilt_max``; the tilt
  follows it first-order with time constant ``tau_tilt`` (exact discrete
  lag); acceleration ``g tan(tilt) - drag (v - wind)``;
* vertically: acceleration ``(v_cmd_z - v_z) / tau_vz`` clipped to
  ``±az_max`` (the climb rate follows the command first-order);
* semi-implicit Euler for velocity and position; the centre of mass never
  goes below z = 0.

For small errors the horizontal closed loop is ``tau_tilt tau_velocity s² +
tau_velocity s + 1``; with the defaults (0.1 s, 0.3 s) its step response
reaches 63 % in :data:`RISE_TIME_ARDRONE` ≈ 0.34 s, overshoot < 1 % (measured in
``tests/test_flight_ardrone.py``, drag 0), the vertical one in ``tau_vz`` = 0.4 s.
Parameters and their sources: :class:`~nasfm.sim.flight.vehicles.ARDroneParams`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np
from numba import njit, prange

from ..._threads import threads_for
from ...config import Frozen
from .base import FlightState, SubSteppedFlight, batch_pos_vel, substeps
from .ideal import low_pass
from .vehicles import ARDRONE, ARDroneParams

__all__ = ["PLAN_RATE_ARDRONE", "RISE_TIME_ARDRONE", "ARDroneFlight", "ARDroneState",
           "control_step"]  # fmt: skip

#: 63 % rise time of the horizontal velocity after a step of v_cmd, default parameters, s
RISE_TIME_ARDRONE = 0.34

#: Sub-step rate of the on-board loop in the plans the expert flies through this model, Hz
#: (:meth:`ARDroneFlight.fly_plan`; the simulator flies the drone at ``sub_rate``). Planning
#: at 240 Hz took 2.2 times as long per episode for the same result: the expert under
#: ``ardrone+onboard`` on 10 fresh environments each of A, C, L, M, Lab and D scored a mean
#: metric of 0.818 / 0.822 (seeds 13 / 29) at 240 Hz, 0.811 / 0.825 at 60 Hz, with 28 / 35 and
#: 29 / 34 of 60 episodes touching something (``docs/experiments/plan_rate.md``).
PLAN_RATE_ARDRONE = 60.0


@dataclasses.dataclass(frozen=True)
class ARDroneState(FlightState):
    """The AR.Drone's state; every array has the batch axis first.

    Attributes:
        pos: (B, 3) m, world frame.
        vel: (B, 3) m/s, world frame.
        acc: (B, 3) m/s², mean acceleration over the last control step.
        v_cmd: (B, 3) m/s, the velocity command the ROS node last sent, world frame.
        tilt: (B, 2) rad, tilt of the thrust toward +x and +y (pitch- and roll-like).
    """

    v_cmd: np.ndarray
    tilt: np.ndarray


@njit(cache=True, error_model="numpy", inline="always")
def control_step(x, y, z, vx, vy, vz, cx, cy, cz, tx, ty, ax_c, ay_c, az_c, wx, wy, dt, n_sub,
                  P):  # fmt: skip
    """One control step of one drone: the ROS node's integration, then ``n_sub`` sub-steps of
    the on-board loop. Returns the position, velocity, velocity command and tilt after it."""
    a_max, v_max, vz_max, tilt_max, tau_v, tau_t, tau_vz, az_max, drag, g = (
        P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8], P[9]
    )  # fmt: skip
    h = dt / n_sub
    lag = 1.0 - math.exp(-h / tau_t)
    # the ROS node: integrate the acceleration into the velocity command, clip
    cx = cx + min(max(ax_c, -a_max), a_max) * dt
    cy = cy + min(max(ay_c, -a_max), a_max) * dt
    cz = cz + min(max(az_c, -a_max), a_max) * dt
    ch = math.sqrt(cx * cx + cy * cy)
    if ch > v_max:
        cx *= v_max / ch
        cy *= v_max / ch
    cz = min(max(cz, -vz_max), vz_max)
    # the on-board loop, at sub-steps
    for _ in range(n_sub):
        dx = min(max(math.atan((cx - vx) / (tau_v * g)), -tilt_max), tilt_max)
        dy = min(max(math.atan((cy - vy) / (tau_v * g)), -tilt_max), tilt_max)
        tx += lag * (dx - tx)
        ty += lag * (dy - ty)
        ax = g * math.tan(tx) - drag * (vx - wx)
        ay = g * math.tan(ty) - drag * (vy - wy)
        az = min(max((cz - vz) / tau_vz, -az_max), az_max)
        vx += ax * h
        vy += ay * h
        vz += az * h
        x += vx * h
        y += vy * h
        z += vz * h
        if z < 0.0:
            z = 0.0
            vz = max(vz, 0.0)
    return x, y, z, vx, vy, vz, cx, cy, cz, tx, ty


@njit(cache=True, error_model="numpy", parallel=True)
def _ardrone_kernel(
    pos, vel, acc, v_cmd, tilt, cmd, wind, active, dt, n_sub, P,
    o_pos, o_vel, o_acc, o_vcmd, o_tilt,
):  # fmt: skip
    for b in prange(pos.shape[0]):
        if not active[b]:
            for i in range(3):
                o_pos[b, i] = pos[b, i]
                o_vel[b, i] = vel[b, i]
                o_acc[b, i] = acc[b, i]
                o_vcmd[b, i] = v_cmd[b, i]
            o_tilt[b, 0] = tilt[b, 0]
            o_tilt[b, 1] = tilt[b, 1]
            continue
        x, y, z, vx, vy, vz, cx, cy, cz, tx, ty = control_step(
            pos[b, 0], pos[b, 1], pos[b, 2], vel[b, 0], vel[b, 1], vel[b, 2],
            v_cmd[b, 0], v_cmd[b, 1], v_cmd[b, 2], tilt[b, 0], tilt[b, 1],
            cmd[b, 0], cmd[b, 1], cmd[b, 2], wind[b, 0], wind[b, 1], dt, n_sub, P,
        )  # fmt: skip
        o_pos[b, 0], o_pos[b, 1], o_pos[b, 2] = x, y, z
        o_vel[b, 0], o_vel[b, 1], o_vel[b, 2] = vx, vy, vz
        o_acc[b, 0] = (vx - vel[b, 0]) / dt
        o_acc[b, 1] = (vy - vel[b, 1]) / dt
        o_acc[b, 2] = (vz - vel[b, 2]) / dt
        o_vcmd[b, 0], o_vcmd[b, 1], o_vcmd[b, 2] = cx, cy, cz
        o_tilt[b, 0], o_tilt[b, 1] = tx, ty


@njit(cache=True, error_model="numpy", parallel=True)
def _plan_kernel(pos, vel, v_cmd, tilt, hold, plans, sm, frames, dt, n_sub, P, out):
    """:meth:`FlightModel.fly_plan` of the AR.Drone (still air), every plan in one pass."""
    for m in prange(pos.shape[0]):
        x, y, z = pos[m, 0], pos[m, 1], pos[m, 2]
        vx, vy, vz = vel[m, 0], vel[m, 1], vel[m, 2]
        cx, cy, cz = v_cmd[m, 0], v_cmd[m, 1], v_cmd[m, 2]
        tx, ty = tilt[m, 0], tilt[m, 1]
        ax, ay, az = hold[m, 0], hold[m, 1], hold[m, 2]
        for k in range(plans.shape[1]):
            for _ in range(frames):
                ax, ay, az = low_pass(sm, ax, ay, az, plans, m, k)
                x, y, z, vx, vy, vz, cx, cy, cz, tx, ty = control_step(
                    x, y, z, vx, vy, vz, cx, cy, cz, tx, ty, ax, ay, az, 0.0, 0.0, dt, n_sub, P
                )
            out[m, k, 0], out[m, k, 1], out[m, k, 2] = x, y, z


class ARDroneFlight(SubSteppedFlight):
    """AR.Drone 2.0 behind the thesis's velocity-command node (see the module docstring).

    Args:
        params: the vehicle (default :data:`~nasfm.sim.flight.vehicles.ARDRONE`).
        sub_rate: sub-step rate of the on-board loop, Hz (>= 200).
        plan_rate: its sub-step rate in the plans :meth:`fly_plan` flies, Hz (> 0; at most
            ``sub_rate``; default :data:`PLAN_RATE_ARDRONE`).
    """

    name: ClassVar[str] = "ardrone"
    #: the vehicle flown when none is given
    default_vehicle: ClassVar[Frozen | None] = ARDRONE

    def __init__(self, params: ARDroneParams = ARDRONE, sub_rate: float = 240.0,
                 plan_rate: float = PLAN_RATE_ARDRONE):  # fmt: skip
        super().__init__(sub_rate)
        if not 0.0 < plan_rate <= self.sub_rate:
            raise ValueError(f"plan_rate = {plan_rate} Hz: use a rate in (0, sub_rate = "
                             f"{self.sub_rate:g} Hz]")  # fmt: skip
        self.plan_rate = float(plan_rate)
        self.params = params
        p = params
        self._P = np.array(
            [p.a_max, p.v_max, p.vz_max, p.tilt_max, p.tau_velocity, p.tau_tilt, p.tau_vz,
             p.az_max, p.drag, p.gravity]
        )  # fmt: skip

    def initial(self, pos: np.ndarray, vel: np.ndarray) -> ARDroneState:
        """Trimmed flight: the velocity command equal to the velocity (clipped to the limits).

        Args:
            pos: (B, 3) m, world frame.
            vel: (B, 3) m/s, world frame.
        """
        pos, vel = batch_pos_vel(pos, vel)
        B = pos.shape[0]
        v_cmd = vel.copy()
        ch = np.hypot(v_cmd[:, 0], v_cmd[:, 1])
        scale = np.minimum(1.0, self.params.v_max / np.maximum(ch, 1e-300))
        v_cmd[:, :2] *= scale[:, None]
        v_cmd[:, 2] = np.clip(v_cmd[:, 2], -self.params.vz_max, self.params.vz_max)
        # the trim tilt that holds the velocity against the drag (0 at rest)
        tilt = np.clip(
            np.arctan(self.params.drag * vel[:, :2] / self.params.gravity),
            -self.params.tilt_max,
            self.params.tilt_max,
        )
        return ARDroneState(pos=pos, vel=vel, acc=np.zeros((B, 3)), v_cmd=v_cmd, tilt=tilt)

    def kernel(self):
        """The velocity-loop kernel and its parameter vector."""
        return _ardrone_kernel, (self._P,)

    @property
    def response_time(self) -> float:
        """The velocity loop's rise time (:data:`RISE_TIME_ARDRONE` for the documented
        vehicle; about ``tau_velocity + tau_tilt`` for another)."""
        p = self.params
        return (
            RISE_TIME_ARDRONE
            * (p.tau_velocity + p.tau_tilt)
            / (ARDRONE.tau_velocity + ARDRONE.tau_tilt)
        )

    def fly_plan(
        self,
        state: ARDroneState,
        plans: np.ndarray,
        hold: np.ndarray,
        smoothing: float,
        frames_per_knot: int,
        dt: float,
    ) -> np.ndarray:
        """:meth:`FlightModel.fly_plan` in one fused kernel, in still air (a planner does not
        know the wind), the on-board loop at ``plan_rate`` sub-steps: with ``plan_rate =
        sub_rate`` the same numbers as the generic loop without wind."""
        f64 = np.float64
        plans = np.ascontiguousarray(plans, f64)
        out = np.empty((plans.shape[0], plans.shape[1], 3))
        threads_for(plans.shape[0])
        _plan_kernel(*(np.ascontiguousarray(a, f64) for a in (state.pos, state.vel, state.v_cmd,
                                                              state.tilt, hold)),
                     plans, float(smoothing), int(frames_per_knot), float(dt),
                     substeps(dt, self.plan_rate), self._P, out)  # fmt: skip
        return out
