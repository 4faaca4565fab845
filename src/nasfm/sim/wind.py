"""Wind at the drone: none, steady, or steady plus Dryden-type gusts.

:func:`wind_step` is pure: ``(params, state, drone_pos, drone_vel, step, key,
dt) -> (wind (B, 3) m/s world frame, new_state)``; the wind goes to the flight
model's ``integrate(..., wind=)``.

``gusts``: the steady ``mean`` plus turbulence, per axis a discrete first-order
shaping filter (an Ornstein-Uhlenbeck process, the first-order form of the
Dryden spectrum)

    g[k+1] = a g[k] + σ sqrt(1 - a²) n[k],   a = exp(-V dt / L),

exact for a process of standard deviation σ and correlation time L / V. V is
the drone's airspeed through the frozen turbulence field, ``|v - mean|``
floored at ``min_airspeed``. Intensities and length scales follow the
MIL-F-8785C low-altitude model (MIL-HDBK-1797 form) at the drone's height h
(feet in the standard; clipped to its 10-1000 ft range):

    L_w = h,   L_u = L_v = h / (0.177 + 0.000823 h)^1.2,
    σ_w = 0.1 W20,   σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4,

with W20 the wind speed at 20 ft (6.1 m), ``w20``. The u and v axes (along
and across the mean wind) share σ and L, so the world x and y axes get them
directly; w is vertical. The full Dryden v and w spectra are second order;
the first-order filter keeps their variance and correlation time. Noise is
counter-based on ``(key[b], step[b])`` (:mod:`nasfm.noise`): an episode's wind
never depends on its batch. :func:`wind_initial` draws the gusts from their
stationary distribution.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit, prange
from pydantic import Field

from .._arrays import batch_vector
from .._threads import threads_for
from ..config import Frozen, WindMode
from ..noise import gauss2, mix64

__all__ = [
    "WIND_MODES",
    "WindMode",
    "WindParams",
    "WindState",
    "dryden_scales",
    "wind_initial",
    "wind_step",
]

FT = 0.3048  # m per foot
_SALT_GUST = 0x6775737400000006
_SALT_GUST0 = 0x6775737400000007


#: wind modes by name
WIND_MODES: dict[str, WindMode] = {m.value: m for m in WindMode}


class WindParams(Frozen):
    """The wind model (see the module docstring)."""

    mode: WindMode = Field(WindMode.NONE, description="none, steady or gusts")
    mean: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="steady wind, world frame, m/s"
    )
    w20: float = Field(
        3.0, ge=0, description="wind speed at 6.1 m (20 ft) setting the gust intensity, m/s"
    )
    min_airspeed: float = Field(
        1.0, gt=0, description="floor of the airspeed that sets the correlation time, m/s"
    )


@dataclasses.dataclass(frozen=True)
class WindState:
    """The gust filter's state.

    Attributes:
        gust: (B, 3) m/s, the turbulence part of the wind, world frame.
    """

    gust: np.ndarray


@njit(cache=True, error_model="numpy", inline="always")
def _scales(z, w20):
    """(σ_h, L_h, σ_w, L_w) in m/s and m at height z (m), MIL-F-8785C low altitude."""
    h = min(max(z / FT, 10.0), 1000.0)
    d = 0.177 + 0.000823 * h
    sw = 0.1 * w20
    return sw / d**0.4, h / d**1.2 * FT, sw, h * FT


def dryden_scales(height: float, w20: float) -> tuple[float, float, float, float]:
    """MIL-F-8785C low-altitude intensities and length scales.

    Args:
        height: m above ground (clipped to 3.05-305 m, the model's 10-1000 ft).
        w20: wind speed at 6.1 m, m/s.

    Returns:
        ``(sigma_horizontal m/s, L_horizontal m, sigma_vertical m/s, L_vertical m)``.
    """
    return tuple(float(x) for x in _scales(float(height), float(w20)))


@njit(cache=True, error_model="numpy", parallel=True)
def _gust_kernel(gust, pos, vel, steps, keys, mean, w20, vmin, dt, salt, stationary, out):
    for b in prange(gust.shape[0]):
        sh, lh, sw, lw = _scales(pos[b, 2], w20)
        ax = vel[b, 0] - mean[0]
        ay = vel[b, 1] - mean[1]
        az = vel[b, 2] - mean[2]
        V = max(math.sqrt(ax * ax + ay * ay + az * az), vmin)
        k = mix64(keys[b] ^ np.uint64(salt))
        g1, g2 = gauss2(k, steps[b], 0)
        g3, _ = gauss2(k, steps[b], 1)
        if stationary:
            out[b, 0] = sh * g1
            out[b, 1] = sh * g2
            out[b, 2] = sw * g3
            continue
        ah = math.exp(-V * dt / lh)
        av = math.exp(-V * dt / lw)
        out[b, 0] = ah * gust[b, 0] + sh * math.sqrt(1.0 - ah * ah) * g1
        out[b, 1] = ah * gust[b, 1] + sh * math.sqrt(1.0 - ah * ah) * g2
        out[b, 2] = av * gust[b, 2] + sw * math.sqrt(1.0 - av * av) * g3


def _run(params, gust, drone_pos, drone_vel, step, key, dt, salt, stationary):
    B = gust.shape[0]
    out = np.empty((B, 3))
    threads_for(B)
    _gust_kernel(
        np.ascontiguousarray(gust, np.float64),
        np.ascontiguousarray(drone_pos, np.float64),
        np.ascontiguousarray(drone_vel, np.float64),
        batch_vector(step, np.int64, B),
        batch_vector(key, np.uint64, B),
        np.asarray(params.mean, np.float64),
        float(params.w20),
        float(params.min_airspeed),
        float(dt),
        np.uint64(salt),
        stationary,
        out,
    )
    return out


def wind_initial(params: WindParams, drone_pos: np.ndarray, key: np.ndarray) -> WindState:
    """The gusts at the start of an episode, drawn from their stationary distribution.

    Args:
        params: the wind model.
        drone_pos: (B, 3) m, world frame (its height sets the intensities).
        key: (B,) uint64.
    """
    drone_pos = np.asarray(drone_pos, dtype=np.float64)
    B = drone_pos.shape[0]
    if params.mode is not WindMode.GUSTS:
        return WindState(gust=np.zeros((B, 3)))
    zeros = np.zeros((B, 3))
    return WindState(gust=_run(params, zeros, drone_pos, zeros, 0, key, 1.0, _SALT_GUST0, True))


def wind_step(
    params: WindParams,
    state: WindState,
    drone_pos: np.ndarray,
    drone_vel: np.ndarray,
    step: np.ndarray,
    key: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, WindState]:
    """The wind at the drone over the next control step (pure).

    Args:
        params: the wind model.
        state: the gusts before this step.
        drone_pos: (B, 3) m, world frame.
        drone_vel: (B, 3) m/s, world frame.
        step: (B,) int, the control step (the noise counter).
        key: (B,) uint64.
        dt: control step, s.

    Returns:
        ``(wind (B, 3) m/s world frame, new_state)``.
    """
    drone_pos = np.asarray(drone_pos, dtype=np.float64)
    B = drone_pos.shape[0]
    mean = np.asarray(params.mean, dtype=np.float64)
    if params.mode is WindMode.NONE:
        return np.zeros((B, 3)), state
    if params.mode is WindMode.STEADY:
        return np.broadcast_to(mean, (B, 3)).copy(), state
    gust = _run(params, state.gust, drone_pos, drone_vel, step, key, dt, _SALT_GUST, False)
    return mean + gust, WindState(gust=gust)
