"""Sweep grouping: a device's stream of ``angle`` events into *solve windows*.

Angles arrive one sensor hit at a time (:class:`decoder.events.SweepAngle`; ``lighthouse`` = LH1
station 0/1 or LH2 channel, ``axis`` = LH1 x/y sweep or LH2 plane 0/1, ``timecode`` in 48 MHz
device ticks).  They are grouped in two steps:

1. **Sweeps.**  The hits of one ``(lighthouse, axis)`` form a sweep until a hit arrives more than
   ``sweep_gap_ticks`` (default 3 ms) after the sweep's last hit; the sweep is then *closed*.  (A
   rotor crosses a device in well under a millisecond, and the next sweep of the same key is at least
   8.3 ms later on LH1, one rotor turn on LH2.)
2. **Solve windows.**  When a closed sweep completes a station's pair (its other axis has a sweep
   not used for a window yet, no older than ``window_ticks``; on LH1 no older than half of it, so
   that x pairs with the y sweep that follows it), a :class:`SolveWindow` is emitted: the
   most recent sweep of every ``(lighthouse, axis)`` whose mean time lies within ``window_ticks``
   before the closing sweep's last hit.  Older sweeps are *stale* and left out (counted).  So there
   is one solve per station pass: LH1 ~60 Hz with two stations (each solve sees both stations'
   latest x and y sweeps), LH2 ~50 Hz per channel.

``window_ticks`` defaults per generation to one full schedule: LH1 one cycle of four sweeps
(1 600 000 ticks = 33.3 ms), LH2 one rotor turn of the slowest channel plus 5 %
(1 007 000 ticks = 21 ms).

A window's reference time (``timecode``) is its newest hit; ``hit_timecode`` keeps every hit's own
time so a solver can compensate motion within the window.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from decoder.events import SweepAngle
from decoder.timecode import TICKS_PER_SECOND
from solver.measurements import AngleMeasurements

LH1_WINDOW_TICKS = 1_600_000
"""One LH1 cycle (four 8.33 ms sweeps), 48 MHz ticks."""
LH2_WINDOW_TICKS = 1_007_000
"""One rotor turn of the slowest LH2 channel (50.05 Hz) plus 5 %, 48 MHz ticks."""
DEFAULT_SWEEP_GAP_TICKS = 144_000
"""3 ms: a silence this long closes a sweep."""


def default_window_ticks(generation: int) -> int:
    return LH1_WINDOW_TICKS if generation == 1 else LH2_WINDOW_TICKS


@dataclass(frozen=True)
class GroupingOptions:
    """:param window_ticks: solve window length in 48 MHz ticks (None: per generation, see the module
        docstring).  :param sweep_gap_ticks: silence that closes a sweep."""

    window_ticks: int | None = None
    sweep_gap_ticks: int = DEFAULT_SWEEP_GAP_TICKS


@dataclass
class Sweep:
    """The hits of one ``(lighthouse, axis)`` pass; times in 48 MHz ticks."""

    lighthouse: int
    axis: int
    sensors: list[int] = field(default_factory=list)
    angles: list[float] = field(default_factory=list)
    timecodes: list[int] = field(default_factory=list)
    paired: bool = False
    serial: int = 0

    @property
    def last(self) -> int:
        """The newest hit (ticks); computed once per length of the hit list."""
        t = self.__dict__.get("_last")
        if t is None or self.__dict__.get("_nl") != len(self.timecodes):
            t = int(np.max(self.timecodes))
            self.__dict__["_last"], self.__dict__["_nl"] = t, len(self.timecodes)
        return t

    def _known(self, last: int, mean_time: float) -> Sweep:
        """Set :attr:`last` and :attr:`time` already known to the caller (the grouper has them for
        every sweep of a stretch at once)."""
        n = len(self.timecodes)
        self.__dict__.update(_last=int(last), _nl=n, _time=float(mean_time), _n=n)
        return self

    @property
    def time(self) -> float:
        """Mean hit time (ticks); computed once (a closed sweep does not change)."""
        t = self.__dict__.get("_time")
        if t is None or self.__dict__.get("_n") != len(self.timecodes):
            t = float(np.mean(self.timecodes))
            self.__dict__["_time"], self.__dict__["_n"] = t, len(self.timecodes)
        return t


@dataclass(frozen=True)
class SolveWindow:
    """The angles of one solve.

    :param timecode: reference time, the newest hit (48 MHz ticks, the device's 64-bit clock).
    :param meas: the angles; ``meas.station`` is the ``lighthouse`` of the angle events.
    :param hit_timecode: (M,) each measurement's own hit time (ticks).
    :param trigger: the lighthouse whose completed pair triggered this window.
    :param stale_sweeps: sweeps left out because they were older than the window.
    """

    device: str
    generation: int
    timecode: int
    meas: AngleMeasurements
    hit_timecode: npt.NDArray[np.int64]
    trigger: int
    stale_sweeps: int = 0

    def dt_s(self) -> npt.NDArray[np.float64]:
        """(M,) hit time minus the reference time, seconds (<= 0)."""
        return (self.hit_timecode - self.timecode).astype(float) / TICKS_PER_SECOND

    def sweep_index(self) -> npt.NDArray[np.int64]:
        """(M,) index of the (lighthouse, axis) sweep each measurement belongs to."""
        keys = self.meas.station * 2 + self.meas.axis
        _, inv = np.unique(keys, return_inverse=True)
        return inv.astype(np.int64)


class SweepGrouper:
    """Per-device grouping of angle events into :class:`SolveWindow` (see the module docstring).

    ``push(angle)`` returns the windows the angle completes (usually none); ``flush()`` closes the
    open sweeps at the end of a stream.  Non-finite angles are kept (the solver drops them with a
    count); events of another device or of a second generation are counted in ``rejected``.
    """

    def __init__(self, device: str, options: GroupingOptions = GroupingOptions()) -> None:
        self.device = device
        self.options = options
        self.generation: int | None = None
        self.window_ticks: int | None = options.window_ticks
        self._open: dict[tuple[int, int], Sweep] = {}
        self._latest: dict[tuple[int, int], Sweep] = {}
        self._carry: tuple | None = None  # push_columns: hits of sweeps still open
        self.closed: list[Sweep] = []  # push: sweeps closed since the caller last took them
        self._serial = 0
        self.windows = 0
        self.sweeps = 0
        self.stale_sweeps = 0
        self.rejected = 0

    def push(self, ev: SweepAngle) -> list[SolveWindow]:
        if ev.device != self.device or ev.gen not in (1, 2) or (self.generation is not None
                                                               and ev.gen != self.generation):
            self.rejected += 1
            return []
        if self.generation is None:
            self.generation = int(ev.gen)
            if self.window_ticks is None:
                self.window_ticks = default_window_ticks(self.generation)
        tc = int(ev.timecode)
        out: list[SolveWindow] = []
        gap = self.options.sweep_gap_ticks
        if self._open:
            for k in [k for k, s in self._open.items() if tc - s.timecodes[-1] > gap]:
                sw_closed = self._open.pop(k)
                self.closed.append(sw_closed)
                out.extend(self._close(sw_closed))
        key = (int(ev.lighthouse), int(ev.axis))
        sw = self._open.get(key)
        if sw is None:
            self._serial += 1
            sw = self._open[key] = Sweep(key[0], key[1], serial=self._serial)
        sw.sensors.append(int(ev.sensor))
        sw.angles.append(float(ev.angle))
        sw.timecodes.append(tc)
        return out

    def open_since(self) -> int | None:
        """The oldest hit of a sweep still open (ticks), or None."""
        t = [s.timecodes[0] for s in self._open.values()]
        if self._carry is not None and len(self._carry[0]):
            t.append(int(self._carry[0].min()))
        return int(min(t)) if t else None

    def take_closed(self) -> list[Sweep]:
        """The sweeps :meth:`push` closed since the last call."""
        out, self.closed = self.closed, []
        return out

    def flush(self) -> list[SolveWindow]:
        """Close every open sweep (end of the stream); the windows they complete."""
        return self.flush_sweeps()[0]

    def flush_sweeps(self) -> tuple[list[SolveWindow], list[Sweep]]:
        """As :meth:`flush`, with the sweeps closed."""
        out: list[SolveWindow] = []
        closed: list[Sweep] = []
        for k in sorted(self._open, key=lambda k: self._open[k].timecodes[-1]):
            closed.append(self._open[k])
            out.extend(self._close(self._open[k]))
        self._open.clear()
        if self._carry is not None:
            tc, lh, ax, se, an = self._carry
            self._carry = None
            w, sw = self._segments(tc, lh, ax, se, an, final=True)
            out.extend(w)
            closed.extend(sw)
        return out, closed

    def push_columns(self, timecode: npt.ArrayLike, lighthouse: npt.ArrayLike, axis: npt.ArrayLike,
                     sensor: npt.ArrayLike, angle: npt.ArrayLike, gen: npt.ArrayLike
                     ) -> tuple[list[SolveWindow], list[Sweep]]:
        """The columnar form of :meth:`push` for a stretch of this device's angles (same units and
        rules): ``(windows, sweeps closed)``.  Sweeps still open at the stretch's end are carried
        into the next call (or :meth:`flush_sweeps`)."""
        tc = np.asarray(timecode, np.int64)
        gen = np.asarray(gen)
        if tc.size == 0:
            return [], []
        if self.generation is None:
            g0 = gen[(gen == 1) | (gen == 2)]
            if g0.size == 0:
                self.rejected += int(tc.size)
                return [], []
            self.generation = int(g0[0])
            if self.window_ticks is None:
                self.window_ticks = default_window_ticks(self.generation)
        keep = gen == self.generation
        self.rejected += int(tc.size - np.count_nonzero(keep))
        parts = [np.asarray(a)[keep] for a in (timecode, lighthouse, axis, sensor, angle)]
        parts = [parts[0].astype(np.int64), parts[1].astype(np.int64), parts[2].astype(np.int64),
                 parts[3].astype(np.int64), parts[4].astype(float)]
        if self._carry is not None:
            parts = [np.concatenate([c, p]) for c, p in zip(self._carry, parts)]
            self._carry = None
        return self._segments(*parts, final=False)

    def _segments(self, tc, lh, ax, se, an, final: bool) -> tuple[list[SolveWindow], list[Sweep]]:
        order = np.argsort(tc, kind="stable")
        tc, lh, ax, se, an = tc[order], lh[order], ax[order], se[order], an[order]
        gap = self.options.sweep_gap_ticks
        key = lh * 2 + ax
        idx = np.argsort(key, kind="stable")  # by key, time order within a key
        k_sorted = key[idx]
        t_sorted = tc[idx]
        brk = np.flatnonzero((np.diff(k_sorted) != 0) | (np.diff(t_sorted) > gap)) + 1
        starts = np.concatenate([[0], brk])
        ends = np.concatenate([brk, [idx.size]])
        seg_last = t_sorted[ends - 1]
        # a sweep closes at the first hit (any key) more than `gap` after its last hit
        nxt = np.searchsorted(tc, seg_last + gap, side="right")
        closed = nxt < tc.size
        if final:
            close_t = np.where(closed, tc[np.minimum(nxt, tc.size - 1)], seg_last + gap)
            closed[:] = True
        else:
            close_t = np.where(closed, tc[np.minimum(nxt, tc.size - 1)], 0)
        windows: list[SolveWindow] = []
        sweeps: list[Sweep] = []
        seq = np.flatnonzero(closed)
        seq = seq[np.lexsort((seg_last[seq], close_t[seq]))]
        seg_mean = np.add.reduceat(t_sorted.astype(np.float64), starts) / (ends - starts)
        for i in seq.tolist():
            h = idx[starts[i]:ends[i]]
            self._serial += 1
            sw = Sweep(int(lh[h[0]]), int(ax[h[0]]), se[h], an[h], tc[h], serial=self._serial)._known(
                seg_last[i], seg_mean[i])
            sweeps.append(sw)
            windows.extend(self._close(sw))
        if not final and not np.all(closed):
            rest = np.sort(np.concatenate([idx[starts[i]:ends[i]] for i in np.flatnonzero(~closed)]))
            self._carry = (tc[rest], lh[rest], ax[rest], se[rest], an[rest])
        return windows, sweeps

    def _close(self, sw: Sweep) -> list[SolveWindow]:
        self.sweeps += 1
        self._latest[(sw.lighthouse, sw.axis)] = sw
        other = self._latest.get((sw.lighthouse, 1 - sw.axis))
        W = self.window_ticks or LH2_WINDOW_TICKS
        # LH1 sweeps x then y 8.3 ms apart; the y sweep of the previous pass is 25 ms before an x.
        # Pairing x with that one (a capture starting between a station's x and y) would stay out of
        # phase for good: every window of that station would span the whole cycle.
        pair = W // 2 if self.generation == 1 else W
        if other is None or other.paired or abs(sw.time - other.time) > pair:
            return []
        sw.paired = other.paired = True
        ref = sw.last
        parts = []
        stale = 0
        for s in self._latest.values():
            if ref - s.time <= W:
                parts.append(s)
            elif not s.paired:
                stale += 1
        self.stale_sweeps += stale
        n = sum(len(s.sensors) for s in parts)
        station = np.empty(n, np.int64)
        sensor = np.empty(n, np.int64)
        axis = np.empty(n, np.int64)
        angle = np.empty(n)
        hit = np.empty(n, np.int64)
        i = 0
        for s in sorted(parts, key=lambda s: (s.lighthouse, s.axis)):
            j = i + len(s.sensors)
            station[i:j] = s.lighthouse
            axis[i:j] = s.axis
            sensor[i:j] = s.sensors
            angle[i:j] = s.angles
            hit[i:j] = s.timecodes
            i = j
        self.windows += 1
        return [SolveWindow(self.device, self.generation or 0, ref,
                            AngleMeasurements(station, sensor, axis, angle), hit, sw.lighthouse, stale)]
