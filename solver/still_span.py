"""The part of a still stop where the accelerometer says the device is at rest, and its mean reading.

A stop found from the light (its angles within a tolerance of the stop's first ones) starts and
ends a little inside the motion around it: ~1 mrad of angle is a few millimetres at a few metres,
which a robot leaving a stop covers in its first 0.1-0.3 s, at ~1-2 m/s^2.  The stop's mean
accelerometer reading, its "up", then leans by that acceleration times the share of the stop it
lasts: 5-20 mrad on the robot scenes, where the accelerometer's own noise averages to ~0.1 mrad.

:func:`still_span` finds the departures from rest at either end of a stretch of readings: the
readings further from their median vector than ``k`` times the median such distance (the noise's
scale; at least ``floor`` times the median's length), in runs of at least ``sustain_s`` (a single
noisy reading is not a departure).  The span is what lies between the last departure that starts in
the first half and the first that ends in the second half; its mean is over the readings within
it that are not departures themselves.  Units: any (the readings' own, typically g); times 48 MHz
ticks.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from solver.units import TICKS_PER_SECOND

ArrayF = npt.NDArray[np.float64]


def still_span(timecode: npt.ArrayLike, accel: npt.ArrayLike, k: float = 4.0, floor: float = 1e-3,
               sustain_s: float = 0.012, min_samples: int = 20) -> tuple[int, int, ArrayF] | None:
    """``(first tick, last tick, mean reading (3,))`` of the at-rest part of ``accel`` (N, 3) at
    ``timecode`` (N,) (see the module docstring); the whole stretch's mean when it has fewer than
    ``min_samples`` readings; None when it has none."""
    tc = np.asarray(timecode, np.int64).reshape(-1)
    a = np.asarray(accel, float).reshape(-1, 3)
    n = len(tc)
    if n == 0:
        return None
    if n < min_samples:
        return int(tc[0]), int(tc[-1]), a.mean(axis=0)
    med = np.median(a, axis=0)
    r = np.linalg.norm(a - med, axis=1)
    thr = max(k * float(np.median(r)), floor * float(np.linalg.norm(med)))
    out = r > thr
    period = max(float(np.median(np.diff(tc))), 1.0) if n > 1 else 1.0
    need = max(3, int(np.ceil(sustain_s * TICKS_PER_SECOND / period)))
    # runs of consecutive departures: [start, end) index pairs of those at least `need` long
    edges = np.diff(np.concatenate([[0], out.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    long_ = (ends - starts) >= need
    starts, ends = starts[long_], ends[long_]
    half = n // 2
    lead = ends[starts < half]
    i0 = int(lead.max()) if lead.size else 0
    trail = starts[ends > half]
    trail = trail[trail >= i0]
    i1 = int(trail.min()) if trail.size else n
    if i1 - i0 < min_samples:  # departures everywhere: no rest part to speak of
        return int(tc[0]), int(tc[-1]), a[~out].mean(axis=0) if np.any(~out) else a.mean(axis=0)
    keep = ~out[i0:i1]
    return int(tc[i0]), int(tc[i1 - 1]), a[i0:i1][keep].mean(axis=0)
