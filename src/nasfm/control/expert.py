"""The automatic privileged expert: sampling-based model-predictive control (MPPI).

The people do not react to the drone (SPEC §4), so at ``reset`` the expert rolls
the people of every environment forward to the end of the episode and knows
the companion's (and every bot's) exact future. Every ``replan_every`` frames
it samples ``samples`` acceleration sequences over a horizon of ``knots``
piecewise-constant knots, flies each through the drone's dynamics, scores them
and takes the softmin-weighted mean (model predictive path integral control;
Williams et al. 2017). The dynamics are those of the flight model the rollout
flies (:meth:`~nasfm.sim.flight.FlightModel.fly_plan` of its
:meth:`~nasfm.sim.flight.FlightModel.planner`, passed in by :meth:`plan_with`):
the point mass itself, the AR.Drone itself with its velocity-command lag, the
point mass for the quadrotor. Everything is batched over environments and
samples; the cost of every sampled point is one fused numba kernel.

Cost per sampled point (drone position p at knot time t_k):

- ``w_metric (1 - rho)``: the proxemic metric (SPEC §8) against the companion's
  centre at t_k — the drone keeps 0.8-1.6 m from it, outside personal space;
- ``w_distance``: distance beyond the sphere B, so that a far drone comes back;
- ``w_behind``: being behind the walking companion (bearing beyond ~110°) —
  the expert flies beside or slightly ahead;
- ``w_height (z - cruise)^2``: the cruise height, above people's heads;
- ``w_obstacle``: a quadratic barrier within ``margin`` of any obstacle,
  floor or bound, and ``w_contact`` for a contact — it must not collide;
- the same barrier around every person's body (companion and bots);
- ``w_accel |a|^2`` and ``w_smooth |a_k - a_{k-1}|^2``: effort and smoothness;
- ``w_rest |v - v_c|^2`` while the companion stands: the drone's horizontal velocity
  relative to the companion's over each knot. Round a standing person the metric is the
  same all along a ring, so without it the sampling noise lets a hovering drone slide
  round them, and DAgger's labels never tell a policy that slides to stop.

Where the companion stands, the sampling noise is ``rest_noise`` of its walking std: the
softmin-weighted mean of the samples is itself noisy, and on a cost that is almost flat round a
standing person that noise, replanned every few frames, walks the drone slowly away (the hold
test of :mod:`nasfm.evaluation.robustness`: 0.37 m in 9 s at full noise, 0.10 m at 0.3).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange
from pydantic import Field

from .._threads import threads_for
from ..config import FeatureParams, Frozen, SimParams
from ..noise import normal_field
from ..sim.engine import step_people
from ..sim.flight import FlightModel, IdealFlight
from ..sim.state import WorldBatch
from ..world.geometry import static_within, trunk_beyond, trunk_nearest
from ..world.metric import MetricParams, proxemic_at

__all__ = ["ExpertController", "ExpertParams"]


#: m/s, a companion faster than this walks (its heading counts; slower, it stands)
WALKING_SPEED = 0.2


class ExpertParams(Frozen):
    """Settings of the privileged MPPI expert."""

    samples: int = Field(96, ge=4, description="sampled acceleration sequences per environment")
    knots: int = Field(20, ge=2, description="piecewise-constant controls in the horizon")
    knot_frames: int = Field(3, ge=1, description="frames per piecewise-constant knot")
    replan_every: int = Field(3, ge=1, description="frames between plans")
    smoothing: float = Field(
        0.9,
        ge=0,
        lt=1,
        description="per-frame low-pass of the command (weight of the previous one); the "
        "planner flies the filtered command, so it plans with the lag",
    )
    noise: float = Field(1.2, gt=0, description="std of the sampled accelerations, m/s²")
    rest_noise: float = Field(
        0.3,
        gt=0,
        le=1,
        description="the sampled accelerations' std at knots where the companion stands, as a "
        "share of ``noise``",
    )
    temperature: float = Field(0.3, gt=0, description="MPPI temperature (cost units)")
    cruise_height: float = Field(2.2, description="preferred height, m")
    side_distance: float = Field(0.72, gt=0, description="horizontal offset of the guide, m")
    margin: float = Field(0.35, ge=0, description="clearance beyond the contact radius, m")
    w_metric: float = 4.0
    w_distance: float = 0.5
    w_behind: float = 1.5
    w_height: float = 0.6
    w_obstacle: float = 60.0
    w_contact: float = 400.0
    w_accel: float = 0.004
    w_smooth: float = 0.02
    w_rest: float = Field(
        10.0,
        ge=0,
        description="weight of the drone's horizontal speed relative to a standing "
        "companion, per knot, (m/s)⁻²",
    )
    seed: int = Field(0, ge=0, description="seed of the sampling noise (mixed with each env's key)")


@njit(cache=True, error_model="numpy", parallel=True)
def _row_costs(rows, pts, times, people_future, people_mask, heading, walking, solids, zones, w,
               out):  # fmt: skip
    """Every sampled plan's cost summed over its knots, one fused pass (the terms of the module
    docstring, per point; the effort and smoothness terms are added by the caller).

    rows (M,): the environments planned for (row i of every (M, ...) array is environment
    rows[i] of the batch); pts (M, N, K, 3) m; times (M, K) frame index into people_future
    (Tf, B, P, 2) (person 0 is the companion); heading (M, K, 2) its walking direction and
    walking (M, K) whether it walks; zones = (d_c, d_b, d_a, d_r, centre height) m;
    w = (w_metric, w_distance, w_behind, w_height, cruise height, w_obstacle, w_contact,
    contact radius, margin, person radius, person height). Writes out (M, N).
    """
    M, N, K, _ = pts.shape
    P = people_mask.shape[1]
    rc, margin, pr, ph = w[7], w[8], w[9], w[10]
    reach = rc + margin
    for i in prange(M):
        b = rows[i]
        for n in range(N):
            total = 0.0
            for k in range(K):
                x = pts[i, n, k, 0]
                y = pts[i, n, k, 1]
                z = pts[i, n, k, 2]
                t = times[i, k]
                dx = x - people_future[t, b, 0, 0]
                dy = y - people_future[t, b, 0, 1]
                dz = z - zones[4]
                rn = np.sqrt(dx * dx + dy * dy)
                dist = np.sqrt(rn * rn + dz * dz)
                c = w[0] * (1.0 - proxemic_at(dist, zones[0], zones[1], zones[2], zones[3]))
                c += w[1] * max(0.0, dist - zones[1])
                if walking[i, k]:
                    cosb = (dx * heading[i, k, 0] + dy * heading[i, k, 1]) / max(rn, 1e-9)
                    c += w[2] * max(0.0, -cosb - 0.35) ** 2
                c += w[3] * (z - w[4]) ** 2
                # only a distance below ``reach`` costs: what lies beyond is skipped unread
                best = static_within(solids, b, x, y, z, reach)
                for p in range(P):
                    if people_mask[b, p]:
                        qx = people_future[t, b, p, 0]
                        qy = people_future[t, b, p, 1]
                        if trunk_beyond(x, y, z, qx, qy, pr, ph, reach):
                            continue
                        best = min(best, trunk_nearest(x, y, z, qx, qy, pr, ph)[3])
                if best < reach:
                    gap = reach - best
                    c += w[5] * gap * gap
                    if best < rc + 0.02:
                        c += w[6]
                total += c
            out[i, n] = total


def _sample_costs(pts, times, people_future, people_mask, heading, walking, solids, zones, w, out):
    """:func:`_row_costs` of every environment of the batch (rows 0 .. B - 1)."""
    every = np.arange(pts.shape[0])
    _row_costs(every, pts, times, people_future, people_mask, heading, walking, solids, zones, w,
               out)  # fmt: skip


@njit(cache=True, error_model="numpy", parallel=True)
def _sequences(field, nominal, guide, vel, noise, share, brake_time, a_max, out):
    """The sampled plans (B, N, K, 3) m/s², elementwise in one pass (the numpy of before, bit
    for bit): noise ``field`` * ``noise`` * ``share`` (B, K) (less where the companion stands),
    smoothed once along the knots (0.6 this knot + 0.4 the one before), on the warm-started
    ``nominal`` (B, K, 3); sample 0 the nominal itself, 1 the ``guide`` (B, 3) held, 2 the brake
    (-``vel`` / ``brake_time``), 3 zero; clipped to ``a_max``."""
    B, N, K, _ = field.shape
    for b in prange(B):
        for n in range(N):
            for k in range(K):
                for d in range(3):
                    if n == 0:
                        v = nominal[b, k, d]
                    elif n == 1:
                        v = guide[b, d]
                    elif n == 2:
                        v = -vel[b, d] / brake_time
                    elif n == 3:
                        v = 0.0
                    else:
                        e = field[b, n, k, d] * noise * share[b, k]
                        if k > 0:
                            e = 0.6 * e + 0.4 * (field[b, n, k - 1, d] * noise * share[b, k - 1])
                        v = nominal[b, k, d] + e
                    out[b, n, k, d] = min(max(v, -a_max), a_max)


@njit(cache=True, error_model="numpy", inline="always")
def _numpy_sum(a, n):
    """``a[:n].sum()`` in numpy's order (its pairwise sum: eight running sums below 128
    terms), so that the fused costs equal the numpy of before bit for bit."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    while i < n - n % 8:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return res


@njit(cache=True, error_model="numpy", parallel=True)
def _effort_costs(seqs, hold, pts, start, moved, standing, w, total):
    """Adds to ``total`` (B, N) the effort, smoothness and rest terms of every plan, one pass:
    ``w[0] |a|^2``, ``w[1] |a_k - a_{k-1}|^2`` (a_{-1}: the held command ``hold`` (B, 3)) and,
    at knots where the companion is ``standing`` (B, K), ``w[2]`` times the squared horizontal
    velocity of the drone relative to it over the knot: its points ``pts`` (B, N, K, 3) m from
    ``start`` (B, 2) m against the companion's ``moved`` (B, K, 2) m per knot of ``w[3]`` s.
    Each sum in numpy's order (:func:`_numpy_sum`): the same bits as the numpy of before."""
    B, N, K, _ = seqs.shape
    assert K * 3 <= 128  # noqa: S101 (numpy's pairwise sum splits beyond; knots are ~20)
    for b in prange(B):
        buf = np.empty(K * 3)
        for n in range(N):
            for k in range(K):
                for d in range(3):
                    buf[3 * k + d] = seqs[b, n, k, d] ** 2
            effort = _numpy_sum(buf, 3 * K)
            for k in range(1, K):
                for d in range(3):
                    buf[3 * (k - 1) + d] = (seqs[b, n, k, d] - seqs[b, n, k - 1, d]) ** 2
            smooth = _numpy_sum(buf, 3 * (K - 1))
            first = 0.0
            for d in range(3):
                first += (seqs[b, n, 0, d] - hold[b, d]) ** 2
            for k in range(K):
                rx = ((pts[b, n, k, 0] - (start[b, 0] if k == 0 else pts[b, n, k - 1, 0]))
                      - moved[b, k, 0]) / w[3]  # fmt: skip
                ry = ((pts[b, n, k, 1] - (start[b, 1] if k == 0 else pts[b, n, k - 1, 1]))
                      - moved[b, k, 1]) / w[3]  # fmt: skip
                buf[k] = (rx * rx + ry * ry) * (1.0 if standing[b, k] else 0.0)
            rest = _numpy_sum(buf, K)
            total[b, n] += w[0] * effort
            total[b, n] += w[1] * smooth
            total[b, n] += w[1] * first
            if w[2] != 0.0:
                total[b, n] += w[2] * rest


class ExpertController:
    """Privileged MPPI expert (see the module docstring). ``B`` environments at once."""

    name = "expert"

    def __init__(
        self,
        params: ExpertParams | None = None,
        sim: SimParams | None = None,
        flight: FlightModel | None = None,
    ) -> None:
        self.params = params or ExpertParams()
        self.sim = sim or SimParams()
        #: the flight model the expert plans with: fly the episodes with the same one
        self.flight = flight or IdealFlight.of(self.sim)
        self.metric = MetricParams()
        #: m, height of the companion's centre point (the metric's point)
        self.centre_height = FeatureParams().centre_height
        p, sim, m = self.params, self.sim, self.metric
        # the constants of the fused sample cost (_row_costs), packed once
        self._zones = np.array([m.d_c, m.d_b, m.d_a, m.d_r, self.centre_height])
        self._terms = np.array([p.w_metric, p.w_distance, p.w_behind, p.w_height,
                                p.cruise_height, p.w_obstacle, p.w_contact, sim.collision_radius,
                                p.margin, sim.people.radius, sim.people.height])  # fmt: skip

    def plan_with(self, flight: FlightModel) -> None:
        """Plan through the planner of ``flight`` (the rollout passes the model it flies)."""
        self.flight = flight.planner()

    # ------------------------------------------------------------------ episode start
    def reset(self, world: WorldBatch) -> None:
        p = self.params
        horizon = p.knots * p.knot_frames
        steps = int(world.max_steps.max()) + horizon + 1
        future = np.empty((steps + 1, world.batch_size, world.people_pos.shape[1], 2))
        w = world
        future[0] = w.people_pos
        for t in range(steps):
            if w.done.all():
                future[t + 1 :] = w.people_pos
                break
            w = step_people(w, self.sim, self.flight)
            future[t + 1] = w.people_pos
        self._future = future
        #: the people of the futures (a world shown at ``act`` may carry other people: the
        #: tracks of the world sensed on board, another layout)
        self._people_mask = world.people_mask.copy()
        self._start = world.step.copy()
        salt = np.uint64(0xE4BE27 + p.seed)
        self._keys = world.noise_key ^ salt
        self._plan = np.zeros((world.batch_size, p.knots, 3))
        self._plan[:] = self._guide(world)[:, None, :]
        self._hold = np.zeros((world.batch_size, 3))
        self._command = np.zeros((world.batch_size, 3))
        self._since = p.replan_every  # plan at the first frame
        self._into_knot = 0  # frames flown of the plan's first knot

    # ------------------------------------------------------------------ helpers
    def _frame(self, world: WorldBatch, ahead) -> np.ndarray:
        """Index into the people's future of (world time + ahead frames), clamped."""
        idx = (world.step - self._start)[:, None] + np.asarray(ahead)[None, :]
        return np.minimum(idx, self._future.shape[0] - 1)

    def _heading(self, world: WorldBatch, frames: np.ndarray, rows: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Companion walking direction (B, K, 2) and speed (B, K) at the given frames (B, K)
        (of the environments ``rows`` only: (M, ...), frames (M, K))."""
        b = (np.arange(world.batch_size) if rows is None else rows)[:, None]
        nxt = np.minimum(frames + 3, self._future.shape[0] - 1)
        d = (self._future[nxt, b, 0] - self._future[frames, b, 0]) / (3 * self.sim.dt)
        speed = np.linalg.norm(d, axis=-1)
        return d / np.maximum(speed, 1e-9)[..., None], speed

    def _guide(self, world: WorldBatch) -> np.ndarray:
        """A PD command toward the point beside the companion, on the drone's current side."""
        p = self.params
        frames = self._frame(world, [p.knot_frames * 3])
        b = np.arange(world.batch_size)
        c = self._future[frames[:, 0], b, 0]
        h, speed = self._heading(world, frames)
        h = h[:, 0]
        rel = world.drone_pos[:, :2] - c
        side = np.sign(h[:, 0] * rel[:, 1] - h[:, 1] * rel[:, 0])
        side[side == 0] = 1.0
        perp = np.stack([-h[:, 1], h[:, 0]], axis=1) * side[:, None]
        still = speed[:, 0] < WALKING_SPEED
        n = np.linalg.norm(rel, axis=1, keepdims=True)
        away = np.where(n > 1e-6, rel / np.maximum(n, 1e-9), perp)
        direction = np.where(still[:, None], away, perp + 0.25 * h)
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9)
        target = np.concatenate(
            [c + p.side_distance * direction, np.full((world.batch_size, 1), p.cruise_height)],
            axis=1,
        )
        cv = np.concatenate([h * speed[:, :1], np.zeros((world.batch_size, 1))], axis=1)
        return 1.5 * (target - world.drone_pos) + 2.0 * (cv - world.drone_vel)

    def _moved(self, world: WorldBatch, frames: np.ndarray, rows: np.ndarray | None = None
               ) -> np.ndarray:  # fmt: skip
        """(B, K, 2) m, how far the companion moves over each knot (to the given frames (B, K));
        of the environments ``rows`` only: (M, K, 2), frames (M, K)."""
        b = np.arange(world.batch_size) if rows is None else rows
        comp = self._future[frames, b[:, None], 0]  # (B, K, 2) the companion at the knots
        now = self._future[self._frame(world, [0])[b, 0], b, 0]
        return np.diff(comp, axis=1, prepend=now[:, None])

    def _rest_cost(self, world: WorldBatch, pts, frames, standing) -> np.ndarray:
        """(B, N) sum over the knots where the companion stands of the squared horizontal
        velocity of the drone relative to the companion over the knot, (m/s)² (the rest term
        of :func:`_effort_costs` alone)."""
        B, N, K, _ = pts.shape
        total = np.zeros((B, N))
        w = np.array([0.0, 0.0, 1.0, self.params.knot_frames * self.sim.dt])
        _effort_costs(np.zeros((B, N, K, 3)), np.zeros((B, 3)), np.ascontiguousarray(pts),
                      world.drone_pos[:, :2].copy(), self._moved(world, frames),
                      np.asarray(standing, dtype=np.bool_), w, total)  # fmt: skip
        return total

    # ------------------------------------------------------------------ control
    def act(self, world: WorldBatch) -> np.ndarray:
        p = self.params
        if self._since >= p.replan_every:
            self._replan(world)
            self._since = 0
        self._since += 1
        self._into_knot += 1
        self._hold = p.smoothing * self._hold + (1.0 - p.smoothing) * self._command
        return self._hold.copy()

    def _replan(self, world: WorldBatch) -> None:
        """Plan again in every running environment (a finished one's plan is never flown
        again; each environment's plan depends on its own row only, so leaving the finished
        ones out changes no other)."""
        p, sim = self.params, self.sim
        N, K, R = p.samples, p.knots, p.knot_frames
        # warm start: drop the knots already flown
        nominal = self._plan
        while self._into_knot >= R:
            nominal = np.concatenate([nominal[:, 1:], nominal[:, -1:]], axis=1)
            self._into_knot -= R
        self._plan = nominal
        rows = np.flatnonzero(~world.done)
        if rows.size == 0:
            return
        M = rows.size
        frames = self._frame(world, (np.arange(K) + 1) * R)[rows]  # (M, K)
        heading, speed = self._heading(world, frames, rows)
        walking = speed > WALKING_SPEED
        # counter-based: an environment's noise depends on its own key and frame only
        field = normal_field(self._keys[rows], world.step[rows], N, K)
        share = np.where(walking, 1.0, p.rest_noise) if p.rest_noise < 1.0 else np.ones((M, K))
        seqs = np.empty((M, N, K, 3))
        # the kernels are parallel over rows: one row's samples never spread over threads, and a
        # lone row on several threads only waits for them (4-13x slower on a busy machine)
        rows_work = M * N if M > 1 else 1
        threads_for(rows_work)
        _sequences(field, nominal[rows], self._guide(world)[rows], world.drone_vel[rows],
                   p.noise, share, R * sim.dt, sim.a_max, seqs)  # fmt: skip

        # the simulator's own flight model, frame by frame, for every sample
        drones = world.state.drone.take(np.repeat(rows, N))  # (M * N) drones
        hold = np.repeat(self._hold[rows], N, axis=0)  # (M * N, 3)
        flat = seqs.reshape(M * N, K, 3)
        pts = self.flight.fly_plan(drones, flat, hold, p.smoothing, R, sim.dt).reshape(M, N, K, 3)

        total = np.empty((M, N))
        threads_for(rows_work)
        _row_costs(rows, pts, frames, self._future, self._people_mask, heading, walking,
                      world.solids.arrays, self._zones, self._terms, total)  # fmt: skip
        w = np.array([p.w_accel, p.w_smooth, p.w_rest, R * sim.dt])
        _effort_costs(seqs, self._hold[rows], np.ascontiguousarray(pts),
                      world.drone_pos[rows, :2].copy(), self._moved(world, frames, rows),
                      ~walking, w, total)  # fmt: skip

        best = total.min(axis=1, keepdims=True)
        weights = np.exp(-(total - best) / p.temperature)
        weights /= weights.sum(axis=1, keepdims=True)
        self._plan = nominal.copy()
        self._plan[rows] = np.einsum("bn,bnkd->bkd", weights, seqs)
        self._command[rows] = np.clip(self._plan[rows, 0], -sim.a_max, sim.a_max)
