"""The hook between the sweep grouper and the estimators: classify each block of closed sweeps
(:mod:`survive_py.tracking.hit_classifier`), log every hit (:mod:`survive_py.tracking.hit_log`),
and pass on only the ``ok`` hits, in the sweeps (fusion) and in the solve windows (per-sweep
estimator, station geometry).

A window holds the latest sweeps of every station, some closed in an earlier block; the filter
keeps the keys of the flagged hits of the last ``KEEP_TICKS`` to take them out of the windows too.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from solver.measurements import AngleMeasurements
from survive_py.tracking.hit_classifier import FLAG_NAMES, FLAG_OK, ClassifierOptions, HitClassifier
from survive_py.tracking.hit_log import HitLog
from survive_py.tracking.sweep_grouping import SolveWindow, Sweep

KEEP_TICKS = 9_600_000
"""Flagged hits are remembered for windows this long before a block's oldest hit (0.2 s, several
windows' span)."""


def _key(tc: np.ndarray, lh: np.ndarray, ax: np.ndarray, se: np.ndarray) -> np.ndarray:
    """One int64 per hit: time (ticks), station, axis and sensor (< 64 stations x 2 axes x 4096 sensors
    would not overflow before 2^43 ticks, 2 days of clock)."""
    return ((np.asarray(tc, np.int64) * 64 + np.asarray(lh, np.int64)) * 2 + np.asarray(ax, np.int64)) * 4096 \
        + np.asarray(se, np.int64)


class HitFilter:
    """Per-device classifiers, the shared log and the flagged-key memory (see the module docstring).
    ``log=None`` keeps no log; ``enabled=False`` classifies (and logs) every hit but passes
    everything on (for comparisons)."""

    def __init__(self, options: ClassifierOptions = ClassifierOptions(), log: HitLog | None = None,
                 enabled: bool = True) -> None:
        self.options = options
        self.log = log
        self.enabled = enabled
        self.classifiers: dict[str, HitClassifier] = {}
        self._flagged: dict[str, np.ndarray] = {}
        self.left_out = 0  # hits taken out of sweeps
        self.flag_totals = np.zeros(len(FLAG_NAMES), np.int64)  # hits per flag, logged or not (memory flat)

    def counts(self) -> dict[str, int]:
        """Hits per flag name over the run so far (all devices), whether or not a log is kept."""
        return {name: int(n) for name, n in zip(FLAG_NAMES, self.flag_totals)}

    def set_model(self, device: str, points_m: np.ndarray) -> None:
        """``device``'s sensor positions (N, 3), metres (its configuration arrived)."""
        c = self.classifiers.get(device)
        if c is None:
            self.classifiers[device] = HitClassifier(points_m, self.options)
        else:
            c.set_model(points_m)

    def apply(self, device: str, sweeps: list[Sweep], windows: list[SolveWindow]
              ) -> tuple[list[Sweep], list[SolveWindow]]:
        """Classify ``sweeps`` (closed, in closing order), log them; the sweeps and windows with only
        ``ok`` hits (a sweep left empty is dropped)."""
        if sweeps:
            sweeps = self._classify(device, sweeps)
        if windows and self.enabled:
            fk = self._flagged.get(device)
            if fk is not None and fk.size:
                windows = [self._filter_window(w, fk) for w in windows]
        return sweeps, windows

    def _classify(self, device: str, sweeps: list[Sweep]) -> list[Sweep]:
        clf = self.classifiers.get(device)
        if clf is None:
            clf = self.classifiers[device] = HitClassifier(None, self.options)
        if len(sweeps) == 1:  # the live path: one sweep at a time
            s0 = sweeps[0]
            se = np.asarray(s0.sensors, np.int64)
            an = np.asarray(s0.angles, float)
            tc = np.asarray(s0.timecodes, np.int64)
            starts, ends = np.zeros(1, np.int64), np.array([se.size], np.int64)
            lh, ax = np.full(se.size, s0.lighthouse, np.int64), np.full(se.size, s0.axis, np.int64)
        else:
            lens = np.fromiter((len(s.sensors) for s in sweeps), np.int64, len(sweeps))
            ends = np.cumsum(lens)
            starts = ends - lens
            lh = np.repeat(np.fromiter((s.lighthouse for s in sweeps), np.int64, len(sweeps)), lens)
            ax = np.repeat(np.fromiter((s.axis for s in sweeps), np.int64, len(sweeps)), lens)
            se = np.concatenate([np.asarray(s.sensors, np.int64) for s in sweeps])
            an = np.concatenate([np.asarray(s.angles, float) for s in sweeps])
            tc = np.concatenate([np.asarray(s.timecodes, np.int64) for s in sweeps])
        flag, reason, resid, other = clf.classify(lh, ax, se, an, tc, starts, ends)
        self.flag_totals += np.bincount(flag.astype(np.int64), minlength=len(FLAG_NAMES))[: len(FLAG_NAMES)]
        if self.log is not None:
            self.log.append(device, timecode=tc, lighthouse=lh, sensor=se, axis=ax, angle=an, flag=flag,
                            reason=reason, residual=resid, other_angle=other)
        bad = flag != FLAG_OK
        if not self.enabled or not np.any(bad):
            return sweeps
        self.left_out += int(np.count_nonzero(bad))
        keys = _key(tc[bad], lh[bad], ax[bad], se[bad])
        old = self._flagged.get(device)
        oldest = int(tc.min())  # a window of this block may hold sweeps of the last blocks
        if old is not None and old.size:
            old = old[(old // (2 * 64 * 4096)) >= oldest - KEEP_TICKS]
            keys = np.concatenate([old, keys])
        self._flagged[device] = keys
        out: list[Sweep] = []
        for k, s in enumerate(sweeps):
            a, b = int(starts[k]), int(ends[k])
            fb = bad[a:b]
            if not np.any(fb):
                out.append(s)
                continue
            keep = ~fb
            if not np.any(keep):
                continue
            out.append(Sweep(s.lighthouse, s.axis, se[a:b][keep], an[a:b][keep], tc[a:b][keep], s.paired, s.serial))
        return out

    @staticmethod
    def _filter_window(w: SolveWindow, flagged_keys: np.ndarray) -> SolveWindow:
        m = w.meas
        k = _key(w.hit_timecode, m.station, m.axis, m.sensor)
        drop = np.isin(k, flagged_keys)
        if not np.any(drop):
            return w
        keep = ~drop
        return replace(w, meas=AngleMeasurements(m.station[keep], m.sensor[keep], m.axis[keep], m.angle[keep]),
                       hit_timecode=w.hit_timecode[keep])
