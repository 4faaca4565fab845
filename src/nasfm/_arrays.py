"""Per-environment vectors handed to the numba kernels, in one layout whatever the batch."""

from __future__ import annotations

import numpy as np

__all__ = ["batch_vector"]


def batch_vector(value, dtype, B: int) -> np.ndarray:
    """``value`` as a contiguous, writable (B,) array of ``dtype`` (a scalar broadcast and
    copied); an array that is one already is passed on as it is (the per-step path: no copy).

    Always writable: a broadcast view is read-only, and numba compiles a kernel again for a
    read-only argument (a batch of one got its own signature where a larger one copied).
    """
    a = np.asarray(value, dtype=dtype)
    if a.shape == (B,) and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(np.broadcast_to(a, (B,)))
