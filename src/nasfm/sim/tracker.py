"""A multi-person tracker: detector frames in, people's positions and velocities out.

Each environment keeps up to ``max_tracks`` tracks, each a constant-velocity Kalman filter on
the ground (state ``x, y, vx, vy``; white-acceleration process noise of ``accel_sigma`` per axis,
Bar-Shalom et al. 2001, §6.3.2). The detections' noise is isotropic (one std per detection,
:attr:`nasfm.sim.people_detector.Detections.sigma`), so the x and y filters share one 2 x 2
covariance ``(pxx, pxv, pvv)``.

Every control step (:func:`track_step`) every track is predicted ``dt`` ahead; on a detector
frame the detections are associated to the tracks by greedy global nearest neighbour: among the
pairs inside the gate (squared Mahalanobis distance of the innovation ``<= gate``; 9.21 lets 99 %
of true pairs through, two degrees of freedom) the pair of least ``d² + 2 ln S`` (the
innovation's negative log-likelihood up to a constant) is taken first, then the next among the
rest. An associated track is updated; a track is *confirmed* after ``confirm_hits`` updates; a
tentative track that misses a detector frame dies, and any track not updated for more than
``max_coast`` s dies (people out of view or occluded coast until then). Each detection left over
starts a tentative track at its position, at rest, with a velocity std of ``speed_sigma``.

What the features and the path predictor read: :meth:`TrackState.people` (the confirmed tracks),
or :func:`with_companion` (the companion from its own fix in slot 0, the tracks after it).
Batched over environments in one numba kernel; a loop over time steps is the caller's.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit, prange
from pydantic import Field

from .._threads import threads_for
from ..config import Frozen

__all__ = ["TrackState", "TrackerParams", "track_step", "tracker_initial", "with_companion"]


class TrackerParams(Frozen):
    """The tracker (see the module docstring)."""

    accel_sigma: float = Field(
        1.0, gt=0, description="white-acceleration process noise std per axis, m/s²"
    )
    gate: float = Field(
        9.21, gt=0, description="largest squared Mahalanobis distance of a pair, unitless"
    )
    max_tracks: int = Field(16, ge=1, le=256, description="track slots per environment, count")
    confirm_hits: int = Field(3, ge=1, description="updates before a track is reported, count")
    max_coast: float = Field(1.0, ge=0, description="a track unseen for longer dies, s")
    speed_sigma: float = Field(1.5, gt=0, description="a new track's velocity std per axis, m/s")


@dataclasses.dataclass(frozen=True)
class TrackState:
    """The tracks of ``B`` environments, ``T = max_tracks`` slots each; batch axis first.

    Attributes:
        pos: (B, T, 2) m, estimated ground positions (in the detections' frame).
        vel: (B, T, 2) m/s, estimated velocities.
        cov: (B, T, 3) the covariance shared by the x and y filters: pxx m², pxv m²/s, pvv m²/s².
        alive: (B, T) bool; confirmed: (B, T) bool.
        hits: (B, T) int64, updates so far; since: (B, T) s since the last update.
        ident: (B, T) int64, the track's number in its environment (0, 1, ... by birth).
        next_ident: (B,) int64.
    """

    pos: np.ndarray
    vel: np.ndarray
    cov: np.ndarray
    alive: np.ndarray
    confirmed: np.ndarray
    hits: np.ndarray
    since: np.ndarray
    ident: np.ndarray
    next_ident: np.ndarray

    @property
    def batch_size(self) -> int:
        return self.pos.shape[0]

    def people(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(pos (B, T, 2) m, vel (B, T, 2) m/s, mask (B, T))``: the confirmed tracks."""
        mask = self.alive & self.confirmed
        return (
            np.where(mask[..., None], self.pos, 0.0),
            np.where(mask[..., None], self.vel, 0.0),
            mask,
        )

    def take(self, index) -> TrackState:
        """Select environments (index array or slice)."""
        return TrackState(
            **{f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)}
        )


def tracker_initial(params: TrackerParams, batch: int) -> TrackState:
    """No tracks in ``batch`` environments."""
    B, T = int(batch), params.max_tracks
    return TrackState(
        pos=np.zeros((B, T, 2)),
        vel=np.zeros((B, T, 2)),
        cov=np.zeros((B, T, 3)),
        alive=np.zeros((B, T), dtype=np.bool_),
        confirmed=np.zeros((B, T), dtype=np.bool_),
        hits=np.zeros((B, T), dtype=np.int64),
        since=np.zeros((B, T)),
        ident=np.full((B, T), -1, dtype=np.int64),
        next_ident=np.zeros(B, dtype=np.int64),
    )


@njit(cache=True, error_model="numpy", inline="always")
def _predict(pos, vel, cov, since, t, dt, q2):
    """Move track ``t`` (of one environment's arrays) ``dt`` ahead: x += v dt, P = F P F' + Q."""
    pos[t, 0] += vel[t, 0] * dt
    pos[t, 1] += vel[t, 1] * dt
    pxx, pxv, pvv = cov[t, 0], cov[t, 1], cov[t, 2]
    cov[t, 0] = pxx + 2.0 * dt * pxv + dt * dt * pvv + q2 * dt**4 / 4.0
    cov[t, 1] = pxv + dt * pvv + q2 * dt**3 / 2.0
    cov[t, 2] = pvv + q2 * dt * dt
    since[t] += dt


@njit(cache=True, error_model="numpy", inline="always")
def _update(pos, vel, cov, t, zx, zy, r2):
    """Kalman update of track ``t`` with a detection at ``(zx, zy)`` of variance ``r2``."""
    pxx, pxv, pvv = cov[t, 0], cov[t, 1], cov[t, 2]
    s = pxx + r2
    kx, kv = pxx / s, pxv / s
    ix, iy = zx - pos[t, 0], zy - pos[t, 1]
    pos[t, 0] += kx * ix
    pos[t, 1] += kx * iy
    vel[t, 0] += kv * ix
    vel[t, 1] += kv * iy
    cov[t, 0] = (1.0 - kx) * pxx
    cov[t, 1] = (1.0 - kx) * pxv
    cov[t, 2] = pvv - kv * pxv


@njit(cache=True, error_model="numpy", parallel=True)
def _track_kernel(pos, vel, cov, alive, confirmed, hits, since, ident, next_ident,
                  zpos, zsig, zvalid, fresh, dt, f, confirm_hits, costs, used_all,
                  updated_all):  # fmt: skip
    """One control step of every environment's tracks, in place (``f``: the float params).

    One kernel for prediction, association, updates, births and deaths: they run on a few
    small per-environment arrays that stay in cache. ``costs`` (B, T, M), ``used_all`` (B, M)
    and ``updated_all`` (B, T) are work space (filled here where fresh), so that no
    environment allocates in the parallel loop.
    """
    q2, gate, max_coast, v2 = f[0] * f[0], f[1], f[2], f[3] * f[3]
    B, T = alive.shape
    M = zvalid.shape[1]
    for b in prange(B):
        for t in range(T):
            if alive[b, t]:
                _predict(pos[b], vel[b], cov[b], since[b], t, dt, q2)
        if fresh[b]:
            cost = costs[b]
            cost[:, :] = np.inf
            for t in range(T):
                if not alive[b, t]:
                    continue
                for j in range(M):
                    if not zvalid[b, j]:
                        continue
                    s = cov[b, t, 0] + zsig[b, j] ** 2
                    ix, iy = zpos[b, j, 0] - pos[b, t, 0], zpos[b, j, 1] - pos[b, t, 1]
                    d2 = (ix * ix + iy * iy) / s
                    if d2 <= gate:
                        cost[t, j] = d2 + 2.0 * math.log(s)
            used = used_all[b]
            used[:] = False
            updated = updated_all[b]
            updated[:] = False
            while True:  # greedy global nearest neighbour
                best, bt, bj = np.inf, -1, -1
                for t in range(T):
                    for j in range(M):
                        if cost[t, j] < best:
                            best, bt, bj = cost[t, j], t, j
                if bt < 0:
                    break
                cost[bt, :] = np.inf
                cost[:, bj] = np.inf
                used[bj], updated[bt] = True, True
                _update(pos[b], vel[b], cov[b], bt, zpos[b, bj, 0], zpos[b, bj, 1],
                        zsig[b, bj] ** 2)  # fmt: skip
                hits[b, bt] += 1
                since[b, bt] = 0.0
                confirmed[b, bt] = confirmed[b, bt] or hits[b, bt] >= confirm_hits
            for t in range(T):
                if alive[b, t] and not updated[t] and not confirmed[b, t]:
                    alive[b, t] = False  # a tentative track missed a frame
            free = 0
            for j in range(M):
                if not zvalid[b, j] or used[j]:
                    continue
                while free < T and alive[b, free]:
                    free += 1
                if free == T:
                    break
                pos[b, free, 0], pos[b, free, 1] = zpos[b, j, 0], zpos[b, j, 1]
                vel[b, free, 0], vel[b, free, 1] = 0.0, 0.0
                cov[b, free, 0], cov[b, free, 1], cov[b, free, 2] = zsig[b, j] ** 2, 0.0, v2
                alive[b, free], hits[b, free], since[b, free] = True, 1, 0.0
                confirmed[b, free] = confirm_hits <= 1
                ident[b, free] = next_ident[b]
                next_ident[b] += 1
        for t in range(T):
            if alive[b, t] and since[b, t] > max_coast:
                alive[b, t] = False
            if not alive[b, t]:
                confirmed[b, t] = False


def track_step(
    params: TrackerParams, state: TrackState, detections, dt: float, fresh=None
) -> TrackState:
    """The tracks one control step later (pure: ``state`` is not modified).

    Args:
        params: the tracker.
        state: the tracks now.
        detections: a :class:`~nasfm.sim.people_detector.Detections` (its ``pos``, ``sigma``
            and ``valid``; anything with those fields).
        dt: s, the control step.
        fresh: (B,) bool, the environments where ``detections`` is a new detector frame
            (default all); elsewhere the tracks are only predicted.
    """
    B = state.batch_size
    new = {f.name: getattr(state, f.name).copy() for f in dataclasses.fields(state)}
    fresh = np.ones(B, dtype=np.bool_) if fresh is None else np.asarray(fresh, dtype=np.bool_)
    zpos = np.ascontiguousarray(detections.pos, dtype=np.float64)
    zsig = np.ascontiguousarray(detections.sigma, dtype=np.float64)
    zvalid = np.ascontiguousarray(detections.valid, dtype=np.bool_)
    if zpos.shape[0] != B or zvalid.shape != zpos.shape[:2] or zsig.shape != zvalid.shape:
        raise ValueError(f"detections for {B} environments expected: pos {zpos.shape}, "
                         f"sigma {zsig.shape}, valid {zvalid.shape}")  # fmt: skip
    f = np.array([params.accel_sigma, params.gate, params.max_coast, params.speed_sigma])
    T, M = state.alive.shape[1], zvalid.shape[1]
    threads_for(int(np.count_nonzero(fresh)))  # a step of predictions alone: too little work
    # to wake threads for (on a busy machine waking them cost 30x the predictions)
    _track_kernel(new["pos"], new["vel"], new["cov"], new["alive"], new["confirmed"], new["hits"],
                  new["since"], new["ident"], new["next_ident"], zpos, zsig, zvalid,
                  np.ascontiguousarray(fresh), float(dt), f, params.confirm_hits,
                  np.empty((B, T, M)), np.empty((B, M), dtype=np.bool_),
                  np.empty((B, T), dtype=np.bool_))  # fmt: skip
    return TrackState(**new)


def with_companion(
    state: TrackState, companion_pos, companion_vel, exclude: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """People as the simulator lays them out: the companion's own fix first, then the tracks.

    The companion keeps its tag or radio fix (``companion_pos``, ``companion_vel``); confirmed
    tracks within ``exclude`` m of it are the camera seeing the companion and are left out.

    Args:
        state: the tracks.
        companion_pos: (B, 2) m; companion_vel: (B, 2) m/s.
        exclude: m.

    Returns:
        ``(pos (B, 1 + T, 2) m, vel (B, 1 + T, 2) m/s, mask (B, 1 + T))``; slot 0 the companion.
    """
    cp = np.ascontiguousarray(companion_pos, dtype=np.float64)
    cv = np.ascontiguousarray(companion_vel, dtype=np.float64)
    B, T = state.alive.shape
    out_pos, out_vel = np.empty((B, 1 + T, 2)), np.empty((B, 1 + T, 2))
    out_mask = np.empty((B, 1 + T), dtype=np.bool_)
    _companion_kernel(state.pos, state.vel, state.alive, state.confirmed, cp, cv, float(exclude),
                      out_pos, out_vel, out_mask)  # fmt: skip
    return out_pos, out_vel, out_mask


@njit(cache=True, error_model="numpy")
def _companion_kernel(pos, vel, alive, confirmed, cp, cv, exclude, out_pos, out_vel, out_mask):
    """:func:`with_companion`'s layout into ``out_*`` (serial: a few numbers per track)."""
    B, T = alive.shape
    for b in range(B):
        out_pos[b, 0, 0], out_pos[b, 0, 1] = cp[b, 0], cp[b, 1]
        out_vel[b, 0, 0], out_vel[b, 0, 1] = cv[b, 0], cv[b, 1]
        out_mask[b, 0] = True
        for t in range(T):
            shown = alive[b, t] and confirmed[b, t]
            x, y = (pos[b, t, 0], pos[b, t, 1]) if shown else (0.0, 0.0)
            dx, dy = x - cp[b, 0], y - cp[b, 1]
            shown = shown and not math.sqrt(dx * dx + dy * dy) <= exclude
            out_mask[b, 1 + t] = shown
            out_pos[b, 1 + t, 0] = pos[b, t, 0] if shown else 0.0
            out_pos[b, 1 + t, 1] = pos[b, t, 1] if shown else 0.0
            out_vel[b, 1 + t, 0] = vel[b, t, 0] if shown else 0.0
            out_vel[b, 1 + t, 1] = vel[b, t, 1] if shown else 0.0
