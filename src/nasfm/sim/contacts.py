"""Phases 3 and 4 of the step: the drone's contacts, then the episode's bookkeeping.

Contacts (SPEC §2): after the flight model has moved the drone, its collision sphere
(``collision_radius``) is pushed out of the people (cylinders), then the solids, in order,
for up to 3 passes, then out of the floor and into the bounds; the velocity component into
each surface is removed, and every surface touched sets a :class:`~nasfm.sim.state.Contact`
bit. Bookkeeping: contact onsets and frames, time, done and outcome.

Both are scalar numba functions of one environment, inlined into the engine's kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..world.geometry import env_bounds_nearest, solid_nearest, surface_normal, trunk_nearest
from .state import Contact, Outcome

__all__ = ["bookkeeping_phase", "contact_env", "contact_phase"]

_OBSTACLE = np.int8(Contact.OBSTACLE)
_FLOOR = np.int8(Contact.FLOOR)
_PERSON = np.int8(Contact.PERSON)
_BOUNDS = np.int8(Contact.BOUNDS)
_REACHED = np.int8(Outcome.REACHED)
_TIMEOUT = np.int8(Outcome.TIMEOUT)
_COLLISION = np.int8(Outcome.COLLISION)


@njit(cache=True, error_model="numpy", inline="always")
def _bounds_contact(b, x, y, z, vx, vy, vz, solids, rc):
    """The drone kept ``rc`` inside env b's bounds; returns the state and whether it touched."""
    d = env_bounds_nearest(solids, b, x, y, z)[3]
    if d >= rc:
        return x, y, z, vx, vy, vz, False
    q = solids[3][b]
    lx, hx = q[0] + rc, q[3] - rc
    ly, hy = q[1] + rc, q[4] - rc
    lz, hz = max(q[2], 0.0) + rc, q[5] - rc
    if x < lx:
        x, vx = lx, max(vx, 0.0)
    elif x > hx:
        x, vx = hx, min(vx, 0.0)
    if y < ly:
        y, vy = ly, max(vy, 0.0)
    elif y > hy:
        y, vy = hy, min(vy, 0.0)
    if z < lz:
        z, vz = lz, max(vz, 0.0)
    elif z > hz:
        z, vz = hz, min(vz, 0.0)
    return x, y, z, vx, vy, vz, True


@njit(cache=True, error_model="numpy", inline="always")
def contact_phase(b, x, y, z, vx, vy, vz, people_pos, people_mask, solids, pr, ph, rc):
    """Phase 3 for running env b: push the drone's sphere out of people, solids, floor, bounds.

    Args:
        x, y, z, vx, vy, vz: the drone after the flight phase, m and m/s.
        people_pos: (B, P, 2) m, the people after the people phase.

    Returns:
        (x, y, z, vx, vy, vz, bits): the corrected drone and its :class:`Contact` bits.
    """
    P = people_pos.shape[1]
    bits = np.int8(0)
    for _ in range(3):
        moved = False
        for k in range(P + solids[2][b]):
            if k < P:
                if not people_mask[b, k]:
                    continue
                qx, qy, qz, d = trunk_nearest(x, y, z, people_pos[b, k, 0], people_pos[b, k, 1],
                                              pr, ph)  # fmt: skip
                bit = _PERSON
            else:
                qx, qy, qz, d = solid_nearest(solids, b, k - P, x, y, z)
                bit = _OBSTACLE
            if d >= rc:
                continue
            nx, ny, nz, ok = surface_normal(x, y, z, qx, qy, qz, d)
            if not ok:
                nx, ny, nz = 0.0, 0.0, 1.0 if d >= 0.0 else -1.0
            x = qx + nx * rc * 1.000001
            y = qy + ny * rc * 1.000001
            z = qz + nz * rc * 1.000001
            vn = vx * nx + vy * ny + vz * nz
            if vn < 0.0:
                vx -= vn * nx
                vy -= vn * ny
                vz -= vn * nz
            bits |= bit
            moved = True
        if not moved:
            break
    if z < rc:
        z = rc
        if vz < 0.0:
            vz = 0.0
        bits |= _FLOOR
    if solids[4][b]:
        x, y, z, vx, vy, vz, touched = _bounds_contact(b, x, y, z, vx, vy, vz, solids, rc)
        if touched:
            bits |= _BOUNDS
    return x, y, z, vx, vy, vz, bits


@njit(cache=True, error_model="numpy")
def contact_env(b, x, y, z, vx, vy, vz, people_pos, people_mask, solids, pr, ph, rc):
    """:func:`contact_phase` compiled once on its own, for the kernels that call it (the
    phased path's contacts kernel and the sub-stepped models' fused step): its compile is
    paid once, not once per kernel. ``b`` is an int64 (``np.int64(b)`` from a ``prange``)."""
    return contact_phase(b, x, y, z, vx, vy, vz, people_pos, people_mask, solids, pr, ph, rc)


# ----------------------------------------------------------------------------- bookkeeping


@njit(cache=True, error_model="numpy", inline="always")
def bookkeeping_phase(b, bits, reached_last, bk, o_bk):
    """Phase 4 for running env b: contact counters, time, done and outcome.

    ``bk`` = (step, contact, n_contacts, contact_frames, max_steps, end_on_contact) at time t;
    ``o_bk`` = (step, done, outcome, contact, n_contacts, contact_frames), written.
    """
    step = bk[0]
    contact = bk[1]
    n_contacts = bk[2]
    contact_frames = bk[3]
    max_steps = bk[4]
    end_on_contact = bk[5]
    o_step = o_bk[0]
    o_done = o_bk[1]
    o_outcome = o_bk[2]
    o_contact = o_bk[3]
    o_n_contacts = o_bk[4]
    o_contact_frames = o_bk[5]
    o_contact[b] = bits
    if bits != 0:
        o_contact_frames[b] = contact_frames[b] + 1
        if contact[b] == 0:
            o_n_contacts[b] = n_contacts[b] + 1
    ns = step[b] + 1
    o_step[b] = ns
    if reached_last:
        o_done[b] = True
        o_outcome[b] = _REACHED
    elif bits != 0 and end_on_contact[b]:
        o_done[b] = True
        o_outcome[b] = _COLLISION
    elif ns >= max_steps[b]:
        o_done[b] = True
        o_outcome[b] = _TIMEOUT
