"""The human path predictor (SPEC §6, thesis 5.1): where the companion will be 1 s ahead.

A trained ``predictor`` model maps the last ``window`` (10) per-frame (30 Hz) position
increments of the companion along ONE horizontal axis, m, to its displacement along that axis
over the next ``horizon_frames`` (30) frames, m. The x and y axes share the model.

:class:`LearnedPathPredictor` implements the :class:`PathPredictor`
protocol for a batch of ``B`` environments: it keeps the last ``window + 1`` companion positions of
each environment; once they exist it returns ``position + (model(x increments), model(y
increments))``, and before that (the first ``window`` frames of an episode) the constant-velocity
prediction ``position + velocity * horizon`` (SPEC §6, ours). :meth:`LearnedPathPredictor.
predict_track` gives the same outputs for a whole recording at once (used to build policy datasets
with the learned predictor)."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numba import njit

from ..config import FeatureParams, SimParams
from ..io_utils import file_sha256
from ..sim.state import WorldBatch
from ..stages import ModelKind

__all__ = [
    "CV_BLEND",
    "ConstantVelocityPredictor",
    "LearnedPathPredictor",
    "PathModel",
    "PathPredictor",
    "blend_with_cv",
    "increment_windows",
]

#: a path model's metadata key for its shrinkage toward constant velocity (see :class:`PathModel`)
CV_BLEND = "cv_blend"

_DEFAULT = FeatureParams()


@runtime_checkable
class PathPredictor(Protocol):
    """Predicts where the companion will be ``horizon`` s ahead (SPEC §6).

    ``reset`` is called once with the initial batch; ``predict`` is called once per frame, in
    order, so an implementation may keep a history of the companion's positions.
    """

    def reset(self, world: WorldBatch) -> None: ...

    def predict(self, world: WorldBatch) -> np.ndarray:
        """(B, 2) m, world frame: the companion's predicted ground position."""
        ...


class ConstantVelocityPredictor:
    """``P_c + v_c * horizon``: the companion keeps its current ground velocity.

    Args:
        horizon: s, how far ahead to predict (default: ``FeatureParams().horizon``, 1 s).
    """

    def __init__(self, horizon: float = _DEFAULT.horizon) -> None:
        self.horizon = float(horizon)

    def reset(self, world: WorldBatch) -> None:
        pass

    def predict(self, world: WorldBatch) -> np.ndarray:
        """(B, 2) m, world frame."""
        return world.companion_pos + world.companion_vel * self.horizon


def increment_windows(pos: np.ndarray, window: int) -> np.ndarray:
    """Sliding windows of per-frame increments of a 1-D track.

    Args:
        pos: (T,) m, positions along one axis, one per frame.
        window: increments per window.

    Returns:
        (max(T - window, 0), window): row ``j`` holds ``pos[j+1] - pos[j], ...,
        pos[j+window] - pos[j+window-1]``, the increments that end at frame ``t = j + window``.
    """
    d = np.diff(np.asarray(pos, dtype=np.float64))
    if d.shape[0] < window:
        return np.zeros((0, window))
    return np.lib.stride_tricks.sliding_window_view(d, window).copy()


def blend_with_cv(
    disp: np.ndarray, increments: np.ndarray, weight: float, window: int, horizon_frames: int
) -> np.ndarray:
    """``weight * disp + (1 - weight) * cv``: a displacement shrunk toward constant velocity.

    Args:
        disp: (N,) m, the model's displacement ``horizon_frames`` ahead.
        increments: (N, >= window) m, per-frame increments, oldest first.
        weight: the model's share, 0-1 (0: constant velocity, 1: the model).
        window: increments constant velocity averages (its velocity is their mean per frame).
        horizon_frames: frames ahead.

    Returns:
        (N,) m.
    """
    cv = increments[:, -window:].sum(axis=1) * (horizon_frames / window)
    return weight * disp + (1.0 - weight) * cv


class PathModel:
    """A trained path-prediction model: increments of one axis -> displacement 1 s ahead.

    A model whose metadata holds ``cv_blend: {"weight": w, "window": k}`` predicts
    :func:`blend_with_cv` of its output (w of the model, 1 - w of the velocity over the last k
    frames): the shrinkage toward constant velocity that the real-walker study chooses
    (:mod:`nasfm.people.transfer`). Without it, w = 1.

    Args:
        model: a trained ``predictor`` model: anything with the attributes ``kind``, ``stem``,
            ``path`` and ``metadata`` and a ``predict((N, window)) -> (N, 1)`` method (a
            :class:`~nasfm.learn.models.Model` or its numpy twin
            :class:`~nasfm.learn.fastmlp.FastModel`; load one with
            :func:`nasfm.learn.modelset.load_path_predictor`).
    """

    def __init__(self, model: Any) -> None:
        if model.kind != ModelKind.PREDICTOR:
            where = model.path or model.stem
            raise ValueError(f"{where}: a {model.kind} model, not a path predictor")
        self.model = model
        dataset = model.metadata.get("dataset", {})
        self.window = int(dataset.get("window", len(model.feature_names)))
        self.horizon_frames = int(dataset.get("horizon_frames", 30))
        self.dt = float(dataset.get("dt", SimParams().dt))  # s, between the frames it learned
        blend = model.metadata.get(CV_BLEND) or {}
        self.cv_weight = float(blend.get("weight", 1.0))
        self.cv_window = int(blend.get("window", min(10, self.window)))
        if not 0.0 <= self.cv_weight <= 1.0 or not 1 <= self.cv_window <= self.window:
            where = model.path or model.stem
            raise ValueError(f"{where}: metadata {CV_BLEND}: weight must be in [0, 1] and "
                             f"window in [1, {self.window}], got {blend}")  # fmt: skip

    @property
    def metadata(self) -> dict[str, Any]:
        return self.model.metadata

    @property
    def horizon(self) -> float:
        """s, how far ahead the model predicts."""
        return self.horizon_frames * self.dt

    def predict(self, increments: np.ndarray) -> np.ndarray:
        """(N, window) m, per-frame increments (oldest first) -> (N,) m, displacement ahead."""
        disp = self.model.predict(increments)[:, 0]
        if self.cv_weight == 1.0:
            return disp
        return blend_with_cv(disp, increments, self.cv_weight, self.cv_window, self.horizon_frames)


@njit(cache=True, error_model="numpy")
def _push_positions(hist, count, last_step, pos, step):
    """Append ``pos[b]`` to the history of every environment whose ``step`` moved on."""
    B, H = hist.shape[0], hist.shape[1]
    for b in range(B):
        if step[b] == last_step[b]:
            continue
        for t in range(H - 1):
            hist[b, t, 0] = hist[b, t + 1, 0]
            hist[b, t, 1] = hist[b, t + 1, 1]
        hist[b, H - 1, 0] = pos[b, 0]
        hist[b, H - 1, 1] = pos[b, 1]
        count[b] = min(count[b] + 1, H)
        last_step[b] = step[b]


@njit(cache=True, error_model="numpy")
def _ready_increments(hist, count):
    """The environments with a full history, and their increments: x rows, then y rows."""
    B, H = hist.shape[0], hist.shape[1]
    n = 0
    for b in range(B):
        if count[b] >= H:
            n += 1
    rows = np.empty(n, dtype=np.int64)
    inc = np.empty((2 * n, H - 1))
    k = 0
    for b in range(B):
        if count[b] < H:
            continue
        rows[k] = b
        for t in range(H - 1):
            inc[k, t] = hist[b, t + 1, 0] - hist[b, t, 0]
            inc[n + k, t] = hist[b, t + 1, 1] - hist[b, t, 1]
        k += 1
    return rows, inc


class LearnedPathPredictor:
    """A :class:`~nasfm.perception.predictor.PathPredictor` backed by a trained path model.

    Args:
        model: a :class:`PathModel`.
    """

    def __init__(self, model: PathModel) -> None:
        self.model = model
        self._hist: np.ndarray | None = None  # (B, window + 1, 2) m, oldest first
        self._count: np.ndarray | None = None  # (B,) positions held
        self._last_step: np.ndarray | None = None  # (B,) world.step of the newest position
        self._out: np.ndarray | None = None  # the last answer, and the positions it was for
        self._out_pos: np.ndarray | None = None

    @property
    def horizon(self) -> float:
        return self.model.horizon

    def describe(self) -> dict[str, Any]:
        """What a dataset records about the predictor that fed ``f_g``."""
        m = self.model.model
        out: dict[str, Any] = {"name": "learned", "model": m.stem, "horizon_s": self.horizon}
        if m.path is not None:
            out["path"] = str(m.path)
            out["sha256"] = file_sha256(m.path)
        return out

    def reset(self, world: WorldBatch) -> None:
        B, W = world.batch_size, self.model.window
        self._hist = np.zeros((B, W + 1, 2))
        self._count = np.zeros(B, dtype=np.int64)
        self._last_step = np.full(B, -1, dtype=np.int64)
        self._out = self._out_pos = None

    def predict(self, world: WorldBatch) -> np.ndarray:
        """(B, 2) m, world frame: the companion's ground position ``horizon`` s ahead.

        Records the current position of every environment whose ``world.step`` moved on
        since the last call, so calling twice in one frame changes nothing.
        """
        if self._hist is None or self._hist.shape[0] != world.batch_size:
            self.reset(world)
        assert self._hist is not None and self._count is not None and self._last_step is not None
        pos = np.ascontiguousarray(world.companion_pos, dtype=np.float64)
        step = np.ascontiguousarray(world.step, dtype=np.int64)
        same = self._out is not None and np.array_equal(step, self._last_step)
        if same and np.array_equal(pos, self._out_pos):
            return self._out.copy()  # a second call in the same frame: the same answer
        _push_positions(self._hist, self._count, self._last_step, pos, step)
        out = pos + np.asarray(world.companion_vel, dtype=np.float64) * self.horizon
        rows, stacked = _ready_increments(self._hist, self._count)
        n = rows.shape[0]
        if n:
            disp = self.model.predict(stacked).reshape(2, n).T
            out[rows] = pos[rows] + disp
        self._out, self._out_pos = out.copy(), pos.copy()
        return out

    def predict_track(self, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """The outputs of :meth:`predict` over a whole recording, in one batched call.

        Args:
            pos: (T, 2) m, the companion's ground positions, one per frame.
            vel: (T, 2) m/s, its velocities.

        Returns:
            (T, 2) m, the prediction at every frame.
        """
        pos = np.asarray(pos, dtype=np.float64)
        out = pos + np.asarray(vel, dtype=np.float64) * self.horizon
        W = self.model.window
        T = pos.shape[0]
        if T > W:
            wx = increment_windows(pos[:, 0], W)  # row j ends at frame j + W
            wy = increment_windows(pos[:, 1], W)
            disp = self.model.predict(np.concatenate([wx, wy])).reshape(2, T - W).T
            out[W:] = pos[W:] + disp
        return out
