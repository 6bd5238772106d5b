"""Units every layer shares (the decoder may import this module, as it does ``solver.se3``).

``TICKS_PER_SECOND``: the lighthouse device clock, 48 MHz; every ``timecode`` and every ``*_ticks``
value of the project counts these ticks.
"""

from __future__ import annotations

TICKS_PER_SECOND = 48_000_000
