"""The 95 % interval of a rate: one home for the interval every table reports a rate of
episodes with (the headline rows' contact rates on fresh environments, the RL comparison of a
fine-tuned policy against its base). Standard library only: a foundation below every folder.
"""

from __future__ import annotations

import math
from statistics import NormalDist

__all__ = ["Z95", "rate_interval"]

#: The two-sided 95 % quantile of the standard normal distribution.
Z95 = NormalDist().inv_cdf(0.975)


def rate_interval(k: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a rate of ``k`` events in ``n`` episodes (NaN, NaN
    for none): centre ``(k + z²/2) / (n + z²)``, half width
    ``z √(k (n − k) / n + z²/4) / (n + z²)``; exactly 0 below at ``k = 0``, 1 above at ``k = n``.

    Raises:
        ValueError: ``k`` outside ``[0, n]``.
    """
    if n <= 0:
        return float("nan"), float("nan")
    if not 0 <= k <= n:
        raise ValueError(f"rate_interval: {k} events in {n} episodes")
    z2 = Z95 * Z95
    centre = (k + z2 / 2) / (n + z2)
    half = Z95 * math.sqrt(k * (n - k) / n + z2 / 4) / (n + z2)
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high
