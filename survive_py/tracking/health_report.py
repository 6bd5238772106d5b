"""Tracking health of a capture: what ``survive-py health`` writes (``docs/health.md``).

:func:`collect` runs the capture once, either through the whole tracker
(:class:`survive_py.tracking.tracker_pipeline.TrackerPipeline`: poses, IMU bias, gravity tilt,
station residuals over time, events) or *decode-only* (decode, sweep grouping and the hit
classifier; no poses), and keeps what the report needs.  :func:`build_report` turns that into the
``health.json`` document; :func:`summary_text` into a few lines for people.

Units: times in seconds from the device's first hit or 48 MHz ticks where named ``timecode``;
angles in radians unless the name says ``_deg``; IMU accelerometer bias in m/s^2 and gyro bias in
rad/s, both in the IMU frame.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from survive_py.sources.errors import CaptureWarning
from survive_py.tracking.hit_classifier import (
    FLAG_NAMES,
    FLAG_OK,
    REASON_NAMES,
    ClassifierOptions,
)
from survive_py.tracking.hit_filter import HitFilter
from survive_py.tracking.hit_log import HitLog
from survive_py.tracking.reflection_map import StationMap, build_maps, sensor_statistics
from survive_py.tracking.sweep_grouping import TICKS_PER_SECOND, SweepGrouper
from survive_py.tracking.tracking_events import TrackingEvent

LOST_AFTER_S = 0.5
"""A device counts as lost once it has had no pose for this long (or on a ``lost`` status)."""
STILL_GYRO_RAD_S = 0.02
"""Decode-only IMU bias: samples whose gyro magnitude stays under this are taken as still."""


@dataclass
class HealthData:
    """What one pass over the capture leaves for the report."""

    path: str
    tracked: bool
    hit_log: HitLog
    stations: list[dict]  # survive_py.capture_summary.base_stations entries (OOTX facts and counters)
    records: list = field(default_factory=list)  # PoseRecord (tracked)
    pipeline: Any = None  # TrackerPipeline (tracked)
    imu: dict[str, dict] = field(default_factory=dict)  # decode-only IMU statistics per device
    fault: Any = None
    ootx_seen: list[tuple[str, int, object, int]] = field(default_factory=list)  # (device, lighthouse, cal, tc)


def collect(path: str | Path, track: bool = True, options=None, on_progress: Callable[[int], None] | None = None,
            loaded_stations=None) -> HealthData:
    """One pass over ``path``: tracked (``track=True``, with ``options``, a ``TrackOptions``, and
    ``loaded_stations``, a ``solver.station_config.StationSet`` or None) or decode-only.
    ``on_progress(bytes_read)`` is called per batch."""
    from survive_py.capture_summary import base_stations as base_station_summary  # info's station rule
    from survive_py.pipeline import open_capture
    from survive_py.tracking.tracker_pipeline import TrackerPipeline, TrackOptions

    path = str(path)
    if track:
        opts = replace(options if options is not None else TrackOptions(), log_hits=True)
        pipe, cap_ = TrackerPipeline.from_capture(path, opts, loaded_stations)
        cap: Any = cap_
        seen: list[tuple[str, int, object, int]] = []
        on_ootx = pipe.registry.on_ootx

        def watch_ootx(ev) -> None:  # every decoded OOTX, with the device's light time so far
            d = pipe.devices.get(ev.device)
            seen.append((ev.device, int(ev.lighthouse), ev.calibration, d.last_light_tc if d is not None else 0))
            on_ootx(ev)

        pipe.registry.on_ootx = watch_ootx  # type: ignore[method-assign]  # an observer on this instance
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pipe.survey(path, loaded_stations)
            recs = list(pipe.run_capture(cap, on_progress=None if on_progress is None
                                         else (lambda: on_progress(pipe.progress_bytes))))
        return HealthData(path, True, pipe.hit_log, base_station_summary(cap.light_decoders), recs, pipe,
                          fault=cap.fault, ootx_seen=seen)
    max_s = getattr(options, "max_seconds", None)
    log = HitLog()
    hits = HitFilter(getattr(options, "hits", None) or ClassifierOptions(), log)
    groupers: dict[str, SweepGrouper] = {}
    imu: dict[str, dict] = {}
    first: dict[str, int] = {}
    last_tc: dict[str, int] = {}
    ootx_seen: list[tuple[str, int, object, int]] = []
    cap = open_capture(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CaptureWarning)
        for cols, objs in cap.batches():
            ev: Any
            for _, ev in objs:
                if getattr(ev, "kind", None) == "config":
                    P = np.asarray(ev.config.sensor_positions_m, dtype=np.float64)
                    if P.ndim == 2 and P.shape[1:] == (3,) and len(P):
                        hits.set_model(ev.device, P)
                elif getattr(ev, "kind", None) == "ootx":
                    ootx_seen.append((ev.device, int(ev.lighthouse), ev.calibration, last_tc.get(ev.device, 0)))
            stop = False
            for c in cols:
                if c.kind == "ootx":
                    ootx_seen.extend((ev.device, int(ev.lighthouse), ev.calibration, last_tc.get(ev.device, 0))
                                     for ev in c.events())
                if not len(c) or c.kind not in ("imu", "angle"):
                    continue
                tc = c.cols["timecode"]
                t0 = first.setdefault(c.device, int(tc[0]))
                keep = None
                if max_s is not None:
                    keep = tc <= t0 + int(max_s * TICKS_PER_SECOND)
                    stop |= not bool(np.all(keep))
                if c.kind == "imu":
                    _imu_stats(imu.setdefault(c.device, {}), c.cols, keep)
                elif c.kind == "angle":
                    k = c.cols if keep is None else {n: v[keep] for n, v in c.cols.items()}
                    if not len(k["timecode"]):
                        continue
                    last_tc[c.device] = max(last_tc.get(c.device, 0), int(k["timecode"].max()))
                    g = groupers.setdefault(c.device, SweepGrouper(c.device))
                    ws, sw = g.push_columns(k["timecode"], k["lighthouse"], k["axis"], k["sensor"], k["angle"], k["gen"])
                    hits.apply(c.device, sw, ws)
            if on_progress is not None:
                on_progress(cap.bytes_read)
            if stop:
                break
        for dev, g in groupers.items():
            ws, sw = g.flush_sweeps()
            hits.apply(dev, sw, ws)
    return HealthData(path, False, log, base_station_summary(cap.light_decoders), imu=imu, fault=cap.fault,
                      ootx_seen=ootx_seen)


def _imu_stats(acc_: dict, cols: dict, keep) -> None:
    """Decode-only IMU: sample count, time span, and sums over still samples (gyro bias, up)."""
    tc, a, w = cols["timecode"], np.asarray(cols["accel_g"], float), np.asarray(cols["gyro_rad_s"], float)
    if keep is not None:
        tc, a, w = tc[keep], a[keep], w[keep]
    if not len(tc):
        return
    still = np.linalg.norm(w, axis=1) < STILL_GYRO_RAD_S
    acc_["n"] = acc_.get("n", 0) + len(tc)
    acc_["t0"] = min(acc_.get("t0", int(tc[0])), int(tc[0]))
    acc_["t1"] = max(acc_.get("t1", int(tc[-1])), int(tc[-1]))
    acc_["still"] = acc_.get("still", 0) + int(still.sum())
    acc_["gyro_sum"] = acc_.get("gyro_sum", np.zeros(3)) + w[still].sum(axis=0)
    acc_["acc_sum"] = acc_.get("acc_sum", np.zeros(3)) + a[still].sum(axis=0)


def tracking_events(records) -> list[TrackingEvent]:
    """``tracking_lost`` / ``tracking_regained`` per device from its pose records: lost at the first
    record without a pose of a stretch that lasts ``LOST_AFTER_S`` or says ``lost``, regained at the
    next record with a pose.  Stretches before a device's first pose are start-up, not a loss."""
    out: list[TrackingEvent] = []
    by_dev: dict[str, list] = {}
    for r in records:
        by_dev.setdefault(r.device, []).append(r)
    for dev, rs in by_dev.items():
        tc = np.array([r.timecode for r in rs], np.int64)
        order = np.argsort(tc, kind="stable")
        tc = tc[order]
        ok = np.array([rs[i].ok for i in order], bool)
        lost_status = np.array([rs[i].status == "lost" for i in order], bool)
        if not ok.any():
            continue
        # stretches of records without a pose, after the first pose
        bad = ~ok
        bad[: int(np.argmax(ok))] = False
        edges = np.diff(np.concatenate([[0], bad.view(np.int8), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)  # [start, end)
        for a, b in zip(starts.tolist(), ends.tolist()):
            t_last_ok = int(tc[a - 1])
            t_back = int(tc[b]) if b < tc.size else None
            span = ((t_back if t_back is not None else int(tc[b - 1])) - t_last_ok) / TICKS_PER_SECOND
            if span < LOST_AFTER_S and not lost_status[a:b].any():
                continue
            status = rs[order[a]].status
            out.append(TrackingEvent("tracking_lost", int(tc[a]), device=dev, detail=f"status {status}"))
            if t_back is not None:
                out.append(TrackingEvent("tracking_regained", t_back, device=dev,
                                         detail=f"after {span:.2f} s without a pose"))
    return sorted(out, key=lambda e: e.timecode)


def ootx_events(seen: list[tuple[str, int, object, int]]) -> list[TrackingEvent]:
    """``ootx_changed`` whenever a device decodes a station's OOTX calibration other than the one it
    decoded before (``seen``: (device, lighthouse, calibration, device timecode so far) in order)."""
    last: dict[tuple[str, int], object] = {}
    out = []
    for dev, L, cal, tc in seen:
        prev = last.get((dev, L))
        if prev is not None and prev != cal:
            pid, nid = getattr(prev, "id", None), getattr(cal, "id", None)
            out.append(TrackingEvent("ootx_changed", int(tc), device=dev, lighthouse=L,
                                     detail=f"id {pid} -> {nid}" if pid != nid else "calibration fields changed"))
        last[(dev, L)] = cal
    return out


def _flag_counts(c: dict[str, np.ndarray], sel: np.ndarray) -> dict[str, int]:
    n = np.bincount(c["flag"][sel].astype(np.int64), minlength=len(FLAG_NAMES))
    return {name: int(n[i]) for i, name in enumerate(FLAG_NAMES)}


def _reason_counts(c: dict[str, np.ndarray], sel: np.ndarray) -> dict[str, int]:
    n = np.bincount(c["reason"][sel].astype(np.int64), minlength=len(REASON_NAMES))
    return {name: int(n[i]) for i, name in enumerate(REASON_NAMES) if name and n[i]}


def all_hits(log: HitLog) -> dict[str, np.ndarray]:
    """Every device's hit columns concatenated, with ``device`` as an object array."""
    parts = [(d, log.device_columns(d)) for d in log.devices]
    if not parts:
        return {"device": np.zeros(0, object), **{k: np.zeros(0) for k in log.device_columns("")}}
    out = {k: np.concatenate([c[k] for _, c in parts]) for k in parts[0][1]}
    out["device"] = np.concatenate([np.full(c["timecode"].size, d, object) for d, c in parts])
    return out


def station_maps(log: HitLog) -> dict[int, StationMap]:
    """The reflection maps of every station (all devices' hits)."""
    c = all_hits(log)
    return build_maps(c["lighthouse"], c["axis"], c["angle"], c["other_angle"], c["flag"] != FLAG_OK, c["timecode"])


def _stability(records, lighthouse: int, bin_s: float) -> dict:
    """A station's fit over time: per ``bin_s`` bin of device time, the median of the per-station
    residual RMS (rad) of the pose records with a pose."""
    t, v = [], []
    t0 = None
    for r in records:
        x = r.station_rms_rad.get(lighthouse) if r.ok else None
        if x is None or not math.isfinite(x):
            continue
        if t0 is None:
            t0 = r.timecode
        t.append((r.timecode - t0) / TICKS_PER_SECOND)
        v.append(x)
    if not v:
        return {"bins": [], "median_rms_rad": None, "worst_bin_rms_rad": None}
    t_a, v_a = np.asarray(t), np.asarray(v)
    b = np.floor(t_a / bin_s).astype(np.int64)
    bins = []
    for k in np.unique(b).tolist():
        sel = b == k
        bins.append([round(k * bin_s, 3), float(f"{np.median(v_a[sel]):.3g}"), int(sel.sum())])
    med = [x[1] for x in bins]
    return {"bin_s": bin_s, "bins": bins, "median_rms_rad": float(f"{np.median(v_a):.3g}"),
            "worst_bin_rms_rad": max(med)}


def build_report(data: HealthData, maps: dict[int, StationMap] | None = None, bin_s: float = 1.0) -> dict:
    """The ``health.json`` document (see ``docs/health.md``)."""
    log = data.hit_log
    c = all_hits(log)
    maps = maps if maps is not None else station_maps(log)
    pipe = data.pipeline
    sens = sensor_statistics(c["lighthouse"], c["sensor"], c["flag"], c["residual"])
    ootx = {int(s["lighthouse"]): s for s in data.stations}
    stations = []
    keys = sorted(set(np.unique(c["lighthouse"]).tolist()) | set(ootx))
    events = [e for e in getattr(pipe, "events", None) or [] if isinstance(e, TrackingEvent)]
    events += tracking_events(data.records) + ootx_events(data.ootx_seen)
    events.sort(key=lambda e: e.timecode)
    for L in keys:
        sel = c["lighthouse"] == L
        counts = _flag_counts(c, sel)
        n = int(sel.sum())
        st: dict = {"lighthouse": int(L), "hits": n, "flagged": n - counts["ok"],
                    "flagged_share": round((n - counts["ok"]) / n, 5) if n else None,
                    "flags": counts, "reasons": _reason_counts(c, sel & (c["flag"] != FLAG_OK)),
                    "devices": sorted(set(c["device"][sel].tolist()))}
        m = maps.get(int(L))
        st["reflective_regions"] = m.regions if m is not None else []
        o = ootx.get(int(L))
        if o is not None:
            per = o.get("per_device", {})
            st["generation"] = o.get("gen")
            st["id"] = o.get("id")
            st["ootx"] = {"status": "decoded" if o.get("decoded_by") else "not_decoded",
                          "decoded_by": o.get("decoded_by", []), "conflicting": o.get("conflicting", []),
                          "packets": sum(int(v.get("ootx_packets", 0)) for v in per.values()),
                          "crc_failures": sum(int(v.get("ootx_crc_failures", 0)) for v in per.values()),
                          "merged_frames": sum(int(v.get("ootx_merged", 0)) for v in per.values()),
                          "repetitions": max((int(v.get("ootx_repetitions", 0)) for v in per.values()), default=0)}
        else:
            st["ootx"] = {"status": "not_seen"}
        if pipe is not None:
            e = pipe.registry.entries.get(int(L))
            if e is not None:
                st["calibration_source"] = e.calibration_source or None
                st["pose_source"] = e.pose_source or None
                T = e.T_world_station
                st["T_world_station"] = None if T is None else [round(float(x), 6) for x in T.as_xyz_qwxyz()]
            st["pose_stability"] = _stability(data.records, int(L), bin_s)
            st["pose_stability"]["station_moved_events"] = sum(1 for ev in events if ev.kind == "station_moved"
                                                               and ev.lighthouse == L)
        st["sensors"] = [{k: v for k, v in s.items() if k != "lighthouse"} for s in sens if s["lighthouse"] == L]
        stations.append(st)
    devices = []
    for dev in sorted(set(log.devices) | ({r.device for r in data.records}) | set(data.imu)):
        cd = log.device_columns(dev)
        n = int(cd["timecode"].size)
        span = (int(cd["timecode"].max()) - int(cd["timecode"].min())) / TICKS_PER_SECOND if n > 1 else 0.0
        nok = int(np.count_nonzero(cd["flag"] == FLAG_OK))
        d: dict = {"device": dev, "hits": n, "ok_hits": nok, "light_span_s": round(span, 3),
                   "hit_rate_hz": round(n / span, 1) if span > 0 else None,
                   "ok_hit_rate_hz": round(nok / span, 1) if span > 0 else None,
                   "flags": _flag_counts(cd, np.ones(n, bool))}
        if pipe is not None:
            recs = [r for r in data.records if r.device == dev]
            statuses: dict[str, int] = {}
            for r in recs:
                statuses[r.status] = statuses.get(r.status, 0) + 1
            d["poses"] = {"records": len(recs), "with_pose": sum(1 for r in recs if r.ok), "statuses": statuses}
            est = pipe.devices[dev].estimator if dev in pipe.devices else None
            bias = getattr(est, "bias", None)
            if bias is not None:
                d["imu_bias"] = {"source": "fusion estimate at the end",
                                 "accel_m_s2": [round(float(x), 6) for x in bias.accelerometer()],
                                 "gyro_rad_s": [round(float(x), 7) for x in bias.gyroscope()]}
            tilt = getattr(est, "gravity_tilt_deg", float("nan"))
            d["gravity_tilt_deg"] = round(float(tilt), 4) if math.isfinite(tilt) else None
        im = data.imu.get(dev)
        if im:
            d["imu_samples"] = im["n"]
            d["imu_rate_hz"] = round(im["n"] / ((im["t1"] - im["t0"]) / TICKS_PER_SECOND), 1) if im["t1"] > im["t0"] else None
            if im["still"]:
                d["imu_bias"] = {"source": f"mean gyro of {im['still']} still samples (decode-only)",
                                 "gyro_rad_s": [round(float(x), 7) for x in im["gyro_sum"] / im["still"]]}
            d.setdefault("gravity_tilt_deg", None)
        devices.append(d)
    total = _flag_counts(c, np.ones(c["timecode"].size, bool))
    ntot = int(c["timecode"].size)
    return {"capture": data.path, "mode": "track" if data.tracked else "decode-only",
            "hits": ntot, "flagged": ntot - total["ok"], "flags": total,
            "flagged_share": round((ntot - total["ok"]) / ntot, 5) if ntot else None,
            "stations": stations, "devices": devices, "events": [e.as_dict() for e in events],
            "fault": None if data.fault is None else str(data.fault)}


def summary_text(rep: dict) -> str:
    """A few lines: totals, per station, per device, events."""
    lines = [f"{rep['capture']} ({rep['mode']}): {rep['hits']} hits, {rep['flagged']} flagged"
             + (f" ({100 * rep['flagged_share']:.2f} %)" if rep["flagged_share"] is not None else "")]
    for s in rep["stations"]:
        share = "" if s["flagged_share"] is None else f" ({100 * s['flagged_share']:.2f} %)"
        why = ", ".join(f"{k} {v}" for k, v in s["reasons"].items())
        regs = s["reflective_regions"]
        rtxt = "; ".join(f"around ({r['centre_rad'][0]:+.2f}, {r['centre_rad'][1]:+.2f}) rad, {r['flagged_hits']} hits"
                         for r in regs[:3])
        o = s["ootx"]
        otxt = o["status"] + (f", {o['packets']} packets, {o['crc_failures']} CRC failures, "
                              f"{o['merged_frames']} merged" if "packets" in o else "")
        lines.append(f"  lighthouse {s['lighthouse']}: {s['hits']} hits, {s['flagged']} flagged{share}"
                     + (f" [{why}]" if why else "") + f"; OOTX {otxt}"
                     + (f"; {len(regs)} reflective region(s): {rtxt}" if regs else ""))
        ps = s.get("pose_stability")
        if ps and ps.get("median_rms_rad") is not None:
            lines.append(f"    fit: median residual {ps['median_rms_rad'] * 1e3:.3f} mrad, worst {ps['bin_s']:g} s bin "
                         f"{ps['worst_bin_rms_rad'] * 1e3:.3f} mrad, {ps['station_moved_events']} move event(s)")
    for d in rep["devices"]:
        rate = "n/a" if d["hit_rate_hz"] is None else f"{d['hit_rate_hz']:.0f}"
        parts = [f"  {d['device']}: {d['hits']} hits ({rate} Hz)"]
        if "poses" in d:
            p = d["poses"]
            parts.append(f"{p['with_pose']}/{p['records']} records with a pose")
        b = d.get("imu_bias")
        if b is not None:
            parts.append("gyro bias [" + ", ".join(f"{x:+.5f}" for x in b["gyro_rad_s"]) + "] rad/s")
        if d.get("gravity_tilt_deg") is not None:
            parts.append(f"gravity tilt {d['gravity_tilt_deg']:.3f} deg")
        lines.append(", ".join(parts))
    ev = rep["events"]
    lines.append(f"  events: {len(ev)}" + ("" if not ev else ": " + ", ".join(
        f"{e['kind']}@{e['timecode']}" for e in ev[:8]) + (" ..." if len(ev) > 8 else "")))
    if rep.get("fault"):
        lines.append(f"  capture fault: {rep['fault']}")
    return "\n".join(lines) + "\n"


def with_max_seconds(options, max_seconds: float | None):
    """``options`` (a ``TrackOptions``) with ``max_seconds`` set when given."""
    return options if max_seconds is None else replace(options, max_seconds=max_seconds)
