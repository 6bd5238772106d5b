"""The per-hit log of a tracking run: every decoded angle that reached the sweep grouper, with its
classification (:mod:`survive_py.tracking.hit_classifier`).

Columns (``HIT_COLUMNS``; ``TrackerPipeline.hit_log`` holds one of these after a run):

=============== ==========================================================================
``timecode``    the hit's time, 48 MHz ticks (the device's 64-bit clock)
``device``      libsurvive codename
``lighthouse``  LH1 station 0/1, LH2 channel (as in the ``angle`` events)
``sensor``      model sensor index
``axis``        LH1 x/y sweep 0/1, LH2 plane 0/1
``angle``       radians
``flag``        ``ok``, ``reflection``, ``outlier`` or ``invalid`` (code ``FLAG_*``)
``reason``      why (``prediction``, ``neighbours``, ``duplicate``, ``region``, ``residual``,
                ``isolated``, ``non_finite``, ``unknown_sensor``; empty for ``ok``)
``residual``    angle minus the classifier's prediction after the sweep's common motion, rad
                (empty: no prediction)
``other_angle`` the same sensor's latest angle on the other axis, rad (the map coordinate)
=============== ==========================================================================

Only ``ok`` hits go on to the estimators, the station solve and the averaging.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from survive_py.tracking.hit_classifier import FLAG_NAMES, FLAG_OK, REASON_NAMES

HIT_COLUMNS = ("timecode", "device", "lighthouse", "sensor", "axis", "angle", "flag", "reason", "residual",
               "other_angle")
_NUMERIC = (("timecode", np.int64), ("lighthouse", np.int8), ("sensor", np.int16), ("axis", np.int8),
            ("angle", np.float64), ("flag", np.int8), ("reason", np.int8), ("residual", np.float32),
            ("other_angle", np.float32))
"""Column types: 30 bytes a hit (about 200 MB an hour of a 2 000-hit/s LH2 device); the angle
is kept exactly, the residual and the map coordinate to float32 (~1e-7 rad)."""
PENDING_BLOCKS = 256
"""Small blocks (the live path appends one sweep at a time) are merged into one per this many."""


class HitLog:
    """Hit columns per device, appended a block at a time (see the module docstring)."""

    def __init__(self) -> None:
        self._chunks: dict[str, list[dict[str, np.ndarray]]] = {}
        self._pending: dict[str, list[dict[str, np.ndarray]]] = {}
        self._cache: dict[str, dict[str, np.ndarray]] = {}

    def append(self, device: str, **cols: np.ndarray) -> None:
        """One block of one device's hits: every numeric column of ``HIT_COLUMNS`` by name."""
        block = {k: np.asarray(cols[k]).astype(t, copy=False) for k, t in _NUMERIC}
        if not block["timecode"].size:
            return
        self._cache.pop(device, None)
        if block["timecode"].size >= 64:
            self._flush(device)
            self._chunks.setdefault(device, []).append(block)
            return
        pend = self._pending.setdefault(device, [])
        pend.append(block)
        if len(pend) >= PENDING_BLOCKS:
            self._flush(device)

    def _flush(self, device: str) -> None:
        pend = self._pending.pop(device, None)
        if pend:
            self._chunks.setdefault(device, []).append({k: np.concatenate([b[k] for b in pend]) for k, _ in _NUMERIC})

    @property
    def devices(self) -> list[str]:
        return sorted(set(self._chunks) | set(self._pending))

    def device_columns(self, device: str) -> dict[str, np.ndarray]:
        """One device's numeric columns, in arrival order (sweep by sweep)."""
        c = self._cache.get(device)
        if c is None:
            self._flush(device)
            ch = self._chunks.get(device, [])
            c = {k: (np.concatenate([b[k] for b in ch]) if ch else np.zeros(0, t)) for k, t in _NUMERIC}
            self._cache[device] = c
        return c

    def __len__(self) -> int:
        return sum(b["timecode"].size for d in (self._chunks, self._pending) for ch in d.values() for b in ch)

    def _selection(self, device: str, t0: int | None, t1: int | None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        c = self.device_columns(device)
        tc = c["timecode"]
        m = np.ones(tc.size, bool)
        if t0 is not None:
            m &= tc >= t0
        if t1 is not None:
            m &= tc <= t1
        return c, m

    def counts(self, device: str | None = None, t0: int | None = None, t1: int | None = None) -> dict[str, int]:
        """Hits per flag name (``ok``, ``reflection``, ...) of ``device`` (None: all) with
        ``t0 <= timecode <= t1`` (ticks; None: unbounded)."""
        out = {name: 0 for name in FLAG_NAMES}
        for dev in ([device] if device is not None else self.devices):
            c, m = self._selection(dev, t0, t1)
            n = np.bincount(c["flag"][m].astype(np.int64), minlength=len(FLAG_NAMES))
            for i, name in enumerate(FLAG_NAMES):
                out[name] += int(n[i])
        return out

    def count_flagged(self, device: str | None = None, t0: int | None = None, t1: int | None = None) -> int:
        """Hits not ``ok`` (left out of the solve) of ``device`` (None: all) in ``[t0, t1]`` ticks."""
        c = self.counts(device, t0, t1)
        return sum(v for k, v in c.items() if k != FLAG_NAMES[FLAG_OK])

    def write_csv(self, path: str | Path) -> int:
        """Write every hit, one row each, columns ``HIT_COLUMNS`` (time order per device); rows written."""
        n = 0
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(HIT_COLUMNS)
            for dev in self.devices:
                c = self.device_columns(dev)
                order = np.argsort(c["timecode"], kind="stable")
                flag = np.asarray(FLAG_NAMES, object)[c["flag"][order].astype(np.int64)]
                reason = np.asarray(REASON_NAMES, object)[c["reason"][order].astype(np.int64)]
                res = c["residual"][order]
                oth = c["other_angle"][order]
                res_s = np.where(np.isfinite(res), np.char.mod("%.7f", np.nan_to_num(res)), "")
                oth_s = np.where(np.isfinite(oth), np.char.mod("%.7f", np.nan_to_num(oth)), "")
                ang_s = np.char.mod("%.9f", c["angle"][order])
                rows = zip(c["timecode"][order].tolist(), [dev] * order.size, c["lighthouse"][order].tolist(),
                           c["sensor"][order].tolist(), c["axis"][order].tolist(), ang_s.tolist(), flag.tolist(),
                           reason.tolist(), res_s.tolist(), oth_s.tolist())
                w.writerows(rows)
                n += order.size
        return n


def read_hits_csv(path: str | Path) -> dict[str, np.ndarray]:
    """A ``--hits`` file back as columns (``device``, ``flag``, ``reason`` as strings; empty numbers
    NaN; columns it does not know as strings).  ``ValueError`` naming the file when it is not one."""
    with open(path, newline="") as fh:
        r = csv.reader(fh)
        header = next(r, [])
        if header[:7] != list(HIT_COLUMNS[:7]):
            raise ValueError(f"{path}: not a hits file (expected the columns {','.join(HIT_COLUMNS[:7])} "
                             "of 'track --hits')")
        rows = list(r)
    cols = list(zip(*rows)) if rows else [()] * len(header)
    out: dict[str, np.ndarray] = {}
    for name, v in zip(header, cols):
        try:
            if name in ("timecode", "lighthouse", "sensor", "axis"):
                out[name] = np.asarray([int(x) for x in v], np.int64)
            elif name in ("angle", "residual", "other_angle"):
                out[name] = np.asarray([float(x) if x else np.nan for x in v], float)
            else:
                out[name] = np.asarray(v, object)
        except ValueError:
            raise ValueError(f"{path}: column {name} holds a value that is no number") from None
    return out


MAX_WINDOW_TICKS = 2_400_000
"""A pose sample's hits: those since the previous sample of its device, at most 50 ms back."""


def window_counts(hit_timecode: np.ndarray, hit_flagged: np.ndarray, sample_timecode: np.ndarray,
                  max_window_ticks: int = MAX_WINDOW_TICKS) -> tuple[np.ndarray, np.ndarray]:
    """Per pose sample of one device (timecodes in 48 MHz ticks, any order): ``(hits, flagged)`` in
    its window ``(max(previous sample, t - max_window_ticks), t]``; hits counted once."""
    ht = np.asarray(hit_timecode, np.int64)
    order = np.argsort(ht, kind="stable")
    ht = ht[order]
    cf = np.concatenate([[0], np.cumsum(np.asarray(hit_flagged, bool)[order])])
    st = np.asarray(sample_timecode, np.int64)
    so = np.argsort(st, kind="stable")
    s_sorted = st[so]
    prev = np.concatenate([[np.iinfo(np.int64).min // 2], s_sorted[:-1]])
    lo = np.maximum(prev, s_sorted - int(max_window_ticks))
    a = np.searchsorted(ht, lo, side="right")
    b = np.searchsorted(ht, s_sorted, side="right")
    hits = np.empty(st.size, np.int64)
    flagged = np.empty(st.size, np.int64)
    hits[so] = b - a
    flagged[so] = cf[b] - cf[a]
    return hits, flagged
