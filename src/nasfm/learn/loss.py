"""Helpers of the training loop: the loss weights of the states near people and surfaces, the
weighted squared error, and the warm start from a trained model (:mod:`.train` uses them)."""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
import torch

from ..config import FeatureParams
from .models import Model

__all__ = ["near_weights", "warm_start", "weighted_mse"]


def near_weights(feature_names: Sequence[str], X: np.ndarray, near_weight: float) -> np.ndarray:
    """(N,) sample weights ``1 + near_weight * min(|F_h| / A_h + |F_o| / A_o, 2)``: the closer a
    state lies to a person or a surface (the larger its repulsive forces), the more its error
    costs, up to ``1 + 2 * near_weight`` (at a person's offset ``d_h``, ``|F_h| = A_h``)."""
    params = FeatureParams()
    fh = [i for i, n in enumerate(feature_names) if n.startswith("fh_")]
    fo = [i for i, n in enumerate(feature_names) if n.startswith("fo_")]
    near = np.linalg.norm(X[:, fh], axis=1) / params.a_person
    near = near + np.linalg.norm(X[:, fo], axis=1) / params.a_obstacle
    return 1.0 + near_weight * np.minimum(near, 2.0)


def weighted_mse(out: torch.Tensor, y: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    return (w * ((out - y) ** 2).mean(dim=1)).sum() / w.sum()


def warm_start(model: Model, init: Model) -> None:
    """Copy ``init``'s weights and standardisation into ``model`` (same network and features)."""
    same = (
        init.module is not None
        and model.module is not None
        and init.metadata.get("architecture") == model.metadata.get("architecture")
        and init.feature_names == model.feature_names
    )
    if not same:
        raise ValueError(
            f"warm start: {init.stem} is not a {model.metadata['architecture']} network on "
            f"{len(model.feature_names)} features like {model.stem}"
        )
    model.module.load_state_dict(copy.deepcopy(init.module.state_dict()))
    model.standardisation = init.standardisation
