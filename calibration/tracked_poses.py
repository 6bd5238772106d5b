"""A capture's tracked poses as arrays, for the robot-cell calibration (through the tracker's public API).

``track_poses`` runs the tracker (``survive_py.tracking.tracker_pipeline.TrackerPipeline``, as
``track_capture`` does, with progress; the fusion estimator by default: it gives each pose a
covariance and a velocity) and keeps one device's records as arrays on
the host clock of the capture (``calibration.capture_clock``). Frames and units as in
``survive_py.tracking.pose_record``: ``T_world_tracker`` is the device's ``modelPoints`` frame in the
tracking world (metres); ``covariance`` the 6x6 of the body-frame right perturbation ``[omega (rad),
v (m)]``; ``velocity_world`` m/s; ``angular_velocity_body`` rad/s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from calibration.capture_clock import HostClock, capture_host_clock
from calibration.errors import InsufficientDataError
from solver.se3 import ArrayF
from solver.units import TICKS_PER_SECOND

if TYPE_CHECKING:
    from survive_py.tracking.pose_record import PoseRecord


def excluded_hits(record: object) -> int:
    """Light measurements the tracking left out of one pose (gated as outliers, non-finite, ...).

    What the estimators report per record: ``measurements - measurements_used`` (the fusion
    estimator's gate, the sweep solver's outliers).  The hits flagged before the solve (reflections,
    outliers: ``survive_py.tracking.hit_classifier``) never reach a record; they are counted from the
    tracking's hit log by :meth:`TrackedPoses.flagged_hits`.
    """
    n = int(getattr(record, "measurements", 0)) - int(getattr(record, "measurements_used", 0))
    return max(n, 0)


@dataclass(frozen=True)
class TrackedPoses:
    """One device's pose records as arrays (N records, in time order); rows without a pose have
    ``ok`` False and NaN poses. ``status`` is the record's status string; ``residual_rms_rad`` the
    RMS of its light residuals (radians)."""

    device: str
    timecode: np.ndarray
    host_s: ArrayF
    ok: np.ndarray
    status: np.ndarray
    p: ArrayF
    R: ArrayF
    covariance: ArrayF
    velocity_world: ArrayF
    angular_velocity_body: ArrayF
    excluded: np.ndarray
    measurements: np.ndarray
    residual_rms_rad: ArrayF
    clock: HostClock | None
    messages: tuple[str, ...] = ()
    stations: object | None = None  # solver.station_config.StationSet: the tracking world's stations
    events: tuple = ()  # survive_py.tracking.tracking_events.TrackingEvent values the tracking reported
    hit_log: object | None = None  # survive_py.tracking.hit_log.HitLog of the run (per-hit flags), or None

    def flagged_hits(self, idx: np.ndarray) -> int:
        """Hits flagged before the solve (not ``ok``) between the first and the last record of ``idx``."""
        if self.hit_log is None or idx.size == 0:
            return 0
        tc = self.timecode[idx]
        return int(self.hit_log.count_flagged(self.device, int(tc.min()), int(tc.max())))  # type: ignore[attr-defined]

    def __len__(self) -> int:
        return int(self.timecode.shape[0])


def host_seconds(clock: HostClock | None, timecode) -> ArrayF:
    """Device ticks (48 MHz) as host seconds: by the capture's clock fit, or ticks / 48 MHz without one."""
    tc = np.asarray(timecode, dtype=np.float64)
    return clock.host_s(tc) if clock is not None else tc / TICKS_PER_SECOND


def poses_from_records(records: Sequence[PoseRecord], device: str, clock: HostClock | None,
                       messages: Sequence[str] = ()) -> TrackedPoses:
    """Arrays of one device's ``PoseRecord`` values (see ``TrackedPoses``)."""
    recs = sorted((r for r in records if getattr(r, "device", None) == device), key=lambda r: r.timecode)
    n = len(recs)
    p = np.full((n, 3), np.nan)
    R = np.full((n, 3, 3), np.nan)
    C = np.full((n, 6, 6), np.nan)
    v = np.full((n, 3), np.nan)
    w = np.full((n, 3), np.nan)
    ok = np.zeros(n, dtype=bool)
    for i, r in enumerate(recs):
        T = r.T_world_device
        if r.ok and T is not None:
            ok[i] = True
            p[i], R[i] = T.t, T.R
            if r.covariance is not None:
                C[i] = r.covariance
            if r.velocity_world is not None:
                v[i] = r.velocity_world
            if r.angular_velocity_body is not None:
                w[i] = r.angular_velocity_body
    tc = np.array([int(r.timecode) for r in recs], dtype=np.int64)
    host = host_seconds(clock, tc)
    return TrackedPoses(device, tc, host, ok, np.array([r.status for r in recs], dtype=object), p, R, C, v, w,
                        np.array([excluded_hits(r) for r in recs], dtype=np.int64),
                        np.array([int(getattr(r, "measurements", 0)) for r in recs], dtype=np.int64),
                        np.array([float(getattr(r, "residual_rms_rad", np.nan)) for r in recs]), clock,
                        tuple(messages))


def track_poses(capture: str | Path, device: str | None = None, options: object | None = None,
                progress: Callable[[str, int], None] | None = None, loaded_stations: object | None = None
                ) -> TrackedPoses:
    """Track ``capture`` and return ``device``'s poses (default: the device with most poses).

    ``loaded_stations`` (a ``solver.station_config.StationSet``, e.g. the ``stations`` of an earlier
    run) puts the poses in that run's tracking world; ``progress(stage, bytes_read)`` is called as the
    survey (``"survey"``) and the tracking (``"track"``) read the capture. Raises
    ``InsufficientDataError`` when there is no pose."""
    import warnings

    from survive_py.sources.errors import CaptureWarning
    from survive_py.tracking.tracker_pipeline import TrackerPipeline, TrackOptions

    opts = dataclasses.replace(options if options is not None else TrackOptions(), log_hits=True)  # type: ignore[type-var]
    pipeline, cap = TrackerPipeline.from_capture(capture, opts, loaded_stations)  # type: ignore[arg-type]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CaptureWarning)
        pipeline.survey(capture, loaded_stations,  # type: ignore[arg-type]
                        None if progress is None else (lambda c: progress("survey", c.bytes_read)))
        on = None if progress is None else (lambda: progress("track", pipeline.progress_bytes))
        records = list(pipeline.run_capture(cap, on_progress=on))
    fault = getattr(cap, "fault", None)
    msgs = list(pipeline.messages) + ([f"{fault}; poses up to it were used"] if fault is not None else [])
    counts: dict[str, int] = {}
    for r in records:
        if r.ok:
            counts[r.device] = counts.get(r.device, 0) + 1
    if device is None:
        if not counts:
            raise InsufficientDataError(f"{capture}: the tracking gave no pose "
                                        + ("; " + "; ".join(pipeline.messages[:3]) if pipeline.messages else ""))
        device = max(counts, key=lambda k: counts[k])
    elif device not in counts:
        raise InsufficientDataError(f"{capture}: no pose of device {device!r} (devices with poses: "
                                    f"{', '.join(sorted(counts)) or 'none'})")
    clock = capture_host_clock(capture, device)
    tp = poses_from_records(records, device, clock, msgs)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            stations = pipeline.registry.station_set()
    except Exception:  # noqa: BLE001 - the stations are an extra; the poses stand without them
        stations = None
    # health events (station moved, tracking lost, OOTX changed): a pipeline that reports them keeps
    # them as ``events`` (survive_py.tracking.tracking_events); none today is fine
    events = tuple(e for e in getattr(pipeline, "events", ()) or () if getattr(e, "device", None) in (None, device))
    return dataclasses.replace(tp, stations=stations, events=events, hit_log=pipeline.hit_log)
