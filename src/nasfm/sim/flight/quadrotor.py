"""A rigid-body quadrotor with its on-board cascaded autopilot (flight model ``quadrotor``).

The policy's command — an acceleration in the world frame, m/s², ``(B, 3)`` —
is a *setpoint* for an autopilot like a real one, not an acceleration the
drone obeys. Every sub-step (``sub_rate`` Hz, >= 200, default 240 Hz: 8
sub-steps per 1/30 s control step) the autopilot runs, then the body moves:

1. the command is clipped per axis to ``a_max``; above ``v_max`` a braking
   term ``-k_v_limit (|v| - v_max) v/|v|`` is added;
2. thrust vector ``F = m (a + g e_z)`` (RotorPy's cmd_acc input is ``F / m``),
   its vertical part floored at ``min_thrust_fraction`` of the weight and its
   tilt from vertical limited to ``tilt_max`` (horizontal part shortened);
3. desired attitude: body z along F, heading fixed (body y ⟂ world x, as
   RotorPy's cmd_acc); collective thrust ``F · z_B`` (current body z);
4. attitude P: the attitude error ``e = ½ vee(R_dᵀR − RᵀR_d)`` (rad) gives a
   body-rate setpoint ``-(kp_att/kd_att) e`` clipped to ``rate_max``;
5. body-rate P of gain ``kd_att``: the angular acceleration setpoint, the
   moments ``J α + Ω × JΩ``;
6. mixer: rotor thrusts from [thrust, moments], rotor speeds
   ``sqrt(f / k_thrust)`` clipped to [rotor_speed_min, rotor_speed_max].

Steps 4-5 equal RotorPy's attitude PD ``J(-kp e - kd Ω) + Ω × JΩ`` while the
rate setpoint is inside its limit. The rotor speed setpoints are held over the
sub-step (a zero-order hold, like RotorPy's ``Multirotor.step``) while the
state — position, velocity, attitude quaternion, body rates and the four rotor
speeds with their first-order lag ``tau_motor`` — is integrated by one
explicit-midpoint step (``integrator="midpoint"``, second order, the default:
within 0.1 mm of RotorPy's tightly-toleranced RK45 over 3 s of varied flight)
or one classical Runge-Kutta step (``"rk4"``: within 1e-8 m, 1.6x the cost);
the quaternion is renormalised after each sub-step. Forces: rotor thrust and yaw moment ∝ ω²,
rotor drag (H force) and inflow ∝ ω × local airspeed, parasitic drag ∝
|airspeed|², gravity; the airspeed is relative to the ``wind`` argument.
Ground contact: the centre of mass never goes below z = 0 (z clamped, downward
speed removed); the simulator's contact stage keeps the collision sphere out.

With the Crazyflie defaults and no drag, the horizontal acceleration follows a
step of the setpoint with a 63 % rise time of 0.14 s
(:data:`RISE_TIME_CRAZYFLIE`, the slow pole of the attitude loop) and under
1 % overshoot, the vertical one in 0.08 s (the motor lag); measured by
``tests/test_flight_quadrotor.py``. The autopilot has no velocity feedback (as
RotorPy's cmd_acc), so rotor drag — about 0.25 (m/s²)/(m/s) at hover for the
Crazyflie — makes the realised acceleration fall short of the setpoint in
fast flight.

Frames: world z up (ROS REP 103); body FLU; quaternion ``[x, y, z, w]``
(scalar last, as scipy and RotorPy) rotating body vectors into the world.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np
from numba import njit, prange

from ...config import Frozen
from .base import FlightState, SubSteppedFlight, batch_pos_vel
from .ideal import IdealFlight
from .quadrotor_dynamics import autopilot, axpy, derivative, param_vector, rk4_step
from .vehicles import CRAZYFLIE, QuadrotorParams

__all__ = [
    "INTEGRATORS",
    "RISE_TIME_CRAZYFLIE",
    "QuadrotorFlight",
    "QuadrotorState",
    "fly_env",
    "write_env",
]

#: sub-step integrators: classical Runge-Kutta (4th order) and explicit midpoint (2nd order)
INTEGRATORS = ("rk4", "midpoint")

#: 63 % rise time of the horizontal acceleration after a setpoint step, Crazyflie, no drag, s
RISE_TIME_CRAZYFLIE = 0.14


@dataclasses.dataclass(frozen=True)
class QuadrotorState(FlightState):
    """The quadrotor's state; every array has the batch axis first.

    Attributes:
        pos: (B, 3) m, world frame.
        vel: (B, 3) m/s, world frame.
        acc: (B, 3) m/s², mean acceleration over the last control step.
        quat: (B, 4) attitude quaternion [x, y, z, w], body to world, unit norm.
        rate: (B, 3) rad/s, body rates in the body frame.
        rotor: (B, 4) rad/s, rotor speeds.
    """

    quat: np.ndarray
    rate: np.ndarray
    rotor: np.ndarray


@njit(cache=True, error_model="numpy")
def fly_env(b, pos, vel, quat, rate, rotor, cmd, wind, h, n_sub, rk4, P, mixer, rpos, rdir):
    """Environment b's ``n_sub`` sub-steps of ``h`` s from the arrays' row b (the module docstring).

    Returns:
        (s, px, py, pz): the 14-tuple (v, q, Ω, ω) of :mod:`.quadrotor_dynamics` and the
        position, m, after the control step (before the simulator's contacts).

    Compiled once on its own (``b`` an int64: ``np.int64(b)`` from a ``prange``) and called by
    this model's kernel and the step's fused kernel (:mod:`nasfm.sim.fused_flight`): its
    compile, most of the model's, is paid once; the call costs nothing beside 8 sub-steps.
    """
    px = pos[b, 0]
    py = pos[b, 1]
    pz = pos[b, 2]
    s = (
        vel[b, 0], vel[b, 1], vel[b, 2], quat[b, 0], quat[b, 1], quat[b, 2], quat[b, 3],
        rate[b, 0], rate[b, 1], rate[b, 2], rotor[b, 0], rotor[b, 1], rotor[b, 2], rotor[b, 3],
    )  # fmt: skip
    ax = cmd[b, 0]
    ay = cmd[b, 1]
    az = cmd[b, 2]
    wdx = wind[b, 0]
    wdy = wind[b, 1]
    wdz = wind[b, 2]
    for _ in range(n_sub):
        # the autopilot's rotor setpoints are held over the sub-step
        c = autopilot(s, ax, ay, az, P, mixer)
        k1 = derivative(s, c, wdx, wdy, wdz, P, rpos, rdir)
        if rk4:  # classical Runge-Kutta
            s2 = axpy(s, k1, 0.5 * h)
            k2 = derivative(s2, c, wdx, wdy, wdz, P, rpos, rdir)
            s3 = axpy(s, k2, 0.5 * h)
            k3 = derivative(s3, c, wdx, wdy, wdz, P, rpos, rdir)
            s4 = axpy(s, k3, h)
            k4 = derivative(s4, c, wdx, wdy, wdz, P, rpos, rdir)
            # position: its slopes are the stage velocities
            px += h / 6.0 * (s[0] + 2.0 * s2[0] + 2.0 * s3[0] + s4[0])
            py += h / 6.0 * (s[1] + 2.0 * s2[1] + 2.0 * s3[1] + s4[1])
            pz += h / 6.0 * (s[2] + 2.0 * s2[2] + 2.0 * s3[2] + s4[2])
            s = rk4_step(s, k1, k2, k3, k4, h)
        else:  # explicit midpoint (second order)
            s2 = axpy(s, k1, 0.5 * h)
            k2 = derivative(s2, c, wdx, wdy, wdz, P, rpos, rdir)
            px += h * s2[0]
            py += h * s2[1]
            pz += h * s2[2]
            s = rk4_step(s, k2, k2, k2, k2, h)
        if pz < 0.0:  # ground: no falling through z = 0
            pz = 0.0
            if s[2] < 0.0:
                s = (s[0], s[1], 0.0) + s[3:]
    return s, px, py, pz


@njit(cache=True, error_model="numpy", inline="always")
def write_env(b, s, vel, dt, o_acc, o_quat, o_rate, o_rotor):
    """Environment b's realised mean acceleration (against ``vel``, m/s), attitude, rates and
    rotor speeds from the sub-steps' 14-tuple ``s``."""
    for i in range(3):
        o_acc[b, i] = (s[i] - vel[b, i]) / dt
        o_rate[b, i] = s[7 + i]
    for i in range(4):
        o_quat[b, i] = s[3 + i]
        o_rotor[b, i] = s[10 + i]


@njit(cache=True, error_model="numpy", parallel=True)
def _quad_kernel(
    pos, vel, acc, quat, rate, rotor, cmd, wind, active, dt, n_sub, rk4, P, mixer, rpos, rdir,
    o_pos, o_vel, o_acc, o_quat, o_rate, o_rotor,
):  # fmt: skip
    B = pos.shape[0]
    h = dt / n_sub
    for b in prange(B):
        if not active[b]:
            for i in range(3):
                o_pos[b, i] = pos[b, i]
                o_vel[b, i] = vel[b, i]
                o_acc[b, i] = acc[b, i]
                o_rate[b, i] = rate[b, i]
            for i in range(4):
                o_quat[b, i] = quat[b, i]
                o_rotor[b, i] = rotor[b, i]
            continue
        s, px, py, pz = fly_env(np.int64(b), pos, vel, quat, rate, rotor, cmd, wind, h, n_sub,
                                rk4, P, mixer, rpos, rdir)  # fmt: skip
        o_pos[b, 0] = px
        o_pos[b, 1] = py
        o_pos[b, 2] = pz
        for i in range(3):
            o_vel[b, i] = s[i]
        write_env(b, s, vel, dt, o_acc, o_quat, o_rate, o_rotor)


class QuadrotorFlight(SubSteppedFlight):
    """Rigid-body quadrotor behind an on-board cascaded autopilot (see the module docstring).

    Args:
        params: the vehicle and its autopilot (default: the Crazyflie 2.x).
        sub_rate: sub-step rate, Hz (>= 200); a control step of ``dt`` runs
            ``ceil(dt * sub_rate)`` sub-steps (8 at 240 Hz and dt = 1/30 s).
        integrator: ``"midpoint"`` (2nd order, default) or ``"rk4"`` (:data:`INTEGRATORS`).
    """

    name: ClassVar[str] = "quadrotor"
    #: the vehicle flown when none is given
    default_vehicle: ClassVar[Frozen | None] = CRAZYFLIE

    def __init__(
        self,
        params: QuadrotorParams = CRAZYFLIE,
        sub_rate: float = 240.0,
        integrator: str = "midpoint",
    ):
        super().__init__(sub_rate)
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator = {integrator!r}: use one of {', '.join(INTEGRATORS)}")
        self.integrator = integrator
        self.params = params
        self._P = param_vector(params)
        self._mixer = np.ascontiguousarray(params.mixer)
        self._rpos = np.ascontiguousarray(params.rotor_positions)
        self._rdir = np.asarray(params.rotor_directions, dtype=np.float64)

    def initial(self, pos: np.ndarray, vel: np.ndarray) -> QuadrotorState:
        """Level, not rotating, rotors at hover speed.

        Args:
            pos: (B, 3) m, world frame.
            vel: (B, 3) m/s, world frame.
        """
        pos, vel = batch_pos_vel(pos, vel)
        B = pos.shape[0]
        quat = np.zeros((B, 4))
        quat[:, 3] = 1.0
        return QuadrotorState(
            pos=pos,
            vel=vel,
            acc=np.zeros((B, 3)),
            quat=quat,
            rate=np.zeros((B, 3)),
            rotor=np.full((B, 4), self.params.hover_rotor_speed),
        )

    @property
    def response_time(self) -> float:
        """The documented vehicle's rise time (:data:`RISE_TIME_CRAZYFLIE`; the step test)."""
        return RISE_TIME_CRAZYFLIE

    def planner(self) -> IdealFlight:
        """The ideal point mass with this vehicle's command limits: the autopilot follows an
        acceleration setpoint within 0.14 s, and the expert planning through the rigid body
        itself (the generic :meth:`fly_plan` loop) flew 8x slower for a mean metric higher by
        under 0.01 (L, Lab, C under quadrotor + mocap + gusts, 4 validation environments each)."""
        return IdealFlight(a_max=self.params.a_max, v_max=self.params.v_max)

    def kernel(self):
        """The rigid-body kernel and its parameters (integrator, vehicle, mixer, rotors)."""
        rk4 = self.integrator == "rk4"
        return _quad_kernel, (rk4, self._P, self._mixer, self._rpos, self._rdir)
