"""The quadrotor's sub-steps for a block of environments at once, SIMD across them (speed).

The step's fused kernel (:mod:`nasfm.sim.fused_flight`) loads up to :data:`LANES`
environments into one work array (:func:`load_block`; row ``k`` of lane ``l`` at
``k * LANES + l``), runs every explicit-midpoint sub-step as one loop over the lanes
(:func:`midpoint_lane`), which LLVM vectorises (packed square roots and divisions: the flight
about 3x, the whole step 1.7x the scalar kernel's speed on this AVX2 machine;
``benchmarks/bench_quad_step.py``), and reads each lane back (:func:`write_lane`). Each lane
runs the operations of :func:`~nasfm.sim.flight.quadrotor.fly_env` on its own environment in
the same order, so the numbers are the same bit for bit (``tests/test_quad_fused.py``); only
the ground check is written as selects.

What keeps the loop vectorisable (each one, missing, left it scalar): the loop written in the
parallel kernel's body (a function compiled on its own and called was not vectorised), one
work array with constant row offsets (LLVM checks no aliasing at run time), no branch in the
loop, and ``error_model="numpy"`` on the kernel (Python's zero-division checks are branches;
no denominator of the model is zero for a finite state: the thrust is floored above zero, see
:func:`~nasfm.sim.flight.quadrotor_dynamics.autopilot`). ``rk4`` stays on the scalar kernel.
"""

from __future__ import annotations

from numba import njit

from .quadrotor_dynamics import autopilot, axpy, derivative, rk4_step

__all__ = ["LANES", "ROWS", "load_block", "midpoint_lane", "write_lane"]

#: Environments flown together by :func:`fly_block`.
LANES = 32
# rows of the work array: position (3), the 14-tuple (v, q, Ω, ω), command (3), wind (3)
_CMD = 17
ROWS = 23


@njit(cache=True, error_model="numpy", inline="always")
def load_block(A, lo, n, pos, vel, quat, rate, rotor, cmd, wind):
    """Environments ``lo .. lo + n - 1`` (``n <= LANES``) into lanes ``0 .. n - 1`` of ``A``."""
    L = LANES
    for l in range(n):
        b = lo + l
        for i in range(3):
            A[i * L + l] = pos[b, i]
            A[(3 + i) * L + l] = vel[b, i]
            A[(10 + i) * L + l] = rate[b, i]
            A[(_CMD + i) * L + l] = cmd[b, i]
            A[(_CMD + 3 + i) * L + l] = wind[b, i]
        for i in range(4):
            A[(6 + i) * L + l] = quat[b, i]
            A[(13 + i) * L + l] = rotor[b, i]


@njit(cache=True, error_model="numpy", inline="always")
def midpoint_lane(A, l, h, P, mixer, rpos, rdir):
    """One explicit-midpoint sub-step of lane l (``fly_env``'s), the ground kept as selects."""
    L = LANES
    s = (
        A[3 * L + l], A[4 * L + l], A[5 * L + l], A[6 * L + l], A[7 * L + l], A[8 * L + l],
        A[9 * L + l], A[10 * L + l], A[11 * L + l], A[12 * L + l], A[13 * L + l],
        A[14 * L + l], A[15 * L + l], A[16 * L + l],
    )  # fmt: skip
    ax = A[_CMD * L + l]
    ay = A[(_CMD + 1) * L + l]
    az = A[(_CMD + 2) * L + l]
    wx = A[(_CMD + 3) * L + l]
    wy = A[(_CMD + 4) * L + l]
    wz = A[(_CMD + 5) * L + l]
    c = autopilot(s, ax, ay, az, P, mixer)
    k1 = derivative(s, c, wx, wy, wz, P, rpos, rdir)
    s2 = axpy(s, k1, 0.5 * h)
    k2 = derivative(s2, c, wx, wy, wz, P, rpos, rdir)
    px = A[l] + h * s2[0]
    py = A[L + l] + h * s2[1]
    pz = A[2 * L + l] + h * s2[2]
    s = rk4_step(s, k2, k2, k2, k2, h)
    below = pz < 0.0  # ground: no falling through z = 0
    A[l] = px
    A[L + l] = py
    A[2 * L + l] = 0.0 if below else pz
    A[3 * L + l] = s[0]
    A[4 * L + l] = s[1]
    A[5 * L + l] = 0.0 if (below and s[2] < 0.0) else s[2]
    for k in range(3, 14):
        A[(k + 3) * L + l] = s[k]


@njit(cache=True, error_model="numpy", inline="always")
def write_lane(A, l, b, vel, dt, o_acc, o_quat, o_rate, o_rotor):
    """Environment b's (lane l's) realised mean acceleration (against ``vel``, m/s), attitude,
    rates and rotor speeds written (as ``quadrotor.write_env``); returns its position and
    velocity."""
    L = LANES
    for i in range(3):
        o_acc[b, i] = (A[(3 + i) * L + l] - vel[b, i]) / dt
        o_rate[b, i] = A[(10 + i) * L + l]
    for i in range(4):
        o_quat[b, i] = A[(6 + i) * L + l]
        o_rotor[b, i] = A[(13 + i) * L + l]
    return A[l], A[L + l], A[2 * L + l], A[3 * L + l], A[4 * L + l], A[5 * L + l]
