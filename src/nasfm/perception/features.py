"""The force features of the drone (SPEC §5; thesis 4.2, eq. 4.1-4.6).

Every function takes a :class:`~nasfm.sim.state.WorldBatch` of ``B`` environments and returns
one row per environment, float64, world frame, SI units. The five groups:

- ``f_c = P_c - P_R`` (eq. 4.1): companion attractive force, m. ``P_c`` is the companion's centre
  point, its ground position plus ``centre_height`` (1.2 m, chest height; the metric of SPEC §8
  uses the same point).
- ``f_g = P_g - P_R`` (eq. 4.2): goal attractive force, m. ``P_g`` is the companion's centre point
  predicted ``horizon`` (1 s) ahead by a :class:`~nasfm.perception.predictor.PathPredictor`.
- ``F_h = sum_h A_h exp((d_h - |r_h|) / B_h) r_h / |r_h|`` (eq. 4.5-4.6): pedestrian repulsive
  force over the companion and the bots, ``r_h`` from the person's centre point to the drone.
- ``F_o = sum_o A_o exp((d_o - |r_o|) / B_o) r_o / |r_o|`` (eq. 4.3-4.4): static object repulsive
  force, ``r_o`` from the nearest surface point of obstacle ``o`` to the drone, over the obstacles
  within ``sensing_range`` (walls, trunks, canopies, the floor and the faces of the bounds).
- ``v_R``: the drone's velocity, m/s.

The thesis's direction ``P_o - P_R`` points at the object; here it is object -> drone (SPEC §5).

**Frames.** The thesis's simulator is y-up and its people walk on the x-z plane; this project is
z-up (SPEC §1, ROS REP 103) and people walk on the x-y plane. So the thesis's "y component of the
object repulsive force" (the 13-value feature vector of stages AB and D, thesis 6.2-6.3) is our
``fo_z``, the only component of ``F_o`` kept by the ``"vertical"`` layout.

**Inside an obstacle.** ``|r_o|`` in the exponent is the *signed* distance to the surface (it
equals ``|r_o|`` outside and is negative inside, so the force keeps growing as the drone goes
deeper), and the direction is ``sign(d) r_o / |r_o|``: it always points out of the solid. When the
drone lies exactly on a surface (``r_o = 0``) the direction is the gradient of the signed distance,
by central differences.

**Bounds** (Lab) are six planar faces, each an obstacle of its own, so that a drone in a corner is
pushed by both walls. The bottom face is left out when it lies at or below the floor (z <= 0):
the floor is already an obstacle there.

Feature layouts (SPEC §5, thesis 6.4): ``"full"`` = ``[f_c, f_g, F_h, F_o, v_R]`` (15 values,
stages KL and Lab); ``"vertical"`` = the same with ``F_o`` reduced to ``fo_z`` (13 values, stages AB
and D); ``"full-no-velocity"`` and ``"vertical-no-velocity"``: either without ``v_R`` (12 and 10
values, an ablation beyond the thesis: :data:`WITHOUT_VELOCITY`); ``"full+bystanders"`` adds
``F_b`` (18; :func:`person_force`). Columns and slices: :data:`LAYOUTS`, :data:`GROUPS`.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from numba import njit, prange

from .._threads import threads_for
from ..config import FeatureParams, SimParams
from ..sim.episode import Episode
from ..sim.state import WorldBatch, from_specs, take
from ..world.geometry import floor_nearest, solid_gradient, solid_nearest, surface_normal

__all__ = [
    "GROUPS",
    "LAYOUTS",
    "WITHOUT_VELOCITY",
    "Layout",
    "companion_force",
    "episode_features",
    "episode_world",
    "feature_vector",
    "feature_width",
    "goal_force",
    "obstacle_force",
    "person_force",
]

_DEFAULT = FeatureParams()


# ----------------------------------------------------------------------------- layouts


class Layout(enum.StrEnum):
    """Which columns a feature vector holds."""

    FULL = "full"  # [f_c, f_g, F_h, F_o, v_R]: 15 values (KL, Lab)
    VERTICAL = "vertical"  # [f_c, f_g, F_h, fo_z, v_R]: 13 values (AB, D)
    FULL_NO_VELOCITY = "full-no-velocity"  # [f_c, f_g, F_h, F_o]: 12 values (an ablation)
    VERTICAL_NO_VELOCITY = "vertical-no-velocity"  # [f_c, f_g, F_h, fo_z]: 10 values
    FULL_BYSTANDERS = "full+bystanders"  # [f_c, f_g, F_h, F_o, v_R, F_b]: 18 values


def _xyz(group: str) -> tuple[str, str, str]:
    return (f"{group}_x", f"{group}_y", f"{group}_z")


#: Column names of each layout, in order.
LAYOUTS: dict[str, tuple[str, ...]] = {
    Layout.FULL: (*_xyz("fc"), *_xyz("fg"), *_xyz("fh"), *_xyz("fo"), *_xyz("v")),
    Layout.VERTICAL: (*_xyz("fc"), *_xyz("fg"), *_xyz("fh"), "fo_z", *_xyz("v")),
    Layout.FULL_NO_VELOCITY: (*_xyz("fc"), *_xyz("fg"), *_xyz("fh"), *_xyz("fo")),
    Layout.VERTICAL_NO_VELOCITY: (*_xyz("fc"), *_xyz("fg"), *_xyz("fh"), "fo_z"),
}
LAYOUTS[Layout.FULL_BYSTANDERS] = (*LAYOUTS[Layout.FULL], *_xyz("fb"))

#: Each thesis layout without the drone's velocity ``v_R`` (the velocity-feature ablation of
#: the realistic-flight study: on a real drone the velocity is the noisiest input).
WITHOUT_VELOCITY: dict[str, Layout] = {
    Layout.FULL: Layout.FULL_NO_VELOCITY,
    Layout.VERTICAL: Layout.VERTICAL_NO_VELOCITY,
}


def _group_slices(columns: tuple[str, ...]) -> dict[str, slice]:
    out: dict[str, slice] = {}
    for i, name in enumerate(columns):
        g = name.rsplit("_", 1)[0]
        s = out.get(g)
        out[g] = slice(i, i + 1) if s is None else slice(s.start, i + 1)
    return out


#: Column slice of each feature group per layout: ``GROUPS["full"]["fo"] == slice(9, 12)``.
GROUPS: dict[str, dict[str, slice]] = {name: _group_slices(cols) for name, cols in LAYOUTS.items()}


def feature_width(layout: str) -> int:
    """Number of columns of a layout: 15 (``"full"``) or 13 (``"vertical"``)."""
    return len(LAYOUTS[Layout(layout)])


# ----------------------------------------------------------------------------- attractive forces


def _centre(xy: np.ndarray, height: float) -> np.ndarray:
    """(..., 2) ground positions -> (..., 3) centre points at ``height``."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.concatenate([xy, np.full((*xy.shape[:-1], 1), height)], axis=-1)


def companion_force(world: WorldBatch, params: FeatureParams = _DEFAULT) -> np.ndarray:
    """Companion attractive force ``f_c = P_c - P_R`` (thesis eq. 4.1).

    Args:
        world: the batch.
        params: ``centre_height`` sets the companion's centre point.

    Returns:
        (B, 3) m, world frame: from the drone to the companion's centre point.
    """
    return _centre(world.companion_pos, params.centre_height) - world.drone_pos


def goal_force(
    world: WorldBatch, predicted_xy: np.ndarray, params: FeatureParams = _DEFAULT
) -> np.ndarray:
    """Goal attractive force ``f_g = P_g - P_R`` (thesis eq. 4.2).

    Args:
        world: the batch.
        predicted_xy: (B, 2) m, world frame, the companion's ground position predicted
            ``horizon`` s ahead (from a :class:`~nasfm.perception.predictor.PathPredictor`).
        params: ``centre_height`` lifts the prediction to a centre point.

    Returns:
        (B, 3) m, world frame: from the drone to the predicted centre point.
    """
    predicted_xy = np.asarray(predicted_xy, dtype=np.float64)
    if predicted_xy.shape != (world.batch_size, 2):
        raise ValueError(
            f"predicted_xy must have shape ({world.batch_size}, 2), got {predicted_xy.shape}"
        )
    return _centre(predicted_xy, params.centre_height) - world.drone_pos


# ----------------------------------------------------------------------------- obstacle force


@njit(cache=True, error_model="numpy", parallel=True)
def _obstacle_kernel(drone_pos, solids, a, bb, d0, rng, out):
    B = drone_pos.shape[0]
    for b in prange(B):
        x = drone_pos[b, 0]
        y = drone_pos[b, 1]
        z = drone_pos[b, 2]
        fx = 0.0
        fy = 0.0
        fz = 0.0
        # ---- solids: walls, trunks, canopies
        for k in range(solids[2][b]):
            qx, qy, qz, d = solid_nearest(solids, b, k, x, y, z)
            if d > rng:
                continue
            nx, ny, nz, ok = surface_normal(x, y, z, qx, qy, qz, d)
            if not ok:
                # on the surface: the outward normal is the gradient of the signed distance
                # b an int64 here as in the kernel's first typing: one compiled solid_gradient
                nx, ny, nz = solid_gradient(solids, np.int64(b), k, x, y, z)
                if nx == 0.0 and ny == 0.0 and nz == 0.0:
                    continue
            mag = a * math.exp((d0 - d) / bb)
            fx += mag * nx
            fy += mag * ny
            fz += mag * nz
        # ---- the floor z = 0: its outward normal is +z, inside or out
        _, _, _, d = floor_nearest(x, y, z)
        if d <= rng:
            fz += a * math.exp((d0 - d) / bb)
        # ---- the bounds: six faces, the normal pointing into the box
        if solids[4][b]:
            bounds = solids[3][b]
            for axis in range(3):
                p = drone_pos[b, axis]
                for side in range(2):
                    if side == 0:
                        if axis == 2 and bounds[2] <= 0.0:
                            continue  # at or below the floor, which counts already
                        d = p - bounds[axis]
                        sgn = 1.0
                    else:
                        d = bounds[3 + axis] - p
                        sgn = -1.0
                    if d > rng:
                        continue
                    f = sgn * a * math.exp((d0 - d) / bb)
                    if axis == 0:
                        fx += f
                    elif axis == 1:
                        fy += f
                    else:
                        fz += f
        out[b, 0] = fx
        out[b, 1] = fy
        out[b, 2] = fz


def obstacle_force(world: WorldBatch, params: FeatureParams = _DEFAULT) -> np.ndarray:
    """Static object repulsive force ``F_o`` (thesis eq. 4.3-4.4, repulsive direction).

    ``F_o = sum_o A_o exp((d_o - dist_o) / B_o) n_o`` over the walls, trunks, canopies, the floor
    and the faces of the bounds whose signed distance ``dist_o`` to the drone is at most
    ``sensing_range``; ``n_o`` is the unit vector from the obstacle's nearest surface point to
    the drone, flipped inside the solid so that it always points out (see the module notes).
    Masked (padding) obstacles are skipped, so a batch gives the same rows as its environments
    one by one.

    Args:
        world: the batch.
        params: ``a_obstacle`` (A_o), ``b_obstacle`` (B_o, m), ``d_obstacle`` (d_o, m),
            ``sensing_range`` (m).

    Returns:
        (B, 3) float64, world frame (z up: the thesis's y component is column 2).
    """
    w = world
    out = np.empty((w.batch_size, 3))
    threads_for(world.batch_size)
    _obstacle_kernel(
        np.ascontiguousarray(w.drone_pos, dtype=np.float64), w.solids.arrays,
        params.a_obstacle, params.b_obstacle, params.d_obstacle, params.sensing_range, out,
    )  # fmt: skip
    return out


# ----------------------------------------------------------------------------- person force


@njit(cache=True, error_model="numpy", parallel=True)
def _person_kernel(drone_pos, people_pos, people_mask, h, a, bb, d0, out):
    B = drone_pos.shape[0]
    P = people_pos.shape[1]
    for b in prange(B):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for p in range(P):
            if not people_mask[b, p]:
                continue
            rx = drone_pos[b, 0] - people_pos[b, p, 0]
            ry = drone_pos[b, 1] - people_pos[b, p, 1]
            rz = drone_pos[b, 2] - h
            n = math.sqrt(rx * rx + ry * ry + rz * rz)
            mag = a * math.exp((d0 - n) / bb)
            if n > 1e-12:
                fx += mag * rx / n
                fy += mag * ry / n
                fz += mag * rz / n
            else:
                fz += mag  # at the centre point itself: push up, over the heads
        out[b, 0] = fx
        out[b, 1] = fy
        out[b, 2] = fz


def person_force(
    world: WorldBatch, params: FeatureParams = _DEFAULT, bystanders_ahead: bool = False
) -> np.ndarray:
    """Pedestrian repulsive force ``F_h`` (thesis eq. 4.5-4.6, repulsive direction):
    ``F_h = sum_h A_h exp((d_h - |r_h|) / B_h) r_h / |r_h|`` over the companion and the bots,
    ``r_h`` from the person's centre point (ground position + ``centre_height``) to the drone.
    Masked people are skipped. A drone exactly at a centre point is pushed straight up.

    Args:
        world: the batch.
        params: ``a_person`` (A_h), ``b_person`` (B_h, m), ``d_person`` (d_h, m),
            ``centre_height`` (m); ``horizon`` (s) with ``bystanders_ahead``.
        bystanders_ahead: ``F_b`` instead (beyond the thesis): the same sum over the bots
            only, each where it will be ``horizon`` s ahead at its present velocity.

    Returns:
        (B, 3) float64, world frame.
    """
    out = np.empty((world.batch_size, 3))
    people, mask = world.people_pos, world.people_mask
    if bystanders_ahead:
        people = people + params.horizon * world.people_vel
        mask = mask.copy()
        mask[:, 0] = False
    threads_for(world.batch_size)
    _person_kernel(
        np.ascontiguousarray(world.drone_pos, dtype=np.float64),
        np.ascontiguousarray(people, dtype=np.float64), mask,
        params.centre_height, params.a_person, params.b_person, params.d_person, out,
    )  # fmt: skip
    return out


# ----------------------------------------------------------------------------- feature vector


def feature_vector(
    world: WorldBatch,
    predicted_xy: np.ndarray,
    layout: str = Layout.FULL,
    params: FeatureParams = _DEFAULT,
    f_o: np.ndarray | None = None,
) -> np.ndarray:
    """The drone's feature vector in every environment (SPEC §5, thesis 4.2 and 6.4).

    Args:
        world: the batch.
        predicted_xy: (B, 2) m, the companion's ground position ``horizon`` s ahead.
        layout: a :class:`Layout` (:data:`LAYOUTS` names the columns).
        params: the force parameters.
        f_o: (B, 3) :func:`obstacle_force` of this world with these parameters, when the
            caller has it already (the controller's collision detector needs it too).

    Returns:
        (B, n) float64, the columns of :data:`LAYOUTS` ``[layout]``: m for f_c and f_g, m/s for
        v_R, the (unitless) force magnitudes of the parameters for F_h, F_o and F_b.
    """
    layout = Layout(layout)
    groups = GROUPS[layout]
    out = np.empty((world.batch_size, feature_width(layout)))
    out[:, groups["fc"]] = companion_force(world, params)
    out[:, groups["fg"]] = goal_force(world, predicted_xy, params)
    out[:, groups["fh"]] = person_force(world, params)
    fo = obstacle_force(world, params) if f_o is None else f_o
    out[:, groups["fo"]] = fo if groups["fo"].stop - groups["fo"].start == 3 else fo[:, 2:3]
    if "v" in groups:
        out[:, groups["v"]] = world.drone_vel
    if "fb" in groups:
        out[:, groups["fb"]] = person_force(world, params, bystanders_ahead=True)
    return out


# ----------------------------------------------------------------------------- recorded episodes


def episode_world(episode: Episode) -> WorldBatch:
    """A batch with one row per frame of a recorded episode (B = T frames).

    The static contents (obstacles, bounds, masks) are those of ``episode.env`` repeated T
    times; the drone and the people are the recorded states.
    """
    base = from_specs([episode.env], params=SimParams(dt=episode.dt))
    T = episode.frames
    P = base.people_pos.shape[1]
    if episode.people_pos.shape[1:] != (P, 2):
        raise ValueError(f"episode has {episode.people_pos.shape[1]} people, its environment {P}")
    world = take(base, np.zeros(T, dtype=np.int64))
    return world.replace(
        drone_pos=np.asarray(episode.drone_pos, dtype=np.float64),
        drone_vel=np.asarray(episode.drone_vel, dtype=np.float64),
        people_pos=np.asarray(episode.people_pos, dtype=np.float64),
        people_vel=np.asarray(episode.people_vel, dtype=np.float64),
    )


def episode_features(
    episode: Episode,
    layout: str = Layout.FULL,
    predictor_xy: np.ndarray | None = None,
    params: FeatureParams = _DEFAULT,
) -> np.ndarray:
    """The feature matrix of a recorded episode, all frames in one batched call.

    Args:
        episode: the recording (drone (T, 3), people (T, P, 2), its environment).
        layout: ``"full"`` or ``"vertical"``.
        predictor_xy: (T, 2) m, the companion's predicted ground position at each frame;
            default constant velocity, ``companion_pos + companion_vel * horizon``.
        params: the force parameters.

    Returns:
        (T, 15) or (T, 13) float64, row t = :func:`feature_vector` of frame t.
    """
    if predictor_xy is None:
        predictor_xy = episode.companion_pos + episode.companion_vel * params.horizon
    return feature_vector(episode_world(episode), predictor_xy, layout, params)
