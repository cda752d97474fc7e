"""Binomial confidence intervals of success rates."""

from __future__ import annotations

import math

Z95 = 1.959963984540054  # standard normal quantile of 0.975: a two-sided 95% interval


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``successes / n``.

    Unlike the normal (Wald) interval it stays inside [0, 1] and is not degenerate at 0/n or n/n, which
    matters for the small episode counts of robot evaluations.

    Args:
        successes: Successful episodes (0 <= successes <= n).
        n: Episodes.
        z: Standard normal quantile of the confidence level (default: 95%, two-sided).

    Returns:
        ``(low, high)`` as fractions; ``(0.0, 1.0)`` when ``n`` is 0 (nothing is known).

    Raises:
        ValueError: ``n`` negative or ``successes`` outside [0, n].
    """
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denominator = 1 + z2 / n
    center = (p + z2 / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    low = 0.0 if successes == 0 else max(0.0, center - half)  # exact bounds: no rounding noise at 0/n, n/n
    high = 1.0 if successes == n else min(1.0, center + half)
    return low, high
