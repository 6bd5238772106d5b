"""Lighthouse 1 (gen 1) measurement model: a point in a station's frame -> the sweep angle it sees.

Frames and units
    ``points_station`` are metres in the **station frame** (the lighthouse looks along its own
    -Z axis, +Y up on the station face, +X completing a right-handed frame).  Angles are radians.

Axes
    axis 0 = the x (horizontal) sweep, axis 1 = the y (vertical) sweep.  With zero calibration
    ``x = -atan2(X, -Z)`` and ``y = atan2(Y, -Z)``, so ``(1, 0, -1) -> x = -pi/4``; 0 is straight
    ahead.  These are the angles libsurvive's gen-1 pipeline reports (timeinsweep*pi/400000 - pi/2).

Calibration (libsurvive ``survive_reproject_axis``)
    With ``Z' = -Z`` and, for axis 0, ``(a, o, s) = (X, Y, +1)``; for axis 1, ``(Y, X, -1)``::

        t  = pi/2 - s*atan2(a, Z')
        t -= phase
        t -= asin(clamp(tilt * o / sqrt(a^2 + Z'^2)))      # tilt in tan form: tan(OOTX tilt)
        t -= gibmag * cos(gibphase + t)
        t += curve * atan2(o, Z')^2
        angle = t - pi/2

    ``tilt`` is the **tan form** (``tan`` of the OOTX half-float), as libsurvive keeps it and as its
    ``.json`` stores ``fcaltilt``; ``ogeephase``/``ogeemag`` are unused by LH1.

All functions are vectorised over N points; ``axis`` may be one int or an (N,) int array.
The Jacobian is exact (analytic) except where an ``asin`` argument is clamped, where it is 0.
They validate their input here and evaluate the compiled kernel
:func:`solver.model_kernels.lh1_angle_grad` (the one implementation of the rule above, also
callable from numba code) through :func:`solver.model_kernels.evaluate`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from solver.calibration_model import LighthouseCalibration
from solver.model_kernels import evaluate, evaluate_both_axes

ArrayF = npt.NDArray[np.float64]

GENERATION = 1


def angles(points_station: npt.ArrayLike, cal: LighthouseCalibration, axis: npt.ArrayLike) -> ArrayF:
    """Sweep angles (rad), shape (N,), of points (N, 3) in the station frame, for ``axis`` (0 or 1)."""
    return evaluate(points_station, cal.stacked(), axis, GENERATION, False)[0]


def angles_and_jacobian(points_station: npt.ArrayLike, cal: LighthouseCalibration,
                        axis: npt.ArrayLike) -> tuple[ArrayF, ArrayF]:
    """Angles (N,) and their derivative with respect to the station-frame point, (N, 3) in rad/m."""
    ang, J = evaluate(points_station, cal.stacked(), axis, GENERATION, True)
    assert J is not None
    return ang, J


def angles_xy(points_station: npt.ArrayLike, cal: LighthouseCalibration) -> ArrayF:
    """Both axes at once: (N, 2) with column 0 = x sweep, column 1 = y sweep."""
    return evaluate_both_axes(points_station, cal.stacked(), GENERATION)
