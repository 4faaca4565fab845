"""The numpy inference path (``nasfm.learn.fastmlp``) against torch, and the models benchmark."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from torch import nn

from nasfm.bench.models import bench_models
from nasfm.bench.throughput import batched_throughput
from nasfm.bench.timed_models import _synthetic_dataset, controller_models, synthetic_models
from nasfm.control.nasfm import NASFMController
from nasfm.learn.datasets import Kind
from nasfm.learn.fastmlp import SMALL_BATCH, FastMLP, FastModel
from nasfm.learn.models import LayoutMismatchError, make_model, save_model
from nasfm.perception.collision import CollisionDetector
from nasfm.perception.predictor import LearnedPathPredictor, PathModel
from nasfm.sim.engine import step
from nasfm.sim.state import from_specs
from nasfm.world.generate import generate

RNG = np.random.default_rng(7)


def _torch64(module: nn.Module, X: np.ndarray) -> np.ndarray:
    """The reference: the same module in float64, eval mode (dropout off)."""
    ref = copy.deepcopy(module).double().eval()
    with torch.no_grad():
        return ref(torch.from_numpy(X)).numpy()


def _reference(model, X: np.ndarray) -> np.ndarray:
    """A model's ``decision`` computed with its module in float64."""
    std = model.standardisation
    out = _torch64(model.module, std.x(X))
    return out[:, 0] if model.is_classifier else std.y_inverse(out)


@pytest.mark.parametrize(
    "layers",
    [
        [nn.Linear(10, 16), nn.Tanh(), nn.Linear(16, 23), nn.Tanh(), nn.Linear(23, 1)],
        [nn.Linear(6, 30), nn.ReLU(), nn.Dropout(0.3), nn.Linear(30, 15), nn.ReLU(),
         nn.Linear(15, 1), nn.Sigmoid()],
        [nn.Linear(4, 5, bias=False), nn.Identity(), nn.Sigmoid(), nn.Linear(5, 2)],
    ],
)  # fmt: skip
def test_fastmlp_matches_torch_float64(layers):
    torch.manual_seed(0)
    module = nn.Sequential(*layers)
    module.train()  # dropout would be active in torch; the export is inference, always off
    X = RNG.normal(scale=3.0, size=(257, layers[0].in_features))
    net = FastMLP.from_module(module)
    if all(m.bias is not None for m in layers if isinstance(m, nn.Linear)):
        assert net.parameter_count() == sum(p.numel() for p in module.parameters())
    np.testing.assert_allclose(net(X), _torch64(module, X), rtol=0, atol=1e-10)
    np.testing.assert_allclose(net(X[0]), _torch64(module, X[:1]), rtol=0, atol=1e-10)
    # a few rows run in the fused kernel, more in numpy's matmul: both agree with torch, on
    # either side of the switch, in float64 and in float32
    net32 = net.astype(np.float32)
    for n in (1, 2, SMALL_BATCH, SMALL_BATCH + 1):
        ref = _torch64(module, X[:n])
        np.testing.assert_allclose(net(X[:n]), ref, rtol=0, atol=1e-10)
        out32 = net32(X[:n])
        assert out32.dtype == np.float32
        np.testing.assert_allclose(out32, ref, rtol=1e-4, atol=1e-4)


def test_fused_kernel_equals_the_numpy_layers():
    """The small-batch kernel gives the numpy path's values, row for row, for every activation
    (sigmoid far out in both tails, where the naive formula over- or underflows)."""
    for acts in (("tanh", "relu", "linear"), ("relu", "sigmoid", "sigmoid"), ("linear",) * 3):
        sizes = (7, 11, 5, 3)
        weights = tuple(RNG.normal(size=(a, b)) for a, b in zip(sizes, sizes[1:], strict=False))
        biases = tuple(RNG.normal(size=b) for b in sizes[1:])
        net = FastMLP(weights, biases, acts)
        X = RNG.normal(scale=40.0, size=(SMALL_BATCH, sizes[0]))
        h = X
        for w, b, a in zip(weights, biases, acts, strict=True):
            z = h @ w + b
            h = {"tanh": np.tanh, "relu": lambda v: np.maximum(v, 0.0), "linear": lambda v: v,
                 "sigmoid": lambda v: 0.5 * (1.0 + np.tanh(0.5 * v))}[a](z)  # fmt: skip
        np.testing.assert_allclose(net(X), h, rtol=1e-12, atol=1e-12)


def test_fastmlp_refuses_what_it_cannot_export():
    with pytest.raises(TypeError, match="BatchNorm1d"):
        FastMLP.from_module(nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4)))
    with pytest.raises(TypeError, match="does not follow a dense layer"):
        FastMLP.from_module(nn.Sequential(nn.Tanh(), nn.Linear(3, 4)))
    with pytest.raises(ValueError, match="do not match"):
        FastMLP((np.zeros((3, 4)),), (np.zeros(3),), ("linear",))


@pytest.mark.parametrize(
    ("kind", "stage", "name"),
    [
        (Kind.POLICY, "KL", "mlp5"),
        (Kind.POLICY, "AB", "mlp3"),
        (Kind.POLICY, "KL", "mlp3-wide"),
        (Kind.PREDICTOR, "paths", "mlp5"),
        (Kind.COLLISION, "collision", "mlp2"),
        (Kind.COLLISION, "collision", "mlp3"),
    ],
)
def test_fast_model_matches_torch(kind, stage, name):
    ds = _synthetic_dataset(kind, stage, np.random.default_rng(1))
    model = make_model(kind, name, ds, seed=3)
    fast = FastModel(model)
    std = ds.standardisation
    X = std.x_mean + 2.0 * std.x_std * RNG.normal(size=(300, len(ds.feature_names)))
    # float64: standardisation folded into the layers, equal to torch in float64 to rounding.
    np.testing.assert_allclose(fast.decision(X), _reference(model, X), rtol=0, atol=1e-10)
    # Model.predict runs torch in float32: equal to float32 rounding.
    if model.is_classifier:
        np.testing.assert_allclose(fast.predict_proba(X), model.predict_proba(X), atol=1e-5)
        assert fast.predict(X).dtype == np.int64
    else:
        np.testing.assert_allclose(fast.predict(X), model.predict(X), atol=1e-5)
    fast32 = FastModel(model, np.float32)
    assert fast32.decision(X).dtype == np.float32
    np.testing.assert_allclose(fast32.decision(X), fast.decision(X), atol=1e-4)
    # Everything else passes through to the model.
    assert fast.stem == model.stem and fast.layout == model.layout
    assert fast.metadata is model.metadata


def test_fast_model_linear_and_naive_and_layout():
    ds = _synthetic_dataset(Kind.POLICY, "AB", np.random.default_rng(2))
    linear = make_model(Kind.POLICY, "linear", ds)
    linear.weights = {"coef": RNG.normal(size=(3, 13)), "intercept": RNG.normal(size=3)}
    X = RNG.normal(size=(50, 13))
    np.testing.assert_allclose(FastModel(linear).predict(X), linear.predict(X), atol=1e-12)
    naive = make_model(Kind.POLICY, "naive", ds)
    assert np.array_equal(FastModel(naive).predict(X), np.zeros((50, 3)))
    col = make_model(Kind.COLLISION, "naive", _synthetic_dataset(Kind.COLLISION, "c", RNG))
    assert np.array_equal(FastModel(col).predict_proba(np.zeros((4, 6))), np.zeros(4))
    with pytest.raises(LayoutMismatchError, match="13 features"):
        FastModel(linear).predict(np.zeros((2, 15)))
    with pytest.raises(TypeError, match="regressor"):
        FastModel(linear).predict_proba(X)


def test_fast_controller_flies_like_the_torch_one():
    """The same closed-loop commands (to float32 rounding) with every model in numpy."""
    models = synthetic_models("KL", seed=0)

    def controller(wrap):
        return NASFMController(
            wrap(models.policy),
            LearnedPathPredictor(PathModel(wrap(models.predictor))),
            CollisionDetector(wrap(models.collision)),
        )

    slow, fast = controller(lambda m: m), controller(FastModel)
    world = from_specs([generate("L", 0, 0)])
    slow.reset(world)
    fast.reset(world)
    for _ in range(40):  # past the predictor's 10-frame history
        a_slow, a_fast = slow.act(world), fast.act(world)
        np.testing.assert_allclose(a_fast, a_slow, atol=1e-4)
        world = step(world, a_fast)


def test_bench_models_reports_positive_figures():
    r = bench_models(calls=15, batch=256, repeat=1)
    for key in ("controller_step_us", "controller_step_us_torch", "batched_samples_per_s",
                "batched_samples_per_s_numpy"):  # fmt: skip
        assert r[key] > 0, key
    assert r["models"]["parameters"] == {"policy": 1529, "predictor": 1339, "collision": 241}
    paths = batched_throughput(synthetic_models().policy, batch=64, repeat=1)
    assert set(paths) == {"torch_module", "model_predict", "numpy32", "numpy64"}


def test_the_timed_models_are_named_by_their_files(tmp_path):
    # A DAgger policy is saved under its own name (policy-KL-mlp3-wide-dagger.npz) while the
    # model names its network (mlp3-wide): the benchmark names what it timed by the file.
    rng = np.random.default_rng(2)
    ds = _synthetic_dataset(Kind.POLICY, "KL", rng)
    save_model(make_model(Kind.POLICY, "mlp5", ds, seed=1), tmp_path / "policy-KL-mlp5.npz")
    assert controller_models(tmp_path).describe()["policy"] == "policy-KL-mlp5"
    wide = make_model(Kind.POLICY, "mlp3-wide", ds, seed=1)
    save_model(wide, tmp_path / "policy-KL-mlp3-wide-dagger.npz")
    picked = controller_models(tmp_path)
    described = picked.describe()
    assert described["policy"] == "policy-KL-mlp3-wide-dagger"  # preferred over mlp5
    assert described["parameters"]["policy"] == wide.parameter_count() == 5379
    assert described["predictor"] is None and described["collision"] is None
    with pytest.raises(FileNotFoundError, match="no such model folder"):
        controller_models(tmp_path / "absent")
