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
import math
from typing import ClassVar

import numpy as np
from numba import njit, prange

from .base import FlightModel, FlightState, batch_pos_vel, run_kernel, substeps
from .vehicles import CRAZYFLIE, QuadrotorParams

__all__ = ["INTEGRATORS", "RISE_TIME_CRAZYFLIE", "QuadrotorFlight", "QuadrotorState"]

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


# indices into the parameter vector handed to the kernel
_MASS, _IXX, _IYY, _IZZ, _KT, _KM, _KD, _KZ, _CDX, _CDY, _CDZ, _TAU = range(12)
_WMIN, _WMAX, _G, _KP, _KDATT, _TILT, _RATE, _AMAX, _VMAX, _KV, _FZMIN = range(12, 23)
_IIXX, _IIYY, _IIZZ, _IKT = range(23, 27)  # reciprocals


def _param_vector(p: QuadrotorParams) -> np.ndarray:
    return np.array(
        [
            p.mass, p.ixx, p.iyy, p.izz, p.k_thrust, p.k_moment, p.k_rotor_drag, p.k_inflow,
            p.c_drag[0], p.c_drag[1], p.c_drag[2], p.tau_motor,
            p.rotor_speed_min, p.rotor_speed_max, p.gravity, p.kp_att, p.kd_att,
            math.tan(p.tilt_max), p.rate_max, p.a_max, p.v_max, p.k_v_limit,
            p.min_thrust_fraction * p.mass * p.gravity,
            1.0 / p.ixx, 1.0 / p.iyy, 1.0 / p.izz, 1.0 / p.k_thrust,
        ]
    )  # fmt: skip


@njit(cache=True, inline="always")
def _rotation(qx, qy, qz, qw):
    """Rotation matrix (row major, 9 values) of a quaternion, normalising it."""
    s = 2.0 / (qx * qx + qy * qy + qz * qz + qw * qw)
    r00 = 1.0 - s * (qy * qy + qz * qz)
    r01 = s * (qx * qy - qz * qw)
    r02 = s * (qx * qz + qy * qw)
    r10 = s * (qx * qy + qz * qw)
    r11 = 1.0 - s * (qx * qx + qz * qz)
    r12 = s * (qy * qz - qx * qw)
    r20 = s * (qx * qz - qy * qw)
    r21 = s * (qy * qz + qx * qw)
    r22 = 1.0 - s * (qx * qx + qy * qy)
    return r00, r01, r02, r10, r11, r12, r20, r21, r22


@njit(cache=True, inline="always")
def _autopilot(s, ax, ay, az, P, mixer):
    """Rotor speed setpoints (4 values, rad/s) for an acceleration setpoint (m/s², world).

    ``s`` is the 14-tuple (v, q, Ω, ω) of :func:`_deriv`.
    """
    vx, vy, vz, qx, qy, qz, qw, wx, wy, wz = s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9]  # noqa: E501  # fmt: skip
    amax = P[_AMAX]
    ax = min(max(ax, -amax), amax)
    ay = min(max(ay, -amax), amax)
    az = min(max(az, -amax), amax)
    sp = math.sqrt(vx * vx + vy * vy + vz * vz)
    if sp > P[_VMAX]:
        k = P[_KV] * (sp - P[_VMAX]) / sp
        ax -= k * vx
        ay -= k * vy
        az -= k * vz
    m = P[_MASS]
    fx = m * ax
    fy = m * ay
    fz = max(m * (az + P[_G]), P[_FZMIN])
    h = math.sqrt(fx * fx + fy * fy)
    hmax = fz * P[_TILT]
    if h > hmax:
        fx *= hmax / h
        fy *= hmax / h
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(qx, qy, qz, qw)
    thrust = max(fx * r02 + fy * r12 + fz * r22, 0.0)
    # desired attitude: columns b1, b2, b3 (b3 along F, b2 = b3 x e_x normalised)
    fn = math.sqrt(fx * fx + fy * fy + fz * fz)
    b3x = fx / fn
    b3y = fy / fn
    b3z = fz / fn
    n2 = math.sqrt(b3z * b3z + b3y * b3y)
    b2y = b3z / n2
    b2z = -b3y / n2
    b1x = b2y * b3z - b2z * b3y
    b1y = b2z * b3x
    b1z = -b2y * b3x
    # M = R_d^T R: M_ij = b_i . (column j of R); e = 1/2 vee(M - M^T)
    m01 = b1x * r01 + b1y * r11 + b1z * r21
    m02 = b1x * r02 + b1y * r12 + b1z * r22
    m10 = b2y * r10 + b2z * r20
    m12 = b2y * r12 + b2z * r22
    m20 = b3x * r00 + b3y * r10 + b3z * r20
    m21 = b3x * r01 + b3y * r11 + b3z * r21
    ex = 0.5 * (m21 - m12)
    ey = 0.5 * (m02 - m20)
    ez = 0.5 * (m10 - m01)
    # attitude P -> body-rate setpoint (limited) -> body-rate P
    ka = P[_KP] / P[_KDATT]
    rdx = -ka * ex
    rdy = -ka * ey
    rdz = -ka * ez
    rn = math.sqrt(rdx * rdx + rdy * rdy + rdz * rdz)
    if rn > P[_RATE]:
        rdx *= P[_RATE] / rn
        rdy *= P[_RATE] / rn
        rdz *= P[_RATE] / rn
    kd = P[_KDATT]
    ixx = P[_IXX]
    iyy = P[_IYY]
    izz = P[_IZZ]
    mx = ixx * kd * (rdx - wx) + (wy * izz * wz - wz * iyy * wy)
    my = iyy * kd * (rdy - wy) + (wz * ixx * wx - wx * izz * wz)
    mz = izz * kd * (rdz - wz) + (wx * iyy * wy - wy * ixx * wx)
    return (
        _rotor_speed(mixer, 0, thrust, mx, my, mz, P),
        _rotor_speed(mixer, 1, thrust, mx, my, mz, P),
        _rotor_speed(mixer, 2, thrust, mx, my, mz, P),
        _rotor_speed(mixer, 3, thrust, mx, my, mz, P),
    )


@njit(cache=True, inline="always")
def _rotor_speed(mixer, i, thrust, mx, my, mz, P):
    """Speed setpoint of rotor i (rad/s) from the mixer, clipped to the rotor's limits."""
    f = mixer[i, 0] * thrust + mixer[i, 1] * mx + mixer[i, 2] * my + mixer[i, 3] * mz
    w = math.sqrt(abs(f) * P[_IKT])
    if f < 0.0:
        w = -w
    return min(max(w, P[_WMIN]), P[_WMAX])


@njit(cache=True, inline="always")
def _rotor_wrench(rpos, rdir, i, om, ux, uy, uz, wx, wy, wz, P):
    """Force and moment (body frame, N and N·m) of rotor i turning at ``om`` rad/s."""
    px = rpos[i, 0]
    py = rpos[i, 1]
    pz = rpos[i, 2]
    lx = ux + (wy * pz - wz * py)
    ly = uy + (wz * px - wx * pz)
    lz = uz + (wx * py - wy * px)
    hx = -om * P[_KD] * lx
    hy = -om * P[_KD] * ly
    hz = P[_KT] * om * om - om * P[_KZ] * lz
    mx = py * hz - pz * hy
    my = pz * hx - px * hz
    mz = px * hy - py * hx + rdir[i] * P[_KM] * om * om
    return hx, hy, hz, mx, my, mz


@njit(cache=True, inline="always")
def _deriv(s, c, windx, windy, windz, P, rpos, rdir):
    """Time derivative of ``s`` = (v (3), q (4), Ω (3), ω (4)) under rotor setpoints ``c`` (4)."""
    vx, vy, vz, qx, qy, qz, qw, wx, wy, wz = s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9]  # noqa: E501  # fmt: skip
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(qx, qy, qz, qw)
    ax = vx - windx
    ay = vy - windy
    az = vz - windz
    ux = r00 * ax + r10 * ay + r20 * az
    uy = r01 * ax + r11 * ay + r21 * az
    uz = r02 * ax + r12 * ay + r22 * az
    f0 = _rotor_wrench(rpos, rdir, 0, s[10], ux, uy, uz, wx, wy, wz, P)
    f1 = _rotor_wrench(rpos, rdir, 1, s[11], ux, uy, uz, wx, wy, wz, P)
    f2 = _rotor_wrench(rpos, rdir, 2, s[12], ux, uy, uz, wx, wy, wz, P)
    f3 = _rotor_wrench(rpos, rdir, 3, s[13], ux, uy, uz, wx, wy, wz, P)
    un = math.sqrt(ux * ux + uy * uy + uz * uz)
    fbx = f0[0] + f1[0] + f2[0] + f3[0] - un * P[_CDX] * ux
    fby = f0[1] + f1[1] + f2[1] + f3[1] - un * P[_CDY] * uy
    fbz = f0[2] + f1[2] + f2[2] + f3[2] - un * P[_CDZ] * uz
    mx = f0[3] + f1[3] + f2[3] + f3[3]
    my = f0[4] + f1[4] + f2[4] + f3[4]
    mz = f0[5] + f1[5] + f2[5] + f3[5]
    im = 1.0 / P[_MASS]
    ixx = P[_IXX]
    iyy = P[_IYY]
    izz = P[_IZZ]
    it = 1.0 / P[_TAU]
    return (
        (r00 * fbx + r01 * fby + r02 * fbz) * im,
        (r10 * fbx + r11 * fby + r12 * fbz) * im,
        (r20 * fbx + r21 * fby + r22 * fbz) * im - P[_G],
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy + qz * wx - qx * wz),
        0.5 * (qw * wz + qx * wy - qy * wx),
        -0.5 * (qx * wx + qy * wy + qz * wz),
        (mx - (wy * izz * wz - wz * iyy * wy)) * P[_IIXX],
        (my - (wz * ixx * wx - wx * izz * wz)) * P[_IIYY],
        (mz - (wx * iyy * wy - wy * ixx * wx)) * P[_IIZZ],
        (c[0] - s[10]) * it,
        (c[1] - s[11]) * it,
        (c[2] - s[12]) * it,
        (c[3] - s[13]) * it,
    )


@njit(cache=True, inline="always")
def _axpy(s, k, c):
    """The 14-tuple ``s + c k``."""
    return (
        s[0] + c * k[0], s[1] + c * k[1], s[2] + c * k[2], s[3] + c * k[3], s[4] + c * k[4],
        s[5] + c * k[5], s[6] + c * k[6], s[7] + c * k[7], s[8] + c * k[8], s[9] + c * k[9],
        s[10] + c * k[10], s[11] + c * k[11], s[12] + c * k[12], s[13] + c * k[13],
    )  # fmt: skip


@njit(cache=True, inline="always")
def _rk4_sum(k1, k2, k3, k4, i):
    return k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]


@njit(cache=True, inline="always")
def _rk4(s, k1, k2, k3, k4, h):
    """One RK4 update of the 14-tuple ``s`` from its stage slopes; quaternion renormalised."""
    c = h / 6.0
    qx = s[3] + c * _rk4_sum(k1, k2, k3, k4, 3)
    qy = s[4] + c * _rk4_sum(k1, k2, k3, k4, 4)
    qz = s[5] + c * _rk4_sum(k1, k2, k3, k4, 5)
    qw = s[6] + c * _rk4_sum(k1, k2, k3, k4, 6)
    qn = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    return (
        s[0] + c * _rk4_sum(k1, k2, k3, k4, 0),
        s[1] + c * _rk4_sum(k1, k2, k3, k4, 1),
        s[2] + c * _rk4_sum(k1, k2, k3, k4, 2),
        qx * qn, qy * qn, qz * qn, qw * qn,
        s[7] + c * _rk4_sum(k1, k2, k3, k4, 7),
        s[8] + c * _rk4_sum(k1, k2, k3, k4, 8),
        s[9] + c * _rk4_sum(k1, k2, k3, k4, 9),
        s[10] + c * _rk4_sum(k1, k2, k3, k4, 10),
        s[11] + c * _rk4_sum(k1, k2, k3, k4, 11),
        s[12] + c * _rk4_sum(k1, k2, k3, k4, 12),
        s[13] + c * _rk4_sum(k1, k2, k3, k4, 13),
    )  # fmt: skip


@njit(cache=True, parallel=True)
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
            c = _autopilot(s, ax, ay, az, P, mixer)
            k1 = _deriv(s, c, wdx, wdy, wdz, P, rpos, rdir)
            if rk4:  # classical Runge-Kutta
                s2 = _axpy(s, k1, 0.5 * h)
                k2 = _deriv(s2, c, wdx, wdy, wdz, P, rpos, rdir)
                s3 = _axpy(s, k2, 0.5 * h)
                k3 = _deriv(s3, c, wdx, wdy, wdz, P, rpos, rdir)
                s4 = _axpy(s, k3, h)
                k4 = _deriv(s4, c, wdx, wdy, wdz, P, rpos, rdir)
                # position: its slopes are the stage velocities
                px += h / 6.0 * (s[0] + 2.0 * s2[0] + 2.0 * s3[0] + s4[0])
                py += h / 6.0 * (s[1] + 2.0 * s2[1] + 2.0 * s3[1] + s4[1])
                pz += h / 6.0 * (s[2] + 2.0 * s2[2] + 2.0 * s3[2] + s4[2])
                s = _rk4(s, k1, k2, k3, k4, h)
            else:  # explicit midpoint (second order)
                s2 = _axpy(s, k1, 0.5 * h)
                k2 = _deriv(s2, c, wdx, wdy, wdz, P, rpos, rdir)
                px += h * s2[0]
                py += h * s2[1]
                pz += h * s2[2]
                s = _rk4(s, k2, k2, k2, k2, h)
            if pz < 0.0:  # ground: no falling through z = 0
                pz = 0.0
                if s[2] < 0.0:
                    s = (s[0], s[1], 0.0) + s[3:]
        o_pos[b, 0] = px
        o_pos[b, 1] = py
        o_pos[b, 2] = pz
        for i in range(3):
            o_vel[b, i] = s[i]
            o_acc[b, i] = (s[i] - vel[b, i]) / dt
            o_rate[b, i] = s[7 + i]
        for i in range(4):
            o_quat[b, i] = s[3 + i]
            o_rotor[b, i] = s[10 + i]


class QuadrotorFlight(FlightModel):
    """Rigid-body quadrotor behind an on-board cascaded autopilot (see the module docstring).

    Args:
        params: the vehicle and its autopilot (default: the Crazyflie 2.x).
        sub_rate: sub-step rate, Hz (>= 200); a control step of ``dt`` runs
            ``ceil(dt * sub_rate)`` sub-steps (8 at 240 Hz and dt = 1/30 s).
        integrator: ``"midpoint"`` (2nd order, default) or ``"rk4"`` (:data:`INTEGRATORS`).
    """

    name: ClassVar[str] = "quadrotor"

    def __init__(
        self,
        params: QuadrotorParams = CRAZYFLIE,
        sub_rate: float = 240.0,
        integrator: str = "midpoint",
    ):
        if not sub_rate >= 200.0:
            raise ValueError(f"sub_rate = {sub_rate} Hz: use at least 200 Hz")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator = {integrator!r}: use one of {', '.join(INTEGRATORS)}")
        self.integrator = integrator
        self.params = params
        self.sub_rate = float(sub_rate)
        self._P = _param_vector(params)
        self._mixer = np.ascontiguousarray(params.mixer)
        self._rpos = np.ascontiguousarray(params.rotor_positions)
        self._rdir = np.asarray(params.rotor_directions, dtype=np.float64)

    def substeps(self, dt: float) -> int:
        """Number of sub-steps in a control step of ``dt`` seconds."""
        return substeps(dt, self.sub_rate)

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

    def integrate(
        self,
        state: QuadrotorState,
        command: np.ndarray,
        dt: float,
        active: np.ndarray,
        wind: np.ndarray | None = None,
    ) -> QuadrotorState:
        """Fly one control step (see :meth:`FlightModel.integrate`).

        Args:
            state: the drone at time t.
            command: (B, 3) m/s², acceleration setpoint, world frame.
            dt: control step, s.
            active: (B,) bool.
            wind: (B, 3) m/s, air velocity at the drone, world frame (None: still air).
        """
        params = (self.integrator == "rk4", self._P, self._mixer, self._rpos, self._rdir)
        return run_kernel(_quad_kernel, state, command, dt, active, wind, self.substeps(dt),
                          params)  # fmt: skip
