"""The quadrotor's equations inside a sub-step: autopilot, rotors, forces, integrator steps.

Numba functions inlined into :mod:`.quadrotor`'s kernel (see its docstring for the model).
The state of a sub-step is a 14-tuple ``s``: velocity (3, m/s, world), attitude quaternion
(4, ``[x, y, z, w]``, body to world), body rates (3, rad/s, body FLU) and rotor speeds
(4, rad/s); the position is integrated by the kernel from the stage velocities. ``P`` is
:func:`param_vector` of the vehicle (indices ``_MASS`` ... below).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .vehicles import QuadrotorParams

__all__ = ["autopilot", "axpy", "derivative", "param_vector", "rk4_step"]

# indices into the parameter vector handed to the kernel
_MASS, _IXX, _IYY, _IZZ, _KT, _KM, _KD, _KZ, _CDX, _CDY, _CDZ, _TAU = range(12)
_WMIN, _WMAX, _G, _KP, _KDATT, _TILT, _RATE, _AMAX, _VMAX, _KV, _FZMIN = range(12, 23)
_IIXX, _IIYY, _IIZZ, _IKT = range(23, 27)  # reciprocals


def param_vector(p: QuadrotorParams) -> np.ndarray:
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


@njit(cache=True, error_model="numpy", inline="always")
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


@njit(cache=True, error_model="numpy", inline="always")
def autopilot(s, ax, ay, az, P, mixer):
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


@njit(cache=True, error_model="numpy", inline="always")
def _rotor_speed(mixer, i, thrust, mx, my, mz, P):
    """Speed setpoint of rotor i (rad/s) from the mixer, clipped to the rotor's limits."""
    f = mixer[i, 0] * thrust + mixer[i, 1] * mx + mixer[i, 2] * my + mixer[i, 3] * mz
    w = math.sqrt(abs(f) * P[_IKT])
    if f < 0.0:
        w = -w
    return min(max(w, P[_WMIN]), P[_WMAX])


@njit(cache=True, error_model="numpy", inline="always")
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


@njit(cache=True, error_model="numpy", inline="always")
def derivative(s, c, windx, windy, windz, P, rpos, rdir):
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


@njit(cache=True, error_model="numpy", inline="always")
def axpy(s, k, c):
    """The 14-tuple ``s + c k``."""
    return (
        s[0] + c * k[0], s[1] + c * k[1], s[2] + c * k[2], s[3] + c * k[3], s[4] + c * k[4],
        s[5] + c * k[5], s[6] + c * k[6], s[7] + c * k[7], s[8] + c * k[8], s[9] + c * k[9],
        s[10] + c * k[10], s[11] + c * k[11], s[12] + c * k[12], s[13] + c * k[13],
    )  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def _rk4_sum(k1, k2, k3, k4, i):
    return k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]


@njit(cache=True, error_model="numpy", inline="always")
def rk4_step(s, k1, k2, k3, k4, h):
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
