"""What a deployed model must be, checked once at load, for ``.onnx`` and ``.npz`` files alike.

:func:`check_model` refuses, in one line ``"<file>: <field>: <reason>"``, a model the
controller core could not run on every frame: the wrong kind; a policy whose layout is not its
stage's or whose inputs are not that layout's columns; a path predictor whose window (metadata
``dataset.window``) is not its input size or whose horizon is not a positive frame count; a
collision detector that does not take ``(F_o, v_R)`` or whose threshold is not a probability;
an output count other than the controller reads (policy: one value per axis; predictor and
detector: one); and a model that, run on a few probe inputs, gives outputs of the wrong shape
or not finite (NaN weights, a hand-edited graph).

:func:`onnx_weights` reads the weights (initializers) of an ONNX file with a few lines of
protobuf wire format, so :class:`~nasfm.learn.onnx_model.OnnxModel` refuses NaN or infinite
weights without the ``onnx`` package (a deployment install has onnxruntime only). The format's
names (:data:`FORMAT`, :data:`FORMAT_VERSION`, :data:`PROPS`) live here, read by the exporter
(:mod:`nasfm.deploy.onnx`) and the reader (:mod:`nasfm.learn.onnx_model`) alike.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from ..perception.features import LAYOUTS
from ..stages import STAGES, ModelKind, policy_stage

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "PROPS",
    "ModelRefused",
    "check_model",
    "check_onnx_weights",
    "onnx_weights",
]

FORMAT = "nasfm.onnx"
FORMAT_VERSION = 1
#: The metadata properties of an exported file (see :mod:`nasfm.deploy.onnx`).
PROPS = tuple(
    f"nasfm.{name}"
    for name in ("format", "format_version", "kind", "stage", "model", "layout",
                 "feature_names", "target_names", "threshold", "metadata")
)  # fmt: skip
#: Outputs per row the controller reads: a policy's acceleration has one value per axis of the
#: world, the predictor one displacement per axis row, the detector one logit.
OUTPUTS = {ModelKind.POLICY: 3, ModelKind.PREDICTOR: 1, ModelKind.COLLISION: 1}
#: The collision detector's inputs: ``F_o`` (3) and the drone's velocity ``v_R`` (3).
COLLISION_INPUTS = 6


class ModelRefused(ValueError):
    """A model file the controller cannot run (``"<file>: <field>: <reason>"``, one line)."""


def _where(model: Any) -> str:
    return str(getattr(model, "path", None) or getattr(model, "stem", "model"))


def _field(model: Any, name: str) -> str:
    """The field's name as the file spells it (``nasfm.layout`` in ONNX metadata)."""
    path = getattr(model, "path", None)
    return f"nasfm.{name}" if str(path or "").endswith(".onnx") else name


def _refuse(model: Any, name: str, reason: str) -> ModelRefused:
    return ModelRefused(f"{_where(model)}: {_field(model, name)}: {reason}")


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _check_inputs(model: Any, kind: ModelKind) -> None:
    names = tuple(model.feature_names)
    layout = model.layout
    if kind is ModelKind.POLICY:
        try:
            stage = policy_stage(model.stage)
        except ValueError as exc:
            raise _refuse(model, "stage", str(exc)) from None
        if layout != stage.layout:
            raise _refuse(
                model,
                "layout",
                f"{layout!r}, but stage {stage.name} policies take {stage.layout!r}",
            )
        if names != LAYOUTS[layout]:
            raise _refuse(
                model,
                "feature_names",
                f"{len(names)} columns, not the {len(LAYOUTS[layout])} of layout {layout!r}",
            )
    elif kind is ModelKind.PREDICTOR:
        want = STAGES["paths"].layout
        if layout != want:
            raise _refuse(model, "layout", f"{layout!r}, a path predictor takes {want!r}")
        dataset = model.metadata.get("dataset", {}) if isinstance(model.metadata, dict) else {}
        if not isinstance(dataset, dict):
            raise _refuse(model, "metadata", "dataset is not a JSON object")
        window = dataset.get("window", len(names))
        if not _positive_int(window) or window != len(names):
            raise _refuse(
                model,
                "metadata",
                f"dataset.window {window!r} is not the model's {len(names)} inputs",
            )
        horizon = dataset.get("horizon_frames", 1)
        if not _positive_int(horizon):
            raise _refuse(
                model,
                "metadata",
                f"dataset.horizon_frames {horizon!r} is not a positive number of frames",
            )
        dt = dataset.get("dt", 1.0)
        if not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
            raise _refuse(model, "metadata", f"dataset.dt {dt!r} is not a time step in s")
    else:
        want = STAGES["collision"].layout
        if layout != want or len(names) != COLLISION_INPUTS:
            raise _refuse(
                model,
                "layout",
                f"{layout!r} with {len(names)} inputs, a collision "
                f"detector takes {want!r} ({COLLISION_INPUTS})",
            )
        threshold = model.threshold
        if not (math.isfinite(threshold) and 0.0 < threshold < 1.0):
            raise _refuse(model, "threshold", f"{threshold!r} is not a probability in (0, 1)")


def _probe(model: Any, kind: ModelKind) -> None:
    """Run the model on four fixed inputs: the outputs must have the shape and be finite."""
    F = len(model.feature_names)
    X = np.stack([np.zeros(F), np.ones(F), -np.ones(F), np.linspace(-1.0, 1.0, F)])
    try:
        if kind is ModelKind.COLLISION:
            out = np.asarray(model.predict_proba(X), dtype=np.float64)
            want: tuple[int, ...] = (4,)
        else:
            out = np.asarray(model.predict(X), dtype=np.float64)
            want = (4, OUTPUTS[kind])
    except Exception as exc:  # any backend's failure on a well-formed input refuses the model
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelRefused(f"{_where(model)}: cannot be run ({first})") from None
    if out.shape != want:
        got = "x".join(str(n) for n in out.shape[1:]) or "1"
        raise ModelRefused(
            f"{_where(model)}: outputs: {got} values per input, a {kind} "
            f"gives {want[1] if len(want) > 1 else 1}"
        )
    bad = ~np.isfinite(out)
    if kind is ModelKind.COLLISION:
        bad |= (out < 0.0) | (out > 1.0)
    rows = int(bad.reshape(4, -1).any(axis=1).sum())
    if rows:
        raise ModelRefused(
            f"{_where(model)}: outputs: not finite on {rows} of 4 probe inputs "
            "(NaN or infinite weights?)"
        )


def check_model(model: Any, kind: str) -> None:
    """Refuse ``model`` unless the controller can run it as ``kind`` (see the module docstring).

    Args:
        model: a loaded model (:class:`~nasfm.learn.onnx_model.OnnxModel`,
            :class:`~nasfm.learn.fastmlp.FastModel`, or anything with their interface).
        kind: ``policy``, ``predictor`` or ``collision``.

    Raises:
        ModelRefused: ``"<file>: <field>: <reason>"``.
    """
    kind = ModelKind(kind)
    if model.kind != kind:
        raise _refuse(model, "kind", f"a {model.kind} model, not a {kind}")
    _check_inputs(model, kind)
    outputs = len(model.target_names)
    if outputs != OUTPUTS[kind]:
        raise _refuse(model, "target_names", f"{outputs} outputs, a {kind} gives {OUTPUTS[kind]}")
    _probe(model, kind)


# ----------------------------------------------------------------------------- ONNX weights


def _varint(buf: memoryview, i: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        if i >= len(buf) or shift > 63:
            raise ValueError("truncated varint")
        byte = buf[i]
        i += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, i
        shift += 7


def _fields(buf: memoryview) -> Iterator[tuple[int, int, Any]]:
    """(field number, wire type, value) of one protobuf message."""
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire in (1, 5):
            size = 8 if wire == 1 else 4
            value, i = buf[i : i + size], i + size
        elif wire == 2:
            size, i = _varint(buf, i)
            value, i = buf[i : i + size], i + size
        else:
            raise ValueError(f"wire type {wire}")
        if i > len(buf):
            raise ValueError("truncated message")
        yield field, wire, value


#: ONNX TensorProto data types of floating point: numpy dtype.
_FLOATS = {1: "<f4", 10: "<f2", 11: "<f8"}
# ModelProto.graph = 7, GraphProto.initializer = 5; TensorProto: data_type = 2,
# float_data = 4, name = 8, raw_data = 9, double_data = 10.
_GRAPH, _INITIALIZER, _TYPE, _FLOAT_DATA, _NAME, _RAW, _DOUBLE_DATA = 7, 5, 2, 4, 8, 9, 10


def _tensor(buf: memoryview) -> tuple[str, np.ndarray | None]:
    name, dtype, chunks = "", None, []
    for field, wire, value in _fields(buf):
        if field == _NAME and wire == 2:
            name = bytes(value).decode("utf-8", "replace")
        elif field == _TYPE and wire == 0:
            dtype = _FLOATS.get(value)
        elif field in (_RAW, _FLOAT_DATA, _DOUBLE_DATA) and wire in (1, 2, 5):
            chunks.append((field, bytes(value)))
    if dtype is None:
        return name, None  # an integer or string tensor: always finite
    parts = []
    for field, data in chunks:
        code = dtype if field == _RAW else ("<f4" if field == _FLOAT_DATA else "<f8")
        parts.append(np.frombuffer(data[: len(data) - len(data) % np.dtype(code).itemsize], code))
    return name, np.concatenate(parts) if parts else np.zeros(0)


def onnx_weights(data: bytes) -> Iterator[tuple[str, np.ndarray]]:
    """(name, values) of every floating-point initializer of a serialised ONNX model.

    Raises:
        ValueError: not a readable protobuf message.
    """
    buf = memoryview(data)
    for field, wire, graph in _fields(buf):
        if field != _GRAPH or wire != 2:
            continue
        for gfield, gwire, tensor in _fields(graph):
            if gfield == _INITIALIZER and gwire == 2:
                name, values = _tensor(tensor)
                if values is not None:
                    yield name, values


def check_onnx_weights(where: str, data: bytes) -> None:
    """Refuse an ONNX model with a NaN or infinite weight (``"<file>: weights <name>: ..."``)."""
    try:
        weights = list(onnx_weights(data))
    except ValueError as exc:
        raise ModelRefused(f"{where}: cannot be read as an ONNX model ({exc})") from None
    for name, values in weights:
        bad = int((~np.isfinite(values.astype(np.float64))).sum())
        if bad:
            raise ModelRefused(
                f"{where}: weights {name!r}: {bad} of {values.size} values are not finite"
            )
