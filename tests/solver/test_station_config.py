from pathlib import Path

import numpy as np
import pytest

from solver.calibration_model import LighthouseCalibration
from solver.geometry import WorldFrameSpec
from solver.se3 import Transform
from solver.station_config import (StationConfigError, StationRecord, StationSet, companion_json_path,
                                   load_companion_stations, load_stations, merge_station_sources,
                                   read_libsurvive_json, save_stations, station_set_from_geometry)

CAPTURES = Path(__file__).resolve().parents[3] / "shared" / "captures"
needs_captures = pytest.mark.skipif(not CAPTURES.is_dir(), reason="../shared/captures not present")


@needs_captures
def test_reads_lh1_json_with_signed_id_and_tan_tilt():
    s = read_libsurvive_json(CAPTURES / "lh1_test_cal.rec.gz.json")
    assert s.world == "libsurvive"
    by = s.by_id()
    assert set(by) == {178605925, (-142728717) & 0xFFFFFFFF}
    r = by[4152238579]
    assert r.generation == 1 and r.channel == 1
    assert r.calibration.tilt[0] == pytest.approx(-0.009453)  # tan form, as the LH1 model takes it
    assert r.calibration.gibphase[1] == pytest.approx(-1.176758)
    np.testing.assert_allclose(r.T_world_station.as_xyz_qwxyz()[:3], [0.235434, -1.555485, 1.676370])
    q = r.T_world_station.quat  # w-first, sign-normalised
    np.testing.assert_allclose(np.abs(q), np.abs(np.array([0.718253, 0.693041, 0.010724, 0.060765]) /
                                                np.linalg.norm([0.718253, 0.693041, 0.010724, 0.060765])), atol=1e-9)


@needs_captures
@pytest.mark.parametrize("name,gen,n", [
    ("lh2_test_cal.rec.gz.json", 2, 2), ("haagh-tracking.rec.gz.json", 2, 2),
    ("tracker-cal-attempt.pcap.gz.json", 2, 4), ("wireless-tracker.pcap.gz.json", 1, 2),
    ("vive_cal.pcap.gz.json", 1, 2)])
def test_reads_every_capture_json(name, gen, n):
    s = read_libsurvive_json(CAPTURES / name)
    assert len(s.stations) == n
    for r in s.stations:
        assert r.generation == gen and r.calibration is not None and r.T_world_station is not None
        assert 0 <= r.station_id < 2 ** 32


@needs_captures
def test_companion_of_a_capture():
    cap = CAPTURES / "lh2_test_cal.pcap.gz"
    assert companion_json_path(cap) == CAPTURES / "lh2_test_cal.pcap.gz.json"
    s = load_companion_stations(cap)
    assert s is not None and {r.channel for r in s.stations} == {10, 6}
    assert load_companion_stations(CAPTURES / "wand-wired-all-buttons.pcap.gz") is None


TEXT = '''"v":"0",
"poser":"MPFIT"
"lighthouse0":{
"index":"0",
"id":"-5",
"mode":"3",
"pose":["1.0","2.0","3.0","1.0","0.0","0.0","0.0"],
"fcalphase":["0.0","-0.006"],
"fcaltilt":["-0.05","0.045"],
"fcalcurve":["0.02","0.19"],
"fcalgibpha":["1.6","1.79"],
"fcalgibmag":["-0.006","-0.006"],
"fcalogeephase":["1.36","2.06"],
"fcalogeemag":["0.2","0.18"],
"OOTXSet":"1",
"PositionSet":"0"
}
"lighthouse1":{
"index":"1",
"id":"7",
"mode":"0",
"pose":["0","0","0","1","0","0","0"],
"fcalphase":["0","0"],
"fcaltilt":["0","0"],
"fcalcurve":["0","0"],
"fcalgibpha":["0","0"],
"fcalgibmag":["0","0"],
"OOTXSet":"0",
"PositionSet":"1"
}
'''


def test_position_and_ootx_flags_are_honoured():
    s = read_libsurvive_json(TEXT)
    a, b = s.stations
    assert a.station_id == 2 ** 32 - 5 and a.generation == 2  # ogee terms -> LH2
    assert a.calibration is not None and a.T_world_station is None  # PositionSet 0
    assert b.calibration is None and b.T_world_station is not None  # OOTXSet 0
    np.testing.assert_allclose(b.T_world_station.t, [0, 0, 0])


def test_malformed_json_raises_config_error(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('"lighthouse0":{ "id": ')
    with pytest.raises(StationConfigError):
        read_libsurvive_json(p)
    with pytest.raises(StationConfigError):
        read_libsurvive_json(tmp_path / "missing.json")


def test_survive_py_file_round_trip(tmp_path):
    cal = LighthouseCalibration(phase=[0.1, -0.2], tilt=[0.01, 0.02], ogeemag=[0.3, -0.1])
    T = Transform.exp([0.1, -0.2, 0.3, 1.0, 2.0, 2.5])
    recs = [StationRecord(4152238579, 1, 2, cal, T, "ootx", "survive-py geometry"),
            StationRecord(12, 2, None, None, None)]
    path = tmp_path / "stations.json"
    save_stations(path, StationSet(tuple(recs), "first_station", 4152238579, 0.25))
    back = load_stations(path)
    assert back.world == "first_station" and back.reference_station == 4152238579 and back.height_offset_m == 0.25
    a, b = back.stations
    assert a.calibration == cal and a.channel == 2 and a.calibration_source == "ootx"
    assert a.T_world_station.distance_to(T) < 1e-12 and a.T_world_station.rotation_angle_to(T) < 1e-12
    assert b.calibration is None and b.T_world_station is None
    models = back.models()
    assert models[12].calibration is None and models[4152238579].generation == 1


def test_bad_survive_py_file(tmp_path):
    p = tmp_path / "s.json"
    p.write_text('{"format": "survive-py-stations", "version": 1, "stations": [{"id": 1}]}')
    with pytest.raises(StationConfigError):
        load_stations(p)
    p.write_text('{"format": "other"}')
    with pytest.raises(StationConfigError):
        load_stations(p)


def test_merge_ootx_over_companion_and_geometry_poses():
    seed = read_libsurvive_json(TEXT)
    new_cal = LighthouseCalibration(phase=[0.0, -0.001], tilt=[-0.04, 0.04])
    merged = merge_station_sources(seed, {2 ** 32 - 5: new_cal, 99: new_cal}, {99: 2})
    assert merged[2 ** 32 - 5].calibration == new_cal and merged[2 ** 32 - 5].calibration_source == "ootx"
    assert merged[7].calibration is None  # companion had no OOTX for it, and neither has the stream
    assert merged[99].generation == 2 and merged[99].T_world_station is None
    # companion seeds the solver when the stream has nothing
    only_seed = merge_station_sources(seed, {})
    assert only_seed[2 ** 32 - 5].calibration is not None
    T = Transform.exp([0, 0, 0.5, 1, 2, 3])
    s = station_set_from_geometry(merged.values(), {7: T}, WorldFrameSpec("device_start"))
    assert s.by_id()[7].T_world_station is T and s.world == "device_start"
