"""A capture's summary as one JSON-able dict: the schema of ``survive-py info --json`` (devices with
their counts, skips, generation and light mode; base stations merged over the devices that saw
them; faults and warnings).  Built here, in the library; the command only prints it."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

from solver.units import TICKS_PER_SECOND
from survive_py.pipeline import Capture
from survive_py.sources.errors import CaptureWarning

_DEVICE_KINDS = {"imu", "pulse", "sync", "sweep", "angle", "button", "input"}


def capture_summary(cap: Capture, on_progress: Callable[[int], None] | None = None) -> dict:
    """Decode the whole capture and summarise it as a JSON-able dict (the schema of ``info --json``,
    described in the README); ``on_progress(bytes_read)`` after each batch."""
    n = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CaptureWarning)
        # counted by the batch (columns and the rare kinds' objects), as cap.events() would yield
        # them one by one: the same counts and summaries without an object per event
        for cols, objs in cap.batches():
            n += sum(len(c) for c in cols) + len(objs)
            if on_progress is not None:
                on_progress(cap.bytes_read)
    devices = []
    other_tags = {}
    for name, s in cap.devices.items():
        if s.config is None and not (set(s.counts) & _DEVICE_KINDS):
            # recording lines of tags that are no tracked device (INFO, OPTION, LH_POSE indices, replay_*)
            other_tags[name] = dict(sorted(s.counts.items()))
            continue
        d: dict[str, Any] = {"device": name, "counts": dict(sorted(s.counts.items()))}
        if s.vid or s.pid:
            d["usb_id"] = f"{s.vid:04x}:{s.pid:04x}"
        if s.config is not None:
            d.update({"serial": s.config.serial, "model": s.config.model,
                      "device_class": s.config.device_class, "sensor_count": s.config.sensor_count})
        if s.first_timecode >= 0:
            d["timecode_first"] = s.first_timecode
            d["timecode_last"] = s.last_timecode
            d["device_duration_s"] = round((s.last_timecode - s.first_timecode) / TICKS_PER_SECOND, 6)
        if cap.router is not None:
            key = next((k for k, dec in cap.router.decoders.items() if dec is not None and dec.name == name), None)
            dec = cap.router.decoders.get(key) if key else None
            if dec is not None:
                skipped = {k: v for k, v in dec.counters.items()
                           if k in ("before_config", "pulses_during_gen_detect", "raw0_pulses_dropped_lh2",
                                    "malformed", "unknown_report", "bad_config")}
                if skipped:
                    d["skipped"] = skipped
                d["light_mode"] = dec.light_mode
                d["generation"] = {1: "LH1", 2: "LH2"}.get(dec.generation, "unknown")
        devices.append(d)
    stations = base_stations(cap.light_decoders)
    out: dict[str, Any] = {
        "file": cap.path,
        "format": cap.format.value,
        "duration_s": round(cap.duration_s, 6),
        "events": n,
        "devices": devices,
        "base_stations": stations,
        "other_records": other_tags,
        "truncated": cap.fault is not None,
        "warnings": dict(cap.warnings),
    }
    if cap.fault is not None:
        out["fault"] = {"type": type(cap.fault).__name__, "reason": cap.fault.reason,
                        "offset": cap.fault.offset, "file_offset": cap.fault.compressed_offset}
    if cap.first_warnings:
        out["first_warnings"] = cap.first_warnings[:10]
    return out


_STATION_FACTS = ("gen", "lighthouse", "channel", "mode", "id", "calibration", "accel_dir")


def base_stations(light_decoders: dict) -> list[dict]:
    """One entry per base station (LH1 by index, LH2 by channel), merged over the devices that
    saw it: the station's facts (generation, channel or mode, id, calibration, accelerometer
    direction) from the first device whose OOTX decoded it, ``seen_by`` / ``decoded_by`` device
    lists, ``conflicting`` devices whose decoded calibration differs from that one, and each
    device's own counters (OOTX packets and CRC failures, syncs, rotor period) under ``per_device``."""
    merged: dict[str, dict] = {}
    for dev, ld in light_decoders.items():
        for key, info in getattr(ld, "stations", {}).items():
            st = merged.get(key)
            if st is None:
                st = merged[key] = {k: info.get(k) for k in _STATION_FACTS}
                st.update(seen_by=[], decoded_by=[], conflicting=[], per_device={})
            st["seen_by"].append(dev)
            st["per_device"][dev] = {k: v for k, v in info.items() if k not in _STATION_FACTS}
            if info.get("calibration") is None:
                continue
            if not st["decoded_by"]:
                st.update({k: info.get(k) for k in _STATION_FACTS})
            elif (info.get("id"), info.get("calibration")) != (st["id"], st["calibration"]):
                st["conflicting"].append(dev)
            st["decoded_by"].append(dev)
    return [merged[k] for k in sorted(merged, key=lambda k: (merged[k]["gen"], merged[k]["lighthouse"]))]
