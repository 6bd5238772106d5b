"""One robot stop's tracked poses averaged into one pose, keeping its covariance.

The mean is ``calibration.averaging``'s robust mean (outlying samples dropped). Covariances are over
the right perturbation ``T = T_mean Exp(xi)``, ``xi = [omega (rad), v (m)]`` in the tracker's own
frame, as the tracking reports them (``survive_py.tracking.pose_record``):

* ``covariance``: the mean of the tracking's per-sample covariances when it gives them (the shape
  and level of what the light supports at this pose: depth against lateral, stations seen); else the
  samples' scatter. What limits an averaged stop is mostly not the sample noise (which averages
  down) but the errors common to its samples (station poses, calibration model), which the per-sample
  covariance reflects in shape; the hand-eye solver re-estimates its level from the residuals.
* ``scatter``: the covariance of the kept samples about the mean (for diagnostics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.averaging import robust_average_poses
from calibration.errors import InsufficientDataError
from solver.se3 import ArrayF, Transform, se3_log_batch


@dataclass(frozen=True)
class StopAverage:
    """The averaged pose ``T_world_tracker`` of one stop, ``covariance`` / ``scatter`` (6x6, see the
    module docstring), ``samples`` kept and ``dropped`` as outliers."""

    T_world_tracker: Transform
    covariance: ArrayF
    scatter: ArrayF
    samples: int
    dropped: int


def average_stop(p: ArrayF, R: ArrayF, covariances: ArrayF | None = None) -> StopAverage:
    """Average one stop's poses ``p`` (N, 3) m and ``R`` (N, 3, 3) (tracking world), with the
    tracking's per-sample covariances ``(N, 6, 6)`` (NaN rows: none for that sample)."""
    n = p.shape[0]
    if n == 0:
        raise InsufficientDataError("a stop needs at least one pose to average")
    poses = [Transform(R[i], p[i]) for i in range(n)]
    ra = robust_average_poses(poses)
    T = ra.pose
    keep = ra.inliers
    Ti = T.inverse()
    RT = np.einsum("ij,njk->nik", Ti.R, R[keep])
    tT = p[keep] @ Ti.R.T + Ti.t
    xi = se3_log_batch(RT, tT)
    k = int(np.count_nonzero(keep))
    scatter = (xi.T @ xi) / max(k - 1, 1)
    cov = scatter
    if covariances is not None:
        C = np.asarray(covariances, dtype=float)[keep]
        good = np.all(np.isfinite(C), axis=(1, 2))
        if np.any(good):
            cov = C[good].mean(axis=0)
    cov = 0.5 * (cov + cov.T)
    return StopAverage(T, cov, scatter, k, n - k)
