"""The policy that reinforcement learning fine-tunes: a frozen base policy plus a residual.

:class:`ResidualActorCritic` (torch) acts with a Gaussian whose mean is the base policy's
command (a trained policy :class:`~nasfm.learn.models.Model`, evaluated once per step in numpy
by :class:`~nasfm.learn.fastmlp.FastModel` and never trained) plus a residual MLP of the
standardised features (the base's own standardisation), whose last layer starts at zero: before
the first update the mean IS the base's command, bit for bit. A learned log standard deviation
per axis (state-independent, as cleanrl's continuous PPO) and a separate critic MLP complete it.

:func:`fold` turns base + residual into ONE policy model of the same file format: both nets are
tanh MLPs of the same input, so their hidden layers are laid side by side (the second and later
layers block-diagonal, zeros between the two nets) and the output layer adds the residual, divided
by the base's output scale (the model's outputs are standardised). The folded model is an
ordinary ``mlp`` model with wider hidden layers (``hidden`` = base + residual widths) and no
dropout: the learned controller, the model sets, ONNX export and the deployed core load it like
any other policy. Its command equals base + residual to float32 rounding.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from .fastmlp import FastModel
from .models import Model
from .models.architectures import MLP, Architecture

__all__ = ["RESIDUAL_WIDTH", "ResidualActorCritic", "fold"]

#: Units per hidden layer of the residual and of the critic (as many layers as the base's).
RESIDUAL_WIDTH = 64


def _mlp(n_in: int, hidden: Sequence[int], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = n_in
    for h in hidden:
        layers += [nn.Linear(width, h), nn.Tanh()]
        width = h
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


def _linears(net: nn.Module) -> list[nn.Linear]:
    return [m for m in net.modules() if isinstance(m, nn.Linear)]


class ResidualActorCritic(nn.Module):
    """Base policy + residual actor, learned log-std, critic (see the module).

    Args:
        base: a trained MLP policy model (tanh hidden layers), frozen.
        hidden: the residual's and the critic's hidden widths, as many as the base's hidden
            layers (default: :data:`RESIDUAL_WIDTH` each).
        init_std: the action noise's initial standard deviation, m/s² (every axis).
        value_scale: the critic's output times this is the value (returns of ~``1 / (1 -
            gamma)`` frames: the network's outputs stay near 1).
    """

    def __init__(
        self,
        base: Model,
        hidden: Sequence[int] | None = None,
        init_std: float = 0.5,
        value_scale: float = 1.0,
    ) -> None:
        super().__init__()
        arch = base.metadata.get("architecture", {})
        where = base.path or base.stem
        if base.kind != "policy" or arch.get("type") != "mlp" or arch.get("activation") != "tanh":
            raise ValueError(f"{where}: RL fine-tunes a tanh MLP policy model")
        depth = len(arch["hidden"])
        hidden = (RESIDUAL_WIDTH,) * depth if hidden is None else hidden
        if len(hidden) != depth:
            raise ValueError(f"{where}: {depth} hidden layers; the residual must have as many "
                             f"to fold into one network, not {len(hidden)}")  # fmt: skip
        self.base = base
        self.fast_base = FastModel(base)
        std = base.standardisation
        self.register_buffer("x_mean", torch.as_tensor(std.x_mean, dtype=torch.float32))
        self.register_buffer("x_std", torch.as_tensor(std.x_std, dtype=torch.float32))
        n_in, n_out = len(base.feature_names), len(base.target_names)
        self.hidden = tuple(int(h) for h in hidden)
        self.residual = _mlp(n_in, self.hidden, n_out)
        last = _linears(self.residual)[-1]
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.critic = _mlp(n_in, self.hidden, 1)
        self.value_scale = float(value_scale)
        self.log_std = nn.Parameter(torch.full((n_out,), math.log(init_std)))

    def base_command(self, obs: np.ndarray) -> np.ndarray:
        """(N, F) raw features -> (N, 3) the base policy's command, m/s² (numpy, float64)."""
        return np.asarray(self.fast_base.predict(obs), dtype=np.float64)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """Raw features (N, F) -> the base's standardised ones."""
        return (obs - self.x_mean) / self.x_std

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """(N, F) raw features -> (N,) the critic's value."""
        return self.critic(self.features(obs))[:, 0] * self.value_scale

    def dist(
        self, obs: torch.Tensor, base: torch.Tensor
    ) -> tuple[torch.distributions.Normal, torch.Tensor]:
        """The action distribution and the residual (N, 3), m/s², of raw features and base
        commands (N, 3)."""
        residual = self.residual(self.features(obs))
        return torch.distributions.Normal(base + residual, self.log_std.exp()), residual


def fold(policy: ResidualActorCritic, metadata: dict[str, Any] | None = None) -> Model:
    """Base + residual as one policy model of the base's format (see the module).

    Args:
        policy: the trained actor-critic.
        metadata: entries added to (or replacing) the base's metadata (e.g. ``variant``, the
            RL ``training`` record).
    """
    base = policy.base
    assert base.module is not None
    b_lin = _linears(base.module)
    r_lin = _linears(policy.residual)
    if len(b_lin) != len(r_lin):
        raise ValueError(f"fold: the base has {len(b_lin) - 1} hidden layers, the residual "
                         f"{len(r_lin) - 1}: give the residual as many")  # fmt: skip
    y_std = torch.as_tensor(base.standardisation.y_std, dtype=torch.float64)
    weights, biases = [], []
    with torch.no_grad():
        for k, (b, r) in enumerate(zip(b_lin, r_lin, strict=True)):
            wb, wr = b.weight.double(), r.weight.double()
            bb, br = b.bias.double(), r.bias.double()
            if k == len(b_lin) - 1:  # the output: base (standardised) + residual / y_std
                weights.append(torch.cat([wb, wr / y_std[:, None]], dim=1))
                biases.append(bb + br / y_std)
            elif k == 0:  # the same input: stacked
                weights.append(torch.cat([wb, wr], dim=0))
                biases.append(torch.cat([bb, br]))
            else:  # block-diagonal
                weights.append(torch.block_diag(wb, wr))
                biases.append(torch.cat([bb, br]))
    hidden = tuple(int(w.shape[0]) for w in weights[:-1])
    arch = Architecture(hidden, "tanh")
    module = MLP(len(base.feature_names), len(base.target_names), arch)
    for lin, w, bias in zip(_linears(module), weights, biases, strict=True):
        with torch.no_grad():
            lin.weight.copy_(w.float())
            lin.bias.copy_(bias.float())
    module.eval()
    meta = copy.deepcopy(base.metadata)
    meta["architecture"] = {"type": "mlp", **arch.to_json()}
    meta["base"] = {"architecture": base.metadata["architecture"],
                    "residual_hidden": list(policy.hidden),
                    "file": str(base.path) if base.path else None}  # fmt: skip
    meta.update(metadata or {})
    model = Model(meta, base.standardisation, module=module)
    model.metadata["parameters"] = model.parameter_count()
    return model
