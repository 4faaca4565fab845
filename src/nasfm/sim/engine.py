"""The step: people walk, the drone flies its command, contacts are resolved, books are kept.

``step(world, accel, params, flight) -> world`` is a pure function over a
:class:`~nasfm.sim.state.WorldBatch`; it reads as four phases, each its own function:

1. **people** (:func:`nasfm.sim.people.people_phase`, SPEC §4): the social force model on
   the ground plane, then the companion's goal cursor and waits;
2. **drone** (SPEC §2): the flight model (:mod:`nasfm.sim.flight`) flies the command; the
   default is the ideal point mass;
3. **contacts** (:func:`nasfm.sim.contacts.contact_phase`): the drone's collision sphere is
   pushed out of people, obstacles, the floor and the bounds;
4. **bookkeeping** (:func:`nasfm.sim.contacts.bookkeeping_phase`): counters, time, done and
   outcome.

Three paths run these phases. Every path starts with the people kernel, the one kernel that
inlines the people phase (its compile is the longest of the simulator's: it is compiled once,
not once per path). With the ideal point mass one kernel, parallel over environments, then
flies, resolves contacts and keeps the books per environment; under the quadrotor and the
AR.Drone (:func:`nasfm.sim.fused_flight.fuses`) that kernel is the flight model's own. Any
other flight model takes the phased path: people kernel -> ``flight.integrate`` -> contacts
kernel -> bookkeeping kernel (:func:`step_phased`, the reference); every path gives batches
bit-identical to it (tested: ``tests/test_sim.py``, ``tests/test_quad_fused.py``).
Each environment is computed by the same sequential code whatever batch it sits in, so a
batch of N environments gives exactly the episodes of N runs of one; padded entries are
skipped, never added as zeros. The statics are passed on, never copied.

Kernels receive their arrays grouped in tuples (state, statics, solids, outputs) and take
them out by index (``o_bk[4]``), never by unpacking (``a, b = o_bk``): numba 0.68 loses the
writes to arrays unpacked from a tuple inside a parallel kernel.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .._threads import threads_for
from ..config import SimParams
from .contacts import bookkeeping_phase, contact_env, contact_phase
from .flight import FlightModel, FlightState
from .flight.ideal import IdealFlight, ideal_step
from .fused_flight import fly_fused, fuses
from .people import people_args, people_phase
from .state import State, WorldBatch

__all__ = ["step", "step_people", "step_phased"]

_DEFAULT = SimParams()

# ----------------------------------------------------------------------------- kernels


@njit(cache=True, error_model="numpy", inline="always")
def _copy_through(b, st, bk, o_people, o_bk, done, outcome):
    """Start env b's outputs as copies of its inputs (a done environment keeps them).

    ``o_bk`` = (step, done, outcome, contact, n_contacts, contact_frames); ``bk`` = (step,
    contact, n_contacts, contact_frames, ...); ``st[1:6]`` and ``o_people`` = (people's
    position, velocity, target, goal index, wait left).
    """
    o_bk[0][b] = bk[0][b]
    o_bk[1][b] = done[b]
    o_bk[2][b] = outcome[b]
    o_bk[3][b] = bk[1][b]
    o_bk[4][b] = bk[2][b]
    o_bk[5][b] = bk[3][b]
    o_people[3][b] = st[4][b]
    o_people[4][b] = st[5][b]
    for p in range(st[1].shape[1]):
        for i in range(2):
            o_people[0][b, p, i] = st[1][b, p, i]
            o_people[1][b, p, i] = st[2][b, p, i]
            o_people[2][b, p, i] = st[3][b, p, i]


@njit(cache=True, error_model="numpy", parallel=True)
def _ideal_kernel(drone, accel, done, people_pos, people_mask, solids, fl, reached, bk, o_drone,
                  o_bk):  # fmt: skip
    """Phases 2-4 with the ideal point mass, per environment (after the people kernel)."""
    pos = drone[0]
    vel = drone[1]
    o_dpos = o_drone[0]
    o_dvel = o_drone[1]
    o_dacc = o_drone[2]
    dt, a_max, v_max, rc, pr, ph = fl
    for b in prange(pos.shape[0]):
        for i in range(3):
            o_dpos[b, i] = pos[b, i]
            o_dvel[b, i] = vel[b, i]
            o_dacc[b, i] = 0.0
        if done[b]:
            continue
        x, y, z, vx, vy, vz, ax, ay, az = ideal_step(
            pos[b, 0], pos[b, 1], pos[b, 2], vel[b, 0], vel[b, 1], vel[b, 2],
            accel[b, 0], accel[b, 1], accel[b, 2], dt, a_max, v_max,
        )  # fmt: skip
        o_dacc[b, 0], o_dacc[b, 1], o_dacc[b, 2] = ax, ay, az
        x, y, z, vx, vy, vz, bits = contact_phase(b, x, y, z, vx, vy, vz, people_pos, people_mask,
                                                  solids, pr, ph, rc)  # fmt: skip
        o_dpos[b, 0], o_dpos[b, 1], o_dpos[b, 2] = x, y, z
        o_dvel[b, 0], o_dvel[b, 1], o_dvel[b, 2] = vx, vy, vz
        bookkeeping_phase(b, bits, reached[b], bk, o_bk)


@njit(cache=True, error_model="numpy", parallel=True)
def _people_kernel(st, sx, solids, bk, done, outcome, pp, dt, o_people, o_bk, o_reached):
    """Phase 1 of every path (with the copy-through of every output): the one kernel that
    inlines the people phase."""
    o_ppos = o_people[0]
    o_pvel = o_people[1]
    o_ptarget = o_people[2]
    o_goal_index = o_people[3]
    o_wait_left = o_people[4]
    for b in prange(done.shape[0]):
        _copy_through(b, st, bk, o_people, o_bk, done, outcome)
        o_reached[b] = False
        if not done[b]:
            o_reached[b] = people_phase(b, st, sx, solids, pp, dt, o_ppos, o_pvel, o_ptarget,
                                        o_goal_index, o_wait_left)  # fmt: skip


@njit(cache=True, error_model="numpy", parallel=True)
def _contact_kernel(pos, vel, done, people_pos, people_mask, solids, pr, ph, rc, o_pos, o_vel,
                    o_bits):  # fmt: skip
    """Phase 3 of the phased path."""
    for b in prange(pos.shape[0]):
        o_bits[b] = 0
        for i in range(3):
            o_pos[b, i] = pos[b, i]
            o_vel[b, i] = vel[b, i]
        if done[b]:
            continue
        x, y, z, vx, vy, vz, bits = contact_env(np.int64(b), pos[b, 0], pos[b, 1], pos[b, 2],
                                                vel[b, 0], vel[b, 1], vel[b, 2], people_pos,
                                                people_mask, solids, pr, ph, rc)  # fmt: skip
        o_pos[b, 0], o_pos[b, 1], o_pos[b, 2] = x, y, z
        o_vel[b, 0], o_vel[b, 1], o_vel[b, 2] = vx, vy, vz
        o_bits[b] = bits


@njit(cache=True, error_model="numpy", parallel=True)
def _bookkeeping_kernel(done, bits, reached, bk, o_bk):
    """Phase 4 of the phased path."""
    for b in prange(done.shape[0]):
        if not done[b]:
            bookkeeping_phase(b, bits[b], reached[b], bk, o_bk)


# ----------------------------------------------------------------------------- the step


#: id(params) -> (params, its people tuple, its ideal point mass): what a step derives from
#: its settings, derived once per settings object (the step runs ~10^5 times a second on one).
_DERIVED: dict[int, tuple[SimParams, tuple[float, ...], IdealFlight]] = {}


def _derived(params: SimParams) -> tuple[tuple[float, ...], IdealFlight]:
    """``params``' :func:`~nasfm.sim.people.people_args` and ideal point mass (cached)."""
    got = _DERIVED.get(id(params))
    if got is None or got[0] is not params:
        if len(_DERIVED) >= 64:
            _DERIVED.clear()
        got = _DERIVED[id(params)] = (params, people_args(params), IdealFlight.of(params))
    return got[1], got[2]


def _check(world: WorldBatch, accel: np.ndarray, params: SimParams) -> np.ndarray:
    accel = np.ascontiguousarray(accel, dtype=np.float64)
    B = world.batch_size
    if accel.shape != (B, 3):
        raise ValueError(f"accel must have shape ({B}, 3), got {accel.shape}")
    # a nan or an inf somewhere (the extremes are then not finite): is it a running one's?
    if accel.size and not (np.isfinite(accel.max()) and np.isfinite(accel.min())):
        bad = ~np.isfinite(accel).all(axis=1) & ~world.state.done
        if bad.any():
            envs = np.flatnonzero(bad).tolist()
            raise ValueError(f"accel is not finite for environments {envs}")
    if world.statics.dt != params.dt:
        raise ValueError(
            f"the batch was built for dt = {world.statics.dt} s, the step has dt = {params.dt} s: "
            "build it with from_specs(..., params=) of the same SimParams"
        )
    return accel


def step(
    world: WorldBatch,
    accel: np.ndarray,
    params: SimParams = _DEFAULT,
    flight: FlightModel | None = None,
    wind: np.ndarray | None = None,
) -> WorldBatch:
    """Advance every environment of the batch by one time step of ``params.dt``.

    Args:
        world: the batch at time t (built with the same ``params`` and flight model).
        accel: (B, 3) m/s², the drone's commanded acceleration, world frame.
        params: simulator settings.
        flight: the drone's flight model; default the ideal point mass with the limits of
            ``params`` (:meth:`~nasfm.sim.flight.IdealFlight.of`), which runs fused.
        wind: (B, 3) m/s, the air velocity at each drone over this step (None: still air);
            only for a flight model with drag — the ideal point mass obeys its command.

    Returns:
        A new batch at time t + dt (environments already done are unchanged), sharing the
        statics of ``world``.

    Raises:
        ValueError: ``accel`` has the wrong shape or a non-finite value in a running
            environment, or ``world`` was built for another ``dt``, or ``wind`` is given
            for the ideal point mass.
    """
    return _step(world, accel, params, flight, wind, True)


def step_phased(
    world: WorldBatch,
    accel: np.ndarray,
    params: SimParams = _DEFAULT,
    flight: FlightModel | None = None,
    wind: np.ndarray | None = None,
) -> WorldBatch:
    """:func:`step` by the phased path whatever the flight model: people kernel ->
    ``flight.integrate`` -> contacts kernel -> bookkeeping kernel. The reference the fused
    paths equal bit for bit (tests, benchmarks); :func:`step` is the one to fly."""
    return _step(world, accel, params, flight, wind, False)


def _step(world, accel, params, flight, wind, fused: bool) -> WorldBatch:
    accel = _check(world, accel, params)
    s, x = world.state, world.statics
    st = (s.step, s.people_pos, s.people_vel, s.people_target, s.goal_index, s.wait_left)
    sx = (x.people_mask, x.people_speed, x.bot_home, x.bot_away, x.goals, x.goals_mask,
          x.goals_wait, x.noise_key, x.tracked, x.track, x.track_end)  # fmt: skip
    bk = (s.step, s.contact, s.n_contacts, s.contact_frames, x.max_steps, x.end_on_contact)
    o_people = (np.empty_like(s.people_pos), np.empty_like(s.people_vel),
                np.empty_like(s.people_target), np.empty_like(s.goal_index),
                np.empty_like(s.wait_left))  # fmt: skip
    o_bk = (np.empty_like(s.step), np.empty_like(s.done), np.empty_like(s.outcome),
            np.empty_like(s.contact), np.empty_like(s.n_contacts),
            np.empty_like(s.contact_frames))  # fmt: skip
    pp, ideal = _derived(params)
    solids = x.solids.arrays
    flight = flight if flight is not None else ideal
    ideal_path = fused and type(flight) is IdealFlight
    if ideal_path and wind is not None:
        raise ValueError("wind: the ideal point mass obeys its command; use a flight model")
    threads_for(world.batch_size)
    reached = np.empty(world.batch_size, dtype=np.bool_)
    _people_kernel(st, sx, solids, bk, s.done, s.outcome, pp, params.dt, o_people, o_bk, reached)
    if ideal_path:
        d = s.drone
        o_drone = (np.empty_like(d.pos), np.empty_like(d.vel), np.empty_like(d.acc))
        fl = (params.dt, flight.a_max, flight.v_max, params.collision_radius, pp[1], pp[2])
        _ideal_kernel((d.pos, d.vel), accel, s.done, o_people[0], sx[0], solids, fl, reached, bk,
                      o_drone, o_bk)  # fmt: skip
        drone = FlightState(pos=o_drone[0], vel=o_drone[1], acc=o_drone[2])
    else:
        drone = _phased(world, accel, params, flight, wind, sx, solids, bk, pp, o_people, o_bk,
                        reached, fused)  # fmt: skip
    return WorldBatch(world.statics, _new_state(drone, o_people, o_bk))


def _phased(world, accel, params, flight, wind, sx, solids, bk, pp, o_people, o_bk, reached,
            fused):  # fmt: skip
    """After the people kernel (its outputs ``o_people``, ``reached``): ``flight.integrate``
    -> contacts kernel -> bookkeeping kernel (with ``fused`` and a model that
    :func:`~nasfm.sim.fused_flight.fuses`: its fused kernel)."""
    s = world.state
    if fused and fuses(flight):
        people = (o_people[0], sx[0], solids)
        cp = (pp[1], pp[2], params.collision_radius)
        return fly_fused(flight, s.drone, accel, wind, s.done, params.dt, people, cp, reached, bk,
                         o_bk)  # fmt: skip
    running = ~s.done
    flown = flight.integrate(s.drone, accel, params.dt, running, wind)
    flown = flown.replace(acc=np.where(running[:, None], flown.acc, 0.0))
    pos, vel = np.empty_like(flown.pos), np.empty_like(flown.vel)
    bits = np.empty(world.batch_size, dtype=np.int8)
    _contact_kernel(np.ascontiguousarray(flown.pos), np.ascontiguousarray(flown.vel), s.done,
                    o_people[0], sx[0], solids, pp[1], pp[2], params.collision_radius, pos, vel,
                    bits)  # fmt: skip
    _bookkeeping_kernel(s.done, bits, reached, bk, o_bk)
    return flight.after_contact(flown, pos, vel)


def _new_state(drone: FlightState, o_people, o_bk) -> State:
    ppos, pvel, ptarget, goal_index, wait_left = o_people
    stp, done, outcome, contact, n_contacts, contact_frames = o_bk
    return State(
        step=stp, drone=drone, people_pos=ppos, people_vel=pvel, people_target=ptarget,
        goal_index=goal_index, wait_left=wait_left, done=done, outcome=outcome, contact=contact,
        n_contacts=n_contacts, contact_frames=contact_frames,
    )  # fmt: skip


def step_people(
    world: WorldBatch, params: SimParams = _DEFAULT, flight: FlightModel | None = None
) -> WorldBatch:
    """Advance the people only (the drone holds still): for planners that roll the people forward.

    People do not react to the drone (SPEC §4), so this gives their exact future.
    """
    hold = world.replace(drone_vel=np.zeros_like(world.drone_vel))
    nxt = step(hold, np.zeros((world.batch_size, 3)), params, flight)
    return nxt.replace(drone_pos=world.drone_pos, drone_vel=world.drone_vel)
