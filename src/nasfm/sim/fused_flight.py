"""Phases 2-4 of the step in one kernel for the sub-stepped flight models (speed).

Under the quadrotor or the AR.Drone the step runs the people kernel of the phased path
(:func:`nasfm.sim.engine`'s ``_people_kernel``, compiled once for every model), then ONE
parallel kernel over the environments that flies each one's sub-steps, pushes its collision
sphere out (:func:`nasfm.sim.contacts.contact_env`) and keeps its books — in place of the
flight kernel, the contacts kernel, the bookkeeping kernel and the numpy between them
(``flight.integrate``'s copies, the realised acceleration zeroed for the environments done,
``after_contact``). The numbers are those of the phased path, bit for bit
(``tests/test_quad_fused.py``), which stays the path of every other flight model.

The quadrotor's midpoint sub-steps run for blocks of :data:`LANES` environments at once,
vectorised across them (:mod:`nasfm.sim.flight.quadrotor_lanes`: the same numbers, about 3x
the speed of the model's own scalar kernel, which ``flight.integrate``, the phased path and
the ``rk4`` integrator keep). At 1,024 mixed environments on one thread the step under the
quadrotor went from 0.37x to 0.67x the ideal step's speed, the AR.Drone's from 0.70x to 0.76x
(``benchmarks/bench_quad_step.py``).

Compile time: the lane loop is inlined in the kernel (a function compiled apart was not
vectorised); the contact phase (:func:`~nasfm.sim.contacts.contact_env`) is compiled once on
its own and called, shared with the phased path's contacts kernel; the AR.Drone's few lines
are inlined. Cold, both models' flight-to-bookkeeping compile took 30 s of CPU against 38 s
for the flight, contacts and bookkeeping kernels before.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit, prange

from .contacts import bookkeeping_phase, contact_env
from .flight import ARDroneFlight, FlightState, QuadrotorFlight
from .flight.ardrone import control_step
from .flight.quadrotor_lanes import LANES, ROWS, load_block, midpoint_lane, write_lane

__all__ = ["FUSED", "fly_fused", "fuses"]


@njit(cache=True, parallel=True, error_model="numpy")
def _quad_step(fs, cmd, wind, done, dt, n_sub, rk4, P, mixer, rpos, rdir, people_pos, people_mask,
               solids, cp, reached, bk, o_bk, o_fs):  # fmt: skip
    """The quadrotor's midpoint sub-steps (:data:`LANES` environments at a time, SIMD across
    them), then contacts and bookkeeping per environment. ``error_model="numpy"``: Python's
    zero-division checks are branches that stop the vectoriser (no denominator here is zero
    for a finite state; see :mod:`nasfm.sim.flight.quadrotor_lanes`).

    ``fs``, ``o_fs`` = (pos, vel, acc, quat, rate, rotor) in and out; ``rk4`` (False here) ...
    ``rdir``: the
    model's :meth:`~nasfm.sim.flight.QuadrotorFlight.kernel` parameters; ``people_pos``: after
    the people phase; ``cp`` = (person radius, person height, collision radius). A done
    environment is flown with its block and left as it was.
    """
    pos = fs[0]
    vel = fs[1]
    quat = fs[3]
    rate = fs[4]
    rotor = fs[5]
    o_pos = o_fs[0]
    o_vel = o_fs[1]
    o_acc = o_fs[2]
    o_quat = o_fs[3]
    o_rate = o_fs[4]
    o_rotor = o_fs[5]
    h = dt / n_sub
    B = pos.shape[0]
    for j in prange((B + LANES - 1) // LANES):
        lo = j * LANES
        n = min(LANES, B - lo)
        A = np.empty(ROWS * LANES)
        load_block(A, lo, n, pos, vel, quat, rate, rotor, cmd, wind)
        for _ in range(n_sub):
            for l in range(n):  # vectorised across the lanes
                midpoint_lane(A, l, h, P, mixer, rpos, rdir)
        for l in range(n):
            b = lo + l
            if done[b]:
                for i in range(3):
                    o_pos[b, i] = pos[b, i]
                    o_vel[b, i] = vel[b, i]
                    o_acc[b, i] = 0.0
                    o_rate[b, i] = rate[b, i]
                for i in range(4):
                    o_quat[b, i] = quat[b, i]
                    o_rotor[b, i] = rotor[b, i]
                continue
            x, y, z, vx, vy, vz = write_lane(A, l, b, vel, dt, o_acc, o_quat, o_rate, o_rotor)
            x, y, z, vx, vy, vz, bits = contact_env(np.int64(b), x, y, z, vx, vy, vz, people_pos,
                                                    people_mask, solids, cp[0], cp[1],
                                                    cp[2])  # fmt: skip
            o_pos[b, 0], o_pos[b, 1], o_pos[b, 2] = x, y, z
            o_vel[b, 0], o_vel[b, 1], o_vel[b, 2] = vx, vy, vz
            bookkeeping_phase(b, bits, reached[b], bk, o_bk)


@njit(cache=True, error_model="numpy", parallel=True)
def _ardrone_step(fs, cmd, wind, done, dt, n_sub, P, people_pos, people_mask, solids, cp, reached,
                  bk, o_bk, o_fs):  # fmt: skip
    """The AR.Drone's control step, contacts and bookkeeping per environment.

    ``fs``, ``o_fs`` = (pos, vel, acc, v_cmd, tilt) in and out; ``P``: the model's parameter
    vector; the rest as :func:`_quad_step`.
    """
    pos = fs[0]
    vel = fs[1]
    v_cmd = fs[3]
    tilt = fs[4]
    o_pos = o_fs[0]
    o_vel = o_fs[1]
    o_acc = o_fs[2]
    o_vcmd = o_fs[3]
    o_tilt = o_fs[4]
    for b in prange(pos.shape[0]):
        if done[b]:
            for i in range(3):
                o_pos[b, i] = pos[b, i]
                o_vel[b, i] = vel[b, i]
                o_acc[b, i] = 0.0
                o_vcmd[b, i] = v_cmd[b, i]
            o_tilt[b, 0] = tilt[b, 0]
            o_tilt[b, 1] = tilt[b, 1]
            continue
        x, y, z, vx, vy, vz, cx, cy, cz, tx, ty = control_step(
            pos[b, 0], pos[b, 1], pos[b, 2], vel[b, 0], vel[b, 1], vel[b, 2],
            v_cmd[b, 0], v_cmd[b, 1], v_cmd[b, 2], tilt[b, 0], tilt[b, 1],
            cmd[b, 0], cmd[b, 1], cmd[b, 2], wind[b, 0], wind[b, 1], dt, n_sub, P,
        )  # fmt: skip
        o_acc[b, 0] = (vx - vel[b, 0]) / dt
        o_acc[b, 1] = (vy - vel[b, 1]) / dt
        o_acc[b, 2] = (vz - vel[b, 2]) / dt
        o_vcmd[b, 0], o_vcmd[b, 1], o_vcmd[b, 2] = cx, cy, cz
        o_tilt[b, 0], o_tilt[b, 1] = tx, ty
        x, y, z, vx, vy, vz, bits = contact_env(np.int64(b), x, y, z, vx, vy, vz, people_pos,
                                                people_mask, solids, cp[0], cp[1],
                                                cp[2])  # fmt: skip
        o_pos[b, 0], o_pos[b, 1], o_pos[b, 2] = x, y, z
        o_vel[b, 0], o_vel[b, 1], o_vel[b, 2] = vx, vy, vz
        bookkeeping_phase(b, bits, reached[b], bk, o_bk)


#: The fused kernel of each sub-stepped flight model (its exact type: a subclass that
#: overrides ``integrate`` or ``after_contact`` takes the phased path).
FUSED = {QuadrotorFlight: _quad_step, ARDroneFlight: _ardrone_step}


def fuses(flight) -> bool:
    """Whether the step flies ``flight`` fused: a model of :data:`FUSED`, the quadrotor with
    its default midpoint integrator (``"rk4"``, a reference for tests, takes the phased path)."""
    return type(flight) in FUSED and getattr(flight, "integrator", "midpoint") == "midpoint"


def fly_fused(flight, drone: FlightState, command, wind, done, dt, people, cp, reached, bk, o_bk):
    """Phases 2-4 of the step under ``flight`` (one that :func:`fuses`), one kernel.

    Args:
        drone: the drone at time t (``flight``'s state).
        command: (B, 3) m/s², finite, float64, contiguous.
        wind: (B, 3) m/s, or None (still air).
        done: (B,) bool, the environments already done (left as they are, acceleration 0).
        people: (people's positions after the people phase (B, P, 2) m, their mask, solids).
        cp: (person radius m, person height m, the drone's collision radius m).
        reached: (B,) bool, the people phase's "companion home" per environment.
        bk, o_bk: the bookkeeping's inputs and outputs (see :mod:`nasfm.sim.contacts`).

    Returns:
        The drone at time t + dt, after contacts (``o_bk`` written).
    """
    f64 = np.float64
    names = [f.name for f in dataclasses.fields(drone)]
    fs = tuple(np.ascontiguousarray(getattr(drone, n), f64) for n in names)
    o_fs = tuple(np.empty_like(a) for a in fs)
    if wind is None:
        wind = np.zeros((drone.batch_size, 3))
    _, fp = flight.kernel()
    FUSED[type(flight)](fs, command, np.ascontiguousarray(wind, f64), done, float(dt),
                        flight.substeps(dt), *fp, *people, cp, reached, bk, o_bk, o_fs)  # fmt: skip
    return type(drone)(**dict(zip(names, o_fs, strict=True)))
