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
