"""Model sets: a folder of trained models, checked against each other, and the learned controller.

A model folder holds files named ``<kind>-<stage>-<model>`` (:func:`~nasfm.learn.models.
model_filename`), ``.npz`` (training's own files) or ``.onnx`` (exported, :mod:`nasfm.deploy.
onnx`): policies (``policy-KL-mlp3``), the path predictor (``predictor-paths-mlp5``) and the
collision detector (``collision-collision-mlp2``). This module is the one reader of such a
folder, for learning, deployment and the report alike:

- :func:`read_model` reads one file of either format and checks it
  (:func:`~nasfm.learn.modelcheck.check_model`: a model the controller could not run on every
  frame is refused at load, in one line naming the file, the field and the reason);
- :class:`ModelSet` loads one policy with its predictor and detector, checks each file's kind,
  stage and input layout against the place it is used in, and builds the learned controller
  (:class:`~nasfm.control.nasfm.NASFMController`) from the objects;
- :func:`models_of` reads every model of one kind and stage, in the thesis's order (the
  report's learning figures).

Inference runs in numpy for ``.npz`` files (:class:`~nasfm.learn.fastmlp.FastModel`, 4x
faster per frame than torch) and in onnxruntime for ``.onnx`` files
(:class:`~nasfm.learn.onnx_model.OnnxModel`). torch is imported only when an ``.npz`` file is
read, onnxruntime only when an ``.onnx`` file is: a deployment install with onnxruntime alone
loads exported folders.

Checked models are kept per process (:func:`read_model`, keyed by the file's path, size and
modification time and the checks asked for): a study stage that builds many controllers from
one folder reads each file once, and a file written again is read again.

:class:`~nasfm.learn.learned.LearnedSpec` names such a controller as plain data, without
loading anything.
"""

from __future__ import annotations

import logging
import os
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..control.nasfm import NASFMController
from ..control.safety import SafetyFilter
from ..perception.collision import CollisionDetector
from ..perception.predictor import LearnedPathPredictor, PathModel
from ..sim.rollout import Controller
from ..stages import STAGES, ModelKind, find_model_file, model_filename
from .modelcheck import check_model
from .onnx_model import OnnxModel
from .options import CONSTANT_VELOCITY, OFF, ModelSetError

__all__ = [
    "FORMATS",
    "READ_CACHE_SIZE",
    "ModelSet",
    "ModelSetError",
    "find_model",
    "clear_read_cache",
    "load_collision_detector",
    "load_path_predictor",
    "models_of",
    "read_model",
]

log = logging.getLogger(__name__)

#: The model file formats a folder may hold: training's ``.npz`` and the exported ``.onnx``.
FORMATS = ("npz", "onnx")

#: Checked numpy / onnxruntime models of this process, most recently used last (read_model).
_READ_CACHE: OrderedDict[tuple[Any, ...], Any] = OrderedDict()
#: At most this many models are kept (a run reads a few dozen files).
READ_CACHE_SIZE = 256


def find_model(
    folder: Path, kind: str, name: str | None = None, stage: str | None = None, fmt: str = "npz"
) -> Path | None:
    """The model file of ``kind`` in ``folder``, of format ``fmt`` (``npz`` or ``onnx``)
    (:func:`~nasfm.stages.find_model_file`; ``stage``: the hint among several).

    Raises:
        ModelSetError: the named file is missing (listing those of the kind), or several
            models of the kind fit and none is preferred.
    """
    try:
        return find_model_file(folder, kind, f".{_format(fmt)}", name, stage)
    except ValueError as exc:
        raise ModelSetError(str(exc)) from None


def _format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise ModelSetError(f"model format {fmt!r}: use one of {', '.join(FORMATS)}")
    return fmt


def _read_npz(path: Path, kind: str, layout: str | None, stage: str | None, numpy: bool) -> Any:
    # The training stack (torch) is imported only for .npz files: a deployment install that
    # runs .onnx files never needs it.
    from .fastmlp import FastModel
    from .models import load_model

    model = load_model(path, kind=kind, layout=layout, stage=stage)  # names the misfit
    return FastModel(model) if numpy else model


def read_model(
    path: str | os.PathLike[str],
    kind: str,
    layout: str | None = None,
    stage: str | None = None,
    numpy: bool = True,
) -> Any:
    """One model file, ``.npz`` or ``.onnx``, refused (one line) unless the controller can run
    it as a ``kind`` model (:func:`~nasfm.learn.modelcheck.check_model`).

    Args:
        path: the file.
        kind: ``policy``, ``predictor`` or ``collision``.
        layout: if given, the input layout the model must take.
        stage: if given, the stage the model must have been trained on.
        numpy: an ``.npz`` file runs in numpy (:class:`~nasfm.learn.fastmlp.FastModel`);
            False: the torch model itself (training and the datasets use it; not checked),
            read afresh each time.

    A checked model is kept for this process and returned again, the same object, while
    the file keeps its path, size and modification time (:func:`clear_read_cache`).

    Raises:
        ValueError: the file is not a model of that kind, layout or stage, or one the
            controller could not run (``"<file>: <field>: <reason>"``).
    """
    path = Path(path)
    if path.suffix == ".onnx" and not numpy:
        return _read_onnx(path, kind, layout, stage)
    if not numpy:  # a torch model may be trained further: always a fresh one
        return _read_npz(path, kind, layout, stage, numpy)
    key = _cache_key(path, kind, layout, stage)
    if key is not None and key in _READ_CACHE:
        _READ_CACHE.move_to_end(key)
        return _READ_CACHE[key]
    if path.suffix != ".onnx":
        model = _read_npz(path, kind, layout, stage, numpy)
        check_model(model, kind)
    else:
        model = _read_onnx(path, kind, layout, stage)
    if key is not None:  # only a model that passed every check is kept
        _READ_CACHE[key] = model
        while len(_READ_CACHE) > READ_CACHE_SIZE:
            _READ_CACHE.popitem(last=False)
    return model


def _cache_key(path: Path, kind: str, layout: str | None, stage: str | None) -> tuple | None:
    """The read cache's key of a file: its resolved path, size and modification time, and the
    checks asked for; None when the file cannot be looked at (the read then says why)."""
    try:
        st = path.stat()
        resolved = path.resolve()
    except OSError:
        return None
    return (str(resolved), st.st_size, st.st_mtime_ns, str(kind), layout, stage)


def clear_read_cache() -> None:
    """Forget every model :func:`read_model` kept (the next read of each file reads it)."""
    _READ_CACHE.clear()


def _read_onnx(path: Path, kind: str, layout: str | None, stage: str | None) -> OnnxModel:
    model = OnnxModel(path)
    check_model(model, kind)  # the kind first: a file of another kind says so
    for field, got, want in (("layout", model.layout, layout), ("stage", model.stage, stage)):
        if want is not None and got != want:
            raise ModelSetError(f"{path}: nasfm.{field}: {got!r}, but {want!r} is needed here")
    return model


def load_path_predictor(path: str | os.PathLike[str], numpy: bool = True) -> LearnedPathPredictor:
    """A trained path predictor (``predictor-paths-<model>``) ready for the controller.

    Args:
        path: the model file.
        numpy: run it in numpy (:class:`~nasfm.learn.fastmlp.FastModel`, fast per frame);
            False: in torch (the datasets are built with it; equal to 1e-12, not bit for bit).
    """
    model = read_model(path, ModelKind.PREDICTOR, STAGES["paths"].layout, numpy=numpy)
    return LearnedPathPredictor(PathModel(model))


def load_collision_detector(path: str | os.PathLike[str]) -> CollisionDetector:
    """A trained collision detector (``collision-collision-<model>``)."""
    return CollisionDetector(read_model(path, ModelKind.COLLISION, STAGES["collision"].layout))


@dataclass(frozen=True)
class ModelSet:
    """One policy with the predictor and collision detector it flies with.

    The models are the checked models themselves (numpy or onnxruntime inference: ``predict``,
    ``predict_proba``, the metadata); :attr:`path_predictor` and :attr:`collision_detector`
    wrap them for the controller.

    Attributes:
        folder: where the models come from.
        policy: the policy; ``policy.stage`` is its training stage.
        predictor: the learned path predictor's model, or None for constant velocity.
        detector: the collision detector's model, or None for no collision override.
    """

    folder: Path
    policy: Any
    predictor: Any | None = None
    detector: Any | None = None

    @classmethod
    def load(
        cls,
        folder: str | os.PathLike[str],
        policy: str | None = None,
        predictor: str | None = None,
        collision: str | None = None,
        stage: str | None = None,
        fmt: str = "npz",
    ) -> ModelSet:
        """Load a model set from a folder.

        Args:
            folder: the model folder.
            policy: the policy's file name or stem (default: the only or preferred one).
            predictor: the predictor's name, ``"cv"`` for constant velocity (default: the
                folder's predictor if it has one, else constant velocity).
            collision: the detector's name, ``"off"`` for none (default: the folder's).
            stage: if given, the policy must have been trained on this stage (among several
                policies, the one of this stage is taken).
            fmt: the files read: ``"npz"`` (training's; needs torch) or ``"onnx"`` (exported;
                needs onnxruntime only).

        Raises:
            ModelSetError: a missing folder or file, or a file of the wrong kind, stage or
                layout for its place, or one the controller could not run (one line naming
                the file, the field and the reason).
        """
        root = Path(folder)
        if not root.is_dir():
            raise ModelSetError(f"{root}: no such model folder")
        path = find_model(root, ModelKind.POLICY, policy, stage, fmt)
        if path is None:
            raise ModelSetError(f"{root}: no policy model (policy-<stage>-<model>.{fmt})")
        pol = read_model(path, ModelKind.POLICY, stage=stage)  # its layout: its stage's
        pred = det = None
        if predictor != CONSTANT_VELOCITY:
            p = find_model(root, ModelKind.PREDICTOR, predictor, fmt=fmt)
            pred = None if p is None else read_model(p, ModelKind.PREDICTOR, STAGES["paths"].layout)
        if collision != OFF:
            p = find_model(root, ModelKind.COLLISION, collision, fmt=fmt)
            det = (
                None
                if p is None
                else read_model(p, ModelKind.COLLISION, STAGES["collision"].layout)
            )
        return cls(root, pol, pred, det)

    def check(self) -> None:
        """Refuse a set whose models the controller cannot run (a set built by hand: each
        model through :func:`~nasfm.learn.modelcheck.check_model`)."""
        for model, kind in ((self.policy, ModelKind.POLICY), (self.predictor, ModelKind.PREDICTOR),
                            (self.detector, ModelKind.COLLISION)):  # fmt: skip
            if model is not None:
                check_model(model, kind)

    @property
    def path_predictor(self) -> LearnedPathPredictor | None:
        """The learned path predictor for the controller (None: constant velocity)."""
        return None if self.predictor is None else LearnedPathPredictor(PathModel(self.predictor))

    @property
    def collision_detector(self) -> CollisionDetector | None:
        """The collision detector for the controller (None: no collision override)."""
        return None if self.detector is None else CollisionDetector(self.detector)

    def controller(self, safety: bool = False, name: str | None = None) -> Controller:
        """The learned controller of this set (over the braking safety filter if ``safety``)."""
        ctrl = NASFMController(self.policy, self.path_predictor, self.collision_detector,
                               name=name or self.policy.stem)  # fmt: skip
        if not safety:
            return ctrl
        guarded = SafetyFilter(ctrl)
        if name is not None:
            guarded.name = name  # the row's own name already says "+ safety filter"
        return guarded


def models_of(folder: str | os.PathLike[str] | None, kind: str, stage: str,
              names: tuple[str, ...]) -> dict[str, Any]:  # fmt: skip
    """``{name: model}`` of the ``.npz`` models ``<kind>-<stage>-<name>`` the folder holds, in
    the order of ``names`` (the report's figures: every model of a stage side by side); a file
    that cannot be read is left out with a warning naming it and the reason."""
    if folder is None or not Path(folder).is_dir():
        return {}
    out = {}
    for name in names:
        path = Path(folder) / model_filename(kind, stage, name)
        if not path.is_file():
            continue
        try:
            out[str(name)] = read_model(path, kind)
        except ValueError as exc:  # a damaged or mismatched file: the figure goes without it
            log.warning("models: skipping %s", exc)
    return out
