"""Base stations of one tracking run: calibrations and poses from every source, one table.

Stations are keyed by ``lighthouse`` exactly as the ``angle`` events number them (LH1: 0/1 as
libsurvive numbers them, i.e. by their place in the sync schedule; LH2: the channel); every device
of a capture sees the same numbering.  Each :class:`StationEntry` carries the OOTX ``station_id``
once known, the factory calibration in model form (:mod:`solver.calibration_model`) and
``T_world_station`` (station frame -> world, metres).

Sources, in order of precedence:

* **Calibration**: the capture's own OOTX stream (``ootx`` events; the raw OOTX tilt is converted
  with ``tilt_form="ootx"``) wins; before it has arrived (or when the stream never completes) the
  calibration of the matching station of a survive-py stations file (``--load-stations``) or of the
  capture's libsurvive ``.json`` companion seeds it.
* **Pose**: a stations file, else (``use_companion_poses``) the ``.json`` companion's pose where its
  ``PositionSet`` is 1 (libsurvive's world), else solved from the capture (see
  :mod:`survive_py.tracking.geometry_setup`).

Matching a file / ``.json`` station to a ``lighthouse`` key: by OOTX id once the capture's OOTX has
given one; before that LH2 by channel (``.json`` ``mode``), LH1 by the ``.json`` block index
(``lighthouseN``, libsurvive's own LH1 numbering) or a stations file's ``channel`` field.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver.calibration_model import LighthouseCalibration, calibration_from_dict
from solver.measurements import StationModel
from solver.se3 import Transform, matrix_to_quat, quat_to_matrix
from solver.station_config import (
    StationConfigError,
    StationRecord,
    StationSet,
    companion_json_path,
    parse_libsurvive_json_text,
    read_libsurvive_json,
)
from survive_py.tracking.tracking_events import TrackingEvent

log = logging.getLogger(__name__)


@dataclass
class StationEntry:
    """Everything known about one base station (``lighthouse`` key, see the module docstring)."""

    lighthouse: int
    generation: int
    station_id: int | None = None
    calibration: LighthouseCalibration | None = None
    calibration_source: str = ""
    T_world_station: Transform | None = None
    pose_source: str = ""

    def model(self) -> StationModel:
        return StationModel(self.generation, self.calibration, self.T_world_station)


def calibration_from_ootx(cal) -> LighthouseCalibration:
    """Model-form calibration of a ``decoder.ootx.BaseStationCalibration`` (raw OOTX tilt: for LH1
    the model takes ``tan`` of it)."""
    d = {"phase": cal.phase, "tilt": cal.tilt, "curve": cal.curve, "gibphase": cal.gibphase,
         "gibmag": cal.gibmag, "ogeephase": cal.ogeephase, "ogeemag": cal.ogeemag}
    return calibration_from_dict(d, generation=int(cal.gen), tilt_form="ootx")


def _json_index_map(path: Path) -> dict[int, int]:
    """``.json`` block index N (``lighthouseN``) -> station id (uint32)."""
    try:
        doc = parse_libsurvive_json_text(path.read_text(errors="replace"))
    except (OSError, StationConfigError):
        return {}
    out = {}
    for k, b in doc.items():
        m = re.fullmatch(r"lighthouse(\d+)", k)
        if m and isinstance(b, dict) and "id" in b:
            try:
                out[int(m.group(1))] = int(float(b["id"])) & 0xFFFFFFFF
            except (TypeError, ValueError):
                pass
    return out


class StationRegistry:
    """The station table of one run (see the module docstring).

    ``models`` is a live ``dict`` lighthouse -> :class:`solver.measurements.StationModel` that the
    pose trackers read; every change of an entry updates it in place.
    """

    def __init__(self, capture_path: str | Path | None = None, loaded: StationSet | None = None,
                 use_companion: bool = True, use_companion_poses: bool = True) -> None:
        self.capture_path = None if capture_path is None else Path(capture_path)
        self.loaded = loaded
        self.use_companion = use_companion
        self.use_companion_poses = use_companion_poses
        self.generation: int | None = None
        self.companion: StationSet | None = None
        self.companion_index: dict[int, int] = {}
        self.entries: dict[int, StationEntry] = {}
        self.models: dict[int, StationModel] = {}
        self.messages: list[str] = []

    # ------------------------------------------------------------------ sources

    def _note(self, text: str) -> None:
        """Record ``text`` in ``messages`` and log it (the command line prints log records)."""
        self.messages.append(text)
        log.info(text)
    def set_generation(self, generation: int) -> None:
        """Called with the generation of the first light; loads the ``.json`` companion then."""
        if self.generation is not None:
            return
        self.generation = int(generation)
        if self.use_companion and self.capture_path is not None:
            j = companion_json_path(self.capture_path)
            if j.exists():
                try:
                    self.companion = read_libsurvive_json(j, self.generation)
                    self.companion_index = _json_index_map(j)
                except StationConfigError as exc:
                    self._note(f"companion {j}: {exc}")

    def _seed_records(self) -> list[tuple[str, StationRecord]]:
        out: list[tuple[str, StationRecord]] = []
        if self.loaded is not None:
            out += [("stations-file", r) for r in self.loaded.stations]
        if self.companion is not None:
            out += [("libsurvive-json", r) for r in self.companion.stations]
        return out

    def _match(self, e: StationEntry, source: str, r: StationRecord) -> bool:
        if r.generation != e.generation:
            return False
        if e.station_id is not None:
            return r.station_id == e.station_id
        if e.generation == 2:
            return r.channel == e.lighthouse
        if source == "libsurvive-json":
            return self.companion_index.get(e.lighthouse) == r.station_id
        return r.channel == e.lighthouse

    def _apply_seeds(self, e: StationEntry) -> None:
        for source, r in self._seed_records():
            if not self._match(e, source, r):
                continue
            if e.calibration is None and r.calibration is not None:
                e.calibration, e.calibration_source = r.calibration, source
            if e.T_world_station is None and r.T_world_station is not None and (
                    source == "stations-file" or self.use_companion_poses):
                e.T_world_station, e.pose_source = r.T_world_station, source
            if e.station_id is None and source == "libsurvive-json" and e.generation == 1:
                pass  # LH1 ids come from OOTX; the .json index only matched
        self.models[e.lighthouse] = e.model()

    def ensure(self, lighthouse: int, generation: int) -> StationEntry:
        """The entry of a station seen in the light, created (and seeded) on first sight."""
        self.set_generation(generation)
        e = self.entries.get(lighthouse)
        if e is None:
            e = self.entries[lighthouse] = StationEntry(int(lighthouse), int(generation))
            self._apply_seeds(e)
        return e

    def on_ootx(self, ev) -> None:
        """An ``ootx`` event (``decoder.events.OotxEvent``): the capture's own calibration."""
        cal = ev.calibration
        e = self.ensure(int(ev.lighthouse), int(ev.gen))
        sid = int(cal.id) & 0xFFFFFFFF
        if e.station_id is not None and e.station_id != sid:
            self._note(f"lighthouse {e.lighthouse}: OOTX id changed {e.station_id} -> {sid}")
            e.T_world_station, e.pose_source = None, ""
        try:
            e.calibration = calibration_from_ootx(cal)
            e.calibration_source = "ootx"
        except ValueError as exc:
            self._note(f"lighthouse {e.lighthouse}: bad OOTX calibration ({exc})")
        if e.station_id != sid:
            e.station_id = sid
            # the id may match a seeded pose now (or reveal that a seed matched by channel was wrong)
            if e.pose_source in ("libsurvive-json", "stations-file"):
                e.T_world_station, e.pose_source = None, ""
            self._apply_seeds(e)
        self.models[e.lighthouse] = e.model()

    def set_pose(self, lighthouse: int, T_world_station: Transform, source: str) -> None:
        e = self.entries[lighthouse]
        e.T_world_station, e.pose_source = T_world_station, source
        self.models[lighthouse] = e.model()

    def clear_poses(self) -> None:
        for k, e in self.entries.items():
            e.T_world_station, e.pose_source = None, ""
            self.models[k] = e.model()

    # ------------------------------------------------------------------ queries
    def calibrated(self) -> list[int]:
        return sorted(k for k, e in self.entries.items() if e.calibration is not None)

    def posed(self) -> list[int]:
        return sorted(k for k, e in self.entries.items() if e.T_world_station is not None
                      and e.calibration is not None)

    def companion_poses(self) -> dict[int, Transform]:
        """lighthouse -> libsurvive's ``T_world_station`` (its world) for matched stations, if any."""
        out: dict[int, Transform] = {}
        if self.companion is None:
            return out
        for k, e in self.entries.items():
            for r in self.companion.stations:
                if r.T_world_station is not None and self._match(e, "libsurvive-json", r):
                    out[k] = r.T_world_station
                    break
        return out

    def stations_list(self) -> list[dict]:
        """``--stations`` output: ``{"lighthouse", "id", "x", "y", "z", "qw", "qx", "qy", "qz"}`` per
        posed station (``T_world_station``: station frame -> world, metres, w-first quaternion),
        plus ``generation``, ``pose_source`` and ``calibration_source``."""
        out = []
        for k in sorted(self.entries):
            e = self.entries[k]
            if e.T_world_station is None:
                continue
            x, y, z, qw, qx, qy, qz = (float(v) for v in e.T_world_station.as_xyz_qwxyz())
            out.append({"lighthouse": k, "id": e.station_id, "x": x, "y": y, "z": z, "qw": qw, "qx": qx,
                        "qy": qy, "qz": qz, "generation": e.generation, "pose_source": e.pose_source,
                        "calibration_source": e.calibration_source})
        return out

    def station_set(self, world: str = "device_start", reference_station: int | None = None,
                    height_offset_m: float = 0.0) -> StationSet:
        """The stations as a :class:`solver.station_config.StationSet` (for ``save_stations``); the
        ``channel`` field holds the ``lighthouse`` key, so a reload matches by it before OOTX."""
        recs = []
        for k in sorted(self.entries):
            e = self.entries[k]
            if e.station_id is None:
                log.warning("lighthouse %s has no OOTX id yet; saved with id 0", k)
            recs.append(StationRecord(e.station_id or 0, e.generation, k, e.calibration, e.T_world_station,
                                      e.calibration_source, e.pose_source))
        return StationSet(tuple(recs), world, reference_station, height_offset_m)


def average_transform(Ts: list[Transform]) -> Transform:
    """Mean of rigid transforms: arithmetic mean of the translations, Markley eigenvector mean of
    the rotations (sign-insensitive)."""
    if not Ts:
        raise ValueError("no transforms to average")
    Q = np.array([matrix_to_quat(T.R) for T in Ts])
    w, V = np.linalg.eigh(Q.T @ Q)
    q = V[:, int(np.argmax(w))]
    return Transform(quat_to_matrix(q / np.linalg.norm(q)), np.mean([T.t for T in Ts], axis=0))


def alignment_to(ours: dict[int, Transform], theirs: dict[int, Transform]) -> Transform | None:
    """``T_theirs_ours`` from the stations both worlds have (mean of per-station estimates)."""
    common = sorted(set(ours) & set(theirs))
    if not common:
        return None
    return average_transform([theirs[k] @ ours[k].inverse() for k in common])


def apply_stale_check(registry: StationRegistry, posed: dict, poses: dict, checks: dict, timecode: int,
                      events: list) -> bool:
    """Apply the start-up check of loaded station poses (``solver.geometry.check_and_resolve_moved_stations``:
    ``poses`` and ``checks`` per station) to the registry, with one ``station_stale``
    :class:`TrackingEvent` per station whose loaded pose (stations file or libsurvive ``.json``) no
    longer fits the capture's first still stretch (``timecode``, device ticks):

    * stale stations the others could re-solve get the new pose (the file's world is kept, held by
      the stations that still fit; ``shift_m`` / ``rotation_deg`` say how far it moved);
    * if the stations disagree and none can be trusted (two stations, and gravity cannot tell which
      one moved), every loaded pose is cleared and False is returned: the caller solves them from
      the capture (its own world, not the file's).
    """
    moved = sorted(k for k, c in checks.items() if c.moved)
    if not moved:
        return True
    trusted = [k for k, c in checks.items() if not c.moved]
    if not trusted:
        for k in moved:
            e = registry.entries[k]
            events.append(TrackingEvent(
                "station_stale", timecode, lighthouse=int(k),
                detail=f"its {e.pose_source or 'loaded'} pose does not fit the capture and the stations disagree; "
                       "every station solved from the capture instead (the file's world is not kept)",
                extra={"pose_source": e.pose_source, "rms_rad": float(checks[k].rms_rad)}))
        registry.clear_poses()
        return False
    for k in moved:
        old, new = posed[k].T_world_station, poses.get(k)
        e = registry.entries[k]
        src = e.pose_source
        if new is not None and new is not old:
            registry.set_pose(k, new, "re-solved (moved)")
            events.append(TrackingEvent(
                "station_stale", timecode, lighthouse=int(k), shift_m=old.distance_to(new),
                rotation_deg=float(np.degrees(old.rotation_angle_to(new))),
                detail=f"its {src or 'loaded'} pose no longer fits the capture: re-solved with lighthouse "
                       f"{', '.join(str(t) for t in trusted)} fixed",
                extra={"pose_source": src, "rms_rad": float(checks[k].rms_rad)}))
        else:
            events.append(TrackingEvent(
                "station_stale", timecode, lighthouse=int(k),
                detail=f"its {src or 'loaded'} pose no longer fits the capture and could not be re-solved",
                extra={"pose_source": src, "rms_rad": float(checks[k].rms_rad)}))
    return True
