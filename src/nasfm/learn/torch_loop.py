"""Torch's training loop for the MLPs: the reference the fused trainer is tested against.

:func:`torch_loop` is what :func:`nasfm.learn.train.fit_torch` runs with ``engine="torch"``:
Adam over shuffled batches in a deterministic session (a fixed thread count and
``torch.use_deterministic_algorithms``, restored afterwards), the validation loss in eval mode
after each epoch, optional early stopping with the best epoch's weights restored.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch

from .loss import weighted_mse

__all__ = ["torch_loop"]


@contextlib.contextmanager
def _torch_session(threads: int) -> Iterator[None]:
    """Deterministic algorithms and a fixed thread count, restored on exit."""
    prev_threads = torch.get_num_threads()
    prev_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(prev_det)
        torch.set_num_threads(prev_threads)


def _epoch(module, optim, loss_fn, x, y, order, batch_size: int, w=None) -> float:
    """One pass over the train split in the given order; the summed loss (× samples)."""
    module.train()
    total = 0.0
    for start in range(0, x.shape[0], batch_size):
        idx = order[start : start + batch_size]
        optim.zero_grad(set_to_none=True)
        out = module(x[idx])
        loss = loss_fn(out, y[idx]) if w is None else weighted_mse(out, y[idx], w[idx])
        loss.backward()
        optim.step()
        total += loss.item() * idx.numel()
    return total


def torch_loop(
    module: torch.nn.Module,
    loss_fn: torch.nn.Module,
    train: tuple[torch.Tensor, torch.Tensor],
    val: tuple[torch.Tensor, torch.Tensor],
    w_train: torch.Tensor | None,
    config: Any,
    on_epoch: Any = None,
) -> dict[str, Any]:
    """Train ``module`` in place (see the module notes); ``config`` a ``TrainConfig``.

    Returns:
        ``{"train_loss": [...], "val_loss": [...], "epochs_run", "best_epoch"}``.
    """
    x_train, y_train = train
    x_val, y_val = val
    n = x_train.shape[0]
    history: dict[str, Any] = {"train_loss": [], "val_loss": []}
    with _torch_session(config.threads):
        torch.manual_seed(config.seed)
        shuffle = np.random.default_rng(config.seed)
        optim = torch.optim.Adam(module.parameters(), lr=config.lr, betas=config.betas)
        best = (float("inf"), -1, None)  # (val loss, epoch, state)
        for epoch in range(config.epochs):
            order = torch.from_numpy(shuffle.permutation(n))
            total = _epoch(module, optim, loss_fn, x_train, y_train, order, config.batch_size,
                           w_train)  # fmt: skip
            module.eval()
            with torch.no_grad():
                val = float(loss_fn(module(x_val), y_val)) if x_val.shape[0] else float("nan")
            history["train_loss"].append(total / n)
            history["val_loss"].append(val)
            if on_epoch is not None:
                on_epoch(epoch, total / n, val)
            if val < best[0]:
                state = copy.deepcopy(module.state_dict()) if config.early_stopping else None
                best = (val, epoch, state)
            if config.early_stopping and epoch - best[1] >= config.patience:
                break
        if config.early_stopping and best[2] is not None:
            module.load_state_dict(best[2])
        module.eval()
    history["epochs_run"] = len(history["train_loss"])
    history["best_epoch"] = best[1]
    return history
