"""Export the learned models to ONNX: ``nasfm export onnx MODEL_DIR --out DIR``.

Each model file ``<kind>-<stage>-<model>.npz`` becomes ``<kind>-<stage>-<model>.onnx``: the dense
layers of :class:`~nasfm.learn.fastmlp.FastMLP` with the input standardisation folded into the
first layer and the output de-standardisation into the last one, in float64, so a call is only
``MatMul -> Add -> activation`` per layer and its outputs equal the numpy path
(:class:`~nasfm.learn.fastmlp.FastModel`) to rounding.

Graph interface (opset 17):

- input ``x``: (N, F) float64, raw features in the order of ``nasfm.feature_names``;
- regressors (policy, predictor): output ``y`` (N, O) float64 in the targets' units
  (policy: m/s², world frame; predictor: m);
- classifiers (collision): outputs ``logit`` (N, 1) and ``probability`` (N, 1) float64.

Metadata (``metadata_props``, UTF-8 strings): ``nasfm.format`` (``"nasfm.onnx"``),
``nasfm.format_version`` (``"1"``), ``nasfm.kind``, ``nasfm.stage``, ``nasfm.model``,
``nasfm.layout``, ``nasfm.feature_names`` and ``nasfm.target_names`` (JSON lists),
``nasfm.threshold``, and ``nasfm.metadata`` (the model file's whole JSON metadata: dataset window
and horizon of a predictor, training, metrics). :class:`~nasfm.learn.onnx_model.OnnxModel` reads
them back.

This module imports the training stack (torch) to read the model files; running the exported
files needs only onnxruntime (:class:`~nasfm.learn.modelset.ModelSet` with ``fmt="onnx"``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from ..io_utils import atomic_path, safe_child
from ..learn.fastmlp import FastMLP, FastModel
from ..learn.modelcheck import FORMAT, FORMAT_VERSION, check_model
from ..learn.models import Model, ModelName, load_model

__all__ = ["FORMAT", "FORMAT_VERSION", "OPSET", "export_folder", "export_model", "model_graph"]

OPSET = 17

#: ONNX operator of each :data:`~nasfm.learn.fastmlp.ACTIVATIONS` key (None: no node).
_OPS = {"linear": None, "tanh": "Tanh", "relu": "Relu", "sigmoid": "Sigmoid"}


#: The logit of a naive collision detector (probability 0): the most negative finite number, so
#: every weight of an exported file is finite (the runtime refuses any other).
NEVER = -np.finfo(np.float64).max


def _network(model: Model) -> FastMLP:
    """The folded float64 layers of ``model``; a naive model is one zero (or :data:`NEVER`)
    layer."""
    net = FastModel(model).net
    if net is not None:
        return net
    F, O = len(model.feature_names), len(model.target_names)
    bias = np.full(O, NEVER) if model.is_classifier else np.zeros(O)
    return FastMLP((np.zeros((F, O)),), (bias,), ("linear",))


def model_graph(model: Model) -> onnx.ModelProto:
    """The ONNX model of a loaded model (see the module docstring for its interface)."""
    net = _network(model)
    nodes, inits = [], []
    h = "x"
    for k, (w, b, act) in enumerate(zip(net.weights, net.biases, net.activations, strict=True)):
        inits += [numpy_helper.from_array(w, f"W{k}"), numpy_helper.from_array(b, f"b{k}")]
        nodes += [
            helper.make_node("MatMul", [h, f"W{k}"], [f"m{k}"]),
            helper.make_node("Add", [f"m{k}", f"b{k}"], [f"z{k}"]),
        ]
        h = f"z{k}"
        if _OPS[act] is not None:
            nodes.append(helper.make_node(_OPS[act], [h], [f"h{k}"]))
            h = f"h{k}"
    F, O = len(model.feature_names), len(model.target_names)
    f64 = TensorProto.DOUBLE
    if model.is_classifier:
        nodes += [
            helper.make_node("Identity", [h], ["logit"]),
            helper.make_node("Sigmoid", [h], ["probability"]),
        ]
        outputs = [
            helper.make_tensor_value_info("logit", f64, ["N", 1]),
            helper.make_tensor_value_info("probability", f64, ["N", 1]),
        ]
    else:
        nodes.append(helper.make_node("Identity", [h], ["y"]))
        outputs = [helper.make_tensor_value_info("y", f64, ["N", O])]
    graph = helper.make_graph(
        nodes, model.stem, [helper.make_tensor_value_info("x", f64, ["N", F])], outputs, inits
    )
    proto = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="nasfm"
    )
    proto.ir_version = min(proto.ir_version, 9)  # readable by older onnxruntime builds
    props = {
        "nasfm.format": FORMAT,
        "nasfm.format_version": str(FORMAT_VERSION),
        "nasfm.kind": model.kind,
        "nasfm.stage": model.stage,
        "nasfm.model": model.name,
        "nasfm.layout": model.layout,
        "nasfm.feature_names": json.dumps(list(model.feature_names)),
        "nasfm.target_names": json.dumps(list(model.target_names)),
        "nasfm.threshold": repr(model.threshold),
        "nasfm.metadata": json.dumps(model.metadata, default=str),
    }
    helper.set_model_props(proto, props)
    onnx.checker.check_model(proto)
    return proto


def _stem(model: Model) -> str:
    """The file's stem: the model file's (``policy-KL-mlp3-dagger``: a variant keeps its
    name), else ``<kind>-<stage>-<model>``."""
    return Path(model.path).name.removesuffix(".npz") if model.path else model.stem


def _target(model: Model, out_dir: str | os.PathLike[str]) -> Path:
    """``<out_dir>/<stem>.onnx``, refused unless it lies directly inside ``out_dir`` (a stem
    read from a hand-made file's metadata never writes elsewhere)."""
    return safe_child(out_dir, _stem(model), f"{model.path or model.stem}: model name", ".onnx")


def _write(proto: onnx.ModelProto, path: Path) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(proto.SerializeToString())
    return path


def export_model(model: Model, out_dir: str | os.PathLike[str]) -> Path:
    """Write ``<out_dir>/<stem>.onnx`` atomically (stem: :func:`_stem`); returns its path.

    Raises:
        ModelRefused: a model the deployed controller could not run (one line).
    """
    check_model(FastModel(model), model.kind)
    return _write(model_graph(model), _target(model, out_dir))


def export_folder(
    model_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str], skip_naive: bool = False
) -> list[Path]:
    """Export every ``<kind>-<stage>-<model>.npz`` of ``model_dir``; returns the files written.

    All or nothing: every model file is read, checked (:func:`~nasfm.learn.modelcheck.
    check_model`: what the deployed controller could not run is refused) and turned into its
    graph before the first file is written; a file that cannot be written removes those this
    call wrote before it.

    Raises:
        ValueError: ``model_dir`` is not a folder or holds no model file (one line).
        ModelFileError: a model file cannot be read (``"<path>: <what>"``); nothing written.
        ModelRefused: a model the controller could not run (``"<path>: <field>: <why>"``);
            nothing written.
    """
    folder = Path(model_dir)
    if not folder.is_dir():
        raise ValueError(f"{folder}: no such model folder")
    files = sorted(p for p in folder.glob("*.npz") if p.name.split("-")[0] in _KINDS)
    if not files:
        raise ValueError(f"{folder}: no model files (<kind>-<stage>-<model>.npz)")
    graphs = []
    for path in files:
        model = load_model(path)
        if skip_naive and model.name == ModelName.NAIVE:
            continue
        check_model(FastModel(model), model.kind)
        graphs.append((model_graph(model), _target(model, out_dir)))
    written: list[Path] = []
    try:
        for proto, path in graphs:
            written.append(_write(proto, path))
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise
    return written


_KINDS = ("policy", "predictor", "collision")
