"""Units every layer shares (the decoder may import this module, as it does ``solver.se3``).

``TICKS_PER_SECOND``: the lighthouse device clock, 48 MHz; every ``timecode`` and every ``*_ticks``
value of the project counts these ticks.
"""

from __future__ import annotations

TICKS_PER_SECOND = 48_000_000

#: standard gravity, m/s^2; the world is z up, so gravity is ``(0, 0, -GRAVITY_M_S2)``
GRAVITY_M_S2 = 9.80665
