"""solver.robust_stats: the median of |x| over finite entries, as numpy computes it."""

import numpy as np
import pytest

from solver.robust_stats import abs_median


@pytest.mark.parametrize("n", [1, 2, 5, 6, 31])
def test_abs_median_equals_numpy_on_finite_values(n: int) -> None:
    x = np.random.default_rng(n).normal(0, 1e-3, n)
    med, count = abs_median(x)
    assert count == n
    assert med == np.median(np.abs(x))


def test_abs_median_skips_nan_and_inf() -> None:
    x = np.array([np.nan, -3e-4, np.inf, 1e-4, -np.inf, 2e-4, 5e-4])
    med, count = abs_median(x)
    assert count == 4
    assert med == pytest.approx(0.5 * (2e-4 + 3e-4), rel=0, abs=1e-18)


def test_abs_median_of_nothing_finite_is_nan_with_count_zero() -> None:
    for x in (np.array([]), np.array([np.nan, np.inf])):
        med, count = abs_median(x)
        assert count == 0 and np.isnan(med)
