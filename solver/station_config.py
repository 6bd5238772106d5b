"""Base-station records: survive-py's stations file, and libsurvive's non-strict ``.json``.

survive-py stations file (strict JSON, written by :func:`save_stations`)::

    {"format": "survive-py-stations", "version": 1,
     "world": {"origin": "device_start" | "first_station" | "libsurvive", "reference_station": ...,
               "height_offset_m": 0.0},
     "stations": [{"id": 3651042988, "generation": 2, "channel": 2,
                   "calibration": {"phase": [a0, a1], ..., "ogeemag": [..]} | null,   # model form
                   "pose_xyz_qwxyz": [x, y, z, qw, qx, qy, qz] | null,               # T_world_station
                   "calibration_source": "ootx" | "libsurvive-json" | ..., "pose_source": "..."}]}

libsurvive ``.json`` (as ``../shared/captures/*.json``): a run of ``"key":"value",`` lines and
``"lighthouseN":{...}`` blocks without enclosing braces or commas between blocks; numbers are
strings; ``id`` may be printed signed (read as uint32); ``pose`` is ``[x, y, z, qw, qx, qy, qz]`` of
the station in libsurvive's world (``T_world_station``); ``fcal*`` is the calibration in model form
(LH1 ``fcaltilt`` = tan(tilt)).  :func:`read_libsurvive_json` takes the calibration when
``OOTXSet`` is 1 and the pose when ``PositionSet`` is 1.

Generation of a libsurvive station: ``configed-lighthouse-gen`` (2 = LH2, 1 = LH1) if present, else
inferred per station: non-zero ogee terms or ``|tilt| > 0.03`` on both axes with opposite signs -> LH2
(LH2 planes carry their ~0.05 rad tilt, LH1 tilts are ~0.01), else LH1.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from solver.calibration_model import LighthouseCalibration, calibration_from_dict
from solver.geometry import WorldFrameSpec
from solver.measurements import StationModel
from solver.se3 import Transform

FORMAT_NAME = "survive-py-stations"
FORMAT_VERSION = 1


class StationConfigError(ValueError):
    """A stations file could not be read."""


@dataclass(frozen=True)
class StationRecord:
    """Everything known about one base station.

    :param station_id: OOTX id (uint32).
    :param generation: 1 or 2.
    :param channel: LH2 channel (libsurvive ``mode``), LH1 mode (0 = A, 1 = B, 2 = C), or None.
    :param calibration: model-form calibration or None.
    :param T_world_station: pose in the file's world, or None.
    """

    station_id: int
    generation: int
    channel: int | None = None
    calibration: LighthouseCalibration | None = None
    T_world_station: Transform | None = None
    calibration_source: str = ""
    pose_source: str = ""

    def model(self) -> StationModel:
        return StationModel(self.generation, self.calibration, self.T_world_station)


@dataclass(frozen=True)
class StationSet:
    stations: tuple[StationRecord, ...]
    world: str = "device_start"  # "device_start", "first_station" or "libsurvive"
    reference_station: int | None = None
    height_offset_m: float = 0.0

    def by_id(self) -> dict[int, StationRecord]:
        return {s.station_id: s for s in self.stations}

    def models(self) -> dict[int, StationModel]:
        """station id -> StationModel, for the solvers."""
        return {s.station_id: s.model() for s in self.stations}


# ----------------------------------------------------------------------------- survive-py file

def _pose_to_list(T: Transform | None) -> list[float] | None:
    return None if T is None else [float(v) for v in T.as_xyz_qwxyz()]


def save_stations(path: str | Path, stations: StationSet) -> None:
    """Write a survive-py stations file (strict JSON, see the module docstring)."""
    doc = {
        "format": FORMAT_NAME, "version": FORMAT_VERSION,
        "world": {"origin": stations.world, "reference_station": stations.reference_station,
                  "height_offset_m": stations.height_offset_m},
        "stations": [{
            "id": int(s.station_id), "generation": int(s.generation), "channel": s.channel,
            "calibration": None if s.calibration is None else s.calibration.to_dict(),
            "pose_xyz_qwxyz": _pose_to_list(s.T_world_station),
            "calibration_source": s.calibration_source, "pose_source": s.pose_source,
        } for s in stations.stations],
    }
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2) + "\n")
    tmp.replace(p)


def load_stations(path: str | Path) -> StationSet:
    """Read a survive-py stations file.  :raises StationConfigError: on any malformed content."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise StationConfigError(f"{path}: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        raise StationConfigError(f"{path}: not a {FORMAT_NAME} file")
    if doc.get("version") != FORMAT_VERSION:
        raise StationConfigError(f"{path}: unsupported version {doc.get('version')!r}")
    try:
        world = doc.get("world") or {}
        out = []
        for e in doc["stations"]:
            gen = int(e["generation"])
            cal = None if e.get("calibration") is None else calibration_from_dict(e["calibration"], generation=gen)
            pose = e.get("pose_xyz_qwxyz")
            T = None if pose is None else _pose_from_list(pose)
            out.append(StationRecord(int(e["id"]) & 0xFFFFFFFF, gen, e.get("channel"), cal, T,
                                     e.get("calibration_source", ""), e.get("pose_source", "")))
        return StationSet(tuple(out), str(world.get("origin", "device_start")), world.get("reference_station"),
                          float(world.get("height_offset_m", 0.0)))
    except (KeyError, TypeError, ValueError) as exc:
        raise StationConfigError(f"{path}: {exc}") from exc


def _pose_from_list(v: Iterable[Any]) -> Transform:
    a = np.asarray([float(x) for x in v])
    if a.shape != (7,) or not np.all(np.isfinite(a)) or np.linalg.norm(a[3:]) < 1e-6:
        raise ValueError(f"bad pose {list(a)}")
    return Transform.from_xyz_qwxyz(a)


def station_set_from_geometry(records: Iterable[StationRecord], T_world_station: Mapping[int, Transform],
                              world: WorldFrameSpec, pose_source: str = "survive-py geometry") -> StationSet:
    """Records with the poses of a geometry solution (keys = station ids) and its world frame."""
    recs = [replace(r, T_world_station=T_world_station[r.station_id], pose_source=pose_source)
            if r.station_id in T_world_station else r for r in records]
    return StationSet(tuple(recs), world.origin, world.reference_station, world.height_offset_m)


# ----------------------------------------------------------------------------- libsurvive .json

def parse_libsurvive_json_text(text: str) -> dict[str, Any]:
    """Parse libsurvive's non-strict config text into a dict (values stay strings/lists)."""
    body = text.strip().replace("\r", "")
    if body.startswith("{") and body.endswith("}"):
        try:
            return json.loads(body)
        except json.JSONDecodeError:
            body = body[1:-1]
    lines = [ln.strip() for ln in body.split("\n") if ln.strip()]
    fixed = []
    for i, ln in enumerate(lines):
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        if nxt.startswith('"') and not ln.endswith((",", "{", "[")):
            ln += ","
        fixed.append(ln)
    s = "{" + "\n".join(fixed) + "}"
    s = re.sub(r",\s*([}\]])", r"\1", s)
    try:
        doc = json.loads(s)
    except json.JSONDecodeError as exc:
        raise StationConfigError(f"not a libsurvive config: {exc}") from exc
    if not isinstance(doc, dict):
        raise StationConfigError("not a libsurvive config")
    return doc


def _infer_generation(cal_d: Mapping[str, Any]) -> int:
    og = [float(x) for x in cal_d.get("fcalogeemag", [0, 0])] + [float(x) for x in cal_d.get("fcalogeephase", [0, 0])]
    tilt = [float(x) for x in cal_d.get("fcaltilt", [0, 0])]
    if any(abs(v) > 0 for v in og):
        return 2
    if len(tilt) == 2 and min(abs(tilt[0]), abs(tilt[1])) > 0.03 and tilt[0] * tilt[1] < 0:
        return 2
    return 1


def read_libsurvive_json(path_or_text: str | Path, generation: int | None = None) -> StationSet:
    """Stations of a libsurvive ``.json`` (file path, or the text itself if it contains a newline).

    Calibrations are taken where ``OOTXSet`` is 1 (or absent but ``fcal*`` present), poses where
    ``PositionSet`` is 1.  Poses are in libsurvive's world (``world="libsurvive"``).
    :raises StationConfigError: if the text cannot be parsed at all; a malformed station block is
        kept with what could be read (calibration or pose None).
    """
    if isinstance(path_or_text, Path) or "\n" not in str(path_or_text):
        try:
            text = Path(path_or_text).read_text(errors="replace")
        except OSError as exc:
            raise StationConfigError(f"{path_or_text}: {exc}") from exc
    else:
        text = str(path_or_text)
    doc = parse_libsurvive_json_text(text)
    gen_all = generation
    if gen_all is None and "configed-lighthouse-gen" in doc:
        try:
            g = int(doc["configed-lighthouse-gen"])
            gen_all = g if g in (1, 2) else None
        except (TypeError, ValueError):
            gen_all = None
    recs = []
    keys = sorted((k for k in doc if re.fullmatch(r"lighthouse\d+", k)), key=lambda k: int(k[10:]))
    for k in keys:
        b = doc[k]
        if not isinstance(b, dict) or "id" not in b:
            continue
        try:
            sid = int(float(b["id"])) & 0xFFFFFFFF
        except (TypeError, ValueError):
            continue
        gen = gen_all if gen_all is not None else _infer_generation(b)
        cal = None
        if str(b.get("OOTXSet", "1")) == "1" and "fcalphase" in b:
            try:
                cal = calibration_from_dict(b, generation=gen, tilt_form="model")
            except ValueError:
                cal = None
        T = None
        if str(b.get("PositionSet", "0")) == "1" and "pose" in b:
            try:
                T = _pose_from_list(b["pose"])
            except (TypeError, ValueError):
                T = None
        ch = None
        try:
            ch = int(b["mode"]) if "mode" in b else None
        except (TypeError, ValueError):
            pass
        recs.append(StationRecord(sid, gen, ch, cal, T, "libsurvive-json" if cal else "",
                                  "libsurvive-json" if T else ""))
    return StationSet(tuple(recs), "libsurvive")


def companion_json_path(capture_path: str | Path) -> Path:
    """``<capture>.json`` beside a capture (libsurvive's playback convention)."""
    p = Path(capture_path)
    return p.with_name(p.name + ".json")


def load_companion_stations(capture_path: str | Path, generation: int | None = None) -> StationSet | None:
    """The stations of a capture's ``.json`` companion, or None if there is none."""
    j = companion_json_path(capture_path)
    if not j.exists():
        return None
    return read_libsurvive_json(j, generation)


def merge_station_sources(seed: StationSet | None, ootx: Mapping[int, LighthouseCalibration],
                          generation_of: Mapping[int, int] | None = None) -> dict[int, StationRecord]:
    """Stations for the solver: calibrations decoded from the capture's own OOTX stream win; the
    companion ``seed`` fills in what the stream lacks (absent or incomplete OOTX), and gives poses.

    :param ootx: station id -> calibration decoded from the capture (model form).
    :param generation_of: station id -> generation for OOTX-only stations (default: the seed's, else 2).
    """
    out: dict[int, StationRecord] = {} if seed is None else dict(seed.by_id())
    for sid, cal in ootx.items():
        sid = int(sid) & 0xFFFFFFFF
        if sid in out:
            out[sid] = replace(out[sid], calibration=cal, calibration_source="ootx")
        else:
            gen = (generation_of or {}).get(sid, 2)
            out[sid] = StationRecord(sid, gen, None, cal, None, "ootx", "")
    return out
