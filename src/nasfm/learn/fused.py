"""The fused trainer: a whole epoch of Adam on a small dense network in one numba kernel.

The networks of this project are tiny (761 to 1,529 parameters for the policies, batch 512):
through torch a training step is almost all dispatch: about 40 operator calls (gather, two
dropout draws, the matmuls, the activations, the loss, autograd's backward, Adam's update) at
tens of microseconds each, 2.4 ms per step on this project's machine for a 797-parameter
network, for 1.2 million multiply-adds. Here one kernel call runs an epoch: for each batch, each
sample's forward pass, its loss gradient and its backward pass accumulate into one gradient
vector, then one Adam update. It computes what :func:`~nasfm.learn.train.fit_torch` computes:

- the same network (:class:`~nasfm.learn.models.MLP`: dense layers, ``tanh`` or ``relu`` on the
  hidden ones, inverted dropout after them in training, a linear output), starting from the
  module's own initial weights and written back into it afterwards, so a model trained here is
  saved, loaded, exported and flown exactly like one trained by torch;
- the same losses: mean squared error over samples and outputs, its sample-weighted form
  (:func:`~nasfm.learn.loss.weighted_mse`), and binary cross-entropy on logits with a positive
  class weight (``BCEWithLogitsLoss(pos_weight=...)``);
- torch's Adam (no weight decay, bias-corrected moments, ``eps`` 1e-8 added to the corrected
  root), in float32 like torch;
- ``tanh`` as a rational function fitted to 1.9e-8 (:func:`fast_tanh`), below float32's own
  resolution, because it vectorises.

Tests check the gradients against torch autograd (1e-4 relative), four epochs of Adam against
``torch.optim.Adam``'s weights (2e-5, dropout off), and training with dropout against torch's
validation losses.
What differs is only the random stream: the dropout masks are counter-based draws keyed by the
training seed (:func:`nasfm.noise.mix64`; the shuffling stays the numpy Generator of the torch
loop), so a seed gives the same weights run after run, but not the weights torch would give.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from numba import njit
from threadpoolctl import threadpool_limits
from torch import nn

from ..noise import mix64
from .fastmlp import FastMLP, sigmoid

__all__ = ["LOSS_BCE", "LOSS_MSE", "FusedNet", "epoch", "fast_tanh", "fit_fused",
           "forward_backward", "loss_of"]  # fmt: skip

#: Loss codes of the kernels.
LOSS_MSE, LOSS_BCE = 0, 1


class FusedNet:
    """A :class:`~nasfm.learn.models.MLP`'s weights packed for the kernels, and back.

    Attributes:
        params: float32, per layer ``W`` (in, out) row-major then ``b`` (out,).
        shapes: (L, 2) int64, (in, out) per layer.
        acts: (L,) int64: 0 none (the output layer), 1 tanh, 2 relu.
        drops: (L,) float32: the dropout rate after each layer in training (0: none).
    """

    def __init__(self, module: nn.Module) -> None:
        # the packing of the numpy inference (FastMLP), which also checks the layers' order
        net = FastMLP.from_module(module, dtype=np.float32)
        hidden, out = net.activations[:-1], net.activations[-1]
        if out != "linear" or any(a not in ("tanh", "relu") for a in hidden):
            raise TypeError("fused training: dense layers with tanh or relu, a linear output")
        self.params, self.shapes, self.acts, _ = net.packed
        self.linears = [m for m in module.modules() if isinstance(m, nn.Linear)]
        self.drops = np.zeros(len(self.linears), dtype=np.float32)
        leaves = [m for m in module.modules() if not any(True for _ in m.children())]
        for k, leaf in enumerate(leaves):
            if not isinstance(leaf, nn.Dropout):
                continue
            if k == 0 or not isinstance(leaves[k - 1], nn.Tanh | nn.ReLU):
                raise TypeError("fused training: a dropout right after an activation only")
            self.drops[sum(isinstance(m, nn.Linear) for m in leaves[:k]) - 1] = leaf.p

    def write_back(self, params: np.ndarray) -> None:
        """Copy packed weights into the torch module's ``Linear`` layers."""
        off = 0
        with torch.no_grad():
            for m, (n_in, n_out) in zip(self.linears, self.shapes, strict=True):
                w = params[off : off + n_in * n_out].reshape(n_in, n_out)
                m.weight.copy_(torch.from_numpy(np.ascontiguousarray(w.T)))
                off += n_in * n_out
                if m.bias is not None:
                    m.bias.copy_(torch.from_numpy(params[off : off + n_out].copy()))
                off += n_out


#: ``tanh(x) ~ x P(x^2) / Q(x^2)`` on ``|x| <= TANH_CLIP`` (its value at the clip beyond),
#: coefficients lowest degree first. Fitted for this project (linear least squares with the
#: Sanathanan-Koerner iteration and Lawson's reweighting towards minimax, on 20,001 points of
#: [0, 9]): largest error 1.9e-8 over the real line, under float32's spacing just below 1
#: (6e-8). A rational function vectorises where libm's ``tanh`` (13 ns a value here) does not.
TANH_P = (9.9999990590741772e-01, 1.3373182805212000e-01, 3.4865680916883212e-03,
          2.0471757553413867e-05, 1.3184414171529824e-08)  # fmt: skip
TANH_Q = (1.0, 4.670647949741137e-01, 2.584191668140582e-02, 3.271369468922875e-04,
          7.702679581181315e-07)  # fmt: skip
TANH_CLIP = 9.0


@njit(cache=True, error_model="numpy", fastmath=True, inline="always")
def fast_tanh(x):
    """``tanh(x)`` to 1.9e-8 (see :data:`TANH_P`), in float64, clipped to [-1, 1]."""
    v = min(max(float(x), -TANH_CLIP), TANH_CLIP)
    s = v * v
    p = (((TANH_P[4] * s + TANH_P[3]) * s + TANH_P[2]) * s + TANH_P[1]) * s + TANH_P[0]
    q = (((TANH_Q[4] * s + TANH_Q[3]) * s + TANH_Q[2]) * s + TANH_Q[1]) * s + TANH_Q[0]
    return min(max(v * p / q, -1.0), 1.0)


@njit(cache=True, error_model="numpy", fastmath=True)
def _activate(z, code, p, train, key, ctr, mask):
    """In place: ``z`` <- act(z) with inverted dropout (``train``); ``mask`` the scale used.

    Element (n, j) keeps with the counter-based uniform of draw ``ctr[0] + n * K + j`` (then
    ``ctr[0]`` moves past them): no state between elements, so the loop vectorises."""
    N, K = z.shape
    if code == 1:
        for n in range(N):
            for j in range(K):
                z[n, j] = fast_tanh(z[n, j])
    elif code == 2:
        for n in range(N):
            for j in range(K):
                z[n, j] = max(z[n, j], 0.0)
    if not (train and p > 0.0):
        mask[:, :] = 1.0
        return
    keep = 1.0 / (1.0 - p)
    cut = np.uint64(p * 4294967296.0)  # drop when the draw's top 32 bits fall below
    base = ctr[0]
    for n in range(N):
        row = base + np.uint64(n * K)
        for j in range(K):
            h = mix64(key ^ ((row + np.uint64(j)) * np.uint64(0x9E3779B97F4A7C15)))
            m = 0.0 if (h >> np.uint64(32)) < cut else keep
            mask[n, j] = m
            z[n, j] *= m
    ctr[0] = base + np.uint64(N * K)


@njit(cache=True, error_model="numpy")
def _views(params, shapes):
    """Per layer the (in, out) weight and (out,) bias views of a packed vector."""
    ws = []
    bs = []
    off = 0
    for k in range(shapes.shape[0]):
        n_in, n_out = shapes[k, 0], shapes[k, 1]
        ws.append(params[off : off + n_in * n_out].reshape((n_in, n_out)))
        off += n_in * n_out
        bs.append(params[off : off + n_out])
        off += n_out
    return ws, bs


@njit(cache=True, error_model="numpy", fastmath=True)
def _loss_grad(out, y, w, rows, loss, pos_weight, d):
    """The batch loss (torch's mean) and its gradient w.r.t. the outputs, into ``d``."""
    N, O = out.shape
    total = 0.0
    norm = float(N)
    weighted = w.shape[0] > 0
    if weighted and loss != LOSS_BCE:
        norm = 0.0
        for n in range(N):
            norm += w[rows[n]]
    for n in range(N):
        r = rows[n]
        if loss == LOSS_BCE:
            z = out[n, 0]
            t = y[r, 0]
            # -pw*t*log(s(z)) - (1-t)*log(1-s(z)), with log s(z) = -softplus(-z)
            sp_neg = max(-z, 0.0) + math.log1p(math.exp(-abs(z)))
            total += pos_weight * t * sp_neg + (1.0 - t) * (sp_neg + z)
            s = sigmoid(z)
            d[n, 0] = (pos_weight * t * (s - 1.0) + (1.0 - t) * s) / N
        else:
            wn = w[r] if weighted else 1.0
            sq = 0.0
            for j in range(O):
                e = out[n, j] - y[r, j]
                sq += e * e
                d[n, j] = 2.0 * wn * e / (O * norm)
            total += wn * sq / O
    return total / norm


@njit(cache=True, error_model="numpy", fastmath=True)
def forward_backward(x, y, w, rows, params, grads, shapes, acts, drops, train, loss, pos_weight,
                     key, ctr, backward=True):  # fmt: skip
    """Loss of the batch ``rows`` and (``backward``) its gradient (into ``grads``, overwritten).

    The dropout masks (``train``) are drawn from ``key`` and the draw counter ``ctr`` (one
    uint64, advanced). ``loss``: :data:`LOSS_MSE` (``w``: sample weights, or an empty array
    for none) or :data:`LOSS_BCE` (one logit, ``pos_weight`` on the positive class). Returns the
    batch loss as torch's loss function reports it (a mean over the batch).
    """
    L = shapes.shape[0]
    N = rows.shape[0]
    ws, bs = _views(params, shapes)
    h = np.empty((N, shapes[0, 0]), dtype=params.dtype)
    for n in range(N):
        r = rows[n]
        for i in range(h.shape[1]):
            h[n, i] = x[r, i]
    hs = [h]  # the input of each layer (after the previous one's dropout)
    masks = [h]  # per hidden layer, the dropout scales (index 0 unused)
    for k in range(L):
        z = np.dot(hs[k], ws[k])
        z += bs[k]
        mask = np.empty_like(z)
        if k < L - 1:
            _activate(z, acts[k], drops[k], train, key, ctr, mask)
        hs.append(z)
        masks.append(mask)
    d = np.empty_like(hs[L])
    total = _loss_grad(hs[L], y, w, rows, loss, pos_weight, d)
    if not backward:
        return total
    gws, gbs = _views(grads, shapes)
    for k in range(L - 1, -1, -1):
        gws[k][:, :] = np.dot(hs[k].T, d)
        gbs[k][:] = d.sum(axis=0)
        if k == 0:
            break
        d_in = np.dot(d, ws[k].T)
        a, m, code = hs[k], masks[k], acts[k - 1]
        for n in range(N):
            for i in range(d_in.shape[1]):
                mi = m[n, i]
                if mi == 0.0:
                    d_in[n, i] = 0.0
                    continue
                ai = a[n, i] / mi  # the activation before dropout
                if code == 1:
                    d_in[n, i] *= (1.0 - ai * ai) * mi
                elif code == 2:
                    d_in[n, i] = d_in[n, i] * mi if ai > 0.0 else 0.0
                else:
                    d_in[n, i] *= mi
        d = d_in
    return total


@njit(cache=True, error_model="numpy", fastmath=True)
def _adam(params, grads, m, v, t, lr, b1, b2, eps):
    c1 = 1.0 - b1**t
    c2 = math.sqrt(1.0 - b2**t)
    step = lr / c1
    for i in range(params.shape[0]):
        g = grads[i]
        m[i] = b1 * m[i] + (1.0 - b1) * g
        v[i] = b2 * v[i] + (1.0 - b2) * g * g
        params[i] -= step * m[i] / (math.sqrt(v[i]) / c2 + eps)


@njit(cache=True, error_model="numpy")
def epoch(x, y, w, order, batch, params, m, v, t, shapes, acts, drops, loss, pos_weight, lr, b1,
          b2, eps, key, ctr):  # fmt: skip
    """One pass over ``order`` in batches of ``batch``; Adam's step count starts at ``t``.
    Returns the summed batch loss (× batch size), as the torch loop records it."""
    grads = np.zeros_like(params)
    total = 0.0
    for s in range(0, order.shape[0], batch):
        rows = order[s : s + batch]
        total += forward_backward(x, y, w, rows, params, grads, shapes, acts, drops, True, loss,
                                  pos_weight, key, ctr) * rows.shape[0]  # fmt: skip
        t += 1
        _adam(params, grads, m, v, t, lr, b1, b2, eps)
    return total


@njit(cache=True, error_model="numpy")
def loss_of(x, y, params, shapes, acts, loss, pos_weight):
    """The loss over all rows with dropout off (the validation loss of the torch loop)."""
    grads = np.zeros_like(params)
    rows = np.arange(x.shape[0])
    empty = np.zeros(0, dtype=params.dtype)
    drops = np.zeros(shapes.shape[0], dtype=params.dtype)
    ctr = np.zeros(1, dtype=np.uint64)
    return forward_backward(x, y, empty, rows, params, grads, shapes, acts, drops, False, loss,
                            pos_weight, np.uint64(0), ctr, False)  # fmt: skip


def _key(seed: int) -> np.uint64:
    """The dropout stream's key of a training seed."""
    return np.uint64(mix64(np.uint64(seed) ^ np.uint64(0xD1B54A32D192ED03)))


def fit_fused(
    module: nn.Module,
    parts: dict[str, tuple[np.ndarray, np.ndarray]],
    config: Any,
    loss: int,
    pos_weight: float = 1.0,
    weights: np.ndarray | None = None,
    on_epoch: Any = None,
) -> dict[str, Any]:
    """Train ``module`` in place, as :func:`~nasfm.learn.train.fit_torch`'s loop does.

    Args:
        module: a :class:`~nasfm.learn.models.MLP` (its weights are the start, and the result).
        parts: ``"train"`` and ``"val"`` inputs and targets, standardised as the model uses them.
        config: a :class:`~nasfm.learn.train.TrainConfig` (epochs, lr, betas, batch size, seed,
            early stopping, patience, threads).
        loss: :data:`LOSS_MSE` or :data:`LOSS_BCE`.
        pos_weight: the positive class's weight (BCE).
        weights: (N_train,) sample weights of the squared error, or None.
        on_epoch: called as ``on_epoch(epoch, train_loss, val_loss)`` after every epoch.

    Returns:
        ``{"train_loss": [...], "val_loss": [...], "epochs_run", "best_epoch"}``.
    """
    net = FusedNet(module)

    def arrays(part: str) -> tuple[np.ndarray, np.ndarray]:
        X, Y = parts[part]
        Y = np.asarray(Y, dtype=np.float32)
        Y = Y.reshape(len(Y), int(net.shapes[-1, 1])) if Y.ndim == 1 else Y
        return np.ascontiguousarray(X, dtype=np.float32), np.ascontiguousarray(Y)

    x, y = arrays("train")
    x_val, y_val = arrays("val")
    n = x.shape[0]
    w = np.zeros(0, np.float32) if weights is None else np.asarray(weights, np.float32)
    params = net.params.copy()
    m, v = np.zeros_like(params), np.zeros_like(params)
    steps = -(-n // config.batch_size)
    key, ctr = _key(config.seed), np.zeros(1, dtype=np.uint64)
    shuffle = np.random.default_rng(config.seed)
    b1, b2 = config.betas
    history: dict[str, Any] = {"train_loss": [], "val_loss": []}
    best: tuple[float, int, np.ndarray | None] = (float("inf"), -1, None)
    with threadpool_limits(limits=config.threads, user_api="blas"):
        for ep in range(config.epochs):
            order = shuffle.permutation(n).astype(np.int64)
            total = epoch(x, y, w, order, config.batch_size, params, m, v, ep * steps,
                          net.shapes, net.acts, net.drops, loss, pos_weight, config.lr, b1, b2,
                          1e-8, key, ctr)  # fmt: skip
            val = float("nan")
            if x_val.shape[0]:
                val = float(loss_of(x_val, y_val, params, net.shapes, net.acts, loss, pos_weight))
            history["train_loss"].append(total / n)
            history["val_loss"].append(val)
            if on_epoch is not None:
                on_epoch(ep, total / n, val)
            if val < best[0]:
                best = (val, ep, params.copy() if config.early_stopping else None)
            if config.early_stopping and ep - best[1] >= config.patience:
                break
    if config.early_stopping and best[2] is not None:
        params = best[2]
    net.write_back(params)
    module.eval()
    history["epochs_run"] = len(history["train_loss"])
    history["best_epoch"] = best[1]
    return history
