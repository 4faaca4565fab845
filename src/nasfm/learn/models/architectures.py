"""The model names, the thesis's architectures and the torch MLP; model file errors."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import torch
from torch import nn

from ...loaders import InputError
from ..datasets import Kind

FORMAT = "nasfm.model"
FORMAT_VERSION = 1
#: Largest model file read (and its arrays unpacked), bytes: the thesis's models are < 100 kB.
MAX_MODEL_BYTES = 200_000_000


class ModelName(enum.StrEnum):
    NAIVE = "naive"  # predicts 0 / always class 0
    LINEAR = "linear"  # least squares (scikit-learn)
    LOGISTIC = "logistic"  # logistic regression (scikit-learn)
    MLP2 = "mlp2"
    MLP3 = "mlp3"
    MLP5 = "mlp5"
    MLP3_WIDE = "mlp3-wide"  # beyond the thesis: its 3-layer shape, 64 units per hidden layer


#: The models of each kind, in the order of the thesis's tables (then ours beyond them).
MODELS: dict[str, tuple[str, ...]] = {
    Kind.POLICY: (
        ModelName.NAIVE,
        ModelName.LINEAR,
        ModelName.MLP3,
        ModelName.MLP5,
        ModelName.MLP3_WIDE,
    ),
    Kind.PREDICTOR: (ModelName.NAIVE, ModelName.LINEAR, ModelName.MLP3, ModelName.MLP5),
    Kind.COLLISION: (ModelName.NAIVE, ModelName.LOGISTIC, ModelName.MLP2, ModelName.MLP3),
}


@dataclasses.dataclass(frozen=True)
class Architecture:
    """A fully connected network: ``in -> hidden... -> out``."""

    hidden: tuple[int, ...]
    activation: str  # "tanh" | "relu", on every hidden layer
    dropout: tuple[float, ...] = ()  # after each hidden layer's activation (empty: none)
    output: str = "linear"  # "linear" | "sigmoid" (the module outputs the logit)

    def __post_init__(self) -> None:
        if self.dropout and len(self.dropout) != len(self.hidden):
            raise ValueError("dropout: one probability per hidden layer, or none")
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"activation {self.activation!r}: one of {', '.join(_ACTIVATIONS)}")

    def to_json(self) -> dict[str, Any]:
        return {
            "hidden": list(self.hidden),
            "activation": self.activation,
            "dropout": list(self.dropout),
            "output": self.output,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Architecture:
        return cls(
            tuple(int(h) for h in data["hidden"]),
            str(data["activation"]),
            tuple(float(p) for p in data["dropout"]),
            str(data["output"]),
        )


_ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU}

#: SPEC §6 (predictor), §7 (collision), §9 (policy).
ARCHITECTURES: dict[tuple[str, str], Architecture] = {
    (Kind.POLICY, ModelName.MLP3): Architecture((18, 23), "tanh", (0.1, 0.1)),
    (Kind.POLICY, ModelName.MLP5): Architecture((18, 23, 19, 15), "tanh", (0.15, 0.1, 0.75, 0.5)),
    (Kind.POLICY, ModelName.MLP3_WIDE): Architecture((64, 64), "tanh"),
    (Kind.PREDICTOR, ModelName.MLP3): Architecture((16, 23), "tanh"),
    (Kind.PREDICTOR, ModelName.MLP5): Architecture((16, 23, 19, 15), "tanh"),
    (Kind.COLLISION, ModelName.MLP2): Architecture((30,), "relu", output="sigmoid"),
    (Kind.COLLISION, ModelName.MLP3): Architecture((30, 15), "relu", output="sigmoid"),
}


class MLP(nn.Module):
    """``Linear -> activation [-> Dropout]`` per hidden layer, then a linear output layer."""

    def __init__(self, n_in: int, n_out: int, arch: Architecture) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = n_in
        for i, h in enumerate(arch.hidden):
            layers += [nn.Linear(width, h), _ACTIVATIONS[arch.activation]()]
            if arch.dropout and arch.dropout[i] > 0:
                layers.append(nn.Dropout(arch.dropout[i]))
            width = h
        layers.append(nn.Linear(width, n_out))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in) standardised inputs -> (N, out) standardised outputs (or logits)."""
        return self.net(x)


class ModelFileError(InputError):
    """A model file that cannot be read; the message is ``"<path>: <what is wrong>"``."""


class ModelMismatchError(ModelFileError):
    """A model file of another kind, stage or layout than its use (or than its own name)."""


class LayoutMismatchError(ValueError):
    """Data with another feature layout than the model's; the message names both."""
