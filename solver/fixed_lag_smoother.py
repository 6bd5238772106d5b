"""A fixed-lag smoother over ``gtsam.ISAM2`` that keeps its Bayes tree in time order.

GTSAM's ``IncrementalFixedLagSmoother`` hands ISAM2 an ordering constraint at every update that has
something to marginalise: the keys to drop in group 0, *every other key in group 1*.  That
overrides ISAM2's own rule (the keys of the new factors eliminated last, so they sit at the root),
and COLAMD is then free to put an old keyframe near the root.  On the fusion graph (a chain of
keyframes, three variables each) every update then re-eliminates a large part of the window, and
now and then more than ISAM2's 65 % mark, when it relinearises *every* factor (a "batch" step).
Measured on the 20 s LH2 robot scene: 7 % of the live updates were batch steps, each 2-3x the
cost of the others (they made the p99 latency); on a synthetic chain of 20 keyframes GTSAM's
smoother re-eliminated 12-66 variables per update where 10 suffice.

This smoother orders the re-eliminated variables by time itself: the keys to marginalise in group
0, then one group per timestamp, oldest first.  The newest keyframe is then always at the root, a
new keyframe's factors re-eliminate only the top of the chain, and the oldest keyframe is always a
leaf, ready for ``marginalizeLeaves``.

COLAMD's groups must be below the number of variables it orders, so the smoother must know which
variables an update re-eliminates.  It therefore decides relinearisation itself (ISAM2's own check
is off): before each update it takes ISAM2's current linear step ``delta`` and relinearises, with
ISAM2's own rule (``force_relinearize``), when a key not fixed by a marginal has
``max |delta| >= relinearize_threshold`` (ISAM2's full check).  In a time-ordered chain the
re-eliminated part is then known: from the keyframe before the oldest such key (its clique holds
that key in its separator), or from the oldest existing key the new factors touch, up to the
newest; each of those timestamps gets its own group.  When that is half the window or more (ISAM2
itself re-eliminates everything, its batch step, from 65 % on), the smoother asks ISAM2 to
re-eliminate the whole window, every timestamp in its own group.
(Groups shared by keys of two timestamps would let COLAMD put a newer key before an older one in a
clique, and ``marginalizeLeaves`` cannot take a key that is not first in its clique: it drops the
value and leaves the key in the tree, the bug of GTSAM's own smoother fixed upstream in 2024.)

Timestamps are seconds (any origin, one per key; the keys of one keyframe share theirs).  Keys
older than ``newest - lag_s`` are marginalised after the update that makes them so, as GTSAM's
smoother does.

Factors linearised by the caller (``gtsam.LinearContainerFactor``, e.g.
:func:`solver.sweep_factor.linear_sweep_factor`: a Python ``CustomFactor`` in ISAM2 costs a copy of
the whole window's ``Values`` at every linearisation) can come with a ``rebuild`` function.  ISAM2
would only extrapolate them to first order; when an update relinearises one of their keys, the
smoother instead replaces each such factor by ``rebuild(estimate)``, built at the current estimate,
in the same update (ISAM2 moves its linearisation point of those keys to the same estimate).  So
they are relinearised as a ``CustomFactor`` would be.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Iterable, Sequence

import gtsam
import numpy as np


class FixedLagSmoother:
    """ISAM2 with a sliding window of ``lag_s`` seconds, time-ordered (see the module docstring).

    :param lag_s: window length, s.  :param relinearize_threshold: ISAM2's ``relinearizeThreshold``
    (the largest component of a variable's tangent step, rad or m, that is left linearised).
    :param factorization: ``"QR"`` (IMU graphs) or ``"CHOLESKY"``.  :param relinearize_skip: check
    for relinearisation every this many updates (ISAM2's ``relinearizeSkip``; the check reads the whole
    window's linear step).

    The estimate and covariance accessors are ISAM2's (``calculateEstimatePose3(key)``, ...,
    ``marginalCovariance(key)``), forwarded.
    """

    BATCH_SHARE = 0.5  # of the window: re-eliminate all of it (below ISAM2's own batch mark, 0.65)

    def __init__(self, lag_s: float, relinearize_threshold: float = 0.01, factorization: str = "QR",
                 relinearize_window_s: float | None = None, wildfire_threshold: float = 1e-7,
                 relinearize_skip: int = 1) -> None:
        if not lag_s > 0:
            raise ValueError(f"lag_s must be positive, got {lag_s!r}")
        if not relinearize_threshold > 0:
            raise ValueError(f"relinearize_threshold must be positive, got {relinearize_threshold!r}")
        if not (isinstance(relinearize_skip, int) and relinearize_skip >= 1):
            raise ValueError(f"relinearize_skip must be an integer >= 1, got {relinearize_skip!r}")
        self.lag_s = float(lag_s)
        self.skip = relinearize_skip
        self._updates = 0
        self.threshold = float(relinearize_threshold)
        self.relin_window_s = None if relinearize_window_s is None else float(relinearize_window_s)
        p = gtsam.ISAM2Params()
        p.setFactorization(factorization)
        p.setRelinearizeThreshold(self.threshold)
        p.enableRelinearization = False  # decided here, before each update (see the module docstring)
        p.findUnusedFactorSlots = True  # reuse the slots of marginalised factors: memory flat over hours
        gn = gtsam.ISAM2GaussNewtonParams()
        gn.setWildfireThreshold(wildfire_threshold)  # GTSAM's 1e-3 leaves sub-millimetre changes unpropagated
        p.setOptimizationParams(gn)
        self.isam = gtsam.ISAM2(p)
        self._times: list[float] = []  # distinct timestamps, increasing
        self._keys: list[list[int]] = []  # the keys of each timestamp
        self._time_of: dict[int, float] = {}
        self._dim: dict[int, int] = {}  # tangent dimension of each key in the window
        self.marginalised = 0  # keys marginalised so far
        self.relinearisations = 0  # updates that relinearised
        self.rebuilt = 0  # caller-linearised factors rebuilt at a new estimate so far
        self._rebuild: dict[int, tuple[tuple[int, ...], Callable]] = {}  # factor slot -> (keys, rebuild)
        self._slots_of: dict[int, list[int]] = {}  # key -> slots of its rebuildable factors

    def __len__(self) -> int:
        """Keys in the window."""
        return len(self._time_of)

    def _stamp(self, key: int, t: float, dim: int) -> None:
        i = bisect.bisect_left(self._times, t)
        if i < len(self._times) and self._times[i] == t:
            self._keys[i].append(key)
        else:
            self._times.insert(i, t)
            self._keys.insert(i, [key])
        self._time_of[key] = t
        self._dim[key] = dim

    def _to_relinearise(self) -> tuple[float | None, list[int]]:
        """The timestamp of the oldest key ISAM2 would relinearise now (None: none) and those keys;
        only keys within ``relinearize_window_s`` of the newest timestamp are candidates (the others
        are frozen)."""
        if not self._dim:
            return None, []
        keys = np.fromiter(self._dim.keys(), np.int64, len(self._dim))
        dims = np.fromiter(self._dim.values(), np.int64, len(self._dim))
        order = np.argsort(keys)  # VectorValues holds its keys in order
        delta = self.isam.getDelta().vector()
        d = dims[order]
        if int(d.sum()) != delta.size:  # pragma: no cover - a key ISAM2 does not hold
            raise RuntimeError(f"smoother window ({int(d.sum())} dims) and ISAM2's delta ({delta.size}) disagree")
        starts = np.concatenate([[0], np.cumsum(d)[:-1]])
        big = np.flatnonzero(np.maximum.reduceat(np.abs(delta), starts) >= self.threshold)
        if big.size == 0:
            return None, []
        lo = -np.inf if self.relin_window_s is None else self._times[-1] - self.relin_window_s
        fixed = self.isam.getFixedVariables()
        relin = [k for k in keys[order[big]].tolist() if self._time_of[k] >= lo and not fixed.count(k)]
        return (min(self._time_of[k] for k in relin) if relin else None), relin

    def _frozen(self) -> gtsam.KeyList | None:
        """The keys older than the relinearisation window (ISAM2's ``noRelinKeys``), or None."""
        if self.relin_window_s is None or not self._times:
            return None
        lo = self._times[-1] - self.relin_window_s
        keys = gtsam.KeyList()
        for t, ks in zip(self._times, self._keys):
            if t >= lo:
                break
            for k in ks:
                keys.push_back(k)
        return keys

    def update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
               stamps: Iterable[tuple[int, float] | tuple[int, float, int]],
               rebuild: Sequence[tuple[int, Callable[[gtsam.Values], gtsam.NonlinearFactor]]
                                 | tuple[int, Callable[[gtsam.Values], gtsam.NonlinearFactor], tuple[int, ...]]] = ()
               ) -> gtsam.ISAM2Result:
        """Add ``graph`` with the new variables ``values`` (each with its timestamp in ``stamps``,
        seconds), update, then marginalise the keys older than the newest timestamp minus the lag.
        ``rebuild``: ``(position in graph, function)`` for factors linearised by the caller; the
        function makes the factor again at an estimate (a ``gtsam.Values`` holding its keys).
        A caller that knows them can add each variable's tangent dimension to its stamp
        ``(key, seconds, dim)`` and the factor's keys to its rebuild entry ``(position, function,
        keys)`` (saves a lookup in GTSAM per entry)."""
        # what this update re-eliminates starts at the oldest of: the existing keys the new factors
        # touch, and the keyframe before the oldest key to relinearise
        touched = [self._time_of[k] for k in graph.keyVector() if k in self._time_of]
        self._updates += 1
        relin_t, relin_keys = self._to_relinearise() if self._updates % self.skip == 0 else (None, [])
        frozen = self._frozen() if relin_t is not None else None
        rebuild = list(rebuild)
        removed = self._rebuild_at_estimate(relin_keys, graph, rebuild) if relin_t is not None else []
        zero = None
        for st in stamps:
            if len(st) == 3:
                self._stamp(int(st[0]), float(st[1]), int(st[2]))
                continue
            if zero is None:
                zero = values.zeroVectors()
            self._stamp(int(st[0]), float(st[1]), int(zero.at(st[0]).size))
        start = min(touched) if touched else self._times[-1]
        if relin_t is not None:
            i = bisect.bisect_left(self._times, relin_t)
            start = min(start, self._times[max(0, i - 1)])
        cut = bisect.bisect_left(self._times, self._times[-1] - self.lag_s)
        first = bisect.bisect_left(self._times, start)
        # a large part to re-eliminate: re-eliminate all of it (ISAM2 then takes its batch step, at 65 %
        # of the variables, for sure), each timestamp in its own group
        everything = sum(len(k) for k in self._keys[first:]) >= self.BATCH_SHARE * len(self._time_of)
        if everything:
            first = 0
        # groups count the re-eliminated timestamps (COLAMD needs each below the number of variables):
        # the keys to marginalise first (0), then from `first` on one per timestamp
        lo, base = max(first, cut), int(first < cut)
        groups = gtsam.KeyGroupMap()
        for keys in self._keys[:cut]:
            for k in keys:
                groups.insert2(k, 0)
        for i in range(lo, len(self._keys)):  # (the keys between are not re-eliminated: no group needed)
            for k in self._keys[i]:
                groups.insert2(k, i - lo + base)
        up = gtsam.ISAM2UpdateParams()
        up.constrainedKeys = groups
        up.force_relinearize = relin_t is not None
        if frozen is not None:
            up.noRelinKeys = frozen
        if removed:
            up.removeFactorIndices = removed
        if everything:
            extra = gtsam.KeyList()
            for k in self._time_of:
                if not values.exists(k):
                    extra.push_back(k)
            up.extraReelimKeys = extra
        self.relinearisations += relin_t is not None
        result = self.isam.update(graph, values, up)
        if rebuild:
            slots = result.getNewFactorsIndices()
            for entry in rebuild:
                pos, fn = entry[0], entry[1]
                fkeys = entry[2] if len(entry) > 2 else tuple(graph.at(pos).keys())
                self._register(int(slots[pos]), fkeys, fn)
        if cut:
            self._marginalise(cut)
        return result

    def _register(self, slot: int, keys: tuple[int, ...], fn: Callable) -> None:
        self._rebuild[slot] = (keys, fn)
        for k in keys:
            self._slots_of.setdefault(k, []).append(slot)

    def _rebuild_at_estimate(self, relin_keys: list[int], graph: gtsam.NonlinearFactorGraph,
                             rebuild: list) -> list[int]:
        """Rebuild the caller-linearised factors on ``relin_keys`` at the current estimate: each new
        one is appended to ``graph`` (and to ``rebuild``, to be registered after the update); the
        slots of the old ones are returned, to be removed in the same update."""
        slots = sorted({s for k in relin_keys for s in self._slots_of.get(k, ())})
        if not slots:
            return []
        estimate = self.isam.calculateEstimate()
        for slot in slots:
            keys, fn = self._rebuild.pop(slot)
            for k in keys:
                self._slots_of[k].remove(slot)
            rebuild.append((graph.size(), fn, keys))
            graph.add(fn(estimate))
        self.rebuilt += len(slots)
        return slots

    def _marginalise(self, cut: int) -> None:
        leaves = gtsam.KeyList()
        for keys in self._keys[:cut]:
            for k in keys:
                leaves.push_back(k)
                del self._time_of[k], self._dim[k]
                for slot in self._slots_of.pop(k, ()):  # marginalised with the key
                    entry = self._rebuild.pop(slot, None)
                    for other in entry[0] if entry else ():
                        if other != k and slot in self._slots_of.get(other, ()):
                            self._slots_of[other].remove(slot)
                self.marginalised += 1
        self.isam.marginalizeLeaves(leaves)
        del self._times[:cut], self._keys[:cut]

    # ISAM2's accessors -------------------------------------------------------------------
    def calculateEstimatePose3(self, key: int) -> gtsam.Pose3:  # noqa: N802 - GTSAM's name
        return self.isam.calculateEstimatePose3(key)

    def calculateEstimateVector(self, key: int):  # noqa: N802
        return self.isam.calculateEstimateVector(key)

    def calculateEstimateConstantBias(self, key: int) -> gtsam.imuBias.ConstantBias:  # noqa: N802
        return self.isam.calculateEstimateConstantBias(key)

    def marginalCovariance(self, key: int):  # noqa: N802
        return self.isam.marginalCovariance(key)

    def getFactors(self) -> gtsam.NonlinearFactorGraph:  # noqa: N802
        return self.isam.getFactorsUnsafe()
