"""Base-station geometry: every station's ``T_world_station`` from a stationary or slowly moving device.

Input: a list of :class:`GeometrySample` (the angles of one or a few sweeps at one device pose, and
optionally the accelerometer at rest), the device's sensor model, and each station's generation and
calibration.  Output: :class:`GeometrySolution` with the station poses, their covariances, device
poses per sample and residual statistics per station.

World frame (:class:`WorldFrameSpec`), metres, **z up** (opposite to gravity, from the accelerometer):

* ``origin="device_start"`` (default): origin at the device frame's origin in sample 0; +x is the
  horizontal projection of the device's +x axis in sample 0 (its +y axis if +x is within 10 deg of
  vertical), +z up, +y = z cross x.
* ``origin="first_station"``: origin at the centre of ``reference_station`` (default: the smallest
  station key solved); +x is the horizontal projection of that station's viewing direction (its
  -Z axis), +z up.
* ``height_offset_m`` is then added to every z (e.g. the height of the device above the floor).

Without any accelerometer data the world's z is the device's z in sample 0 (status ``NO_GRAVITY``).

Method
    1. Initialise: sample 0's device pose from gravity and the heading rule; each station by PnP
       (:mod:`solver.pnp_init`) from a sample with a known device pose; other samples by
       :func:`solver.pose_solver.solve_pose`; repeated until nothing new connects.
    2. Bundle adjustment by Levenberg-Marquardt on the normal equations of the analytic **sparse**
       Jacobian (scipy.sparse; ``scipy.optimize.least_squares`` was tried: its exact trust-region
       solver takes an SVD of the full Jacobian, ~1.4 s per step here, and its LSMR variant stalled on
       the stiff gauge priors): unknowns = 6 per station + 6 per sample (rotation as a right increment
       ``R0 Exp(omega)``, translation as a world increment); residuals = whitened angle residuals
       under a Huber loss (threshold ``huber_k`` sigmas, applied as a square-root-Huber transform),
       gravity residuals ``R_world_device^T e_z - a/|a|`` with ``gravity_sigma_rad`` and, for the
       gauge, sample 0's position and heading held by stiff priors.  ``static=True`` merges all
       samples into one device pose.
    3. Gross outliers (> ``outlier_sigmas``) are dropped and the adjustment is repeated once.

:func:`check_and_resolve_moved_stations` compares a saved geometry with new samples and re-solves,
with a :class:`StationMovedWarning`, the stations that moved.
"""

from __future__ import annotations

from solver.geometry_solve import solve_station_geometry
from solver.geometry_types import (
                                   GeometrySample,
                                   GeometrySolution,
                                   GeometryStatus,
                                   StationMovedWarning,
                                   WorldFrameSpec,
                                   _angle_residuals,
                                   _clean,
                                   _level_rotation,
                                   _up_from_accel,
)
from solver.station_check import StationCheck, check_and_resolve_moved_stations

__all__ = [
    "GeometrySample", "GeometrySolution", "GeometryStatus", "StationCheck", "StationMovedWarning", "WorldFrameSpec",
    "check_and_resolve_moved_stations", "solve_station_geometry", "_angle_residuals", "_clean", "_level_rotation",
    "_up_from_accel",
]
