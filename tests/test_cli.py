import json

from click.testing import CliRunner

from survive_py.cli import main
from tests.conftest import shared_capture


def test_info_json_on_a_truncated_capture_reports_the_fault_and_exits_0():
    p = shared_capture("tracker-gen2-wired-buttons.pcap.gz")
    r = CliRunner().invoke(main, ["info", str(p), "--json", "--no-light"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.output)
    assert s["truncated"] is True and s["fault"]["offset"] == 403984
    [dev] = s["devices"]
    assert dev["device"] == "T20" and dev["serial"] == "LHR-BAB3D7B1" and dev["counts"]["imu"] == 1236


def test_not_a_capture_exits_2_with_one_line(tmp_path):
    p = tmp_path / "x.rec"
    p.write_text("hello world\n")
    r = CliRunner().invoke(main, ["info", str(p)])
    assert r.exit_code == 2
    assert "neither a usbmon pcap nor a libsurvive recording" in r.output


def test_decode_jsonl_schema_and_kind_filter():
    p = shared_capture("lh2_test_cal.pcap.gz")
    r = CliRunner().invoke(main, ["decode", str(p), "--kinds", "imu,sweep", "--no-light"])
    assert r.exit_code == 0
    lines = [json.loads(x) for x in r.output.splitlines()]
    kinds = {d["kind"] for d in lines}
    assert kinds == {"imu", "sweep"}
    imu = next(d for d in lines if d["kind"] == "imu")
    assert set(imu) >= {"kind", "device", "timecode", "accel_g", "gyro_rad_s", "raw"}
    assert imu["device"] == "T20" and len(imu["accel_g"]) == 3 and len(imu["raw"]) == 6
    # a device at rest: |a| close to 1 g
    assert 0.9 < sum(a * a for a in imu["accel_g"]) ** 0.5 < 1.1
    sw = next(d for d in lines if d["kind"] == "sweep")
    assert set(sw) >= {"channel", "sensor", "timecode", "half_clock"}
    assert sum(1 for d in lines if d["kind"] == "sweep") == 19303


def test_decode_csv_has_a_header_then_rows():
    p = shared_capture("wand-wired-all-buttons.pcap.gz")
    r = CliRunner().invoke(main, ["decode", str(p), "--format", "csv", "--kinds", "button", "--no-light"])
    assert r.exit_code == 0
    rows = r.output.splitlines()
    assert rows[0].split(",")[:4] == ["kind", "device", "timecode", "button"]
    assert len(rows) == 1 + 50


def test_decode_ootx_events_carry_id_calibration_and_accel_dir():
    p = shared_capture("lh2_test_cal.pcap.gz")
    r = CliRunner().invoke(main, ["decode", str(p), "--kinds", "ootx"])
    assert r.exit_code == 0
    evs = [json.loads(x) for x in r.output.splitlines()]
    by_ch = {e["lighthouse"]: e for e in evs}
    assert set(by_ch) == {6, 10}
    e = by_ch[10]
    assert set(e) >= {"kind", "device", "gen", "lighthouse", "id", "calibration", "accel_dir"}
    # the values libsurvive saved in this capture's .json (lighthouse0: mode 10, id -623023837)
    assert e["gen"] == 2 and e["id"] == (-623023837) & 0xFFFFFFFF
    assert abs(e["calibration"]["curve"][1] - 0.326416) < 5e-7 and len(e["accel_dir"]) == 3


def _json_ids(path):
    """The station ids libsurvive's (non-strict) .json companion lists, as unsigned 32-bit ints."""
    import re

    return {int(m) & 0xFFFFFFFF for m in re.findall(r'"id"\s*:\s*"?(-?\d+)', path.read_text())}


def test_info_json_lists_each_base_station_once_merged_over_devices():
    """vive_cal: two LH1 stations seen by the HMD and the RF tracker, both decoding the same OOTX;
    haagh: LH2 channel 8 decoded by the three devices that see it, channel 2 (no single frame of it
    passes its CRC) by the two whose repetitions merge into one that does, with the same id."""
    p = shared_capture("vive_cal.pcap.gz")
    s = json.loads(CliRunner().invoke(main, ["info", str(p), "--json"]).output)
    lh1 = [b for b in s["base_stations"] if b["gen"] == 1]
    assert [b["lighthouse"] for b in lh1] == [0, 1]
    assert {b["id"] for b in lh1} == _json_ids(p.with_name(p.name + ".json"))
    for b in lh1:
        assert set(b["seen_by"]) == {"HMD", "WM0"} and "HMD" in b["decoded_by"] and not b["conflicting"]
        assert b["calibration"]["phase"] and b["per_device"]["HMD"]["ootx_packets"] >= 1

    p = shared_capture("haagh-tracking.rec.gz")
    s = json.loads(CliRunner().invoke(main, ["info", str(p), "--json"]).output)
    by_ch = {b["channel"]: b for b in s["base_stations"]}
    assert set(by_ch) == {2, 8}
    assert set(by_ch[8]["seen_by"]) == {"KN0", "KN1", "T20"} and by_ch[8]["decoded_by"]
    assert by_ch[8]["id"] in _json_ids(p.with_name(p.name + ".json")) and by_ch[8]["mode"] == 8
    assert by_ch[2]["id"] == 3651042988 and set(by_ch[2]["decoded_by"]) == {"KN1", "T20"}  # tests/decoder/test_ootx.py
    assert not by_ch[2]["conflicting"]
