"""A camera-like people detector on the drone: what an on-board person detector reports.

Each frame, person ``p`` of environment ``b`` is looked for at ``sight_heights`` on its axis
(points ``(x, y, h)`` above its ground position). A sight point counts if it lies in the
camera's field of view (``h_fov`` about the body x axis, azimuth from x toward y; ``v_fov``
about the horizon; body frame as :mod:`nasfm.sim.range_sensor`'s), within ``max_range`` of the
camera, and the line of sight to it is clear: :func:`nasfm.world.raycast.sight_blocked` finds no
solid, floor or bound before it (the range sensor's caster; other people do not occlude). A
person with a counting sight point is *visible* at range ``r``, the distance to the nearest
counting one; a visible person is detected with probability

    p(r) = p_max / (1 + exp((r - half_range) / falloff))

and reported at its ground position plus Gaussian noise of ``sigma + sigma_rel * r`` per
horizontal axis. False positives: ``false_slots`` slots per frame, each filled with probability
``false_rate / false_slots`` (so ``false_rate`` false detections per frame on average), at a
point uniform over the ground area of the field of view within ``max_range`` horizontally.

Detections are measured relative to the camera and placed from ``reference``, the drone's
position as its controller knows it (its odometry; the true position gives the world frame),
so a drifting estimate shifts them with it. The detector fires at ``rate`` Hz on the control
clock (:func:`nasfm.sim.range_sensor.scan_due` with these params).

Output slots: ``0 .. P-1`` are the people (valid where detected; ``source`` says whom: for
tests and replays only, a tracker must not read it), ``P .. P+K-1`` the false positives
(``source = -1``). All noise is counter-based on ``(key[b], step[b], slot)``: batch = single.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit, prange
from pydantic import Field, model_validator

from .._arrays import batch_vector
from .._threads import threads_for
from ..config import Frozen
from ..noise import gauss2, mix64, uniform1
from ..world.geometry import Solids
from ..world.raycast import sight_blocked

__all__ = ["DetectorParams", "Detections", "detect", "detection_probability"]

# salts of the detector's noise channels
_SALT_DETECT = 0x6465746563740007
_SALT_FALSE = 0x66616C7365000008


class DetectorParams(Frozen):
    """The people detector (see the module docstring). Defaults: an all-round camera set."""

    h_fov: float = Field(360.0, gt=0, le=360, description="horizontal field of view, degrees")
    v_fov: float = Field(90.0, gt=0, le=180, description="vertical field of view, degrees")
    max_range: float = Field(12.0, gt=0, description="no detection beyond this distance, m")
    rate: float = Field(15.0, gt=0, description="detector frames per second, Hz")
    p_max: float = Field(0.95, ge=0, le=1, description="detection probability up close, 0-1")
    half_range: float = Field(
        9.0, gt=0, description="range at which the detection probability is p_max / 2, m"
    )
    falloff: float = Field(
        1.5, gt=0, description="width of the probability's logistic fall with range, m"
    )
    sigma: float = Field(0.05, ge=0, description="position noise std per axis up close, m")
    sigma_rel: float = Field(
        0.02, ge=0, description="position noise std growing with range, m per m of range"
    )
    false_rate: float = Field(0.05, ge=0, description="false detections per frame, mean, count")
    false_slots: int = Field(2, ge=0, le=16, description="most false detections per frame")
    sight_heights: tuple[float, ...] = Field(
        (0.4, 1.0, 1.6),
        min_length=1,
        description="heights on a person's axis the camera looks for, m (visible if any is)",
    )

    @model_validator(mode="after")
    def _check(self) -> DetectorParams:
        if self.false_rate > self.false_slots:
            raise ValueError(
                f"false_rate = {self.false_rate} per frame needs at least that many "
                f"false_slots (has {self.false_slots})"
            )
        if min(self.sight_heights) < 0.0:
            raise ValueError(f"sight_heights: {self.sight_heights} must be >= 0 m")
        return self

    def sigma_at(self, r):
        """Position noise std per axis at range ``r`` (m), m."""
        return self.sigma + self.sigma_rel * np.asarray(r, dtype=np.float64)


def detection_probability(params: DetectorParams, r) -> np.ndarray:
    """The probability that a visible person at range ``r`` (m) is detected."""
    r = np.asarray(r, dtype=np.float64)
    return params.p_max / (1.0 + np.exp((r - params.half_range) / params.falloff))


@dataclasses.dataclass(frozen=True)
class Detections:
    """One detector frame of ``B`` drones; ``M = P + false_slots`` slots.

    Attributes:
        pos: (B, M, 2) m, the detections on the ground, placed from the reference position;
            zero where not valid.
        sigma: (B, M) m, the detector's stated position noise std per axis (its model at the
            detection's range; what a tracker weighs the detection by).
        valid: (B, M) bool.
        source: (B, M) int64, the person detected (-1: a false positive or nothing); for
            tests and replays only.
        visible: (B, P) bool, the people in view and unoccluded (detected or not).
        range: (B, P) m, their range (inf where not visible).
    """

    pos: np.ndarray
    sigma: np.ndarray
    valid: np.ndarray
    source: np.ndarray
    visible: np.ndarray
    range: np.ndarray

    @property
    def batch_size(self) -> int:
        return self.pos.shape[0]


@njit(cache=True, error_model="numpy", inline="always")
def _in_view(m, rx, ry, rz, half_h, half_v, full):
    """(in the field of view, range) of the camera-relative world vector ``(rx, ry, rz)``."""
    bx = m[0, 0] * rx + m[1, 0] * ry + m[2, 0] * rz  # R^T r: the body frame
    by = m[0, 1] * rx + m[1, 1] * ry + m[2, 1] * rz
    bz = m[0, 2] * rx + m[1, 2] * ry + m[2, 2] * rz
    r = math.sqrt(bx * bx + by * by + bz * bz)
    if r == 0.0:
        return True, 0.0
    if abs(math.atan2(bz, math.sqrt(bx * bx + by * by))) > half_v:
        return False, r
    if not full and abs(math.atan2(by, bx)) > half_h:
        return False, r
    return True, r


@njit(cache=True, error_model="numpy", parallel=True)
def _detect_kernel(solids, cam, rot, ref, people, mask, keys, steps, heights, f, out_pos,
                   out_sigma, out_valid, out_source, out_visible, out_range):  # fmt: skip
    """The detector frame of every environment (``f``: the float parameters, see detect)."""
    half_h, half_v, full, tmax = f[0], f[1], f[2] > 0.0, f[3]
    p_max, half_range, falloff, sigma, sigma_rel, p_false = f[4], f[5], f[6], f[7], f[8], f[9]
    B, P = mask.shape
    K = out_valid.shape[1] - P
    for b in prange(B):
        ox, oy, oz = cam[b, 0], cam[b, 1], cam[b, 2]
        m = rot[b]
        kd = mix64(keys[b] ^ np.uint64(_SALT_DETECT))
        kf = mix64(keys[b] ^ np.uint64(_SALT_FALSE))
        step = steps[b]
        for p in range(P):
            best = math.inf
            if mask[b, p]:
                px, py = people[b, p, 0], people[b, p, 1]
                for h in heights:
                    rx, ry, rz = px - ox, py - oy, h - oz
                    ok, r = _in_view(m, rx, ry, rz, half_h, half_v, full)
                    if not ok or r > tmax or r >= best:
                        continue
                    if r > 0.0 and sight_blocked(
                        solids, np.int64(b), ox, oy, oz, rx / r, ry / r, rz / r, r
                    ):
                        continue  # occluded
                    best = r
            out_visible[b, p] = best < math.inf
            out_range[b, p] = best
            out_valid[b, p] = False
            out_source[b, p] = -1
            out_pos[b, p, 0], out_pos[b, p, 1], out_sigma[b, p] = 0.0, 0.0, 0.0
            if best == math.inf:
                continue
            prob = p_max / (1.0 + math.exp((best - half_range) / falloff))
            if uniform1(kd, step, p) >= prob:
                continue
            s = sigma + sigma_rel * best
            g1, g2 = gauss2(kd, step, p)
            out_pos[b, p, 0] = ref[b, 0] + (people[b, p, 0] - ox) + s * g1
            out_pos[b, p, 1] = ref[b, 1] + (people[b, p, 1] - oy) + s * g2
            out_sigma[b, p], out_valid[b, p], out_source[b, p] = s, True, p
        yaw = math.atan2(m[1, 0], m[0, 0])  # the body x axis's heading on the ground
        for j in range(K):
            i = P + j
            out_source[b, i] = -1
            out_valid[b, i] = uniform1(kf, step, 3 * j) < p_false
            if not out_valid[b, i]:
                out_pos[b, i, 0], out_pos[b, i, 1], out_sigma[b, i] = 0.0, 0.0, 0.0
                continue
            a = yaw + (2.0 * uniform1(kf, step, 3 * j + 1) - 1.0) * half_h
            r = tmax * math.sqrt(uniform1(kf, step, 3 * j + 2))  # uniform over the area
            out_pos[b, i, 0] = ref[b, 0] + r * math.cos(a)
            out_pos[b, i, 1] = ref[b, 1] + r * math.sin(a)
            out_sigma[b, i] = sigma + sigma_rel * r


def detect(
    params: DetectorParams,
    solids: Solids,
    camera,
    rotation,
    people_pos,
    people_mask,
    key,
    step,
    reference=None,
) -> Detections:
    """One detector frame of every drone of a batch.

    Args:
        params: the detector.
        solids: the static world of ``B`` environments (``world.solids``).
        camera: (B, 3) m, world frame: the camera (the drone's true position).
        rotation: (B, 3, 3) body-to-world rotations (``range_sensor.yaw_rotation``).
        people_pos: (B, P, 2) m, the people's true ground positions (``world.people_pos``).
        people_mask: (B, P) bool (``world.people_mask``).
        key: (B,) uint64, the environments' noise keys; step: (B,) int, the control step.
        reference: (B, 2 or 3) m, where the detections are placed from (the drone's position
            as its controller knows it); default the camera (the world frame).
    """
    cam = np.ascontiguousarray(camera, dtype=np.float64)
    people = np.ascontiguousarray(people_pos, dtype=np.float64)
    mask = np.ascontiguousarray(people_mask, dtype=np.bool_)
    B, P = mask.shape
    rot = np.ascontiguousarray(rotation, dtype=np.float64)
    ref = cam if reference is None else np.ascontiguousarray(reference, dtype=np.float64)
    bad_ref = ref.ndim != 2 or ref.shape[0] != B or ref.shape[1] not in (2, 3)
    if cam.shape != (B, 3) or rot.shape != (B, 3, 3) or people.shape != (B, P, 2) or bad_ref:
        raise ValueError(f"camera ({B}, 3), rotation ({B}, 3, 3), people ({B}, {P}, 2), "
                         f"reference ({B}, 2 or 3) expected: got {cam.shape}, {rot.shape}, "
                         f"{people.shape}, {ref.shape}")  # fmt: skip
    keys, steps = batch_vector(key, np.uint64, B), batch_vector(step, np.int64, B)
    K = params.false_slots
    f = np.array([
        math.radians(params.h_fov) / 2, math.radians(params.v_fov) / 2,
        1.0 if params.h_fov >= 360.0 else 0.0, params.max_range, params.p_max,
        params.half_range, params.falloff, params.sigma, params.sigma_rel,
        params.false_rate / K if K else 0.0,
    ])  # fmt: skip
    heights = np.array(params.sight_heights, dtype=np.float64)
    pos, sigma = np.empty((B, P + K, 2)), np.empty((B, P + K))
    valid, source = np.empty((B, P + K), dtype=np.bool_), np.empty((B, P + K), dtype=np.int64)
    visible, rng = np.empty((B, P), dtype=np.bool_), np.empty((B, P))
    threads_for(B)
    _detect_kernel(solids.arrays, cam, rot, ref, people, mask, keys, steps, heights, f,
                   pos, sigma, valid, source, visible, rng)  # fmt: skip
    return Detections(pos, sigma, valid, source, visible, rng)
