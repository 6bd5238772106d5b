"""Small robust statistics of residual vectors, compiled (they run once per sweep on the tracking path)."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _abs_median(x):  # pragma: no cover - compiled
    buf = np.empty(x.shape[0])
    n = 0
    for i in range(x.shape[0]):
        v = abs(x[i])
        if np.isfinite(v):
            buf[n] = v
            n += 1
    if n == 0:
        return np.nan, 0
    a = np.sort(buf[:n])
    if n % 2:
        return a[n // 2], n
    return 0.5 * (a[n // 2 - 1] + a[n // 2]), n


def abs_median(x: np.ndarray) -> tuple[float, int]:
    """``(median of |x|, count)`` over the finite entries of the 1-D ``x`` (same units as ``x``);
    ``(nan, 0)`` when none is finite.  The median of an even count is the mean of the middle two."""
    return _abs_median(np.ascontiguousarray(x, np.float64).reshape(-1))
