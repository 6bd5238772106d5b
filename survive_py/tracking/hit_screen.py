"""Screening pose samples by their hits (``calibrate average --hits``; the robot-cell stops).

A pose sample (one row of ``track -o``, with ``timecode`` and ``device``) was solved from the hits
of its window (:func:`survive_py.tracking.hit_log.window_counts`).  The tracker already left the
flagged hits out of the solve; a window in which more than ``max_flagged_share`` of the hits were
flagged (a burst of reflections: the few ok hits left are suspect too) is left out of the average.
Samples whose ``status`` column says the pose is not a light-supported estimate (anything but
``ok``, ``reinitialised``) are left out as well.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.se3 import Transform
from survive_py.tracking.hit_log import read_hits_csv, window_counts

GOOD_STATUSES = ("ok", "reinitialised", "")


@dataclass
class ScreenedSamples:
    """The kept poses and what was left out: ``flagged_hits`` (flagged hits in the samples' windows,
    already out of the solve), ``flagged_windows`` (samples left out for their flagged share),
    ``bad_status`` (samples left out for their status), ``hits`` (all hits in the windows)."""

    poses: list[Transform]
    samples: int
    hits: int
    flagged_hits: int
    flagged_windows: int
    bad_status: int


def screen_pose_samples(rows: list[tuple[dict[str, str], Transform]], hits_file: str | Path,
                        max_flagged_share: float = 0.5) -> ScreenedSamples:
    """Keep the samples of ``rows`` (``calibration.pose_io.iter_pose_rows`` output) whose window is
    not dominated by flagged hits (see the module docstring).  ``ValueError`` when the pose rows have
    no ``timecode``/``device`` or the hits file lacks its columns."""
    if not 0 <= max_flagged_share <= 1:
        raise ValueError(f"max_flagged_share must be in [0, 1], got {max_flagged_share}")
    H = read_hits_csv(hits_file)
    for col in ("timecode", "device", "flag"):
        if col not in H:
            raise ValueError(f"{hits_file}: no '{col}' column (expected a 'track --hits' file)")
    if rows and not all(k in rows[0][0] for k in ("timecode", "device")):
        raise ValueError("the poses have no timecode/device columns (expected 'track -o' rows)")
    tc = np.array([int(r["timecode"]) for r, _ in rows], np.int64)
    dev = np.array([r["device"] for r, _ in rows], object)
    status = np.array([r.get("status", "") for r, _ in rows], object)
    n_hits = np.zeros(len(rows), np.int64)
    n_flag = np.zeros(len(rows), np.int64)
    flagged = H["flag"] != "ok"
    for d in np.unique(dev).tolist() if len(rows) else []:
        sel = dev == d
        hs = H["device"] == d
        n_hits[sel], n_flag[sel] = window_counts(H["timecode"][hs], flagged[hs], tc[sel])
    share = np.where(n_hits > 0, n_flag / np.maximum(n_hits, 1), 0.0)
    bad_window = share > max_flagged_share
    bad_status = ~np.isin(status, GOOD_STATUSES)
    keep = ~bad_window & ~bad_status
    return ScreenedSamples([T for (_, T), k in zip(rows, keep) if k], len(rows), int(n_hits.sum()),
                           int(n_flag.sum()), int(np.count_nonzero(bad_window & ~bad_status)),
                           int(np.count_nonzero(bad_status)))
