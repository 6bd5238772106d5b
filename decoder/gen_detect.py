"""Which base-station generation lights a device, told from its raw0 pulses.

LH1 base stations emit sync flashes of 3000-6500 ticks (62-135 us) every 400 000 ticks (or every
800 000 in the single-station 60 Hz mode).  More than ``LH1_SYNCS`` such flashes spaced like that
mean LH1; ``LH2_PULSES`` pulses without that mean LH2 (whose sweeps the FPGA also reports as pulses
while it is in raw0 mode).  The same rule as libsurvive's ``handle_lightcap``.
"""

from __future__ import annotations

UNKNOWN = -1
LH1 = 1
LH2 = 2

LH1_SYNCS = 10
LH2_PULSES = 500
_SPACINGS = (400_000, 800_000)
_TOL = 0.05


class GenerationDetector:
    __slots__ = ("generation", "_sync_times", "_hits", "_pulses")

    def __init__(self) -> None:
        self.generation = UNKNOWN
        self._sync_times: list[int] = []
        self._hits = 0
        self._pulses = 0

    def push(self, start: int, length: int) -> int:
        """Feed one pulse (48 MHz ticks); returns the generation decided so far."""
        if self.generation != UNKNOWN:
            return self.generation
        self._pulses += 1
        if 3000 <= length <= 6500:
            for prev in self._sync_times:
                d = start - prev
                if any(abs(d - s) <= s * _TOL for s in _SPACINGS):
                    self._hits += 1
                    break
            self._sync_times.append(start)
            if len(self._sync_times) > 4:
                del self._sync_times[0]
            if self._hits > LH1_SYNCS:
                self.generation = LH1
        if self.generation == UNKNOWN and self._pulses > LH2_PULSES:
            self.generation = LH2
        return self.generation

    def decide(self, generation: int) -> None:
        """Set the generation from outside (the host switched the device to raw1, raw1 data seen)."""
        if self.generation == UNKNOWN:
            self.generation = generation
