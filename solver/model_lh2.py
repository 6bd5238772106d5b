"""Lighthouse 2 (gen 2) measurement model: a point in a station's frame -> its sweep-plane angle.

Frames and units
    ``points_station`` are metres in the **station frame** (the lighthouse looks along its -Z axis).
    Angles are radians.

Axes
    axis 0 = plane 0 (slanted by +30 deg plus ``tilt[0]``), axis 1 = plane 1 (-30 deg plus
    ``tilt[1]``).  The *plane angle* returned here is what libsurvive reports for a ``B`` line:
    the rotor angle ``A = 2*pi*dt/period`` minus ``2*pi/3`` (plane 0) or ``4*pi/3`` (plane 1), see
    :func:`rotor_angle_from_plane_angle`.  With zero calibration, a point straight ahead gives 0 on
    both planes and ``(0, 1, -1) -> (-0.615480, +0.615480)``; in general
    ``angle_k = -atan2(X, -Z) - asin(tan(+-pi/6) * Y / sqrt(X^2 + Z^2))``.

Calibration (libsurvive ``survive_reproject_axis_gen2``), with ``Z' = -Z`` and ``sgn = +1`` for
axis 0, ``-1`` for axis 1::

    B   = atan2(Z', X)
    Yd  = tilt + sgn*pi/6                    # tilt is the raw OOTX value (radians)
    q   = clamp(tan(Yd) * Y / sqrt(X^2 + Z'^2))
    sp  = ogeemag * sin(B - asin(q) + ogeephase)
    s   = asin(clamp(Y / (|P| * cos(Yd))))
    m   = f0 s^5 + f1 s^4 + f2 s^3 + f3 s^2,   acc = dm/ds
    c   = sp + curve
    q2  = clamp(q + m*c / (cos(Yd) - acc*c*sin(Yd)))
    angle = B - asin(q2) + gibmag*sin(B - asin(q2) + gibphase) - phase - pi/2

with ``f = [-8.0108022e-6, 0.0028679863, 5.3685255e-6, 0.0076069798]`` (``calc_cal_series``).

Vectorised over N points; ``axis`` may be one int or an (N,) int array.  The Jacobian is analytic
and exact except where an ``asin`` argument is clamped (there it is 0).  The functions validate
their input here and evaluate the compiled kernel :func:`solver.model_kernels.lh2_angle_grad`
(the one implementation of the rule above, also callable from numba code) through
:func:`solver.model_kernels.evaluate`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from solver.calibration_model import LighthouseCalibration
from solver.model_kernels import CAL_SERIES as CAL_SERIES
from solver.model_kernels import PLANE_SLANT as PLANE_SLANT
from solver.model_kernels import evaluate, evaluate_both_axes

ArrayF = npt.NDArray[np.float64]

GENERATION = 2

# CAL_SERIES (libsurvive's ``calc_cal_series`` coefficients) and PLANE_SLANT (pi/6, the nominal
# slant of the two sweep planes) are defined in solver.model_kernels and re-exported from here.


def rotor_angle_from_plane_angle(angle: npt.ArrayLike, axis: npt.ArrayLike) -> ArrayF:
    """Rotor angle ``A = 2*pi*dt/period`` (rad) at which plane ``axis`` produces ``angle``.

    ``A = angle + 2*pi/3`` for plane 0 and ``angle + 4*pi/3`` for plane 1 (so a target straight
    ahead is hit at 120 deg and 240 deg).  libsurvive's ``check_generated`` vector 2.024090911 is this
    quantity for plane 0.
    """
    return np.asarray(angle, dtype=float) + 2.0 * np.pi * (np.asarray(axis) + 1.0) / 3.0


def plane_angle_from_rotor_angle(rotor_angle: npt.ArrayLike, axis: npt.ArrayLike) -> ArrayF:
    """Inverse of :func:`rotor_angle_from_plane_angle`."""
    return np.asarray(rotor_angle, dtype=float) - 2.0 * np.pi * (np.asarray(axis) + 1.0) / 3.0


def angles(points_station: npt.ArrayLike, cal: LighthouseCalibration, axis: npt.ArrayLike) -> ArrayF:
    """Plane angles (rad), shape (N,), of points (N, 3) in the station frame, for plane ``axis``."""
    return evaluate(points_station, cal.stacked(), axis, GENERATION, False)[0]


def angles_and_jacobian(points_station: npt.ArrayLike, cal: LighthouseCalibration,
                        axis: npt.ArrayLike) -> tuple[ArrayF, ArrayF]:
    """Angles (N,) and their derivative with respect to the station-frame point, (N, 3) in rad/m."""
    ang, J = evaluate(points_station, cal.stacked(), axis, GENERATION, True)
    assert J is not None
    return ang, J


def angles_xy(points_station: npt.ArrayLike, cal: LighthouseCalibration) -> ArrayF:
    """Both planes at once: (N, 2) with column 0 = plane 0, column 1 = plane 1."""
    return evaluate_both_axes(points_station, cal.stacked(), GENERATION)
