"""Which base-station generation lights a device, told from its raw0 pulses (the one rule).

LH1 base stations emit sync flashes of 3000-6500 ticks (62-135 us at 48 MHz) every 400 000 ticks
(120 Hz, two stations) or every 800 000 (60 Hz, one station).  Each flash reaches many sensors at
once, so the spacing is measured per sensor: a sync-length pulse on a sensor whose previous
sync-length pulse came 400 000 or 800 000 ticks (+-5 %) earlier is one LH1 signature.  The
device is LH1 at the ``LH1_SYNCS + 2``-th signature (libsurvive's post-incremented count passing
``LH1_SYNCS``) and LH2 once it has seen more than ``LH2_PULSES`` pulses without that (LH2 base
stations run below 55 Hz and cannot produce the signature; the FPGA reports their sweeps as
pulses too while it is in raw0 mode).  The decision follows the light only, never the device's
model.  The same rule as libsurvive's ``handle_lightcap`` (survive_disambiguator.c).

The state lives in a slice of the device's int64 state vector (``decoder.kernels_usb``) starting
at ``base``: ``G_GEN`` (-1 unknown, 1 LH1, 2 LH2), ``G_HITS``, ``G_PULSES`` and the last
sync-length pulse start per hardware sensor id (``G_LAST`` + id, -1 none).  ``push`` is the
compiled rule the report kernels call; ``GenerationDetector`` runs the same kernel on a state of
its own (tests, tools).
"""

from __future__ import annotations

import numpy as np
from numba import njit

UNKNOWN = -1
LH1 = 1
LH2 = 2

LH1_SYNCS = 10          # signatures beyond this count (post-incremented, as libsurvive) mean LH1
LH2_PULSES = 500        # more pulses than this without the LH1 signature mean LH2
SYNC_MIN_TICKS = 3000   # sync-flash pulse length, ticks: SYNC_MIN_TICKS <= length < SYNC_MAX_TICKS
SYNC_MAX_TICKS = 6500
SPACING_120HZ_TICKS = 400_000
SPACING_60HZ_TICKS = 800_000
SPACING_TOLERANCE = 0.05

G_GEN = 0
G_HITS = 1
G_PULSES = 2
G_LAST = 3
N_SENSOR_IDS = 256      # hardware sensor ids are one byte
STATE_SIZE = G_LAST + N_SENSOR_IDS

_LO120 = SPACING_120HZ_TICKS * (1 - SPACING_TOLERANCE)
_HI120 = SPACING_120HZ_TICKS * (1 + SPACING_TOLERANCE)
_LO60 = SPACING_60HZ_TICKS * (1 - SPACING_TOLERANCE)
_HI60 = SPACING_60HZ_TICKS * (1 + SPACING_TOLERANCE)


def reset(st: np.ndarray, base: int) -> None:
    """Put the detector state at ``st[base : base + STATE_SIZE]`` back to 'unknown'."""
    st[base:base + STATE_SIZE] = 0
    st[base + G_GEN] = UNKNOWN
    st[base + G_LAST:base + G_LAST + N_SENSOR_IDS] = -1


@njit(cache=True, nogil=True, _nrt=False)
def push(st, base, hw_sensor, start, length):
    """Feed one raw0 pulse (hardware sensor id, start and length in 48 MHz ticks, start monotonic
    64-bit); returns the generation decided so far (-1, 1 or 2)."""
    gen = st[base + G_GEN]
    if gen != UNKNOWN:
        return gen
    st[base + G_PULSES] += 1
    if SYNC_MIN_TICKS <= length < SYNC_MAX_TICKS and 0 <= hw_sensor < N_SENSOR_IDS:
        slot = base + G_LAST + hw_sensor
        prev = st[slot]
        st[slot] = start
        if prev >= 0:
            d = start - prev
            if _LO120 < d < _HI120 or _LO60 < d < _HI60:
                hits = st[base + G_HITS]
                st[base + G_HITS] = hits + 1
                if hits > LH1_SYNCS:
                    st[base + G_GEN] = LH1
                    return LH1
    if st[base + G_PULSES] > LH2_PULSES:
        st[base + G_GEN] = LH2
    return st[base + G_GEN]


class GenerationDetector:
    """The rule on a state of its own: ``push(hw_sensor, start, length)`` -> generation."""

    __slots__ = ("_st",)

    def __init__(self) -> None:
        self._st = np.zeros(STATE_SIZE, np.int64)
        reset(self._st, 0)

    @property
    def generation(self) -> int:
        return int(self._st[G_GEN])

    def push(self, hw_sensor: int, start: int, length: int) -> int:
        return int(push(self._st, 0, hw_sensor, start, length))

    def decide(self, generation: int) -> None:
        """Set the generation from outside (the host switched the device to raw1, raw1 data seen)."""
        if self._st[G_GEN] == UNKNOWN:
            self._st[G_GEN] = generation
