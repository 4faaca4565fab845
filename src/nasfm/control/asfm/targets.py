"""ASFM target choice among obstacles: clearance of candidate targets and detours."""

from __future__ import annotations

import numpy as np

from ...sim.state import WorldBatch
from ...world.geometry import clearance as static_clearance
from .forces import (
    _brake,
    body_repulsion,
    brake_bodies,
    goal_attraction,
    object_repulsion,
    person_repulsion,
    speed_limit,
)
from .params import ASFMParams


def clearance(world: WorldBatch, points: np.ndarray, vertical: bool = False) -> np.ndarray:
    """Signed distance from points to the nearest wall, trunk, canopy or face of the bounds.

    Args:
        world: the batch.
        points: (B, Q, 3) m, world frame, ``Q`` points per environment.
        vertical: also count the floor and the top and bottom of the bounds (left out when
            judging target points, whose heights are chosen apart from them).

    Returns:
        (B, Q) m, negative inside an obstacle or outside the bounds; +inf with no obstacle.
    """
    return static_clearance(world.solids, points, vertical)


def nearest_obstacle(world: WorldBatch) -> tuple[np.ndarray, np.ndarray]:
    """Clearance of the drone and the outward normal of the nearest obstacle, floor included.

    The normal is the gradient of :func:`clearance` (``vertical=True``), by central
    differences (1 mm).

    Returns:
        (clearance (B,) m, unit normal (B, 3); zero where there is no obstacle).
    """
    e = 1e-3
    offsets = np.concatenate([np.zeros((1, 3)), e * np.eye(3), -e * np.eye(3)])  # (7, 3)
    vals = clearance(world, world.drone_pos[:, None, :] + offsets[None], vertical=True)
    grad = (vals[:, 1:4] - vals[:, 4:7]) / (2 * e)
    grad = np.where(np.isfinite(grad), grad, 0.0)
    n = np.linalg.norm(grad, axis=1, keepdims=True)
    return vals[:, 0], np.where(n > 1e-9, grad / np.maximum(n, 1e-12), 0.0)


def candidate_heights(world: WorldBatch, params: ASFMParams) -> np.ndarray:
    """(B, H) m: the cruise height then ``alt_heights``, below the top of any bounds."""
    h = np.array([params.cruise_height, *params.alt_heights], dtype=np.float64)
    solids = world.solids
    top = solids.bounds_hi[:, 2:3] - params.bounds_margin
    return np.where(solids.has_bounds[:, None], np.minimum(h[None, :], top), h[None, :])


def candidate_targets(
    world: WorldBatch, ground: np.ndarray, heading: np.ndarray, params: ASFMParams
) -> np.ndarray:
    """Target points beside a ground point, on both sides, at every candidate height.

    Args:
        world: the batch.
        ground: (B, 2) m, the companion's (present or predicted) ground position.
        heading: (B, 2) unit, its walking direction.
        params: the target geometry.

    Returns:
        (B, 2, H, 3) m: ``[:, 0]`` on the companion's left, ``[:, 1]`` on its right; heights
        as :func:`candidate_heights`.
    """
    z = candidate_heights(world, params)  # (B, H)
    lat = params.lateral_offset(z)  # (B, H)
    left = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
    base = np.asarray(ground, dtype=np.float64) + params.target_ahead * heading  # (B, 2)
    sides = np.array([1.0, -1.0])
    xy = (
        base[:, None, None, :]
        + (sides[None, :, None] * lat[:, None, :])[..., None] * left[:, None, None, :]
    )
    zz = np.broadcast_to(z[:, None, :, None], (*xy.shape[:3], 1))
    return np.concatenate([xy, zz], axis=3)


def choose_targets(
    world: WorldBatch,
    predicted_xy: np.ndarray,
    heading: np.ndarray,
    choice: np.ndarray,
    params: ASFMParams,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pick the target pair (present, predicted) of every environment (ours).

    A candidate (side, height) is usable when both its targets keep ``clearance`` from the
    obstacles (:func:`clearance`), so an obstacle is seen ``horizon`` ahead, and the straight
    way from the drone to its present target keeps ``path_clearance`` (checked at a quarter,
    half, three quarters and the end of the way), so the drone is not held against a beam
    between it and a free target. The nominal
    candidate (the present side at cruise height) is taken when usable; else the present choice
    is kept while usable; else the first usable one in the order: present side at each height
    of :func:`candidate_heights`, then the other side likewise; else the one with the most
    clearance.

    Args:
        world: the batch.
        predicted_xy: (B, 2) m, the companion's predicted ground position.
        heading: (B, 2) unit, its walking direction.
        choice: (B,) int, the present choice, ``side * H + height`` (side 0 = left, 1 = right).
        params: the parameters.

    Returns:
        (new choice (B,) int, present target (B, 3) m, predicted target (B, 3) m).
    """
    B = world.batch_size
    now = candidate_targets(world, world.companion_pos, heading, params)  # (B, 2, H, 3)
    ahead = candidate_targets(world, predicted_xy, heading, params)
    H = now.shape[2]
    now = now.reshape(B, 2 * H, 3)
    ahead = ahead.reshape(B, 2 * H, 3)
    room = np.minimum(clearance(world, now), clearance(world, ahead))  # (B, 2H)
    if params.path_clearance > 0.0:
        # the way from the drone to the present target must be open too
        u = np.linspace(0.25, 1.0, 4)[None, None, :, None]
        drone = world.drone_pos[:, None, None, :]
        way = drone + u * (now[:, :, None, :] - drone)  # (B, 2H, 4, 3)
        way_room = clearance(world, way.reshape(B, -1, 3)).reshape(B, 2 * H, -1).min(axis=2)
        room = np.minimum(room, way_room + (params.clearance - params.path_clearance))
    usable = room >= params.clearance
    side = choice // H
    heights = np.arange(H)
    order = np.concatenate([side[:, None] * H + heights, (1 - side)[:, None] * H + heights], axis=1)
    ok = np.take_along_axis(usable, order, axis=1)
    first = np.take_along_axis(order, ok.argmax(axis=1)[:, None], axis=1)[:, 0]
    rows = np.arange(B)
    new = np.where(ok.any(axis=1), first, room.argmax(axis=1))
    new = np.where(usable[rows, choice], choice, new)
    nominal = side * H
    new = np.where(usable[rows, nominal], nominal, new)
    return new, now[rows, new], ahead[rows, new]


def detour(world: WorldBatch, target: np.ndarray, params: ASFMParams) -> np.ndarray:
    """Route round the companion when the straight way to the target runs through it (ours).

    If the horizontal segment from the drone to ``target`` passes within ``detour_radius`` of
    the companion's axis, and 0.1 m closer to it than both its ends, while the drone or the
    target is below ``h + 0.45`` m (head plus the drone's contact radius and a margin), the
    target is replaced by a waypoint on the circle of radius ``R = detour_radius + 0.3`` m round
    the companion, at the target's height: the tangent point seen from the drone (a bearing
    step of at least ``detour_step_deg``), turned toward the target's side the shorter way.

    Args:
        world: the batch.
        target: (B, 3) m, world frame.
        params: the parameters.

    Returns:
        (B, 3) m, the target or the waypoint.
    """
    c = world.companion_pos
    d = world.drone_pos[:, :2] - c
    t = np.asarray(target, dtype=np.float64)[:, :2] - c
    seg = t - d
    L2 = np.einsum("bi,bi->b", seg, seg)
    u = np.clip(-np.einsum("bi,bi->b", d, seg) / np.maximum(L2, 1e-12), 0.0, 1.0)
    closest = np.linalg.norm(d + u[:, None] * seg, axis=1)
    low = np.minimum(world.drone_pos[:, 2], target[:, 2]) < params.h + 0.45
    ends = np.minimum(np.linalg.norm(d, axis=1), np.linalg.norm(t, axis=1))
    blocked = low & (closest < params.detour_radius) & (closest < ends - 0.1)
    R = params.detour_radius + 0.3
    rho = np.linalg.norm(d, axis=1)
    b_d = np.arctan2(d[:, 1], d[:, 0])
    turn = np.angle(np.exp(1j * (np.arctan2(t[:, 1], t[:, 0]) - b_d)))
    step = np.maximum(np.arccos(np.minimum(R / np.maximum(rho, 1e-12), 1.0)),
                      np.radians(params.detour_step_deg))  # fmt: skip
    step = np.minimum(step, np.abs(turn))
    b_w = b_d + np.where(turn >= 0.0, 1.0, -1.0) * step
    way = np.stack([c[:, 0] + R * np.cos(b_w), c[:, 1] + R * np.sin(b_w), target[:, 2]], axis=1)
    return np.where(blocked[:, None], way, target)


def asfm_force(
    world: WorldBatch, target_now: np.ndarray, target_ahead: np.ndarray, params: ASFMParams
) -> np.ndarray:
    """The ASFM command for every environment (eq. 3.30 with the speed zones of eq. 3.31).

    Args:
        world: the batch.
        target_now: (B, 3) m, the target beside the companion's present position.
        target_ahead: (B, 3) m, the target beside its predicted position.
        params: the parameters.

    Returns:
        (B, 3) m/s², world frame, each axis within ``a_max``.
    """
    v_cap = speed_limit(world, params)
    force = (
        goal_attraction(world, target_now, v_cap, params)
        + goal_attraction(world, target_ahead, v_cap, params)
        + person_repulsion(world, params)
        + object_repulsion(world, params)
        + body_repulsion(world, params)
    )
    # speed zones: the velocity one step ahead stays within the cap
    v_next = world.drone_vel + force * world.dt
    s = np.linalg.norm(v_next, axis=1)
    scale = np.minimum(1.0, v_cap / np.maximum(s, 1e-12))
    force = (v_next * scale[:, None] - world.drone_vel) / world.dt
    # brake (ours): the approach speed to the nearest obstacle, and to each body (relative to
    # the person), is at most brake_gain (d - brake_distance)
    if params.brake_gain > 0.0:
        v_next = world.drone_vel + force * world.dt
        d, n = nearest_obstacle(world)
        v_next = _brake(v_next, d, n, params.brake_gain, params.brake_distance)
        v_next = brake_bodies(world, v_next, params)
        force = (v_next - world.drone_vel) / world.dt
    # the simulator's per-axis limit, keeping the direction
    peak = np.abs(force).max(axis=1)
    return force * np.minimum(1.0, params.a_max / np.maximum(peak, 1e-12))[:, None]
