"""LH1 (Vive 1.0 base stations): raw light pulses of one device to sweep angles and OOTX bits.

The decision rules are those of libsurvive's default "StateBased" disambiguator
(``src/disambiguator_statebased.c``) and its angle step (``src/survive_process_gen1.c``), whose
``A`` lines are the oracle; written anew here.

**Syncs.** Every base station flashes a sync pulse whose length codes three bits,
``acode = skip<<2 | data<<1 | axis``, nominally ``2750 + 500*acode`` ticks long (a pulse of
2550..6549 ticks is acode ``(len - 2550) // 500``).  ``axis`` tells which rotor sweeps next
(0 = the x sweep, 1 = the y sweep), ``skip`` that this station does *not* sweep, ``data`` is one
bit of its OOTX stream.

**Schedule** (ticks, 48 MHz; one cycle is 1.6 M ticks = 33.3 ms, 0.8 M in single-station mode):

====== ===================================== ============================
offset  syncs (station 1 first, 0 after 20k)  then, for 360 k ticks
====== ===================================== ============================
0       1: acode 4 (skip), 0: acode 0          station 0 sweeps x
400 k   1: acode 5 (skip), 0: acode 1          station 0 sweeps y
800 k   1: acode 0, 0: acode 4 (skip)          station 1 sweeps x
1.2 M   1: acode 1, 0: acode 5 (skip)          station 1 sweeps y
====== ===================================== ============================

Stations are numbered as libsurvive numbers them: ``lighthouse`` 1 is the one whose sync comes
first in each 400 k window ("B", the master in a two-station setup), 0 the one 20 k ticks later.
With a single station (mode A, 60 Hz) the first half of the table repeats every 800 k ticks.

**Lock.** The first 200 pulses are ignored (they are often partial).  Pulses of 2250..6750 ticks
are taken as sync candidates; overlapping ones form one sync (start = the earliest start,
length = the longest).  The last 12 syncs are tested against each place in the schedule (and
against the 60 Hz schedule); a place that explains all 12 (length within 500 ticks of the
expected acode with or without the data bit, time within 500 ticks) locks the state machine.

**Tracking.** Each pulse is placed in the schedule by its centre time; a change of window closes
the previous one.  Leaving a sync window re-anchors that station's cycle offset to the sync's start
and yields its data bit; leaving a sweep window yields the sweep's hits: per sensor the longest
pulse (< 10000 ticks), kept only if its length is within ``[avg/4, 3*avg]`` of that sweep's mean
length (mean over hits longer than 100 ticks).  A confidence score rises by one per matching sync
pulse (to 100) and falls by 3 per sync pulse that matches neither acode (more than 800 ticks off),
by one per sweep hit longer than 3000 ticks and by 10 per second of silence; the lock is lost
(``lost``) when a mismatching sync pulse meets a confidence below 3, after a silence longer than
the confidence allows, or when the confidence sinks below ``LOST_CONFIDENCE`` (-100; an addition
to libsurvive's rules, for a schedule that slipped so far that its syncs land in sweep windows).
Output (angles and OOTX bits) flows only while the confidence is above 80.

**Angle.** ``timeinsweep`` = hit centre (``start + length // 2``) minus the start of the sweeping
station's own sync; ``angle = (timeinsweep - 200000) * pi / 400000`` radians (0 = straight ahead
of the station, at 200 k ticks = 4.17 ms; the angle grows with time, i.e. in the rotor's
direction); hits later than 400 k ticks are rejected (``late_hits``).  libsurvive's reprojection
(``solver.model_lh1``) takes this convention: zero calibration gives x = -atan2(X, -Z),
y = atan2(Y, -Z) in the station frame.

All times are 48 MHz ticks, 64-bit.

**Implementation.** The state machine is compiled: ``decoder.kernels_lh1`` (numba) holds every rule
above, over an int64 state vector.  :class:`Lh1Disambiguator` owns that state, the output buffers
and the per-station :class:`decoder.ootx.OotxDecoder` (the kernels collect the OOTX data bits, about
120 per second per station, and the Python framer assembles them); ``push`` / ``pulse`` feed one pulse,
:meth:`Lh1Disambiguator.run` whole columns, through the same kernel step.
"""

from __future__ import annotations

import numpy as np

from decoder import kernels_lh1 as K
from decoder.events import SweepAngle
from decoder.kernels_lh1 import (  # noqa: F401  (re-exported: the constants of the rules above)
    ANGLE_PER_TICK,
    CAPTURE_WINDOW,
    LIGHT_MIN_LENGTH,
    LOST_CONFIDENCE,
    LOWER_SYNC_TIME,
    PULSE_WINDOW,
    STABILIZE_PULSES,
    SWEEP_MAX_LENGTH,
    SYNC_HISTORY_LEN,
    TICKS_PER_SECOND,
    TIMECENTER_TICKS,
    UPPER_SYNC_TIME,
    acode_of_length,
    acode_timing,
)
from decoder.ootx import OotxDecoder, feed_station_bits

__all__ = ["Lh1Disambiguator", "acode_of_length", "acode_timing", "STATE_NAMES", "LOST_CONFIDENCE"]

STATE_NAMES = (
    "unknown", "wait B acode4", "wait A acode0", "sweep A x", "wait B acode5", "wait A acode1",
    "sweep A y", "wait B acode0", "wait A acode4", "sweep B x", "wait B acode1", "wait A acode5",
    "sweep B y", "end",
)

CHUNK = 4096
"""Angles the output buffer holds per kernel call (a longer run of pulses takes several calls)."""
_BITS_CAP = 1024
_INT_LIMIT = 1 << 62  # pulse fields beyond this are rejected (the kernel computes in int64)


def _counter(index: int, doc: str) -> property:
    return property(lambda self: int(self.st[index]), doc=doc)


class Lh1Disambiguator:
    """The LH1 state machine of one device.

    ``pulse(light_pulse)`` (or ``push(timecode, sensor, length)``; ticks, ``sensor`` the model
    index; Python ints) takes one pulse and returns ``[]`` or a list of outputs: ``SweepAngle``
    events (gen 1) and ``("ootx", lighthouse, BaseStationCalibration)`` when a station's OOTX frame
    completes with a good CRC.  :meth:`run` takes whole int64 columns.  OOTX bits: each sync of a
    station that is left while confident gives its data bit to that station's decoder
    (``ootx[lighthouse]``); once bits flow, a sync window passed without a pulse or left without
    confidence, or skipped over (also after a sweep window, and every whole cycle of a dark gap),
    gives an unknown bit (``missed_bits``), so that a short dropout costs its bits and not the whole
    frame's alignment; a lost lock marks a break in each station's stream (``decoder.ootx.BREAK``).

    Counters: ``ignored`` (pulses before stabilising), ``bad_sensor``, ``lost`` (lock lost),
    ``locks``, ``sync_errors`` (sync pulses matching no acode), ``rejected_hits`` (sweep hits
    outside ``[avg/4, 3*avg]`` or with no locked confidence), ``late_hits``, ``angles``, ``syncs``,
    ``out_of_order``, ``missed_bits``.

    ``legacy``: the rules of libsurvive before 2020 (see :func:`decoder.kernels_lh1.new_state`).
    """

    __slots__ = ("device", "sensor_count", "legacy", "st", "ootx", "_out_i", "_out_f", "_bits")

    def __init__(self, sensor_count: int = 32, legacy: bool = False, device: str = "") -> None:
        self.device = device
        self.sensor_count = sensor_count
        self.legacy = legacy
        self.st = K.new_state(sensor_count, legacy)
        self.ootx: dict[int, OotxDecoder] = {}  # per lighthouse (0/1)
        ns = int(self.st[K.S_NSENS])
        self._out_i = np.zeros((6, CHUNK + ns), np.int64)
        self._out_f = np.zeros(CHUNK + ns, np.float64)
        self._bits = np.zeros((4, _BITS_CAP + K.BITS_PER_EVENT), np.int64)

    # ----------------------------------------------------------------- status
    ignored = _counter(K.S_IGNORED, "pulses ignored before stabilising")
    bad_sensor = _counter(K.S_BAD_SENSOR, "pulses of a sensor outside 0..sensor_count-1")
    lost = _counter(K.S_LOST, "times the lock was lost")
    locks = _counter(K.S_LOCKS, "times the schedule was locked")
    sync_errors = _counter(K.S_SYNC_ERRORS, "sync pulses matching no acode")
    rejected_hits = _counter(K.S_REJECTED_HITS, "sweep hits outside [avg/4, 3*avg] or not confident")
    late_hits = _counter(K.S_LATE_HITS, "sweep hits later than 400k ticks")
    angles = _counter(K.S_ANGLES, "angles emitted")
    syncs = _counter(K.S_SYNCS, "syncs whose data bit was taken")
    out_of_order = _counter(K.S_OUT_OF_ORDER, "pulses earlier than the one before")
    missed_bits = _counter(K.S_MISSED_BITS, "unknown OOTX bits (sync windows without a pulse)")
    state = _counter(K.S_STATE, "index into STATE_NAMES; 0 = not locked")
    confidence = _counter(K.S_CONF, "lock confidence (angles flow above 80)")
    stabilize = _counter(K.S_STAB, "pulses seen towards the 200 ignored at the start")
    failures = _counter(K.S_FAIL, "unlocked pulses that did not lock")
    last_ts = _counter(K.S_LAST_TS, "start of the last pulse taken, ticks")

    @property
    def single_60hz(self) -> bool:
        """Locked to the single-station 60 Hz schedule (mode A)."""
        return bool(self.st[K.S_SINGLE60])

    @property
    def mod_offset(self) -> tuple[int, int]:
        """Each station's cycle offset, ticks."""
        return int(self.st[K.S_MOD0]), int(self.st[K.S_MOD0 + 1])

    @property
    def locked(self) -> bool:
        """The state machine knows where in the schedule it is (not necessarily confident yet)."""
        return self.st[K.S_STATE] != 0

    @property
    def emitting(self) -> bool:
        """Angles and OOTX bits flow (locked with confidence above 80)."""
        st = self.st
        return bool(st[K.S_STATE] != 0 and st[K.S_CONF] > 80)

    @property
    def state_name(self) -> str:
        return STATE_NAMES[self.state]

    # ----------------------------------------------------------------- OOTX
    def _feed_bits(self, nbits: int, out: list) -> None:
        """The kernel's OOTX bits into the stations' decoders; ``(order, lighthouse, cal)`` per
        completed frame into ``out``."""
        out.extend(feed_station_bits(self._bits[:, :nbits], self.ootx, 1))

    # ----------------------------------------------------------------- one pulse
    def push(self, ts: int, sensor: int, length: int) -> list:
        """One pulse: start ``ts`` and ``length`` in ticks, ``sensor`` the model sensor index.

        Returns ``[]`` or a list of ``SweepAngle`` and ``("ootx", lighthouse, calibration)``.
        Raises ``TypeError`` for a value that is not an int, ``OverflowError`` beyond +-2**62."""
        if type(ts) is not int or type(sensor) is not int or type(length) is not int:
            raise TypeError(f"pulse fields {ts!r}, {sensor!r}, {length!r} are not all ints")
        if not (-_INT_LIMIT < ts < _INT_LIMIT and -_INT_LIMIT < length < _INT_LIMIT
                and -_INT_LIMIT < sensor < _INT_LIMIT):
            raise OverflowError("pulse field out of range")
        r = K.lh1_one(self.st, ts, sensor, length, self._out_i, self._out_f, self._bits)
        if not r:
            return _NONE
        out: list = []
        na = r >> 8
        if na:
            dev = self.device
            oi = self._out_i[:, :na].tolist()
            for lh, s, axis, tc, ln, a in zip(oi[0], oi[1], oi[2], oi[3], oi[4], self._out_f[:na].tolist()):
                out.append(_new(SweepAngle, (dev, 1, lh, s, axis, tc, a, ln)))
        nb = r & 0xFF
        if nb:
            cals: list = []
            self._feed_bits(nb, cals)
            for _, lh, cal in cals:
                out.append(("ootx", lh, cal))
        return out

    def pulse(self, ev: tuple) -> list:
        """One ``LightPulse`` (or a tuple ``(device, timecode, sensor, hw_sensor, length)``)."""
        return self.push(ev[1], ev[2], ev[4])

    # ----------------------------------------------------------------- columns
    def run(self, ts: np.ndarray, sensor: np.ndarray, length: np.ndarray, order: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, list]:
        """Pulses as C-contiguous int64 columns (capture order; ``order`` is copied to the outputs).

        Returns ``(rows, angle, ootx)``: ``rows`` int64 ``(6, n)`` with the rows of
        ``decoder.kernels_lh1`` (``O_LH``, ``O_SENSOR``, ``O_AXIS``, ``O_TC``, ``O_LEN``,
        ``O_ORDER``), ``angle`` float64 ``(n,)``, and ``ootx`` a list of
        ``(order, lighthouse, BaseStationCalibration)`` for the frames completed."""
        n = len(ts)
        st = self.st
        parts_i: list[np.ndarray] = []
        parts_f: list[np.ndarray] = []
        ootx: list = []
        i = 0
        while i < n:
            i = K.lh1_run(st, ts, sensor, length, order, i, self._out_i, self._out_f, self._bits)
            na = int(st[K.S_NOUT])
            if na:
                parts_i.append(self._out_i[:, :na].copy())
                parts_f.append(self._out_f[:na].copy())
            nb = int(st[K.S_NBITS])
            if nb:
                self._feed_bits(nb, ootx)
        if not parts_i:
            return np.zeros((6, 0), np.int64), np.zeros(0, np.float64), ootx
        if len(parts_i) == 1:
            return parts_i[0], parts_f[0], ootx
        return np.concatenate(parts_i, axis=1), np.concatenate(parts_f), ootx


_NONE: list = []
_new = tuple.__new__
