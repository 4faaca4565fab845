"""Phase 1 of the step, the people: a social force model on the ground plane (SPEC §4).

Per person: relaxation to the desired velocity toward its target, exponential repulsion by
the other people with an anisotropic field of view, exponential repulsion by the footprints
of the solids that reach below head height and by the side faces of the bounds (each push
dropped where it is weaker than ``PeopleParams.force_tolerance``: beyond ``person_cutoff``,
``obstacle_cutoff``; the pairs within the cut-off found over all pairs or in the cell grid of
:mod:`nasfm.sim.people_grid`, summed in the people's order either way), and seeded
noise (a counter-based hash of the environment's key, the frame and the person, so no
generator state is carried); the speed is capped and a standing companion damped. Then
every person moves and is projected out of every footprint (people never end a step inside
an obstacle); bots swap home <-> away at their target; the companion's goal cursor and waits
advance. A *tracked* person (a recorded walk, :class:`~nasfm.world.spec.Track`) feels no
force and moves exactly to its recording's next frame; the others still avoid it. A tracked
companion is home (the episode a success) on the frame its recording ends.

:func:`people_phase` is a scalar numba function of one environment, inlined into the
engine's kernels. Its tuples: ``st`` = (step, people_pos, people_vel, people_target,
goal_index, wait_left) at time t; ``sx`` = (people_mask, people_speed, bot_home, bot_away,
goals, goals_mask, goals_wait, noise_key, tracked, track, track_end); ``pp`` =
:func:`people_args`.
Arrays are taken out of a tuple by index, never by unpacking (see :mod:`nasfm.sim.engine`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..config import SimParams
from ..noise import gauss2
from ..world.geometry import BOX, CYLINDER, solid_footprint
from .people_grid import build_grid, neighbours

__all__ = ["people_args", "people_phase"]


#: Codes of ``PeopleParams.neighbours`` in ``pp``.
NEIGHBOUR_CODES = {"auto": 0.0, "grid": 1.0, "all_pairs": 2.0}


def people_args(params: SimParams) -> tuple[float, ...]:
    """The :class:`~nasfm.config.PeopleParams` of ``params`` as the tuple ``pp`` of the kernels:
    the physical values, then the squared ``person_cutoff``, the neighbour code and the
    ``obstacle_cutoff``."""
    pp = params.people
    return (
        pp.tau, pp.radius, pp.height, pp.a_person, pp.b_person, pp.a_obstacle, pp.b_obstacle,
        pp.anisotropy, pp.noise, pp.max_speed_factor, pp.goal_radius, pp.person_cutoff ** 2,
        NEIGHBOUR_CODES[pp.neighbours], pp.obstacle_cutoff,
    )  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def _footprint_offset(solids, b, k, x, y, ph):
    """Solid k of env b seen by a person at (x, y): its nearest footprint point, the signed
    distance, the offset ``(x, y) - q`` with its length, and the side (+1 outside, -1 inside)."""
    qx, qy, d = solid_footprint(solids, b, k, x, y, ph)
    nx = x - qx
    ny = y - qy
    nn = math.sqrt(nx * nx + ny * ny)
    s = 1.0 if d >= 0.0 else -1.0
    return qx, qy, d, nx, ny, nn, s


@njit(cache=True, error_model="numpy", inline="always")
def _beyond(solids, b, k, x, y, reach):
    """Whether solid k of env b's footprint surely lies ``reach`` or farther from (x, y): the
    circle around the footprint (a box's ``hx + hy``, a trunk's or a canopy's radius) does."""
    p = solids[1][b, k]
    kind = solids[0][b, k]
    rho = p[3] + p[4] if kind == BOX else (p[2] if kind == CYLINDER else p[3])
    dx = x - p[0]
    dy = y - p[1]
    lim = reach + rho + 1e-6  # a margin over rounding
    return dx * dx + dy * dy > lim * lim


@njit(cache=True, error_model="numpy", inline="always")
def _obstacle_force(b, x, y, fx, fy, solids, pr, ph, a_po, b_po, cut):
    """``(fx, fy)`` plus the repulsion of env b's footprints and bounds on a person at (x, y);
    none from a footprint or a side face ``cut`` (``obstacle_cutoff``) or farther."""
    for k in range(solids[2][b]):
        if _beyond(solids, b, k, x, y, cut):
            continue
        qx, qy, d, nx, ny, nn, s = _footprint_offset(solids, b, k, x, y, ph)
        if d >= cut or nn < 1e-12:  # d = inf: a solid people walk under
            continue
        mag = a_po * math.exp((pr - d) / b_po)
        fx += s * mag * nx / nn
        fy += s * mag * ny / nn
    if solids[4][b]:
        bounds = solids[3][b]
        for axis in range(2):
            c = x if axis == 0 else y
            dlo = c - bounds[axis]
            dhi = bounds[3 + axis] - c
            elo = math.exp((pr - dlo) / b_po) if dlo < cut else 0.0
            ehi = math.exp((pr - dhi) / b_po) if dhi < cut else 0.0
            f = a_po * (elo - ehi)
            if axis == 0:
                fx += f
            else:
                fy += f
    return fx, fy


@njit(cache=True, error_model="numpy", inline="always")
def _pair(fx, fy, x, y, hx, hy, qx, qy, pr, a_pp, b_pp, lam, cut2):
    """``(fx, fy)`` plus the push of a person at (qx, qy) on one at (x, y) heading (hx, hy);
    none from one ``person_cutoff`` or farther (squared: ``cut2``) or at the same point."""
    dx = x - qx
    dy = y - qy
    d2 = dx * dx + dy * dy
    if d2 >= cut2:
        return fx, fy
    d = math.sqrt(d2)
    if d < 1e-9:
        return fx, fy
    nx = dx / d
    ny = dy / d
    cos_phi = -(nx * hx + ny * hy)  # 1 when the other is straight ahead
    w = lam + (1.0 - lam) * 0.5 * (1.0 + cos_phi)
    mag = a_pp * math.exp((2.0 * pr - d) / b_pp) * w
    return fx + mag * nx, fy + mag * ny


@njit(cache=True, error_model="numpy", inline="always")
def _person_force(b, p, tx, ty, stand, st, sx, solids, pp, dt, grid):
    """Social force on person p of env b (state at the start of the step) -> its new velocity.

    ``grid``: :func:`~nasfm.sim.people_grid.build_grid`'s tuple."""
    step = st[0]
    people_pos = st[1]
    people_vel = st[2]
    people_mask = sx[0]
    people_speed = sx[1]
    noise_key = sx[7]
    tau, pr, ph, a_pp, b_pp, a_po, b_po, lam, sigma, vfac = pp[:10]
    P = people_pos.shape[1]
    x = people_pos[b, p, 0]
    y = people_pos[b, p, 1]
    vx = people_vel[b, p, 0]
    vy = people_vel[b, p, 1]
    ex = tx - x
    ey = ty - y
    dist = math.sqrt(ex * ex + ey * ey)
    if dist > 1e-9:
        ex /= dist
        ey /= dist
    else:
        ex = 0.0
        ey = 0.0
    v0 = 0.0 if stand else people_speed[b, p]
    fx = (v0 * ex - vx) / tau
    fy = (v0 * ey - vy) / tau
    # heading for the field of view: the direction of motion, else of the goal
    sp = math.sqrt(vx * vx + vy * vy)
    if sp > 1e-6:
        hx = vx / sp
        hy = vy / sp
    else:
        hx = ex
        hy = ey
    # the people within the cut-off, in increasing index (all pairs or the cell grid)
    at = 2 * P  # where neighbours() lists them
    for i in range(neighbours(b, p, people_pos, people_mask, pp[11], grid)):
        q = grid[1][at + i]
        fx, fy = _pair(fx, fy, x, y, hx, hy, people_pos[b, q, 0], people_pos[b, q, 1], pr, a_pp,
                       b_pp, lam, pp[11])  # fmt: skip
    fx, fy = _obstacle_force(b, x, y, fx, fy, solids, pr, ph, a_po, b_po, pp[13])
    if sigma > 0.0:
        gx, gy = gauss2(noise_key[b], step[b], p)
        fx += sigma * gx
        fy += sigma * gy
    nvx = vx + fx * dt
    nvy = vy + fy * dt
    cap = vfac * people_speed[b, p]
    ns = math.sqrt(nvx * nvx + nvy * nvy)
    if ns > cap:
        nvx *= cap / ns
        nvy *= cap / ns
    if stand:
        nvx *= 0.5  # standing still: damp to rest
        nvy *= 0.5
    return nvx, nvy


@njit(cache=True, error_model="numpy", inline="always")
def _keep_out(b, p, x, y, solids, pr, ph, o_pvel):
    """Person p of env b at (x, y) projected out of every footprint and into the bounds."""
    for _ in range(3):
        moved = False
        for k in range(solids[2][b]):
            if _beyond(solids, b, k, x, y, pr):
                continue
            qx, qy, d, nx, ny, nn, s = _footprint_offset(solids, b, k, x, y, ph)
            if d >= pr or nn < 1e-12:
                continue
            nx = s * nx / nn
            ny = s * ny / nn
            x = qx + nx * pr * 1.000001
            y = qy + ny * pr * 1.000001
            vn = o_pvel[b, p, 0] * nx + o_pvel[b, p, 1] * ny
            if vn < 0.0:
                o_pvel[b, p, 0] -= vn * nx
                o_pvel[b, p, 1] -= vn * ny
            moved = True
        if solids[4][b]:
            q = solids[3][b]
            lim = pr * 1.000001
            x = min(max(x, q[0] + lim), q[3] - lim)
            y = min(max(y, q[1] + lim), q[4] - lim)
        if not moved:
            break
    return x, y


@njit(cache=True, error_model="numpy", inline="always")
def _companion_goals(b, st, sx, dt, goal_r, o_ppos, o_ptarget, o_goal_index, o_wait_left):
    """The companion's goal cursor and waits after it moved; True when it reached its last."""
    goal_index = st[4]
    wait_left = st[5]
    goals = sx[4]
    goals_mask = sx[5]
    goals_wait = sx[6]
    gi = goal_index[b]
    reached_last = False
    if wait_left[b] > 0.0:
        wl = wait_left[b] - dt
        if wl <= 0.0:
            wl = 0.0
            o_goal_index[b] = gi + 1
        o_wait_left[b] = wl
    else:
        cx = o_ppos[b, 0, 0] - goals[b, gi, 0]
        cy = o_ppos[b, 0, 1] - goals[b, gi, 1]
        if cx * cx + cy * cy < goal_r * goal_r:
            last = gi + 1 >= goals.shape[1] or not goals_mask[b, gi + 1]
            if last:
                reached_last = True
            elif goals_wait[b, gi] > 0.0:
                o_wait_left[b] = goals_wait[b, gi]
            else:
                o_goal_index[b] = gi + 1
    o_ptarget[b, 0, 0] = goals[b, o_goal_index[b], 0]
    o_ptarget[b, 0, 1] = goals[b, o_goal_index[b], 1]
    return reached_last


@njit(cache=True, error_model="numpy", inline="always")
def people_phase(b, st, sx, solids, pp, dt, o_ppos, o_pvel, o_ptarget, o_goal_index, o_wait_left):
    """Phase 1 for running env b: move every person; returns whether the companion is home.

    ``st`` = (step, people_pos, people_vel, people_target, goal_index, wait_left) at time t;
    ``sx`` = (people_mask, people_speed, bot_home, bot_away, goals, goals_mask, goals_wait,
    noise_key, tracked, track, track_end); ``pp`` = the :class:`~nasfm.config.PeopleParams` tuple of
    :func:`people_args`.
    The outputs hold copies of the inputs on entry.
    """
    people_pos = st[1]
    people_target = st[3]
    goal_index = st[4]
    wait_left = st[5]
    people_mask = sx[0]
    bot_home = sx[2]
    bot_away = sx[3]
    goals = sx[4]
    tracked = sx[8]
    track = sx[9]
    pr, ph, goal_r = pp[1], pp[2], pp[10]
    P = people_pos.shape[1]
    gi = goal_index[b]
    waiting = wait_left[b] > 0.0
    grid = build_grid(np.int64(b), people_pos, people_mask, pp)  # int64: one compiled version
    # forces from the state at the start of the step
    for p in range(P):
        if not people_mask[b, p] or tracked[b, p]:
            continue
        if p == 0:
            tx, ty, stand = goals[b, gi, 0], goals[b, gi, 1], waiting
        else:
            tx, ty, stand = people_target[b, p, 0], people_target[b, p, 1], False
        o_pvel[b, p, 0], o_pvel[b, p, 1] = _person_force(b, p, tx, ty, stand, st, sx, solids,
                                                         pp, dt, grid)  # fmt: skip
    # integrate, then keep every body out of the obstacles
    for p in range(P):
        if not people_mask[b, p]:
            continue
        if tracked[b, p]:  # exactly along the recording: frame step + 1
            k = min(st[0][b] + 1, track.shape[2] - 1)
            o_ppos[b, p, 0] = track[b, p, k, 0]
            o_ppos[b, p, 1] = track[b, p, k, 1]
            o_pvel[b, p, 0] = (track[b, p, k, 0] - track[b, p, k - 1, 0]) / dt
            o_pvel[b, p, 1] = (track[b, p, k, 1] - track[b, p, k - 1, 1]) / dt
            continue
        x = people_pos[b, p, 0] + o_pvel[b, p, 0] * dt
        y = people_pos[b, p, 1] + o_pvel[b, p, 1] * dt
        x, y = _keep_out(b, p, x, y, solids, pr, ph, o_pvel)
        o_ppos[b, p, 0] = x
        o_ppos[b, p, 1] = y
        if p > 0:
            # bots loop between home and away
            tx = people_target[b, p, 0]
            ty = people_target[b, p, 1]
            if (x - tx) ** 2 + (y - ty) ** 2 < goal_r * goal_r:
                ah = (tx - bot_away[b, p, 0]) ** 2 + (ty - bot_away[b, p, 1]) ** 2
                src = bot_home if ah < 1e-18 else bot_away
                o_ptarget[b, p, 0] = src[b, p, 0]
                o_ptarget[b, p, 1] = src[b, p, 1]
    if tracked[b, 0]:  # a recorded companion is home when its recording ends
        return st[0][b] + 1 >= sx[10][b]
    return _companion_goals(b, st, sx, dt, goal_r, o_ppos, o_ptarget, o_goal_index, o_wait_left)
