"""The fused numba trainer (``nasfm.learn.fused``) against torch autograd and torch.optim.Adam."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

from nasfm.bench.timed_models import _synthetic_dataset
from nasfm.learn import fused
from nasfm.learn.datasets import Kind, Standardisation
from nasfm.learn.loss import weighted_mse
from nasfm.learn.models import make_model
from nasfm.learn.train import TrainConfig, fit

RNG = np.random.default_rng(11)


def _net(act: type[nn.Module], widths=(6, 9, 7, 2), drop: float = 0.0) -> nn.Sequential:
    torch.manual_seed(3)
    layers: list[nn.Module] = []
    for a, b in zip(widths[:-2], widths[1:-1], strict=True):
        layers += [nn.Linear(a, b), act()] + ([nn.Dropout(drop)] if drop else [])
    layers.append(nn.Linear(widths[-2], widths[-1]))
    return nn.Sequential(*layers)


def _torch_grads(module: nn.Module) -> np.ndarray:
    linears = [m for m in module if isinstance(m, nn.Linear)]
    pairs = [(m.weight.grad.numpy().T.ravel(), m.bias.grad.numpy()) for m in linears]
    return np.concatenate([a for pair in pairs for a in pair])


def _grads(module, x, y, w, loss, pos_weight=1.0):
    net = fused.FusedNet(module)
    g = np.zeros_like(net.params)
    rows = np.arange(x.shape[0])
    ctr = np.zeros(1, dtype=np.uint64)
    value = fused.forward_backward(x, y, w, rows, net.params, g, net.shapes, net.acts, net.drops,
                                   False, loss, pos_weight, np.uint64(1), ctr)  # fmt: skip
    return value, g


@pytest.mark.parametrize("act", [nn.Tanh, nn.ReLU])
@pytest.mark.parametrize("loss", ["mse", "weighted", "bce"])
def test_gradients_equal_torch_autograd(act, loss):
    out = 1 if loss == "bce" else 2
    module = _net(act, widths=(6, 9, 7, out))
    x = RNG.normal(scale=2.0, size=(37, 6)).astype(np.float32)
    if loss == "bce":
        y = (RNG.random((37, 1)) < 0.3).astype(np.float32)
    else:
        y = RNG.normal(size=(37, out)).astype(np.float32)
    w = RNG.uniform(0.5, 3.0, size=37).astype(np.float32) if loss == "weighted" else None
    tx, ty = torch.from_numpy(x), torch.from_numpy(y)
    module.zero_grad()
    if loss == "bce":
        ref = nn.BCEWithLogitsLoss(pos_weight=torch.tensor([2.5]))(module(tx), ty)
        value, g = _grads(module, x, y, np.zeros(0, np.float32), fused.LOSS_BCE, 2.5)
    elif loss == "weighted":
        ref = weighted_mse(module(tx), ty, torch.from_numpy(w))
        value, g = _grads(module, x, y, w, fused.LOSS_MSE)
    else:
        ref = nn.MSELoss()(module(tx), ty)
        value, g = _grads(module, x, y, np.zeros(0, np.float32), fused.LOSS_MSE)
    ref.backward()
    assert value == pytest.approx(ref.item(), rel=1e-5)
    np.testing.assert_allclose(g, _torch_grads(module), rtol=1e-4, atol=1e-6)


def test_epochs_of_adam_follow_torch_optim_adam():
    """Without dropout, several epochs in the same batch order give torch's weights."""
    module = _net(nn.Tanh, widths=(5, 8, 6, 3))
    ref = copy.deepcopy(module)
    x = RNG.normal(size=(300, 5)).astype(np.float32)
    y = np.tanh(x[:, :3] * x[:, 1:4]).astype(np.float32)
    cfg = TrainConfig(epochs=4, batch_size=64, lr=1e-2, seed=5)
    history = fused.fit_fused(module, {"train": (x, y), "val": (x[:50], y[:50])}, cfg,
                              fused.LOSS_MSE)  # fmt: skip
    opt = torch.optim.Adam(ref.parameters(), lr=1e-2, betas=(0.9, 0.999))
    shuffle = np.random.default_rng(5)
    tx, ty = torch.from_numpy(x), torch.from_numpy(y)
    losses = []
    for _ in range(4):
        order = torch.from_numpy(shuffle.permutation(300))
        total = 0.0
        for s in range(0, 300, 64):
            idx = order[s : s + 64]
            opt.zero_grad()
            loss = nn.MSELoss()(ref(tx[idx]), ty[idx])
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        losses.append(total / 300)
    for a, b in zip(module.parameters(), ref.parameters(), strict=True):
        np.testing.assert_allclose(a.detach().numpy(), b.detach().numpy(), atol=2e-5)
    np.testing.assert_allclose(history["train_loss"], losses, rtol=1e-4)
    with torch.no_grad():
        val = nn.MSELoss()(ref(tx[:50]), ty[:50]).item()
    assert history["val_loss"][-1] == pytest.approx(val, rel=1e-4)


def test_dropout_masks_drop_at_the_rate_and_repeat_under_a_seed():
    N, K, p = 4000, 25, 0.3
    z = RNG.normal(size=(N, K)).astype(np.float32)

    def masked(key, start):
        a, mask = z.copy(), np.empty_like(z)
        ctr = np.array([start], dtype=np.uint64)
        fused._activate(a, 0, np.float32(p), True, np.uint64(key), ctr, mask)
        assert ctr[0] == start + N * K  # the counter moves past every draw
        return a, mask

    a, mask = masked(7, 0)
    dropped = mask == 0.0
    assert abs(dropped.mean() - p) < 0.01  # 100,000 draws: 4.5 standard errors
    np.testing.assert_allclose(mask[~dropped], 1.0 / (1.0 - p), rtol=1e-6)
    np.testing.assert_allclose(a, z * mask, rtol=1e-6)
    np.testing.assert_array_equal(masked(7, 0)[1], mask)  # the same key and counter: the same
    assert (masked(8, 0)[1] != mask).mean() > 0.3  # another key: other masks
    assert (masked(7, N * K)[1] != mask).mean() > 0.3  # later draws: other masks
    # neighbours are independent: P(both dropped) ~ p^2
    both = (dropped[:, 1:] & dropped[:, :-1]).mean()
    assert abs(both - p * p) < 0.01


def test_fused_training_learns_like_torch_with_dropout():
    """A policy (dropout 0.1, 0.1) on a smooth synthetic target: both loops reach a low
    validation loss, within 25 % of each other, and the fused one repeats under its seed."""
    ds = _synthetic_dataset(Kind.POLICY, "KL", np.random.default_rng(0))
    X = np.random.default_rng(1).normal(size=(3000, ds.X.shape[1]))
    Y = np.stack([np.tanh(X[:, 0] - X[:, 3]), np.sin(X[:, 1]), X[:, 2] * 0.5], axis=1)
    split = np.where(np.arange(3000) < 2400, 0, 1).astype(np.int8)  # train, val
    data = dataclasses.replace(
        ds, X=X, Y=Y, split=split, source=np.zeros(3000, dtype=np.int32),
        standardisation=Standardisation.fit(X[:2400], Y[:2400]),
    )  # fmt: skip
    results = {}
    for engine in ("fused", "torch"):
        cfg = TrainConfig(epochs=25, seed=2, engine=engine)
        results[engine] = fit("policy", "mlp3", data, cfg).metadata["training"]["history"]
    again = fit("policy", "mlp3", data, TrainConfig(epochs=25, seed=2))
    assert again.metadata["training"]["history"] == results["fused"]
    f, t = results["fused"]["val_loss"][-1], results["torch"]["val_loss"][-1]
    first = results["fused"]["val_loss"][0]
    assert f < 0.5 * first and t < 0.5 * first  # both learn
    assert abs(f - t) < 0.25 * t


def test_the_packing_round_trips_and_refuses_other_layers():
    module = _net(nn.ReLU, drop=0.2)
    net = fused.FusedNet(module)
    assert net.params.size == sum(p.numel() for p in module.parameters())
    np.testing.assert_array_equal(net.drops, np.array([0.2, 0.2, 0.0], np.float32))
    np.testing.assert_array_equal(net.acts, [2, 2, 0])
    other = _net(nn.ReLU, drop=0.2)
    with torch.no_grad():
        for p in other.parameters():
            p.add_(1.0)
    fused.FusedNet(other).write_back(net.params)
    for a, b in zip(module.parameters(), other.parameters(), strict=True):
        np.testing.assert_array_equal(a.detach().numpy(), b.detach().numpy())
    with pytest.raises(TypeError, match="BatchNorm1d"):
        fused.FusedNet(nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4), nn.Linear(4, 1)))
    with pytest.raises(TypeError, match="linear output"):
        fused.FusedNet(nn.Sequential(nn.Linear(3, 4), nn.Tanh()))
    assert make_model(Kind.POLICY, "mlp5", _synthetic_dataset(Kind.POLICY, "KL", RNG)).module


def test_fast_tanh_is_within_its_documented_error():
    x = np.concatenate([np.linspace(-12.0, 12.0, 400_001), [0.0, 1e-30, -1e-30, 50.0, -50.0]])
    out = np.array([fused.fast_tanh(v) for v in x[::7]])
    err = np.abs(out - np.tanh(x[::7]))
    assert err.max() < 2e-8
    assert np.all(np.abs(out) <= 1.0)
    assert fused.fast_tanh(0.0) == 0.0 and fused.fast_tanh(-3.0) == -fused.fast_tanh(3.0)
    assert abs(fused.fast_tanh(np.float32(20.0)) - 1.0) < 2e-8  # float32 input too


def test_the_wide_policy_fits_a_rich_target_the_thesis_size_cannot():
    """On a target with more structure than 761 parameters hold (products and oscillations of
    several features), the wide 3-layer policy reaches a clearly lower validation loss than
    the thesis's 3-layer one in the same epochs: the capacity the DAgger aggregate needs."""
    ds = _synthetic_dataset(Kind.POLICY, "AB", np.random.default_rng(0))
    n, f = 6000, ds.X.shape[1]
    X = np.random.default_rng(3).normal(size=(n, f))
    Y = np.stack([np.sin(2 * X[:, 0]) * X[:, 1], np.tanh(X[:, 2] * X[:, 3] - X[:, 4]),
                  np.cos(X[:, 5] + X[:, 6]) * np.tanh(X[:, 7])], axis=1)  # fmt: skip
    split = np.where(np.arange(n) < 5000, 0, 1).astype(np.int8)  # train, val
    data = dataclasses.replace(
        ds, X=X, Y=Y, split=split, source=np.zeros(n, dtype=np.int32),
        standardisation=Standardisation.fit(X[:5000], Y[:5000]),
    )  # fmt: skip
    val = {}
    for name in ("mlp3", "mlp3-wide"):
        model = fit("policy", name, data, TrainConfig(epochs=100, seed=1))
        val[name] = model.metadata["training"]["history"]["val_loss"][-1]
    assert val["mlp3-wide"] < 0.6 * val["mlp3"], val  # measured: 0.23 vs 0.54
