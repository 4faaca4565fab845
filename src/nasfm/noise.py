"""Counter-based random numbers: a value is a function of (key, counter), never of a state.

So the noise of one environment depends on its own key only — not on which other
environments share its batch, nor on how many draws came before — and batched
and single runs agree bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._threads import threads_for

__all__ = ["gauss2", "mix64", "normal1", "normal_field", "uniform1"]


@njit(cache=True, error_model="numpy", inline="always")
def mix64(x):
    """splitmix64 finaliser (Steele, Lea & Flood 2014): a bijection on uint64."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


@njit(cache=True, error_model="numpy", inline="always")
def gauss2(key, frame, person):
    """Two independent standard normals for (key, frame, person), by Box-Muller."""
    c = np.uint64(frame) * np.uint64(0x100000001B3) + np.uint64(person) * np.uint64(2)
    h1 = mix64(key ^ mix64(c + np.uint64(0x9E3779B97F4A7C15)))
    h2 = mix64(key ^ mix64(c + np.uint64(0x3C6EF372FE94F82A)))
    u1 = (float(h1 >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740993.0)  # (0, 1]
    u2 = float(h2 >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    r = math.sqrt(-2.0 * math.log(u1))
    return r * math.cos(2.0 * math.pi * u2), r * math.sin(2.0 * math.pi * u2)


@njit(cache=True, error_model="numpy", inline="always")
def uniform1(key, frame, index):
    """One uniform number in [0, 1) for (key, frame, index), independent of :func:`gauss2`'s."""
    c = np.uint64(frame) * np.uint64(0x100000001B3) + np.uint64(index) * np.uint64(2)
    h = mix64(key ^ mix64(c + np.uint64(0x5851F42D4C957F2D)))
    return float(h >> np.uint64(11)) * (1.0 / 9007199254740992.0)


# Acklam's rational approximation of the standard normal quantile (relative error < 1.2e-9):
# the central region |u - 0.5| <= 0.47575, then the two tails.
_A = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02,
      1.383577518672690e02, -3.066479806614716e01, 2.506628277459239e00)  # fmt: skip
_B = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02,
      6.680131188771972e01, -1.328068155288572e01)  # fmt: skip
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00,
      -2.549732539343734e00, 4.374664141464968e00, 2.938163982698783e00)  # fmt: skip
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)
_TAIL = 0.02425


@njit(cache=True, error_model="numpy", inline="always")
def normal1(key, frame, index):
    """One standard normal for (key, frame, index), by the inverse CDF of one uniform.

    About four times cheaper than :func:`gauss2`'s pair for a caller that needs one number per
    counter (the range sensor's rays); independent of :func:`gauss2` and :func:`uniform1`.
    """
    c = np.uint64(frame) * np.uint64(0x100000001B3) + np.uint64(index) * np.uint64(2)
    h = mix64(key ^ mix64(c + np.uint64(0xD1B54A32D192ED03)))
    u = (float(h >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)  # (0, 1)
    if _TAIL <= u <= 1.0 - _TAIL:
        q = u - 0.5
        r = q * q
        num = (((((_A[0] * r + _A[1]) * r + _A[2]) * r + _A[3]) * r + _A[4]) * r + _A[5]) * q
        return num / (((((_B[0] * r + _B[1]) * r + _B[2]) * r + _B[3]) * r + _B[4]) * r + 1.0)
    q = math.sqrt(-2.0 * math.log(min(u, 1.0 - u)))
    num = ((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5]
    x = num / ((((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0)
    return x if u < 0.5 else -x


@njit(cache=True, error_model="numpy", parallel=True)
def _field(keys, counters, out):
    B, N, K, _ = out.shape
    for b in prange(B):
        for n in range(N):
            for k in range(K):
                c = (counters[b] * N + n) * K + k
                g1, g2 = gauss2(keys[b], c, 0)
                g3, _ = gauss2(keys[b], c, 1)
                out[b, n, k, 0] = g1
                out[b, n, k, 1] = g2
                out[b, n, k, 2] = g3


def normal_field(keys: np.ndarray, counters: np.ndarray, samples: int, knots: int) -> np.ndarray:
    """Standard normals ``(B, samples, knots, 3)``: row b depends on (keys[b], counters[b]) only.

    Args:
        keys: (B,) uint64, one key per environment.
        counters: (B,) int, e.g. the frame at which the numbers are drawn.
    """
    out = np.empty((keys.shape[0], samples, knots, 3))
    rows = keys.shape[0]  # parallel over rows: a lone row runs on one thread
    threads_for(rows * samples if rows > 1 else 1)
    _field(
        np.ascontiguousarray(keys, dtype=np.uint64),
        np.ascontiguousarray(counters, dtype=np.int64),
        out,
    )
    return out
