"""A learned controller of a model folder, named as plain data: no model is loaded here.

:class:`LearnedSpec` is picklable and hashable (for evaluation workers and caches);
:func:`parse_learned` reads the command line's
``DIR[,policy=NAME][,predictor=NAME|cv][,collision=NAME|off][,safety=on][,format=onnx]``
into one (``format=onnx``: the folder's exported ``.onnx`` files, run by onnxruntime). Nothing
of the learning stack (torch) is imported until :meth:`LearnedSpec.build` loads the models,
so naming and listing controllers works in an install without it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .options import CONSTANT_VELOCITY, OFF, SAFETY_SUFFIX, ModelSetError

if TYPE_CHECKING:
    from ..sim.rollout import Controller

__all__ = ["CONSTANT_VELOCITY", "OFF", "LearnedSpec", "ModelSetError", "parse_learned"]


@dataclass(frozen=True)
class LearnedSpec:
    """A learned controller of a model folder, as plain data (picklable, hashable).

    Attributes:
        folder: the model folder.
        policy: the policy's file stem (``policy-KL-mlp3-dagger``), or None for the preferred.
        predictor: ``None`` (the folder's), a name, or ``"cv"``.
        collision: ``None`` (the folder's), a name, or ``"off"``.
        safety: over the braking safety filter.
        name: the controller's name in episodes, tables and figures.
        format: the model files read: ``npz`` (training's) or ``onnx`` (exported).
    """

    folder: str
    policy: str | None = None
    predictor: str | None = None
    collision: str | None = None
    safety: bool = False
    name: str | None = None
    format: str = "npz"

    @property
    def key(self) -> str:
        """Everything that decides the controller's behaviour, as text (for caches)."""
        parts = [f"nasfm:{self.folder}"]
        for k in ("policy", "predictor", "collision"):
            v = getattr(self, k)
            if v is not None:
                parts.append(f"{k}={v}")
        if self.safety:
            parts.append("safety=on")
        if self.format != "npz":
            parts.append(f"format={self.format}")
        return ",".join(parts)

    def build(self) -> Controller:
        """Load the models and make the controller."""
        from .modelset import ModelSet  # the learning stack, only when models are loaded

        models = ModelSet.load(self.folder, self.policy, self.predictor, self.collision,
                               fmt=self.format)  # fmt: skip
        return models.controller(self.safety, self.name or _default_name(self, models))


def _stem(path: Path) -> str:
    return path.name.split(".")[0]


def _default_name(spec: LearnedSpec, models: Any) -> str:
    """``<variant>[ w/o predictor][ w/o collision override][ + safety filter]``."""
    stem = _stem(Path(models.policy.path)) if models.policy.path else models.policy.stem
    variant = stem.split("-", 2)[2] if stem.count("-") >= 2 else stem
    name = variant
    if spec.predictor == CONSTANT_VELOCITY:
        name += " w/o predictor"
    if spec.collision == OFF:
        name += " w/o collision override"
    if spec.safety:
        name += SAFETY_SUFFIX
    return name


_OPTIONS = ("policy", "predictor", "collision", "safety", "format")


def parse_learned(arg: str | None) -> LearnedSpec:
    """``DIR[,policy=NAME][,predictor=NAME|cv][,collision=NAME|off][,safety=on|off]
    [,format=npz|onnx]``.

    Raises:
        ModelSetError: no folder, an unknown option or a bad ``safety`` value.
    """
    if not arg:
        raise ModelSetError("nasfm: give the model folder, e.g. --controller nasfm:runs/models")
    folder, *options = arg.split(",")
    opts: dict[str, Any] = {}
    for opt in options:
        key, sep, value = opt.partition("=")
        if not sep or key not in _OPTIONS:
            raise ModelSetError(
                f"nasfm:{arg}: option {opt!r} is not policy=, predictor=, collision=, safety= "
                "or format="
            )
        opts[key] = value
    safety = opts.pop("safety", OFF)
    if safety not in ("on", OFF):
        raise ModelSetError(f"nasfm:{arg}: safety= takes on or off")
    if opts.get("format", "npz") not in ("npz", "onnx"):
        raise ModelSetError(f"nasfm:{arg}: format= takes npz or onnx")
    return LearnedSpec(folder, safety=safety == "on", **opts)
