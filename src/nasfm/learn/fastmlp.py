"""Numpy inference for the small learned models: no torch per-call overhead at B = 1.

The controller calls three tiny networks per frame (path predictor, policy, collision detector).
Through torch each call costs tens of microseconds of dispatch for a few thousand flops, so the
single-drone step is dominated by overhead. Here the weights are exported once from the torch
``state_dict`` and evaluated with plain numpy in float64:

- :class:`FastMLP` is a stack of dense layers ``h <- act(h @ W + b)`` (``W`` (in, out)), read
  from any ``nn.Module`` made of ``Linear``, ``Tanh``, ``ReLU``, ``Sigmoid``, ``Dropout`` and
  ``Identity`` leaves in order (dropout is inference-off, as in ``module.eval()``).
- :class:`FastModel` wraps a :class:`~nasfm.learn.models.Model` (an MLP, a linear / logistic
  regression or the naive model) with the same inference API (``predict``, ``predict_proba``,
  ``decision``) and every other attribute passed through (``metadata``, ``layout``, ``stem``,
  ...), so it can stand in for the model in :class:`~nasfm.control.nasfm.NASFMController` or a
  :class:`~nasfm.perception.predictor.PathModel`. The input standardisation is folded into the first
  layer and the output de-standardisation into the last one (``W' = W / s``,
  ``b' = b - (m / s) @ W``), so a call is only the layers.

A call on a few rows (at most :data:`SMALL_BATCH`: the controller's one drone, the predictor's
two axes) runs all layers in one numba kernel over the packed weights; numpy's per-operation
dispatch (a matmul, an add and an activation per layer, a few microseconds each) would otherwise
be most of the controller step. Larger batches go through numpy's matmul. Both give the same
values to rounding (tests check 1e-12).

In float64 the result equals the torch module's in float64 up to rounding (tests check 1e-10);
:meth:`Model.predict <nasfm.learn.models.Model.predict>` itself runs torch in float32, so it
differs from both by float32 rounding (~1e-6 relative).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numba import njit
from torch import nn

from .models import Model, ModelName

__all__ = ["ACTIVATIONS", "SMALL_BATCH", "FastMLP", "FastModel"]

#: Calls on at most this many rows run in the fused kernel, larger ones in numpy's matmul
#: (the kernel's plain loops lose to BLAS beyond a few rows).
SMALL_BATCH = 8


def _relu(z: np.ndarray) -> np.ndarray:
    return np.maximum(z, 0.0)


def _sigmoid(z: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + np.exp(-z))


def _identity(z: np.ndarray) -> np.ndarray:
    return z


#: Activation name -> elementwise numpy function.
ACTIVATIONS = {"linear": _identity, "tanh": np.tanh, "relu": _relu, "sigmoid": _sigmoid}

#: Activation name -> its code in :func:`_dense_stack`.
_ACT_CODES = {"linear": 0, "tanh": 1, "relu": 2, "sigmoid": 3}


@njit(cache=True, error_model="numpy", inline="always")
def sigmoid(v):
    """``1 / (1 + exp(-v))`` of a scalar, without overflow for either sign (numba)."""
    if v >= 0.0:
        return 1.0 / (1.0 + math.exp(-v))
    e = math.exp(v)
    return e / (1.0 + e)


@njit(cache=True, error_model="numpy")
def _dense_stack(x, params, shapes, acts, width):
    """All layers on each row of ``x``: ``params`` holds per layer ``W`` (in, out) then ``b``."""
    N = x.shape[0]
    L = shapes.shape[0]
    out = np.empty((N, shapes[L - 1, 1]), dtype=x.dtype)
    h = np.empty(width, dtype=x.dtype)
    g = np.empty(width, dtype=x.dtype)
    for n in range(N):
        for i in range(shapes[0, 0]):
            h[i] = x[n, i]
        off = 0
        for k in range(L):
            n_in = shapes[k, 0]
            n_out = shapes[k, 1]
            bias = off + n_in * n_out
            for j in range(n_out):
                g[j] = params[bias + j]
            for i in range(n_in):
                hi = h[i]
                row = off + i * n_out
                for j in range(n_out):
                    g[j] += hi * params[row + j]
            code = acts[k]
            for j in range(n_out):
                v = g[j]
                if code == 1:
                    v = math.tanh(v)
                elif code == 2:
                    v = max(v, 0.0)
                elif code == 3:
                    v = sigmoid(v)
                h[j] = v
            off = bias + n_out
        for j in range(shapes[L - 1, 1]):
            out[n, j] = h[j]
    return out


#: Torch leaf modules -> the activation they apply (``None``: nothing at inference).
_TORCH_LEAVES: dict[type[nn.Module], str | None] = {
    nn.Tanh: "tanh",
    nn.ReLU: "relu",
    nn.Sigmoid: "sigmoid",
    nn.Dropout: None,
    nn.Identity: None,
}


@dataclasses.dataclass(frozen=True)
class FastMLP:
    """Dense layers evaluated in numpy: ``h <- act_k(h @ weights[k] + biases[k])``.

    Attributes:
        weights: per layer, (in_k, out_k) float (the transpose of torch's ``Linear.weight``).
        biases: per layer, (out_k,).
        activations: per layer, a key of :data:`ACTIVATIONS` (``"linear"``: none).
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activations: tuple[str, ...]

    def __post_init__(self) -> None:
        if not (len(self.weights) == len(self.biases) == len(self.activations) > 0):
            raise ValueError("FastMLP: one weight, bias and activation per layer, at least one")
        for k, (w, b, a) in enumerate(
            zip(self.weights, self.biases, self.activations, strict=True)
        ):
            if w.ndim != 2 or b.shape != (w.shape[1],):
                raise ValueError(f"layer {k}: weight {w.shape} and bias {b.shape} do not match")
            if k and w.shape[0] != self.weights[k - 1].shape[1]:
                raise ValueError(f"layer {k}: {w.shape[0]} inputs, previous layer gives "
                                 f"{self.weights[k - 1].shape[1]}")  # fmt: skip
            if a not in ACTIVATIONS:
                raise ValueError(f"layer {k}: activation {a!r}: one of {', '.join(ACTIVATIONS)}")
        # Bound functions, looked up once: the B = 1 call is all overhead otherwise.
        layers = zip(self.weights, self.biases, self.activations, strict=True)
        object.__setattr__(self, "_layers", tuple((w, b, ACTIVATIONS[a]) for w, b, a in layers))
        # The same layers packed for the small-batch kernel: W row-major, then b, per layer.
        dtype = self.weights[0].dtype
        flat = [a for w, b in zip(self.weights, self.biases, strict=True) for a in (w, b)]
        packed = np.concatenate([np.ravel(a) for a in flat]).astype(dtype)
        shapes = np.array([w.shape for w in self.weights], dtype=np.int64)
        codes = np.array([_ACT_CODES[a] for a in self.activations], dtype=np.int64)
        object.__setattr__(self, "_packed", (packed, shapes, codes, int(shapes.max())))

    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The layers in one vector, per layer ``W`` (in, out) row-major then ``b``; the (L, 2)
        shapes; the activation codes (0 linear, 1 tanh, 2 relu, 3 sigmoid); the widest layer."""
        return self._packed  # type: ignore[attr-defined]

    @property
    def n_in(self) -> int:
        return int(self.weights[0].shape[0])

    @property
    def n_out(self) -> int:
        return int(self.weights[-1].shape[1])

    def parameter_count(self) -> int:
        return int(sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True)))

    @classmethod
    def from_module(cls, module: nn.Module, dtype: Any = np.float64) -> FastMLP:
        """Export a torch network whose leaves are, in order, dense layers and activations.

        The weights come from ``module.state_dict()`` (``<name>.weight`` (out, in) and
        ``<name>.bias`` of each ``Linear``). Dropout and identity leaves are skipped (inference).

        Raises:
            TypeError: a leaf of another type (convolution, normalisation, ...), or two
                activations in a row / an activation before the first dense layer.
        """
        state = module.state_dict()
        weights: list[np.ndarray] = []
        biases: list[np.ndarray] = []
        acts: list[str] = []
        for name, leaf in module.named_modules():
            if any(True for _ in leaf.children()):
                continue  # a container
            if isinstance(leaf, nn.Linear):
                prefix = f"{name}." if name else ""
                w = state[prefix + "weight"].detach().cpu().numpy()
                b = state.get(prefix + "bias")
                b = np.zeros(w.shape[0]) if b is None else b.detach().cpu().numpy()
                weights.append(np.ascontiguousarray(w.T, dtype=dtype))
                biases.append(np.asarray(b, dtype=dtype))
                acts.append("linear")
                continue
            kind = next((v for t, v in _TORCH_LEAVES.items() if isinstance(leaf, t)), "?")
            if kind == "?":
                raise TypeError(f"FastMLP: cannot export a {type(leaf).__name__} layer ({name})")
            if kind is None:
                continue
            if not acts or acts[-1] != "linear":
                raise TypeError(f"FastMLP: activation {name} does not follow a dense layer")
            acts[-1] = kind
        return cls(tuple(weights), tuple(biases), tuple(acts))

    def astype(self, dtype: Any) -> FastMLP:
        """The same network with its weights in ``dtype`` (e.g. float32 for large batches)."""
        return dataclasses.replace(
            self,
            weights=tuple(w.astype(dtype) for w in self.weights),
            biases=tuple(b.astype(dtype) for b in self.biases),
        )

    def fold_input(self, mean: np.ndarray, std: np.ndarray) -> FastMLP:
        """The same network applied to raw inputs ``x`` instead of ``(x - mean) / std``."""
        w0 = self.weights[0] / np.asarray(std, dtype=np.float64)[:, None]
        b0 = self.biases[0] - np.asarray(mean, dtype=np.float64) @ w0
        return dataclasses.replace(self, weights=(w0, *self.weights[1:]),
                                   biases=(b0, *self.biases[1:]))  # fmt: skip

    def fold_output(self, mean: np.ndarray, std: np.ndarray) -> FastMLP:
        """The network followed by ``y * std + mean`` (the last layer must be linear)."""
        if self.activations[-1] != "linear":
            raise ValueError("fold_output: the last layer is not linear")
        std = np.asarray(std, dtype=np.float64)
        w = self.weights[-1] * std[None, :]
        b = self.biases[-1] * std + np.asarray(mean, dtype=np.float64)
        return dataclasses.replace(self, weights=(*self.weights[:-1], w),
                                   biases=(*self.biases[:-1], b))  # fmt: skip

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """(N, in) -> (N, out); a 1-D input (in,) gives (1, out)."""
        h = np.asarray(x, dtype=self.weights[0].dtype)
        if h.ndim == 1:
            h = h[None, :]
        if h.ndim == 2 and h.shape[0] <= SMALL_BATCH and h.shape[1] == self.n_in:
            return _dense_stack(np.ascontiguousarray(h), *self.packed)
        for w, b, act in self._layers:  # type: ignore[attr-defined]
            h = act(h @ w + b)
        return h


class FastModel:
    """A :class:`~nasfm.learn.models.Model`'s inference in numpy (see the module notes).

    Args:
        model: a loaded or freshly made model of any kind and name.
        dtype: of the computation and of the outputs: float64 (default, matches torch in
            float64 to rounding) or float32 (twice the throughput on large batches).
    """

    def __init__(self, model: Model, dtype: Any = np.float64) -> None:
        self.model = model
        self.dtype = np.dtype(dtype)
        std = model.standardisation
        self._n_features = len(model.feature_names)
        self._n_targets = len(model.target_names)
        net: FastMLP | None
        if model.name == ModelName.NAIVE:
            net = None
        elif model.module is not None:
            net = FastMLP.from_module(model.module)
        else:
            coef = np.asarray(model.weights["coef"], dtype=np.float64)
            intercept = np.asarray(model.weights["intercept"], dtype=np.float64)
            net = FastMLP((np.ascontiguousarray(coef.T),), (intercept,), ("linear",))
        if net is not None:
            net = net.fold_input(std.x_mean, std.x_std)
            if not model.is_classifier:
                net = net.fold_output(std.y_mean, std.y_std)
            net = net.astype(self.dtype)
        self.net = net

    def __getattr__(self, name: str) -> Any:
        # Everything that is not inference (metadata, layout, stem, kind, path, ...).
        if name == "model":  # not set yet (copy / unpickle): no recursion
            raise AttributeError(name)
        return getattr(self.model, name)

    def __repr__(self) -> str:
        return f"FastModel({self.model.stem})"

    def _inputs(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=self.dtype)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self._n_features:
            self.model._check_width(X)  # raises the model's LayoutMismatchError
        return X

    def decision(self, X: np.ndarray) -> np.ndarray:
        """Regressors: (N, O) outputs in the targets' units; classifiers: (N,) logits."""
        X = self._inputs(X)
        if self.net is None:
            if self.model.is_classifier:
                return np.full(X.shape[0], -np.inf, dtype=self.dtype)
            return np.zeros((X.shape[0], self._n_targets), dtype=self.dtype)
        out = self.net(X)
        return out[:, 0] if self.model.is_classifier else out

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Raw inputs (N, F) -> raw outputs (N, O); a classifier returns (N,) int labels."""
        if self.model.is_classifier:
            return (self.predict_proba(X) > self.model.threshold).astype(np.int64)
        return self.decision(X)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Classifiers: (N,) probability of class 1."""
        if not self.model.is_classifier:
            raise TypeError(f"{self.model.stem} is a regressor: use predict()")
        return _sigmoid(self.decision(X))
