"""Per-hit classification before the solver: every decoded angle is ``ok`` or flagged, and why.

The classifier sees one device's closed sweeps (the hits of one ``(lighthouse, axis)`` pass, from
:mod:`survive_py.tracking.sweep_grouping`), a block of them at a time, in one compiled kernel.  Its
state is light-only, independent of the estimators: per ``(lighthouse, axis, sensor)`` the last
``ok`` angle (radians) and when (48 MHz ticks), and per station a learned map of angle space.

Per sweep:

1. **Prediction** (at least ``min_predicted`` hits whose sensor had an ``ok`` angle within
   ``max_prediction_age_ticks``): ``d = angle - last ok angle``.  The sweep's common change (the
   device moved or turned) is the densest ``2 * reflection_gate_rad`` window of ``d``; an affine fit
   ``d ~ a + b (last - mean last)`` over the hits in it takes out the rest of a rigid motion, and a
   second fit leaves out the first one's outliers (beyond ``outlier_gate_rad`` or 4x its robust
   spread).  The hit's ``residual`` is what remains.  The gates widen with the second fit's robust
   spread ``s`` (fast motion leaves more than an affine change): ``|residual| >
   max(reflection_gate_rad, 3 g)`` is a ``reflection`` (reason ``prediction``), ``> g =
   max(outlier_gate_rad, 6 s)`` an ``outlier`` (reason ``residual``).  A hit with no fresh
   prediction must lie within half the device's reach of the ok hits' mean (else reason
   ``neighbours``).
2. **Neighbours** (no usable prediction): the device subtends at most its *reach* in one sweep
   (``extent_rad``, or its widest sensor distance over ``min_range_m``); the densest window of that
   width holds the direct hits, a hit outside it is a ``reflection`` (reason ``neighbours``).  A lone
   hit with a prediction up to ``4 * max_prediction_age_ticks`` old must lie within the reach of it;
   a lone hit without one is an ``outlier`` (reason ``isolated``): nothing can check it, and a
   spurious hit looks exactly like that.
3. **Duplicates**: of two hits of one sensor left ``ok`` in one sweep, the one farther from the
   model (larger residual, or farther from the neighbours' centre) is a ``reflection`` (reason
   ``duplicate``).
4. **Reach**: every ``ok`` hit lies within the reach of the median of the sweep's ``ok`` hits (with
   3 or more), else of the last ``ok`` sweep of that station and axis (the reach widened by 2 rad/s
   for the time since); else ``reflection`` (reason ``neighbours``).  This catches a reflection
   that its own earlier reflection "predicts".
5. **Learned region**: every hit lands in a cell of the station's angle map
   (:mod:`survive_py.tracking.reflection_map`: this hit's angle and the same sensor's latest angle on
   the other axis).  A cell with at least ``region_min_hits`` flagged hits and ``region_ratio`` times
   more flagged than ok hits is reflective; a hit there that no fresh prediction vouches for is a
   ``reflection`` (reason ``region``).
6. A non-finite angle, or a sensor beyond the model, is ``invalid``.

Codes (``FLAG_*``, ``REASON_*``) are small integers; ``FLAG_NAMES``/``REASON_NAMES`` name them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from survive_py.tracking.reflection_map import MAP_CELL_RAD, MAP_CELLS, MAP_HALF_RAD

FLAG_OK = 0
FLAG_REFLECTION = 1
FLAG_OUTLIER = 2
FLAG_INVALID = 3
FLAG_NAMES = ("ok", "reflection", "outlier", "invalid")

REASON_NONE = 0
REASON_PREDICTION = 1
REASON_NEIGHBOURS = 2
REASON_DUPLICATE = 3
REASON_REGION = 4
REASON_RESIDUAL = 5
REASON_NON_FINITE = 6
REASON_SENSOR = 7
REASON_ISOLATED = 8
REASON_NAMES = ("", "prediction", "neighbours", "duplicate", "region", "residual", "non_finite",
                "unknown_sensor", "isolated")

MAX_LIGHTHOUSES = 16
"""LH1 stations 0/1, LH2 channels 0..15: the first index of the state arrays."""


@dataclass(frozen=True)
class ClassifierOptions:
    """Gates of :class:`HitClassifier` (radians, 48 MHz ticks).

    :param reflection_gate_rad: residual beyond which a predicted hit is a reflection.
    :param outlier_gate_rad: residual beyond which it is an outlier (below the reflection gate).
    :param extent_rad: widest angle the device's sensors span in one sweep; None: the model's widest
        sensor distance over ``min_range_m`` (at least 0.1 rad; 0.2 rad before the model is known).
    :param min_range_m: the closest a station is expected to be.
    :param max_prediction_age_ticks: a sensor's last ok angle predicts it for this long (0.25 s).
    :param min_predicted: predicted hits a sweep needs for the prediction test.
    :param region_min_hits: flagged hits before a map cell can be reflective.
    :param region_ratio: flagged / ok hits of a reflective cell.
    """

    reflection_gate_rad: float = 0.03
    outlier_gate_rad: float = 0.01
    extent_rad: float | None = None
    min_range_m: float = 0.5
    max_prediction_age_ticks: int = 12_000_000
    min_predicted: int = 3
    region_min_hits: int = 20
    region_ratio: float = 4.0

    def __post_init__(self) -> None:
        if not 0 < self.outlier_gate_rad <= self.reflection_gate_rad:
            raise ValueError("need 0 < outlier_gate_rad <= reflection_gate_rad")
        if (self.extent_rad is not None and self.extent_rad <= 0) or self.min_range_m <= 0 \
                or self.max_prediction_age_ticks <= 0 or self.min_predicted < 1:
            raise ValueError("extent_rad, max_prediction_age_ticks and min_predicted must be positive")


@numba.njit(cache=True)
def _densest(v: np.ndarray, width: float) -> tuple[float, float, int]:
    """Of the values ``v``, the window of ``width`` holding most: (lo, hi, count)."""
    s = np.sort(v)
    n = s.size
    best, blo, bhi = 0, 0.0, 0.0
    j = 0
    for i in range(n):
        j = max(j, i)
        while j + 1 < n and s[j + 1] - s[i] <= width:
            j += 1
        if j - i + 1 > best:
            best, blo, bhi = j - i + 1, s[i], s[j]
    return blo, bhi, best


@numba.njit(cache=True)
def _affine(d: np.ndarray, p: np.ndarray, use: np.ndarray, mid: float) -> tuple[float, float, float, int]:
    """Least squares ``d ~ a + b (p - pm)`` over ``use``: (a, b, pm, count); b = 0 with < 4 hits,
    a = ``mid`` with none."""
    n = 0
    sp = 0.0
    for i in range(d.size):
        if use[i]:
            n += 1
            sp += p[i]
    if n == 0:
        return mid, 0.0, 0.0, 0
    pm = sp / n
    sd = 0.0
    spp = 0.0
    spd = 0.0
    for i in range(d.size):
        if use[i]:
            x = p[i] - pm
            sd += d[i]
            spp += x * x
            spd += x * d[i]
    a = sd / n
    if n < 4 or spp <= 1e-8:
        return a, 0.0, pm, n
    b = spd / spp
    return a, b, pm, n


@numba.njit(cache=True)
def _cell(a: float) -> int:
    c = int(np.floor((a + MAP_HALF_RAD) / MAP_CELL_RAD))
    return min(max(c, 0), MAP_CELLS - 1)


@numba.njit(cache=True)
def _classify(lh, ax, se, an, tc, starts, ends, n_model, ok_ang, ok_tc, any_ang, any_tc, centre_ang, centre_tc, grid,
              refl_gate, out_gate, extent, max_age, min_pred, reg_min, reg_ratio,
              flag, reason, resid, other):
    n_sw = starts.size
    for k in range(n_sw):
        a0, a1 = starts[k], ends[k]
        m = a1 - a0
        if m <= 0:
            continue
        L = lh[a0]
        A = ax[a0]
        tnow = tc[a0]
        # invalid hits and predictions
        pred = np.full(m, np.nan)
        valid = np.zeros(m, np.bool_)
        for i in range(m):
            h = a0 + i
            s = se[h]
            resid[h] = np.nan
            if not np.isfinite(an[h]):
                flag[h], reason[h] = 3, 6
            elif s < 0 or s >= n_model or L < 0 or L >= ok_ang.shape[0]:
                flag[h], reason[h] = 3, 7
            else:
                valid[i] = True
                t0 = ok_tc[L, A, s]
                if t0 > 0 and tc[h] - t0 <= max_age:
                    pred[i] = ok_ang[L, A, s]
        npred = 0
        for i in range(m):
            if valid[i] and np.isfinite(pred[i]):
                npred += 1
        centre = np.nan
        predicted_branch = npred >= min_pred
        if predicted_branch:
            d = np.empty(npred)
            j = 0
            for i in range(m):
                if valid[i] and np.isfinite(pred[i]):
                    d[j] = an[a0 + i] - pred[i]
                    j += 1
            lo, hi, _ = _densest(d, 2.0 * refl_gate)
            mid = 0.5 * (lo + hi)
            # affine fit over the hits near the common change, then again without its outliers
            dd = np.full(m, np.nan)
            use = np.zeros(m, np.bool_)
            for i in range(m):
                if valid[i] and np.isfinite(pred[i]):
                    dd[i] = an[a0 + i] - pred[i]
                    use[i] = abs(dd[i] - mid) <= refl_gate
            a_fit, b_fit, pm, n_use = _affine(dd, pred, use, mid)
            rr = np.abs(dd - (a_fit + b_fit * (pred - pm)))
            spread1 = 1.4826 * np.median(rr[use]) if n_use >= 5 else 0.0
            use2 = use & (rr <= max(out_gate, 4.0 * spread1))
            if np.count_nonzero(use2) >= 4:
                a_fit, b_fit, pm, n_use = _affine(dd, pred, use2, mid)
                rr = np.abs(dd - (a_fit + b_fit * (pred - pm)))
                use = use2
            # gates widened by the inliers' own spread (fast motion leaves more than a rigid shift)
            og = out_gate
            rg = refl_gate
            if n_use >= 5:
                spread = 1.4826 * np.median(rr[use])
                og = max(out_gate, 6.0 * spread)
                rg = max(refl_gate, 3.0 * og)
            cs = 0.0
            cn = 0.0
            for i in range(m):
                h = a0 + i
                if valid[i] and np.isfinite(pred[i]):
                    r = an[h] - pred[i] - (a_fit + b_fit * (pred[i] - pm))
                    resid[h] = r
                    if abs(r) > rg:
                        flag[h], reason[h] = 1, 1
                    elif abs(r) > og:
                        flag[h], reason[h] = 2, 5
                    else:
                        flag[h], reason[h] = 0, 0
                        cs += an[h]
                        cn += 1.0
            if cn > 0:
                centre = cs / cn
            for i in range(m):
                h = a0 + i
                if valid[i] and not np.isfinite(pred[i]):
                    if np.isfinite(centre) and abs(an[h] - centre) <= 0.5 * extent:
                        flag[h], reason[h] = 0, 0
                    else:
                        flag[h], reason[h] = 1, 2
        else:
            nv = 0
            for i in range(m):
                if valid[i]:
                    nv += 1
            if nv > 0:
                v = np.empty(nv)
                j = 0
                for i in range(m):
                    if valid[i]:
                        v[j] = an[a0 + i]
                        j += 1
                lo, hi, _ = _densest(v, extent)
                # the window's centre: the mean of the hits in it
                cs = 0.0
                cn = 0.0
                for i in range(m):
                    if valid[i] and an[a0 + i] >= lo and an[a0 + i] <= hi:
                        cs += an[a0 + i]
                        cn += 1.0
                centre = cs / cn
                for i in range(m):
                    h = a0 + i
                    if not valid[i]:
                        continue
                    if an[h] < lo or an[h] > hi:
                        flag[h], reason[h] = 1, 2
                        continue
                    s = se[h]
                    t0 = ok_tc[L, A, s]
                    if nv == 1:
                        if t0 > 0 and tc[h] - t0 <= 4 * max_age:
                            if abs(an[h] - ok_ang[L, A, s]) > extent:
                                flag[h], reason[h] = 1, 1
                                continue
                        else:
                            flag[h], reason[h] = 2, 8  # alone, and its sensor not seen lately: unchecked
                            continue
                    flag[h], reason[h] = 0, 0
        # duplicates: one sensor twice ok in one sweep -> keep the one nearer the model
        for i in range(m):
            hi_ = a0 + i
            if flag[hi_] != 0:
                continue
            for j in range(i + 1, m):
                hj = a0 + j
                if flag[hj] != 0 or se[hj] != se[hi_]:
                    continue
                if np.isfinite(resid[hi_]) and np.isfinite(resid[hj]):
                    ei, ej = abs(resid[hi_]), abs(resid[hj])
                elif np.isfinite(centre):
                    ei, ej = abs(an[hi_] - centre), abs(an[hj] - centre)
                else:
                    ei, ej = 0.0, 1.0
                if ej >= ei:
                    flag[hj], reason[hj] = 1, 3
                else:
                    flag[hi_], reason[hi_] = 1, 3
                    break
        # every ok hit within reach of its neighbours: this sweep's ok hits, else the last ok
        # sweep of this station and axis (its reach widened by 2 rad/s of motion since)
        nok = 0
        for i in range(m):
            if flag[a0 + i] == 0:
                nok += 1
        ref = np.nan
        reach = extent
        if nok >= 3:
            v = np.empty(nok)
            j = 0
            for i in range(m):
                if flag[a0 + i] == 0:
                    v[j] = an[a0 + i]
                    j += 1
            ref = np.median(v)
        elif centre_tc[L, A] > 0 and tnow - centre_tc[L, A] <= max_age:
            ref = centre_ang[L, A]
            reach += 2.0 * (tnow - centre_tc[L, A]) / 48e6
        if np.isfinite(ref):
            for i in range(m):
                h = a0 + i
                if flag[h] == 0 and abs(an[h] - ref) > reach:
                    flag[h], reason[h] = 1, 2
        cs = 0.0
        cn = 0.0
        for i in range(m):
            if flag[a0 + i] == 0:
                cs += an[a0 + i]
                cn += 1.0
        if cn > 0:
            centre_ang[L, A] = cs / cn
            centre_tc[L, A] = tnow
        # learned reflective regions; then the map and the state
        for i in range(m):
            h = a0 + i
            if not valid[i]:
                other[h] = np.nan
                continue
            s = se[h]
            tq = any_tc[L, 1 - A, s]
            o = any_ang[L, 1 - A, s] if (tq > 0 and tc[h] - tq <= max_age) else np.nan
            other[h] = o
            if np.isfinite(o):
                c0 = _cell(an[h]) if A == 0 else _cell(o)
                c1 = _cell(o) if A == 0 else _cell(an[h])
                nf = grid[L, 1, c0, c1]
                nok = grid[L, 0, c0, c1]
                if flag[h] == 0 and not np.isfinite(resid[h]) and nf >= reg_min and nf >= reg_ratio * nok:
                    flag[h], reason[h] = 1, 4
                grid[L, 1 if flag[h] != 0 else 0, c0, c1] += 1
        for i in range(m):
            h = a0 + i
            if not valid[i]:
                continue
            s = se[h]
            any_ang[L, A, s] = an[h]
            any_tc[L, A, s] = tc[h]
            if flag[h] == 0:
                ok_ang[L, A, s] = an[h]
                ok_tc[L, A, s] = tc[h]


class HitClassifier:
    """One device's hit classifier (see the module docstring); ``classify`` a block of sweeps."""

    def __init__(self, points_m: npt.ArrayLike | None = None, options: ClassifierOptions = ClassifierOptions()) -> None:
        self.options = options
        self.n_model = 64
        self.extent_rad = options.extent_rad if options.extent_rad is not None else 0.2
        S = self.n_model
        self.ok_ang = np.zeros((MAX_LIGHTHOUSES, 2, S))
        self.ok_tc = np.zeros((MAX_LIGHTHOUSES, 2, S), np.int64)
        self.any_ang = np.zeros((MAX_LIGHTHOUSES, 2, S))
        self.any_tc = np.zeros((MAX_LIGHTHOUSES, 2, S), np.int64)
        self.centre_ang = np.zeros((MAX_LIGHTHOUSES, 2))  # last ok sweep's mean angle per station, axis
        self.centre_tc = np.zeros((MAX_LIGHTHOUSES, 2), np.int64)
        self.grid = np.zeros((MAX_LIGHTHOUSES, 2, MAP_CELLS, MAP_CELLS), np.int32)
        if points_m is not None:
            self.set_model(points_m)

    def set_model(self, points_m: npt.ArrayLike) -> None:
        """The device's sensor positions (N, 3), metres, arrived (its configuration); state is kept."""
        P = np.asarray(points_m, float).reshape(-1, 3)
        n = len(P)
        if n > self.ok_ang.shape[2]:
            pad = ((0, 0), (0, 0), (0, n - self.ok_ang.shape[2]))
            self.ok_ang = np.pad(self.ok_ang, pad)
            self.ok_tc = np.pad(self.ok_tc, pad)
            self.any_ang = np.pad(self.any_ang, pad)
            self.any_tc = np.pad(self.any_tc, pad)
        self.n_model = n
        if self.options.extent_rad is None and n >= 2:
            span = float(np.max(np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)))
            self.extent_rad = max(0.1, span / self.options.min_range_m)

    def classify(self, lighthouse: npt.NDArray[np.int64], axis: npt.NDArray[np.int64],
                 sensor: npt.NDArray[np.int64], angle: npt.NDArray[np.float64], timecode: npt.NDArray[np.int64],
                 starts: npt.NDArray[np.int64], ends: npt.NDArray[np.int64]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Hits of consecutive sweeps (sweep ``k`` is ``[starts[k], ends[k])``, one ``(lighthouse,
        axis)`` each, in time order): ``(flag int8, reason int8, residual rad (NaN: none),
        other-axis angle rad for the map (NaN: none))``."""
        n = int(np.asarray(angle).size)
        flag = np.zeros(n, np.int8)
        reason = np.zeros(n, np.int8)
        resid = np.full(n, np.nan)
        other = np.full(n, np.nan)
        if n == 0:
            return flag, reason, resid, other
        o = self.options
        _classify(np.ascontiguousarray(lighthouse, np.int64), np.ascontiguousarray(axis, np.int64),
                  np.ascontiguousarray(sensor, np.int64), np.ascontiguousarray(angle, np.float64),
                  np.ascontiguousarray(timecode, np.int64), np.ascontiguousarray(starts, np.int64),
                  np.ascontiguousarray(ends, np.int64), min(self.n_model, self.ok_ang.shape[2]),
                  self.ok_ang, self.ok_tc, self.any_ang, self.any_tc, self.centre_ang, self.centre_tc, self.grid,
                  o.reflection_gate_rad, o.outlier_gate_rad, self.extent_rad, o.max_prediction_age_ticks,
                  o.min_predicted, o.region_min_hits, o.region_ratio, flag, reason, resid, other)
        return flag, reason, resid, other
