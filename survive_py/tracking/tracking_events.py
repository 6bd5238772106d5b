"""Tracking-health events: what happened to a station or a device during tracking.

One record type, shared by every producer (the station monitor, the estimators' lost/regained
logic, the OOTX decoder) and every consumer (`track` stderr, `health`'s ``events`` list, the
robot-cell calibration's stop exclusions).  Times are device timecodes in 48 MHz ticks (the
64-bit extended clock of the device that saw it); ``host_s`` is the capture's host clock in
seconds where known.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

#: Event kinds.  ``station_moved`` carries ``lighthouse``, ``shift_m`` (metres) and
#: ``rotation_deg``; ``tracking_lost`` / ``tracking_regained`` carry ``device``;
#: ``ootx_changed`` carries ``lighthouse``.
EVENT_KINDS = (
    "station_moved",
    "tracking_lost",
    "tracking_regained",
    "ootx_changed",
    "station_stale",  # a loaded stations file / libsurvive .json pose that no longer fits, at start-up
)


@dataclass(frozen=True)
class TrackingEvent:
    """One health event.  ``timecode`` is in 48 MHz ticks; distances in metres; angles in degrees."""

    kind: str
    timecode: int
    device: str | None = None
    lighthouse: int | None = None
    shift_m: float | None = None
    rotation_deg: float | None = None
    host_s: float | None = None
    detail: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"unknown tracking event kind {self.kind!r}; known: {', '.join(EVENT_KINDS)}")

    def as_dict(self) -> dict:
        """JSON-ready form: ``kind`` and ``timecode`` always, other fields only when set."""
        d = {k: v for k, v in asdict(self).items() if v not in (None, "", {})}
        d.setdefault("kind", self.kind)
        d.setdefault("timecode", self.timecode)
        return d

    def message(self) -> str:
        """One line for stderr."""
        parts = [self.kind, f"at timecode {self.timecode}"]
        if self.device:
            parts.append(f"device {self.device}")
        if self.lighthouse is not None:
            parts.append(f"lighthouse {self.lighthouse}")
        if self.shift_m is not None:
            parts.append(f"shift {self.shift_m * 1000:.1f} mm")
        if self.rotation_deg is not None:
            parts.append(f"rotation {self.rotation_deg:.2f} deg")
        if self.detail:
            parts.append(self.detail)
        return ": ".join(parts[:1]) + " " + ", ".join(parts[1:])
