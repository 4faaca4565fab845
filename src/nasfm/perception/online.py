"""The online linear-regression path predictor of ASFM (thesis 3.4.1, eq. 3.12-3.19)."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit
from pydantic import Field, model_validator

from ..config import Frozen, SimParams
from ..sim.state import WorldBatch

_DT = SimParams().dt  # s, the default time step


class PredictorParams(Frozen):
    """The online linear-regression path predictor (thesis 3.4.1, eq. 3.12-3.19)."""

    p: int = Field(5, ge=1, le=50, description="past increments per sample (thesis: 5)")
    window: int = Field(
        100, ge=2, le=1000, description="increments kept for refitting, N (thesis: 100)"
    )
    lr: float = Field(0.01, gt=0, description="RMSprop learning rate eta")
    gamma: float = Field(0.9, gt=0, lt=1, description="RMSprop decay of E[g²] (thesis: 0.9)")
    eps: float = Field(1e-8, gt=0, description="RMSprop smoothing term epsilon")
    steps: int = Field(3, ge=0, le=100, description="RMSprop steps per frame")
    horizon: float = Field(1.0, gt=0, description="prediction horizon, s")
    mode: Literal["direct", "iterate"] = Field(
        "direct",
        description="'direct': regress the mean velocity over the next horizon on the last p "
        "velocities (SPEC §6 target); 'iterate': regress the next frame's velocity and iterate "
        "the one-step prediction over the horizon (thesis 3.4.1)",
    )
    init: Literal["constant_velocity", "zero"] = Field(
        "constant_velocity",
        description="initial weights: the mean of the last p velocities (w = 1/p), or all zero",
    )
    max_speed: float = Field(
        2.0, gt=0, description="the predicted displacement is capped at max_speed * horizon, m/s"
    )

    @model_validator(mode="after")
    def _check(self) -> PredictorParams:
        need = self.p + self.frames(_DT) if self.mode == "direct" else self.p + 1
        if self.window < need:
            raise ValueError(
                f"window: {self.window} increments cannot hold one training sample of mode "
                f"{self.mode!r} (p + {'horizon frames' if self.mode == 'direct' else '1'} = "
                f"{need}): raise window or lower p"
            )
        return self

    def frames(self, dt: float) -> int:
        """Frames of ``dt`` s in the horizon (30 for 1 s at 30 Hz)."""
        return max(1, round(self.horizon / dt))


# ----------------------------------------------------------------------------- online predictor


@njit(cache=True, error_model="numpy")
def _predictor_kernel(pos, active, fallback, last, vel, count, w, eg2, horizon_frames, direct,
                      lr, gamma, eps, steps, dt, max_disp, out):  # fmt: skip
    """One frame of the online predictor for every environment; writes out (B, 2) displacements.

    vel[b, a, :] is a ring of the last N per-frame velocities along axis a (newest last);
    count[b] how many are valid (-1 before the first position).
    """
    B = pos.shape[0]
    N = vel.shape[2]
    n_w = w.shape[1]
    p = n_w - 1
    K = horizon_frames
    L = K if direct else 1  # target length of one sample, frames
    g = np.empty(n_w)
    for b in range(B):
        out[b, 0] = fallback[b, 0]
        out[b, 1] = fallback[b, 1]
        if not active[b]:
            continue
        # ---- observe
        if count[b] < 0:
            count[b] = 0
        else:
            for a in range(2):
                for i in range(N - 1):
                    vel[b, a, i] = vel[b, a, i + 1]
                vel[b, a, N - 1] = (pos[b, a] - last[b, a]) / dt
            count[b] = min(count[b] + 1, N)
        last[b, 0] = pos[b, 0]
        last[b, 1] = pos[b, 1]
        n = count[b]
        rows = n - p - L + 1
        if rows < 1:
            continue  # nothing to learn from yet: the fallback stands
        start = N - n
        # ---- refit on the window: RMSprop on the mean squared error (eq. 3.15-3.19)
        for _ in range(steps):
            for j in range(n_w):
                g[j] = 0.0
            for a in range(2):  # x and y share one 1-D model
                for i in range(start, start + rows):
                    e = w[b, 0]
                    for j in range(p):
                        e += w[b, j + 1] * vel[b, a, i + j]
                    y = 0.0
                    for t in range(L):
                        y += vel[b, a, i + p + t]
                    e -= y / L
                    g[0] += e
                    for j in range(p):
                        g[j + 1] += e * vel[b, a, i + j]
            for j in range(n_w):
                gj = 2.0 * g[j] / (2 * rows)
                eg2[b, j] = gamma * eg2[b, j] + (1.0 - gamma) * gj * gj
                w[b, j] -= lr * gj / math.sqrt(eg2[b, j] + eps)
        # ---- predict the displacement over the horizon
        for a in range(2):
            if direct:
                y = w[b, 0]
                for j in range(p):
                    y += w[b, j + 1] * vel[b, a, N - p + j]
                out[b, a] = y * K * dt
            else:
                buf = vel[b, a, N - p :].copy()
                total = 0.0
                for _ in range(K):
                    y = w[b, 0]
                    for j in range(p):
                        y += w[b, j + 1] * buf[j]
                    total += y
                    for j in range(p - 1):
                        buf[j] = buf[j + 1]
                    buf[p - 1] = y
                out[b, a] = total * dt
        norm = math.sqrt(out[b, 0] ** 2 + out[b, 1] ** 2)
        if not norm <= max_disp:  # also catches NaN
            s = max_disp / norm if norm == norm else 0.0
            out[b, 0] *= s
            out[b, 1] *= s


class OnlinePathPredictor:
    """The companion's position ``horizon`` ahead by online linear regression (thesis 3.4.1).

    Per environment, a linear model ``f(X) = w0 + sum_j w_j X_j`` (eq. 3.12) of the last ``p``
    per-frame position increments of the companion, expressed as velocities (increment / dt,
    m/s, so that the weights are of order 1/p). x and y share one 1-D model (SPEC §6): every
    window contributes one sample per axis. After each new position the model takes ``steps``
    RMSprop steps (eq. 3.18-3.19) on the mean squared error over the samples that fit in the
    sliding window of the last ``window`` increments (eq. 3.13-3.15).

    ``mode="direct"`` (default): the target of a sample is the mean velocity over the next
    ``horizon`` (the 1 s displacement / 1 s, SPEC §6), and the prediction is one evaluation.
    ``mode="iterate"``: the target is the next frame's velocity (thesis eq. 3.14) and the
    prediction iterates the one-step model over the horizon (30 steps), feeding back its own
    outputs. The direct mode does not amplify small weight errors over 30 steps (RMSprop keeps
    jittering by about ``lr`` around the optimum), at the price of learning from samples one
    horizon old. Until the window holds one sample, the prediction is the constant-velocity
    ``v_c * horizon``. Predicted displacements are capped at ``max_speed * horizon``.

    Batched: every array holds one row per environment; environments never mix.

    State shapes: ``vel (B, 2, N)`` m/s, ``count (B,)``, ``w (B, p+1)``, ``eg2 (B, p+1)``.
    """

    def __init__(self, params: PredictorParams | None = None, dt: float = _DT) -> None:
        self.params = params or PredictorParams()
        self.dt = float(dt)  # s, between the frames it observes (``reset`` takes the world's)
        self._B = -1

    def start(self, batch_size: int) -> None:
        """Forget everything; allocate the state of ``batch_size`` environments."""
        pp = self.params
        B = int(batch_size)
        self._B = B
        self.last = np.zeros((B, 2))
        self.vel = np.zeros((B, 2, pp.window))
        self.count = np.full(B, -1, dtype=np.int64)
        w0 = np.zeros(pp.p + 1)
        if pp.init == "constant_velocity":
            w0[1:] = 1.0 / pp.p
        self.w = np.tile(w0, (B, 1))
        self.eg2 = np.zeros((B, pp.p + 1))

    def reset(self, world: WorldBatch) -> None:
        """:class:`~nasfm.perception.predictor.PathPredictor` protocol: start a batch."""
        self.dt = world.dt
        self.start(world.batch_size)

    def update(
        self,
        position: np.ndarray,
        fallback_velocity: np.ndarray | None = None,
        active: np.ndarray | None = None,
    ) -> np.ndarray:
        """Observe the companion's positions of one frame, refit, predict.

        Args:
            position: (B, 2) m, world frame, the companion's ground position now.
            fallback_velocity: (B, 2) m/s, used as ``v * horizon`` until a model has data
                (default zero).
            active: (B,) bool, environments still running (others are left untouched).

        Returns:
            (B, 2) m, the predicted displacement over the next ``horizon``.
        """
        pp = self.params
        position = np.ascontiguousarray(position, dtype=np.float64)
        B = position.shape[0]
        if position.shape != (B, 2):
            raise ValueError(f"position must have shape (B, 2), got {position.shape}")
        if B != self._B:
            self.start(B)
        if fallback_velocity is None:
            fallback = np.zeros((B, 2))
        else:
            fallback = np.asarray(fallback_velocity, dtype=np.float64) * pp.horizon
        if active is None:
            active = np.ones(B, dtype=bool)
        out = np.empty((B, 2))
        _predictor_kernel(
            position, np.ascontiguousarray(active, dtype=np.bool_), np.ascontiguousarray(fallback),
            self.last, self.vel, self.count, self.w, self.eg2, pp.frames(self.dt),
            pp.mode == "direct", pp.lr, pp.gamma, pp.eps, pp.steps, self.dt,
            pp.max_speed * pp.horizon, out,
        )  # fmt: skip
        return out

    def predict(self, world: WorldBatch) -> np.ndarray:
        """The :class:`~nasfm.perception.predictor.PathPredictor` protocol: (B, 2) m, predicted.

        Call once per frame, in order (each call observes the frame).
        """
        disp = self.update(world.companion_pos, world.companion_vel, ~world.done)
        return world.companion_pos + disp
