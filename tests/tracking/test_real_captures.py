"""Tracking on real captures: residuals per station, agreement with libsurvive's ``.json`` station
poses (frame-invariant distances), jitter of stationary stretches, calibration seeding, bad input.

Each capture is tracked over its first few seconds (device time) to keep the suite fast.  Measured
figures (when written): lh2_test_cal.pcap.gz station residual RMS 7e-5 / 1.5e-4 rad, station
distance 2.086 m vs libsurvive 2.083 m, station-device 3.369 / 1.877 m vs 3.356 / 1.877 m, jitter
~0.1 mm.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tests.conftest import shared_capture
from survive_py.pipeline import open_capture
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture


def _station_rms(recs) -> dict[int, float]:
    out: dict[int, list[float]] = {}
    for r in recs:
        if r.ok:
            for k, v in r.station_rms_rad.items():
                out.setdefault(k, []).append(v)
    return {k: float(np.median(v)) for k, v in out.items()}


def _libsurvive_device_position(name: str, device: str, T_trackref_head) -> np.ndarray:
    """Median of libsurvive's own POSE lines (its head frame) over the first seconds, moved to the
    modelPoints frame: libsurvive's estimate, used only for frame-invariant distances."""
    oracle = shared_capture(f"oracle/{name.replace('.pcap.gz', '.libsurvive.rec.gz')}")
    cap = open_capture(oracle, light=False)
    poses = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for ev in cap.events(["recorded_pose"]):
            if ev.what == "POSE" and ev.device == device:
                poses.append(ev.position_m + ev.quat_wxyz)
            if len(poses) >= 300:
                break
    from solver.se3 import Transform

    T = Transform.from_xyz_qwxyz(np.median(np.array(poses), axis=0)) @ T_trackref_head.inverse()
    return T.t


@pytest.fixture(scope="module")
def lh2_wired():
    return track_capture(shared_capture("lh2_test_cal.pcap.gz"), TrackOptions(max_seconds=4.0))


def test_lh2_residual_rms_per_station_and_status(lh2_wired):
    p, recs = lh2_wired
    assert p.geometry.solution is not None and p.geometry.solution.ok
    ok = [r for r in recs if r.ok]
    assert len(ok) >= 0.95 * len(recs) and len(ok) > 200
    rms = _station_rms(recs)
    assert set(rms) == {6, 10}
    for k, v in rms.items():  # real LH2 angle noise is ~1e-4 rad
        assert 1e-5 < v < 3e-4, (k, v)
    for k in (6, 10):  # the .json seeds the calibration until the LH2 OOTX frame (~8 s) completes
        assert p.registry.entries[k].calibration_source in ("ootx", "libsurvive-json")
        assert p.registry.entries[k].pose_source == "solved"


def test_lh2_agrees_with_libsurvive_json_within_2cm(lh2_wired):
    p, recs = lh2_wired
    theirs = p.registry.companion_poses()
    ours = {k: e.T_world_station for k, e in p.registry.entries.items() if e.T_world_station is not None}
    assert set(theirs) == set(ours) == {6, 10}
    d_ours = np.linalg.norm(ours[6].t - ours[10].t)
    d_theirs = np.linalg.norm(theirs[6].t - theirs[10].t)
    assert abs(d_ours - d_theirs) < 0.02, (d_ours, d_theirs)
    dev = np.median([r.T_world_device.t for r in recs if r.ok], axis=0)
    ls_dev = _libsurvive_device_position("lh2_test_cal.pcap.gz", "T20", p.capture_config("T20").T_trackref_head)
    for k in (6, 10):
        a = np.linalg.norm(ours[k].t - dev)
        b = np.linalg.norm(theirs[k].t - ls_dev)
        assert abs(a - b) < 0.02, (k, a, b)


def test_lh2_stationary_jitter_is_bounded(lh2_wired):
    _, recs = lh2_wired
    pos = np.array([r.T_world_device.t for r in recs if r.ok])
    jitter = pos.std(axis=0)
    assert np.all(jitter < 0.5e-3), jitter  # measured ~0.1 mm per axis


def test_lh1_residuals_and_jitter_of_two_devices():
    p, recs = track_capture(shared_capture("lh1_test_cal.rec.gz"), TrackOptions(max_seconds=3.0))
    for dev in ("HMD", "T20"):
        mine = [r for r in recs if r.device == dev]
        ok = [r for r in mine if r.ok]
        assert len(ok) >= 0.9 * len(mine) and len(ok) > 50, dev
        rms = _station_rms(mine)
        assert set(rms) == {0, 1}
        assert all(2e-5 < v < 6e-4 for v in rms.values()), (dev, rms)
        pos = np.array([r.T_world_device.t for r in ok])
        assert np.all(pos.std(axis=0) < 1e-3), (dev, pos.std(axis=0))


@pytest.mark.xfail(strict=True, reason="LH1: our station distance 3.92 m vs libsurvive's 4.01 m (lh1_test_cal) and "
                   "3.83 m (wireless-tracker); ours is the same 3.92 m in both sessions.  libsurvive's own LH1 "
                   "geometry is 108 mm off the truth on simulated LH1 captures it decodes to the clock tick, with or "
                   "without calibration, where ours is 1.3 mm off (bench/libsurvive_lh1.py): its LH1 .json is no "
                   "2 cm reference")
def test_lh1_agrees_with_libsurvive_json_within_2cm():
    p, _ = track_capture(shared_capture("wireless-tracker.pcap.gz"), TrackOptions(max_seconds=3.0))
    theirs = p.registry.companion_poses()
    ours = {k: e.T_world_station for k, e in p.registry.entries.items() if e.T_world_station is not None}
    d_ours = np.linalg.norm(ours[0].t - ours[1].t)
    d_theirs = np.linalg.norm(theirs[0].t - theirs[1].t)
    assert abs(d_ours - d_theirs) < 0.02, (d_ours, d_theirs)


def test_companion_json_seeds_a_calibration_the_capture_lacks():
    """haagh-tracking: channel 2's OOTX never completes in the recording; the .json seeds it (by
    channel), and not its pose unless the geometry source is the companion."""
    from survive_py.tracking.station_setup import StationRegistry

    reg = StationRegistry(shared_capture("haagh-tracking.rec.gz"), use_companion_poses=False)
    e = reg.ensure(2, 2)
    assert e.calibration is not None and e.calibration_source == "libsurvive-json"
    assert e.T_world_station is None
    reg2 = StationRegistry(shared_capture("haagh-tracking.rec.gz"), use_companion_poses=True)
    assert reg2.ensure(2, 2).pose_source == "libsurvive-json"
    assert reg2.ensure(8, 2).calibration_source == "libsurvive-json"


def test_no_calibration_gives_a_status_per_solve_never_a_pose():
    """Without the .json and before any OOTX frame completes, every solve says why it has no pose."""
    p, recs = track_capture(shared_capture("lh2_test_cal.pcap.gz"), TrackOptions(max_seconds=1.0, use_companion=False))
    assert recs
    assert all(not r.ok and r.T_world_device is None for r in recs)
    assert {r.status for r in recs} <= {"no_usable_station", "too_few_measurements"}
    assert any("no calibration yet" in " ".join(r.skipped_stations.values()) for r in recs)
