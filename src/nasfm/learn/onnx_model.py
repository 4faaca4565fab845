"""Exported models (``.onnx``) run without torch or scikit-learn: onnxruntime and numpy only.

:class:`OnnxModel` has the inference interface of :class:`~nasfm.learn.models.Model` and
:class:`~nasfm.learn.fastmlp.FastModel` (``predict``, ``predict_proba``, ``decision``, and
``kind``, ``stage``, ``name``, ``layout``, ``feature_names``, ``metadata``, ``stem``,
``threshold``), so a model set (:class:`~nasfm.learn.modelset.ModelSet`) and the deployed
controller core run from ``.onnx`` files alone. Everything is checked at load, each refusal one
line naming the file and the field. onnxruntime is the ``deploy`` extra: it is imported when an
``.onnx`` file is read, so the rest of the package runs without it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from .modelcheck import FORMAT, FORMAT_VERSION, PROPS, check_onnx_weights

__all__ = ["MAX_ONNX_BYTES", "OnnxModel"]


#: The largest ONNX file read, bytes (ours are a few hundred kB).
MAX_ONNX_BYTES = 64 << 20


def _onnxruntime(path: Path) -> Any:
    """The onnxruntime module, or one line saying which extra gives it."""
    try:
        import onnxruntime  # the deploy extra: only .onnx files need it
    except ImportError:
        raise ValueError(f"{path}: an .onnx model needs onnxruntime: pip install "
                         "'nasfm[deploy]'") from None  # fmt: skip
    return onnxruntime


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class OnnxModel:
    """One exported model (``<kind>-<stage>-<model>.onnx``) run by onnxruntime on the CPU.

    Everything is checked at load (each refusal one line naming the file and the field): the
    file is a readable ONNX model, every weight is finite, the metadata has every property of
    :data:`~nasfm.learn.modelcheck.PROPS` in its format (JSON lists of names, a JSON object,
    a threshold), the graph takes one float64 input ``x`` of ``len(feature_names)`` columns and
    gives float64 outputs of ``len(target_names)`` columns (``logit`` and ``probability`` of
    one for a classifier).

    Args:
        path: the ``.onnx`` file written by :func:`nasfm.deploy.onnx.export_model`.
        threads: intra-op threads of the session (1: the B = 1 call is all overhead anyway).

    Raises:
        ValueError: not a NASFM ONNX file the runtime can run (``"<path>: <field>: <what>"``).
    """

    def __init__(self, path: str | os.PathLike[str], threads: int = 1) -> None:
        self.path = Path(path)
        if self.path.is_file() and self.path.stat().st_size > MAX_ONNX_BYTES:
            raise ValueError(f"{self.path}: larger than {MAX_ONNX_BYTES >> 20} MB: not a model")
        data = self.path.read_bytes()  # OSError: the file and the reason, one line
        ort = _onnxruntime(self.path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3  # errors only: a refusal is our one line, not its warnings
        try:
            self.session = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own types for missing / bad files
            raise ValueError(
                f"{self.path}: cannot be read as an ONNX model ({_first_line(exc)})"
            ) from None
        props = self.session.get_modelmeta().custom_metadata_map
        if props.get("nasfm.format") != FORMAT:
            raise ValueError(f"{self.path}: nasfm.format: not a NASFM model export")
        check_onnx_weights(str(self.path), data)
        self._read_props(props)
        self._check_graph()
        self._output = "probability" if self.is_classifier else "y"
        self._logit = "logit"

    def _prop(self, props: dict[str, str], key: str) -> str:
        if key not in props:
            raise ValueError(f"{self.path}: {key}: missing from the model's metadata")
        return props[key]

    def _json(self, props: dict[str, str], key: str, kind: type) -> Any:
        try:
            value = json.loads(self._prop(props, key))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{self.path}: {key}: not valid JSON ({exc})") from None
        if not isinstance(value, kind):
            raise ValueError(f"{self.path}: {key}: a JSON {kind.__name__} is needed")
        return value

    def _names(self, props: dict[str, str], key: str) -> tuple[str, ...]:
        names = self._json(props, key, list)
        if not names or not all(isinstance(n, str) for n in names):
            raise ValueError(f"{self.path}: {key}: not a list of column names")
        return tuple(names)

    def _read_props(self, props: dict[str, str]) -> None:
        for key in PROPS:
            self._prop(props, key)
        version = props["nasfm.format_version"]
        if version != str(FORMAT_VERSION):
            raise ValueError(f"{self.path}: nasfm.format_version: {version!r} is not supported "
                             f"(this nasfm reads version {FORMAT_VERSION})")  # fmt: skip
        self.metadata: dict[str, Any] = self._json(props, "nasfm.metadata", dict)
        self.kind = props["nasfm.kind"]
        self.stage = props["nasfm.stage"]
        self.name = props["nasfm.model"]
        self.layout = props["nasfm.layout"]
        self.feature_names = self._names(props, "nasfm.feature_names")
        self.target_names = self._names(props, "nasfm.target_names")
        try:
            self.threshold = float(props["nasfm.threshold"])
        except ValueError:
            raise ValueError(f"{self.path}: nasfm.threshold: "
                             f"{props['nasfm.threshold']!r} is not a number") from None  # fmt: skip

    def _check_graph(self) -> None:
        """One float64 input (N, F); float64 outputs (N, O) of the names the kind has."""
        inputs = self.session.get_inputs()
        if [i.name for i in inputs] != ["x"]:
            got = ", ".join(repr(i.name) for i in inputs)
            raise ValueError(f"{self.path}: graph inputs: {got}, not one tensor 'x'")
        outputs = {o.name: o for o in self.session.get_outputs()}
        width = 1 if self.is_classifier else len(self.target_names)
        wanted = [("x", inputs[0], len(self.feature_names), "nasfm.feature_names")]
        for name in ("logit", "probability") if self.is_classifier else ("y",):
            if name not in outputs:
                raise ValueError(f"{self.path}: graph output {name!r}: missing")
            wanted.append((name, outputs[name], width, "nasfm.target_names"))
        for name, node, size, names in wanted:
            if node.type != "tensor(double)":
                raise ValueError(f"{self.path}: graph {name!r}: {node.type}, not float64")
            shape = node.shape
            if len(shape) != 2 or (isinstance(shape[1], int) and shape[1] != size):
                raise ValueError(f"{self.path}: graph {name!r}: shape {shape}, but {names} "
                                 f"gives {size} columns")  # fmt: skip

    @property
    def is_classifier(self) -> bool:
        return self.kind == "collision"

    @property
    def stem(self) -> str:
        """``<kind>-<stage>-<model>``."""
        return f"{self.kind}-{self.stage}-{self.name}"

    def __repr__(self) -> str:
        return f"OnnxModel({self.stem})"

    def _inputs(self, X: np.ndarray) -> np.ndarray:
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim == 1:
            X = X[None, :]
        F = len(self.feature_names)
        if X.ndim != 2 or X.shape[1] != F:
            raise ValueError(
                f"{self.path}: expects layout {self.layout!r} ({F} features), "
                f"given data of shape {tuple(X.shape)}"
            )
        return X

    def decision(self, X: np.ndarray) -> np.ndarray:
        """Regressors: (N, O) outputs in the targets' units; classifiers: (N,) logits."""
        name = self._logit if self.is_classifier else "y"
        out = self.session.run([name], {"x": self._inputs(X)})[0]
        return out[:, 0] if self.is_classifier else out

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Raw inputs (N, F) -> raw outputs (N, O); a classifier returns (N,) int labels."""
        if self.is_classifier:
            return (self.predict_proba(X) > self.threshold).astype(np.int64)
        return self.session.run(["y"], {"x": self._inputs(X)})[0]

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Classifiers: (N,) probability of class 1."""
        if not self.is_classifier:
            raise TypeError(f"{self.stem} is a regressor: use predict()")
        return self.session.run(["probability"], {"x": self._inputs(X)})[0][:, 0]
