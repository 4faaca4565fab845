"""A slow, plain-python reference of one simulator step for ONE environment.

Written from SPEC §2 and §4 with none of the package's kernels or geometry: scalars, numpy
vectors of 2 or 3 values, python loops. What it shares with the package is only what is not
physics: the parameter models (``SimParams``) and the people's noise, a counter-based hash
(``nasfm.noise.gauss2``). ``tests/test_reference.py`` checks the batched kernel against it.

The step, in order:

1. people (social force on the ground): relaxation toward the desired velocity, repulsion by
   the other people (anisotropic), by the footprints of the solids that reach below head
   height and by the side faces of the bounds, noise; speed cap; standing people damped.
   Then every person moves and is projected out of the footprints (3 passes) and into the
   bounds; bots swap home <-> away at their target; the companion's goal cursor and waits.
2. the drone, an ideal point mass: command clipped per axis to ``a_max``, velocity
   ``v + a dt`` clipped to ``v_max``, position moved by the new velocity.
3. contacts: the drone's sphere pushed out of the people (cylinders), then the solids, in
   order, 3 passes; then the floor; then the bounds (a box it stays inside).
4. bookkeeping: contact bits, onsets and frames, time, done and outcome.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from nasfm.noise import gauss2

OBSTACLE, FLOOR, PERSON, BOUNDS = 1, 2, 4, 8
REACHED, TIMEOUT, COLLISION = 1, 2, 3

# ----------------------------------------------------------------------------- geometry


def box_nearest(p, centre, half, yaw):
    """Nearest surface point of a yawed box and the signed distance (< 0 inside)."""
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(p, float) - centre
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
    offset = np.abs(local) - half
    if (offset > 0).any():
        q = np.clip(local, -half, half)
        dist = float(np.linalg.norm(local - q))
    else:
        axis = int(np.argmax(offset))  # the nearest face (x before y before z on a tie)
        q = local.copy()
        q[axis] = half[axis] if local[axis] >= 0 else -half[axis]
        dist = float(offset[axis])
    world = np.array([c * q[0] - s * q[1], s * q[0] + c * q[1], q[2]]) + centre
    return world, dist


def cylinder_nearest(p, centre_xy, radius, height):
    """Nearest surface point of a vertical cylinder on the floor (z in 0..height)."""
    p = np.asarray(p, float)
    radial = p[:2] - centre_xy
    rho = float(np.linalg.norm(radial))
    u = radial / rho if rho > 0 else np.array([1.0, 0.0])
    out_side, out_top, out_bottom = rho - radius, p[2] - height, -p[2]
    if out_side > 0 or out_top > 0 or out_bottom > 0:
        q = np.array([*(centre_xy + u * min(rho, radius)), min(max(p[2], 0.0), height)])
        return q, float(np.linalg.norm(p - q))
    faces = [out_side, out_top, out_bottom]
    face = int(np.argmax(faces))
    if face == 0:
        return np.array([*(centre_xy + u * radius), p[2]]), out_side
    return np.array([p[0], p[1], height if face == 1 else 0.0]), faces[face]


def sphere_nearest(p, centre, radius):
    d = np.asarray(p, float) - centre
    n = float(np.linalg.norm(d))
    if n == 0:
        return centre + np.array([0, 0, radius]), -radius
    return centre + d * (radius / n), n - radius


@dataclasses.dataclass
class Env:
    """What never changes in one environment."""

    walls: list  # (centre (3,), half (3,), yaw)
    trunks: list  # (centre (2,), radius, height)
    canopies: list  # (centre (3,), radius)
    bounds: tuple | None  # (lo (3,), hi (3,))
    goals: list  # (2,) each
    waits: list  # s, per goal
    speed: list  # m/s, per person
    home: list  # (2,), per person
    away: list  # (2,), per person
    noise_key: int
    max_steps: int
    end_on_contact: bool

    def solids(self):
        """(kind, nearest(p) -> (q, d)) of every solid: walls, then trunks, then canopies."""
        out = [("box", w, lambda p, w=w: box_nearest(p, *w)) for w in self.walls]
        out += [("trunk", t, lambda p, t=t: cylinder_nearest(p, *t)) for t in self.trunks]
        out += [("canopy", c, lambda p, c=c: sphere_nearest(p, *c)) for c in self.canopies]
        return out

    def footprints(self, head):
        """nearest(xy) -> (q (2,), d) of every solid people walk around, in solid order."""
        out = []
        for kind, shape, _ in self.solids():
            if kind == "box":
                centre, half, yaw = shape
                if centre[2] - half[2] < head:  # else people walk under it
                    out.append(functools.partial(_box_cut, centre, half, yaw))
            elif kind == "trunk":
                centre, radius, _ = shape
                out.append(functools.partial(_disc, centre, radius, 0.5 * head))
            elif shape[0][2] - shape[1] < head:
                centre, radius = shape
                # a canopy's widest disc at or below the head
                h = min(max(centre[2], 0.0), head)
                disc = math.sqrt(max(radius**2 - (centre[2] - h) ** 2, 0.0))
                out.append(functools.partial(_disc, centre[:2], disc, 0.5))
        return out


def _box_cut(centre, half, yaw, xy):
    """The box cut by the horizontal plane through its centre."""
    q, d = box_nearest([*xy, centre[2]], centre, half, yaw)
    return q[:2], d


def _disc(centre, radius, z, xy):
    """A disc: the side of an endless cylinder, seen at height z."""
    q, d = cylinder_nearest([*xy, z], centre, radius, 1e30)
    return q[:2], d


@dataclasses.dataclass
class EnvState:
    """What each step changes in one environment."""

    step: int
    drone_pos: np.ndarray
    drone_vel: np.ndarray
    drone_acc: np.ndarray
    people_pos: list  # (2,) per person, 0 = companion
    people_vel: list
    people_target: list
    goal_index: int
    wait_left: float
    done: bool
    outcome: int
    contact: int
    n_contacts: int
    contact_frames: int


# ----------------------------------------------------------------------------- the step


def _social_velocity(env, st, p, target, stand, params):
    pp, dt = params.people, params.dt
    x, v = st.people_pos[p], st.people_vel[p]
    to_goal = target - x
    dist = float(np.linalg.norm(to_goal))
    e = to_goal / dist if dist > 1e-9 else np.zeros(2)
    v0 = 0.0 if stand else env.speed[p]
    force = (v0 * e - v) / pp.tau
    speed = float(np.linalg.norm(v))
    heading = v / speed if speed > 1e-6 else e
    for q, other in enumerate(st.people_pos):
        if q == p:
            continue
        r = x - other
        d = float(np.linalg.norm(r))
        if d < 1e-9:
            continue
        n = r / d
        weight = pp.anisotropy + (1 - pp.anisotropy) * 0.5 * (1 - n @ heading)
        force = force + pp.a_person * math.exp((2 * pp.radius - d) / pp.b_person) * weight * n
    for nearest in env.footprints(pp.height):
        q, d = nearest(x)
        r = x - q
        if np.linalg.norm(r) < 1e-12:
            continue
        out = 1.0 if d >= 0 else -1.0
        mag = pp.a_obstacle * math.exp((pp.radius - d) / pp.b_obstacle)
        force = force + out * mag * r / np.linalg.norm(r)
    if env.bounds is not None:
        lo, hi = env.bounds
        for axis in range(2):
            push = math.exp((pp.radius - (x[axis] - lo[axis])) / pp.b_obstacle)
            pull = math.exp((pp.radius - (hi[axis] - x[axis])) / pp.b_obstacle)
            force[axis] += pp.a_obstacle * (push - pull)
    if pp.noise > 0:
        force = force + pp.noise * np.array(gauss2(np.uint64(env.noise_key), st.step, p))
    v_new = v + force * dt
    cap = pp.max_speed_factor * env.speed[p]
    if np.linalg.norm(v_new) > cap:
        v_new = v_new * (cap / np.linalg.norm(v_new))
    return v_new * 0.5 if stand else v_new  # fmt: skip


def _walk(env, st, p, v, params):
    """Person p's new position (out of the footprints, inside the bounds) and velocity."""
    pr = params.people.radius
    x = st.people_pos[p] + v * params.dt
    for _ in range(3):
        moved = False
        for nearest in env.footprints(params.people.height):
            q, d = nearest(x)
            if d >= pr or np.linalg.norm(x - q) < 1e-12:
                continue
            n = (x - q) / np.linalg.norm(x - q) * (1.0 if d >= 0 else -1.0)
            x = q + n * pr * 1.000001
            if v @ n < 0:
                v = v - (v @ n) * n
            moved = True
        if env.bounds is not None:
            lo, hi = env.bounds
            x = np.clip(x, lo[:2] + pr * 1.000001, hi[:2] - pr * 1.000001)
        if not moved:
            break
    return x, v


def _people(env, st, params):
    """Stage 1: the people's new positions, velocities, targets; the goal cursor."""
    goal_r = params.people.goal_radius
    gi, waiting = st.goal_index, st.wait_left > 0
    targets = [np.array(env.goals[gi])] + [np.array(t) for t in st.people_target[1:]]
    everyone = range(len(st.people_pos))
    vel = [_social_velocity(env, st, p, targets[p], p == 0 and waiting, params) for p in everyone]
    pos, new_targets = [], [np.array(t) for t in st.people_target]
    for p in everyone:
        x, vel[p] = _walk(env, st, p, vel[p], params)
        pos.append(x)
        if p > 0 and np.sum((x - st.people_target[p]) ** 2) < goal_r**2:
            at_away = np.sum((st.people_target[p] - env.away[p]) ** 2) < 1e-18
            new_targets[p] = np.array(env.home[p] if at_away else env.away[p])
    reached, wait, index = False, st.wait_left, gi
    if waiting:
        wait = st.wait_left - params.dt
        if wait <= 0:
            wait, index = 0.0, gi + 1
    elif np.sum((pos[0] - env.goals[gi]) ** 2) < goal_r**2:
        if gi + 1 >= len(env.goals):
            reached = True
        elif env.waits[gi] > 0:
            wait = env.waits[gi]
        else:
            index = gi + 1
    new_targets[0] = np.array(env.goals[index])
    return pos, vel, new_targets, index, wait, reached  # fmt: skip


def _fly(st, accel, params):
    """Stage 2: the ideal point mass."""
    a = np.clip(accel, -params.a_max, params.a_max)
    v = st.drone_vel + a * params.dt
    if np.linalg.norm(v) > params.v_max:
        v = v * (params.v_max / np.linalg.norm(v))
    return st.drone_pos + v * params.dt, v, (v - st.drone_vel) / params.dt


def _contacts(env, people_pos, x, v, params):
    """Stage 3: the drone's sphere out of people, solids, floor and bounds."""
    rc, pr, ph = params.collision_radius, params.people.radius, params.people.height
    surfaces = [(PERSON, lambda p, c=c: cylinder_nearest(p, c, pr, ph)) for c in people_pos]
    surfaces += [(OBSTACLE, nearest) for _, _, nearest in env.solids()]
    bits = 0
    for _ in range(3):
        moved = False
        for bit, nearest in surfaces:
            q, d = nearest(x)
            if d >= rc:
                continue
            r = x - q
            n = r / np.linalg.norm(r) if np.linalg.norm(r) >= 1e-12 else np.array([0.0, 0.0, 1.0])
            n = n * (1.0 if d >= 0 else -1.0)
            x = q + n * rc * 1.000001
            if v @ n < 0:
                v = v - (v @ n) * n
            bits |= bit
            moved = True
        if not moved:
            break
    if x[2] < rc:
        x[2], v[2], bits = rc, max(v[2], 0.0), bits | FLOOR
    if env.bounds is not None:
        lo, hi = env.bounds
        inner_lo = np.array([lo[0], lo[1], max(lo[2], 0.0)]) + rc
        inner_hi = np.asarray(hi) - rc
        clearance = min(min(x - lo), min(hi - x))
        if clearance < rc:
            bits |= BOUNDS
            for axis in range(3):
                if x[axis] < inner_lo[axis]:
                    x[axis], v[axis] = inner_lo[axis], max(v[axis], 0.0)
                elif x[axis] > inner_hi[axis]:
                    x[axis], v[axis] = inner_hi[axis], min(v[axis], 0.0)
    return x, v, bits  # fmt: skip


def reference_step(env: Env, st: EnvState, accel, params) -> EnvState:
    """One step of one environment (a done one is returned unchanged, its acceleration zero)."""
    if st.done:
        return dataclasses.replace(st, drone_acc=np.zeros(3))
    pos, vel, targets, index, wait, reached = _people(env, st, params)
    x, v, acc = _fly(st, np.asarray(accel, float), params)
    x, v, bits = _contacts(env, pos, x.copy(), v.copy(), params)
    step = st.step + 1
    done, outcome = st.done, st.outcome
    if reached:
        done, outcome = True, REACHED
    elif bits and env.end_on_contact:
        done, outcome = True, COLLISION
    elif step >= env.max_steps:
        done, outcome = True, TIMEOUT
    return EnvState(
        step=step, drone_pos=x, drone_vel=v, drone_acc=acc, people_pos=pos, people_vel=vel,
        people_target=targets, goal_index=index, wait_left=wait, done=done, outcome=outcome,
        contact=bits, n_contacts=st.n_contacts + (1 if bits and not st.contact else 0),
        contact_frames=st.contact_frames + (1 if bits else 0),
    )  # fmt: skip
