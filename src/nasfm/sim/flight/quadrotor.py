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
classical Runge-Kutta (RK4) step. Forces: rotor thrust and yaw moment ∝ ω²,
rotor drag (H force) and inflow ∝ ω × local airspeed, parasitic drag ∝
|airspeed|², gravity; the airspeed is relative to the ``wind`` argument.
Ground contact: the centre of mass never goes below z = 0 (z clamped, downward
speed removed); the simulator's contact stage keeps the collision sphere out.

With the Crazyflie defaults the horizontal acceleration follows a step of the
setpoint with a 63 % rise time of about 0.18 s and a small overshoot (measured
by ``tests/test_flight_quadrotor.py``; :data:`RISE_TIME_CRAZYFLIE`).

Frames: world z up (ROS REP 103); body FLU; quaternion ``[x, y, z, w]``
(scalar last, as scipy and RotorPy) rotating body vectors into the world.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np
from numba import njit, prange

from nasfm._threads import threads_for

from .base import FlightModel, FlightState
from .vehicles import CRAZYFLIE, QuadrotorParams

__all__ = ["RISE_TIME_CRAZYFLIE", "QuadrotorFlight", "QuadrotorState"]

#: 63 % rise time of the horizontal acceleration after a setpoint step, Crazyflie defaults, s
RISE_TIME_CRAZYFLIE = 0.18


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


def _param_vector(p: QuadrotorParams) -> np.ndarray:
    return np.array(
        [
            p.mass, p.ixx, p.iyy, p.izz, p.k_thrust, p.k_moment, p.k_rotor_drag, p.k_inflow,
            p.c_drag[0], p.c_drag[1], p.c_drag[2], p.tau_motor,
            p.rotor_speed_min, p.rotor_speed_max, p.gravity, p.kp_att, p.kd_att,
            math.tan(p.tilt_max), p.rate_max, p.a_max, p.v_max, p.k_v_limit,
            p.min_thrust_fraction * p.mass * p.gravity,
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
def _autopilot(vx, vy, vz, qx, qy, qz, qw, wx, wy, wz, ax, ay, az, P, mixer, out):
    """Rotor speed setpoints (rad/s) into ``out`` (4,) for an acceleration setpoint."""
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
    b2x = 0.0
    b2y = b3z / n2
    b2z = -b3y / n2
    b1x = b2y * b3z - b2z * b3y
    b1y = b2z * b3x - b2x * b3z
    b1z = b2x * b3y - b2y * b3x
    # M = R_d^T R: M_ij = b_i . (column j of R); e = 1/2 vee(M - M^T)
    m01 = b1x * r01 + b1y * r11 + b1z * r21
    m02 = b1x * r02 + b1y * r12 + b1z * r22
    m10 = b2x * r00 + b2y * r10 + b2z * r20
    m12 = b2x * r02 + b2y * r12 + b2z * r22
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
    kt = P[_KT]
    for i in range(4):
        f = mixer[i, 0] * thrust + mixer[i, 1] * mx + mixer[i, 2] * my + mixer[i, 3] * mz
        w = math.sqrt(abs(f) / kt)
        if f < 0.0:
            w = -w
        out[i] = min(max(w, P[_WMIN]), P[_WMAX])


@njit(cache=True, inline="always")
def _deriv(vx, vy, vz, qx, qy, qz, qw, wx, wy, wz, o, oc, windx, windy, windz, P, rpos, rdir, d):
    """Time derivatives into ``d`` (17,): p (3), v (3), q (4), Ω (3), rotor speeds (4)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = _rotation(qx, qy, qz, qw)
    ax = vx - windx
    ay = vy - windy
    az = vz - windz
    ux = r00 * ax + r10 * ay + r20 * az
    uy = r01 * ax + r11 * ay + r21 * az
    uz = r02 * ax + r12 * ay + r22 * az
    kt = P[_KT]
    kd = P[_KD]
    kz = P[_KZ]
    km = P[_KM]
    fbx = 0.0
    fby = 0.0
    fbz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(4):
        px = rpos[i, 0]
        py = rpos[i, 1]
        pz = rpos[i, 2]
        lx = ux + (wy * pz - wz * py)
        ly = uy + (wz * px - wx * pz)
        lz = uz + (wx * py - wy * px)
        om = o[i]
        hx = -om * kd * lx
        hy = -om * kd * ly
        hz = kt * om * om - om * kz * lz
        fbx += hx
        fby += hy
        fbz += hz
        mx += py * hz - pz * hy
        my += pz * hx - px * hz
        mz += px * hy - py * hx + rdir[i] * km * om * om
    un = math.sqrt(ux * ux + uy * uy + uz * uz)
    fbx -= un * P[_CDX] * ux
    fby -= un * P[_CDY] * uy
    fbz -= un * P[_CDZ] * uz
    im = 1.0 / P[_MASS]
    d[0] = vx
    d[1] = vy
    d[2] = vz
    d[3] = (r00 * fbx + r01 * fby + r02 * fbz) * im
    d[4] = (r10 * fbx + r11 * fby + r12 * fbz) * im
    d[5] = (r20 * fbx + r21 * fby + r22 * fbz) * im - P[_G]
    d[6] = 0.5 * (qw * wx + qy * wz - qz * wy)
    d[7] = 0.5 * (qw * wy + qz * wx - qx * wz)
    d[8] = 0.5 * (qw * wz + qx * wy - qy * wx)
    d[9] = -0.5 * (qx * wx + qy * wy + qz * wz)
    ixx = P[_IXX]
    iyy = P[_IYY]
    izz = P[_IZZ]
    d[10] = (mx - (wy * izz * wz - wz * iyy * wy)) / ixx
    d[11] = (my - (wz * ixx * wx - wx * izz * wz)) / iyy
    d[12] = (mz - (wx * iyy * wy - wy * ixx * wx)) / izz
    it = 1.0 / P[_TAU]
    for i in range(4):
        d[13 + i] = (oc[i] - o[i]) * it


@njit(cache=True, parallel=True)
def _quad_kernel(
    pos, vel, acc, quat, rate, rotor, cmd, wind, active, dt, n_sub, P, mixer, rpos, rdir,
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
        # state vector s: p (3), v (3), q (4), Ω (3), ω (4); small stack arrays
        s = np.empty(17)
        t = np.empty(17)
        k = np.empty((4, 17))
        oc = np.empty(4)
        for i in range(3):
            s[i] = pos[b, i]
            s[3 + i] = vel[b, i]
            s[10 + i] = rate[b, i]
        for i in range(4):
            s[6 + i] = quat[b, i]
            s[13 + i] = rotor[b, i]
        wdx = wind[b, 0]
        wdy = wind[b, 1]
        wdz = wind[b, 2]
        for _ in range(n_sub):
            _autopilot(s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11], s[12],
                       cmd[b, 0], cmd[b, 1], cmd[b, 2], P, mixer, oc)  # fmt: skip
            # classical RK4 with the rotor speed setpoints held over the sub-step
            for j in range(4):
                if j == 0:
                    for i in range(3, 17):
                        t[i] = s[i]
                else:
                    c = 0.5 * h if j < 3 else h
                    for i in range(3, 17):
                        t[i] = s[i] + c * k[j - 1, i]
                _deriv(t[3], t[4], t[5], t[6], t[7], t[8], t[9], t[10], t[11], t[12],
                       t[13:17], oc, wdx, wdy, wdz, P, rpos, rdir, k[j])  # fmt: skip
            for i in range(17):
                s[i] += h / 6.0 * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
            qn = math.sqrt(s[6] * s[6] + s[7] * s[7] + s[8] * s[8] + s[9] * s[9])
            for i in range(6, 10):
                s[i] /= qn
            if s[2] < 0.0:
                s[2] = 0.0
                if s[5] < 0.0:
                    s[5] = 0.0
        for i in range(3):
            o_pos[b, i] = s[i]
            o_vel[b, i] = s[3 + i]
            o_acc[b, i] = (s[3 + i] - vel[b, i]) / dt
            o_rate[b, i] = s[10 + i]
        for i in range(4):
            o_quat[b, i] = s[6 + i]
            o_rotor[b, i] = s[13 + i]


class QuadrotorFlight(FlightModel):
    """Rigid-body quadrotor behind an on-board cascaded autopilot (see the module docstring).

    Args:
        params: the vehicle and its autopilot (default: the Crazyflie 2.x).
        sub_rate: sub-step rate, Hz (>= 200); a control step of ``dt`` runs
            ``ceil(dt * sub_rate)`` sub-steps (8 at 240 Hz and dt = 1/30 s).
    """

    name: ClassVar[str] = "quadrotor"

    def __init__(self, params: QuadrotorParams = CRAZYFLIE, sub_rate: float = 240.0):
        if not sub_rate >= 200.0:
            raise ValueError(f"sub_rate = {sub_rate} Hz: use at least 200 Hz")
        self.params = params
        self.sub_rate = float(sub_rate)
        self._P = _param_vector(params)
        self._mixer = np.ascontiguousarray(params.mixer)
        self._rpos = np.ascontiguousarray(params.rotor_positions)
        self._rdir = np.asarray(params.rotor_directions, dtype=np.float64)

    def substeps(self, dt: float) -> int:
        """Number of sub-steps in a control step of ``dt`` seconds."""
        return max(1, math.ceil(dt * self.sub_rate - 1e-9))

    def initial(self, pos: np.ndarray, vel: np.ndarray) -> QuadrotorState:
        """Level, not rotating, rotors at hover speed.

        Args:
            pos: (B, 3) m, world frame.
            vel: (B, 3) m/s, world frame.
        """
        pos = np.array(pos, dtype=np.float64, copy=True).reshape(-1, 3)
        vel = np.array(vel, dtype=np.float64, copy=True).reshape(-1, 3)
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
        B = state.batch_size
        f64 = np.float64
        if wind is None:
            wind = np.zeros((B, 3))
        out = [np.empty((B, 3)) for _ in range(3)]
        o_quat = np.empty((B, 4))
        o_rate = np.empty((B, 3))
        o_rotor = np.empty((B, 4))
        threads_for(B)
        _quad_kernel(
            np.ascontiguousarray(state.pos, f64), np.ascontiguousarray(state.vel, f64),
            np.ascontiguousarray(state.acc, f64),
            np.ascontiguousarray(state.quat, f64), np.ascontiguousarray(state.rate, f64),
            np.ascontiguousarray(state.rotor, f64), np.ascontiguousarray(command, f64),
            np.ascontiguousarray(wind, f64), np.ascontiguousarray(active, np.bool_),
            float(dt), self.substeps(dt), self._P, self._mixer, self._rpos, self._rdir,
            out[0], out[1], out[2], o_quat, o_rate, o_rotor,
        )  # fmt: skip
        return QuadrotorState(
            pos=out[0], vel=out[1], acc=out[2], quat=o_quat, rate=o_rate, rotor=o_rotor
        )
