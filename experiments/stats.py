"""The project's statistics: one Wilson score interval for every rate a study or a benchmark reports."""

from __future__ import annotations

import math

__all__ = ["Z95", "wilson"]

Z95 = 1.959964  # the standard normal's 97.5 % quantile: a two-sided 95 % interval


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for k successes out of n (95 % by default); (0, 1) when n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)
