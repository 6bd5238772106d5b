"""Which sensors see a base station, and how strongly.

A sensor at ``p`` (world, metres) with unit normal ``n`` sees a station at ``s`` when

* the station is inside the sensor's acceptance cone: ``n . (s - p)/|s - p| >= cos(cutoff)``;
* the sensor is inside the station's field of view (station frame, looking along -Z):
  LH1 +-60 deg on both sweep axes; LH2 +-70 deg horizontally and +-55 deg vertically;
* the device's own body does not hide it: the ray from the sensor toward the station does not cross
  the body, modelled as the convex hull of the sensor positions shrunk by 3 mm toward its centre
  (the sensors sit on the shell, so the hull is the shell's outline).

``intensity = cos(incidence) / range^2`` (range in metres) drives pulse lengths and the detection
threshold (:func:`detected`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

HALF_FOV_RAD = {1: (np.radians(60.0), np.radians(60.0)), 2: (np.radians(70.0), np.radians(55.0))}
HULL_SHRINK_M = 0.003
#: Detection threshold on ``cos(incidence)/r^2`` (1/m^2): a sensor at 8 m head-on is at threshold.
INTENSITY_THRESHOLD = 1.0 / 64.0


class Body:
    """The device body as a convex polytope in the trackref frame (halfspaces ``A x + b <= 0``)."""

    def __init__(self, points_trackref: np.ndarray, shrink_m: float = HULL_SHRINK_M) -> None:
        P = np.asarray(points_trackref, float)
        c = P.mean(axis=0)
        d = P - c
        nrm = np.linalg.norm(d, axis=1, keepdims=True)
        Q = c + d * np.maximum(nrm - shrink_m, 0.0) / np.where(nrm > 0, nrm, 1.0)
        try:
            hull = ConvexHull(Q)
            self.A = hull.equations[:, :3]
            self.b = hull.equations[:, 3]
        except Exception:  # degenerate (flat) layouts have no body to hide behind
            self.A = np.zeros((0, 3))
            self.b = np.zeros(0)

    def blocks(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """(N,) True where the segment origin -> target (trackref frame) passes through the body."""
        if len(self.b) == 0:
            return np.zeros(len(origins), bool)
        u = targets - origins
        num = -(origins @ self.A.T + self.b)  # (N, F): A.(o + t u) + b <= 0  <=>  t * den <= num
        den = u @ self.A.T
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = num / den
        t_in = np.where(den < 0, ratio, -np.inf).max(axis=1)
        t_out = np.where(den > 0, ratio, np.inf).min(axis=1)
        parallel_out = ((den == 0) & (num < 0)).any(axis=1)
        t_in = np.maximum(t_in, 0.0)
        t_out = np.minimum(t_out, 1.0)
        return (t_in < t_out) & ~parallel_out


def in_station_fov(points_station: np.ndarray, generation: int) -> np.ndarray:
    X, Y, Z = points_station[..., 0], points_station[..., 1], points_station[..., 2]
    front = -Z
    h, v = HALF_FOV_RAD[generation]
    if generation == 1:
        return (front > 0.05) & (np.abs(np.arctan2(X, front)) < h) & (np.abs(np.arctan2(Y, front)) < v)
    rho = np.hypot(X, front)
    return (front > 0.05) & (np.abs(np.arctan2(X, front)) < h) & (np.abs(np.arctan2(Y, rho)) < v)


def sensor_view(p_world: np.ndarray, n_world: np.ndarray, station_pos: np.ndarray, R_world_station: np.ndarray,
                generation: int, cos_cutoff: float, body: Body | None, p_trackref: np.ndarray | None = None,
                station_trackref: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(visible (N,), intensity (N,), points in the station frame (N, 3)) for N sensor samples.

    ``p_trackref`` / ``station_trackref`` (N, 3) are the sensor and the station in the device's
    trackref frame, for the self-occlusion test (skipped when ``body`` is None)."""
    d = station_pos - p_world
    r = np.linalg.norm(d, axis=-1)
    cos_inc = np.einsum("...j,...j->...", n_world, d) / np.where(r > 0, r, 1.0)
    Ps = (p_world - station_pos) @ R_world_station
    vis = (cos_inc >= cos_cutoff) & in_station_fov(Ps, generation)
    if body is not None and p_trackref is not None and station_trackref is not None and np.any(vis):
        idx = np.flatnonzero(vis)
        hidden = body.blocks(p_trackref[idx], station_trackref[idx])
        vis[idx[hidden]] = False
    intensity = np.where(vis, np.maximum(cos_inc, 0.0) / np.maximum(r, 1e-3) ** 2, 0.0)
    return vis, intensity, Ps


def detected(intensity: np.ndarray) -> np.ndarray:
    return intensity > INTENSITY_THRESHOLD
