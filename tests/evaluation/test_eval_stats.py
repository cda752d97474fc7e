"""Wilson score intervals against known values and the closed form."""

from __future__ import annotations

import math

import pytest

from framework.evaluation.stats import Z95, wilson_interval


@pytest.mark.parametrize(
    ("successes", "n", "expected"),
    [
        (0, 10, (0.0, 0.2775)),
        (5, 10, (0.2366, 0.7634)),
        (10, 10, (0.7225, 1.0)),
        (81, 263, (0.2553, 0.3662)),
        (1, 1, (0.2065, 1.0)),
    ],
)
def test_known_values(successes: int, n: int, expected: tuple[float, float]) -> None:
    low, high = wilson_interval(successes, n)
    assert (round(low, 4), round(high, 4)) == expected


def test_closed_form_and_symmetry() -> None:
    for n in (1, 7, 50, 250):
        for s in range(n + 1):
            p, z = s / n, Z95
            center = (p + z * z / (2 * n)) / (1 + z * z / n)
            half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
            low, high = wilson_interval(s, n)
            assert low == pytest.approx(max(0.0, center - half), abs=1e-12)
            assert high == pytest.approx(min(1.0, center + half), abs=1e-12)
            assert 0.0 <= low <= p <= high <= 1.0
            mirror = wilson_interval(n - s, n)
            assert (low, high) == pytest.approx((1 - mirror[1], 1 - mirror[0]), abs=1e-12)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0  # exact, no rounding noise


def test_empty_and_invalid() -> None:
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="successes <= n"):
        wilson_interval(3, 2)
    with pytest.raises(ValueError):
        wilson_interval(-1, 2)


def test_other_levels_and_no_statsmodels() -> None:
    import sys

    narrow, wide = wilson_interval(5, 10, z=1.0), wilson_interval(5, 10)
    assert wide[0] < narrow[0] < 0.5 < narrow[1] < wide[1]
    assert "statsmodels" not in sys.modules
