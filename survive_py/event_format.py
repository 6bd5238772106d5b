"""Events as plain dicts (the CLI's JSON lines and CSV rows).

Every dict has ``kind`` and ``device`` first, then ``timecode`` (64-bit 48 MHz device ticks) where
the event has one, then the event's own fields under their names (units in the names; see
``decoder.events``).  Nested values (configurations, calibrations) become nested dicts.
"""

from __future__ import annotations

import math
from typing import Any


def _plain(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if hasattr(v, "to_json_dict"):
        return v.to_json_dict()
    return v


def event_to_dict(ev: Any) -> dict[str, Any]:
    d: dict[str, Any] = {"kind": ev.kind, "device": ev.device}
    if ev.kind == "ootx":  # the layout: id and accel_dir beside the calibration
        cal = ev.calibration
        d.update({"gen": ev.gen, "lighthouse": ev.lighthouse, "id": cal.id, "calibration": cal.to_json_dict(),
                  "accel_dir": list(cal.accel_dir), "mode": cal.mode, "fw_version": cal.fw_version,
                  "protocol": cal.protocol, "hw_version": cal.hw_version})
        return d
    if ev.kind == "config":
        cfg = ev.config
        d.update({"serial": cfg.serial, "model": cfg.model, "device_class": cfg.device_class,
                  "sensor_count": cfg.sensor_count, "config": cfg.to_json_dict()})
        return d
    for name in ev._fields:
        if name in ("device",):
            continue
        d[name] = _plain(getattr(ev, name))
    return d


def csv_row(d: dict[str, Any], columns: list[str]) -> list[str]:
    """A CSV row for ``columns``; lists are joined with ';', nested dicts left out."""
    row = []
    for c in columns:
        v = d.get(c, "")
        if isinstance(v, list):
            v = ";".join(str(x) for x in v)
        elif isinstance(v, dict):
            v = ""
        elif v is None:
            v = ""
        row.append(str(v))
    return row
