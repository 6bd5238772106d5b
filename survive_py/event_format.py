"""Events as plain dicts (the CLI's JSON lines and CSV rows).

Every dict has ``kind`` and ``device`` first, then ``timecode`` (64-bit 48 MHz device ticks) where
the event has one, then the event's own fields under their names (units in the names; see
``decoder.events``).  Nested values (configurations, calibrations) become nested dicts.

CSV (``decode --format csv``) is one table: a single header row holding the union of the columns
of the kinds asked for (``csv_columns``), one row per event with the cells its kind lacks left
empty, so any CSV reader (``csv.DictReader``) loads it.  Lists are joined with ``;``; nested
values (``config``, ``calibration``) are compact JSON text in their cell.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from typing import Any

# the fields of the two kinds whose dicts are laid out here rather than taken from the event type
OOTX_FIELDS = ("gen", "lighthouse", "id", "calibration", "accel_dir", "mode", "fw_version", "protocol",
               "hw_version")
CONFIG_FIELDS = ("serial", "model", "device_class", "sensor_count", "config")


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
    if ev.kind == "ootx":  # id and accel_dir beside the calibration, where readers look for them
        cal = ev.calibration
        d.update(zip(OOTX_FIELDS, (ev.gen, ev.lighthouse, cal.id, cal.to_json_dict(), list(cal.accel_dir),
                                   cal.mode, cal.fw_version, cal.protocol, cal.hw_version)))
        return d
    if ev.kind == "config":
        cfg = ev.config
        d.update(zip(CONFIG_FIELDS, (cfg.serial, cfg.model, cfg.device_class, cfg.sensor_count,
                                     cfg.to_json_dict())))
        return d
    for name in ev._fields:
        if name in ("device",):
            continue
        d[name] = _plain(getattr(ev, name))
    return d


def kind_fields(kind: str) -> tuple[str, ...]:
    """The keys ``event_to_dict`` gives an event of ``kind`` after ``kind`` and ``device``."""
    if kind == "ootx":
        return OOTX_FIELDS
    if kind == "config":
        return CONFIG_FIELDS
    fields: tuple[str, ...] = getattr(all_event_kinds()[kind], "_fields")  # the events are NamedTuples
    return tuple(f for f in fields if f != "device")


def all_event_kinds() -> dict[str, type]:
    """Every event kind a capture can give: the decoder's and a recording's own."""
    from decoder.events import EVENT_KINDS
    from survive_py.sources.rec import RECORDING_EVENT_KINDS

    return {**EVENT_KINDS, **RECORDING_EVENT_KINDS}


def csv_columns(kinds: Iterable[str]) -> list[str]:
    """The one CSV header for events of ``kinds``: ``kind``, ``device``, ``timecode``, then every
    other field in order of first appearance."""
    cols = ["kind", "device", "timecode"]
    for k in kinds:
        cols.extend(f for f in kind_fields(k) if f not in cols)
    return cols


def csv_row(d: dict[str, Any], columns: list[str]) -> list[str]:
    """A CSV row for ``columns``: lists joined with ';', nested dicts as compact JSON, missing and
    None cells empty."""
    row = []
    for c in columns:
        v = d.get(c, "")
        if isinstance(v, dict):
            v = json.dumps(v, separators=(",", ":"))
        elif isinstance(v, list):
            v = ";".join(json.dumps(x, separators=(",", ":")) if isinstance(x, (list, dict)) else str(x) for x in v)
        elif v is None:
            v = ""
        row.append(str(v))
    return row
