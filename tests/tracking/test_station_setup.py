"""The start-up check of loaded station poses (``station_setup.apply_stale_check``): a stations file
whose pose of one station is stale (the station has since been bumped) gives ``station_stale``
events, and tracking is as good as solving from the capture."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from simhelp import load_truth, trajectory_errors

from solver.calibration_model import calibration_from_dict
from solver.geometry import StationCheck, StationMovedWarning
from solver.measurements import StationModel
from solver.se3 import Transform, so3_exp
from solver.station_config import (
    StationRecord,
    StationSet,
    load_stations,
    save_stations,
)
from survive_py.tracking.geometry_setup import GeometryOptions
from survive_py.tracking.station_setup import StationRegistry, apply_stale_check
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture

ROBOT = Path(__file__).resolve().parents[2] / "captures" / "scenes" / "lh2-robot.pcap.gz"


def _stale_file(path: Path) -> Path:
    """The truth's stations, station index 0 as it stood before a bump: 4 cm and 1.5 deg (yaw) off."""
    doc = json.loads(ROBOT.with_name("lh2-robot.truth.json").read_text())
    recs = []
    for s in doc["stations"]:
        cal = calibration_from_dict(s["calibration"], generation=2, tilt_form="model")
        T = Transform.from_xyz_qwxyz(s["T_world_station"])
        if s["index"] == 0:
            T = Transform(so3_exp(np.radians(1.5) * np.array([0.0, 0.0, 1.0])) @ T.R, T.t + [0.0, 0.04, 0.0])
        recs.append(StationRecord(int(s["ootx"]["id"]), 2, int(s["lighthouse"]), cal, T, "truth", "stations-file"))
    save_stations(path, StationSet(tuple(recs)))
    return path


def test_stale_file_two_stations_falls_back_to_the_capture(tmp_path):
    """Two stations that disagree, a yaw bump (gravity cannot tell which one moved): both are
    reported stale and the geometry is solved from the capture."""
    loaded = load_stations(_stale_file(tmp_path / "stale.json"))
    with pytest.warns(StationMovedWarning, match="disagree"):
        p, recs = track_capture(ROBOT, TrackOptions(max_seconds=8, geometry=GeometryOptions(source="file")), loaded)
    stale = [e for e in p.events if e.kind == "station_stale"]
    assert sorted(e.lighthouse for e in stale) == [0, 5], [e.message() for e in p.events]
    assert all("solved from the capture" in e.detail for e in stale)
    assert all(not e.pose_source.startswith("stations-file") for e in p.registry.entries.values())
    e = trajectory_errors(recs, load_truth(ROBOT))
    assert e.pos_rms_m <= 1e-3, e.pos_rms_m


def _entry_registry(poses: dict[int, Transform]) -> StationRegistry:
    reg = StationRegistry()
    for k, T in poses.items():
        reg.ensure(k, 2)
        reg.set_pose(k, T, "stations-file")
    return reg


def test_a_resolved_stale_station_reports_its_move():
    T = {0: Transform(np.eye(3), np.array([2.0, 1.0, 2.0])), 5: Transform(np.eye(3), np.array([-2.0, 1.0, 2.0])),
         7: Transform(np.eye(3), np.array([0.0, -2.0, 2.0]))}
    reg = _entry_registry(T)
    posed = {k: StationModel(2, None, t) for k, t in T.items()}
    new = Transform(so3_exp(np.radians(2.0) * np.array([1.0, 0, 0])), T[0].t + [0.03, 0.0, 0.0])
    checks = {0: StationCheck(5e-3, 100, True), 5: StationCheck(7e-5, 100, False), 7: StationCheck(8e-5, 100, False)}
    events: list = []
    assert apply_stale_check(reg, posed, {0: new, 5: T[5], 7: T[7]}, checks, 1234, events)
    assert len(events) == 1
    ev = events[0].as_dict()
    assert ev["kind"] == "station_stale" and ev["lighthouse"] == 0 and ev["timecode"] == 1234
    assert abs(ev["shift_m"] - 0.03) < 1e-12 and abs(ev["rotation_deg"] - 2.0) < 1e-9
    assert reg.entries[0].pose_source == "re-solved (moved)" and reg.entries[0].T_world_station is new
    assert reg.entries[5].pose_source == "stations-file"


def test_nothing_stale_nothing_reported():
    T = {0: Transform.identity(), 5: Transform(np.eye(3), np.array([1.0, 0, 0]))}
    reg = _entry_registry(T)
    events: list = []
    checks = {k: StationCheck(7e-5, 100, False) for k in T}
    assert apply_stale_check(reg, {k: StationModel(2, None, t) for k, t in T.items()}, T, checks, 0, events)
    assert events == []
