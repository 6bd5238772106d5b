"""Where a tracked device stood still, and when a stop had settled: both decided by the tracking data.

* ``detect_dwells``: stretches in which the tracked speed and turn rate stay below a threshold
  (``DwellOptions``) for at least ``min_dwell_s`` -- the robot's stops, for robot-log rows without
  times.
* ``settle_index``: the first sample of a stop after which the pose stays within the stop's own noise.
  The reference is the stop's last part (``tail_fraction``): its median position and rotation and the
  spread of its samples about them; the stop has settled from the first sample after which every
  deviation stays below ``settle_k`` times the tail's 95th-percentile deviation (never below
  ``floor_m`` / ``floor_rad``). A robot that rings on arrival thus loses just the ringing, however
  long it lasts, instead of a fixed wait.

Times are seconds on the capture's host clock (``calibration.capture_clock``); positions metres,
angles radians, velocities world-frame m/s, turn rates body-frame rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.tracked_poses import TrackedPoses
from solver.se3 import ArrayF, so3_log_batch


@dataclass(frozen=True)
class DwellOptions:
    """Thresholds of the dwell and settle detection (see the module docstring)."""

    still_speed_m_s: float = 0.01
    still_rate_rad_s: float = 0.03
    min_dwell_s: float = 0.8
    max_gap_s: float = 0.25
    tail_fraction: float = 0.5
    settle_k: float = 2.0
    floor_m: float = 20e-6
    floor_rad: float = 2e-5
    floor_speed_m_s: float = 0.0005


def _speeds(tp: TrackedPoses) -> tuple[ArrayF, ArrayF]:
    """Speed (m/s) and turn rate (rad/s) per record: the estimator's where it gives them, else finite
    differences of the poses."""
    v = np.linalg.norm(tp.velocity_world, axis=1)
    w = np.linalg.norm(tp.angular_velocity_body, axis=1)
    missing = ~np.isfinite(v) | ~np.isfinite(w)
    if np.any(missing & tp.ok):
        t = tp.host_s
        p = tp.p
        dv = np.full(len(tp), np.inf)
        dw = np.full(len(tp), np.inf)
        i = np.flatnonzero(tp.ok)
        if i.size >= 2:
            dt = np.diff(t[i])
            dt[dt <= 0] = np.inf
            sp = np.linalg.norm(np.diff(p[i], axis=0), axis=1) / dt
            rel = np.einsum("nji,njk->nik", tp.R[i[:-1]], tp.R[i[1:]])
            rt = np.linalg.norm(so3_log_batch(rel), axis=1) / dt
            dv[i[1:]] = sp
            dw[i[1:]] = rt
            dv[i[0]], dw[i[0]] = sp[0], rt[0]
        v = np.where(missing, dv, v)
        w = np.where(missing, dw, w)
    return v, w


def detect_dwells(tp: TrackedPoses, options: DwellOptions = DwellOptions()) -> list[tuple[int, int]]:
    """``(first, last + 1)`` record index ranges of the still stretches, in time order."""
    v, w = _speeds(tp)
    still = tp.ok & (v < options.still_speed_m_s) & (w < options.still_rate_rad_s)
    t = tp.host_s
    out: list[tuple[int, int]] = []
    start = None
    last = None
    for i in np.flatnonzero(tp.ok):
        if still[i] and start is not None and last is not None and t[i] - t[last] <= options.max_gap_s:
            last = i
            continue
        if start is not None and last is not None and t[last] - t[start] >= options.min_dwell_s:
            out.append((int(start), int(last) + 1))
        start, last = (i, i) if still[i] else (None, None)
    if start is not None and last is not None and t[last] - t[start] >= options.min_dwell_s:
        out.append((int(start), int(last) + 1))
    return out


def pose_deviations(p: ArrayF, R: ArrayF, p_ref: ArrayF, R_ref: ArrayF) -> tuple[ArrayF, ArrayF]:
    """Distance (m) and rotation angle (rad) of each pose from a reference pose."""
    d = np.linalg.norm(p - p_ref, axis=1)
    a = np.linalg.norm(so3_log_batch(np.einsum("ji,njk->nik", R_ref, R)), axis=1)
    return d, a


def _median_rotation(R: ArrayF) -> ArrayF:
    U, _, Vt = np.linalg.svd(np.sum(R, axis=0))
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def settle_index(p: ArrayF, R: ArrayF, options: DwellOptions = DwellOptions(), speed: ArrayF | None = None) -> int:
    """Index of the first settled sample of one stop's poses ``p`` (N, 3), ``R`` (N, 3, 3), in time
    order; with the tracked ``speed`` (N,) m/s, the speed must have settled to the tail's too."""
    n = p.shape[0]
    if n < 4:
        return 0
    tail = slice(int(n * (1.0 - options.tail_fraction)), n)
    p_ref = np.median(p[tail], axis=0)
    R_ref = _median_rotation(R[tail])
    d, a = pose_deviations(p, R, p_ref, R_ref)
    thr_d = max(options.settle_k * float(np.quantile(d[tail], 0.95)), options.floor_m)
    thr_a = max(options.settle_k * float(np.quantile(a[tail], 0.95)), options.floor_rad)
    off = (d > thr_d) | (a > thr_a)
    if speed is not None and np.all(np.isfinite(speed)):
        thr_v = max(options.settle_k * float(np.quantile(speed[tail], 0.95)), options.floor_speed_m_s)
        off |= speed > thr_v
    bad = np.flatnonzero(off)
    bad = bad[bad < tail.start]  # the tail's own outliers do not move the settle point
    return int(bad[-1]) + 1 if bad.size else 0
