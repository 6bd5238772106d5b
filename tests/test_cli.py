import json

from click.testing import CliRunner

from survive_py.cli import main
from tests.conftest import shared_capture


def test_info_json_on_a_truncated_capture_reports_the_fault_and_exits_0():
    p = shared_capture("tracker-gen2-wired-buttons.pcap.gz")
    r = CliRunner().invoke(main, ["info", str(p), "--json", "--no-light"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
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


# ------------------------------------------------------------------ mistakes: one line, non-zero exit
import csv  # noqa: E402
import struct  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from survive_py.commands.common import bundled_file  # noqa: E402

SCENES = Path(__file__).resolve().parents[1] / "captures" / "scenes"


def _one_line(r, code: int, *needles: str) -> str:
    """``r`` exited ``code`` with exactly one line on stderr holding every needle, and no traceback."""
    assert r.exit_code == code, (r.exit_code, r.output)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.output and r.exception is None or isinstance(r.exception, SystemExit)
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def test_a_misspelt_scene_key_is_an_error(tmp_path):
    scene = tmp_path / "bad.toml"
    scene.write_text((SCENES / "lh2-static.toml").read_text().replace("duration_s", "duratoin_s", 1))
    assert "duratoin_s" in scene.read_text()
    out = tmp_path / "x.pcap.gz"
    _one_line(CliRunner().invoke(main, ["simulate", str(scene), "-o", str(out)]), 2, "'duratoin_s'", "[capture]")
    assert not out.exists()


def test_a_sphere_with_a_negative_radius_is_refused(tmp_path):
    sc = tmp_path / "cell.json"
    sc.write_text(json.dumps({"obstacles": [{"type": "sphere", "name": "ball", "center": [0, 0, 1], "radius": -0.1}]}))
    out = tmp_path / "cell.sdf"
    _one_line(CliRunner().invoke(main, ["scene", str(sc), "-o", str(out)]), 1, "radius", "-0.1", "ball")
    assert not out.exists()


def test_an_ethernet_pcap_exits_2(tmp_path):
    p = tmp_path / "eth.pcap"
    p.write_bytes(struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1) + struct.pack("<IIII", 0, 0, 60, 60)
                  + bytes(60))
    for cmd in ("info", "decode", "track"):
        _one_line(CliRunner().invoke(main, [cmd, str(p)]), 2, "linktype 1", "not usbmon")


def _default_without_companions(tmp_path: Path) -> Path:
    link = tmp_path / "lh2-static.pcap.gz"
    link.symlink_to(bundled_file("lh2-static.pcap.gz"))
    return link


def test_a_malformed_usbdevs_is_one_line(tmp_path):
    p = _default_without_companions(tmp_path)
    Path(f"{p}.usbdevs").write_text("10462 8960 1 5 T2\nnot a device line\n")
    for cmd in ("info", "track"):
        _one_line(CliRunner().invoke(main, [cmd, str(p)]), 1, ".usbdevs", "line 2")


def test_world_libsurvive_needs_the_json_companion(tmp_path):
    p = _default_without_companions(tmp_path)
    _one_line(CliRunner().invoke(main, ["track", str(p), "--world", "libsurvive"]), 1, f"{p}.json", "missing")


@pytest.mark.parametrize("cmd", [
    ["track", "{cap}", "-o", "{missing}/poses.csv"],
    ["track", "{cap}", "--stations", "{missing}/stations.json"],
    ["track", "{cap}", "--save-stations", "{missing}/stations.json"],
    ["decode", "{cap}", "-o", "{missing}/events.jsonl"],
    ["simulate", "{scene}", "-o", "{missing}/sim.pcap.gz"],
    ["scene", "{cell}", "-o", "{missing}/cell.sdf"],
])
def test_an_output_in_a_missing_folder_is_refused_before_the_work(tmp_path, cmd):
    cell = tmp_path / "cell.json"
    cell.write_text(json.dumps({"obstacles": [{"type": "sphere", "name": "b", "center": [0, 0, 1], "radius": 0.1}]}))
    missing = tmp_path / "nope"
    args = [a.format(cap=bundled_file("lh2-static.pcap.gz"), scene=SCENES / "lh2-static.toml", cell=cell,
                     missing=missing) for a in cmd]
    _one_line(CliRunner().invoke(main, args), 1, str(missing), "does not exist")
    assert not missing.exists()


def test_decode_csv_is_one_table_that_dictreader_loads():
    p = bundled_file("lh2-static.pcap.gz")
    r_csv = CliRunner().invoke(main, ["decode", str(p), "--format", "csv"])
    r_json = CliRunner().invoke(main, ["decode", str(p)])
    assert r_csv.exit_code == 0 and r_json.exit_code == 0
    rows = list(csv.DictReader(r_csv.stdout.splitlines()))
    objs = [json.loads(x) for x in r_json.stdout.splitlines()]
    assert len(rows) == len(objs) > 1000
    assert {r["kind"] for r in rows} >= {"imu", "sweep", "sync", "angle", "ootx", "config"}
    for r, o in zip(rows, objs):
        assert r["kind"] == o["kind"] and r["device"] == o["device"]
        assert r.get(None) is None  # no row longer than the header
    cfg = next(r for r in rows if r["kind"] == "config")
    assert json.loads(cfg["config"])["serial"] == cfg["serial"]
    ootx = next(r for r in rows if r["kind"] == "ootx")
    assert json.loads(ootx["calibration"]) == next(o for o in objs if o["kind"] == "ootx")["calibration"]


def test_track_csv_feeds_calibrate_apply_as_it_is(tmp_path):
    """track's CSV goes into calibrate apply unchanged: posed rows come out moved by Y, in order, with
    every other column kept; rows without a pose (a solve that found none) are left out and counted
    on stderr (issue 13: skipped and counted; issue 14: no edit of track's output needed)."""
    cal = tmp_path / "cal.json"
    ident = {"x": 0, "y": 0, "z": 0, "qw": 1, "qx": 0, "qy": 0, "qz": 0}
    cal.write_text(json.dumps({"X": ident, "Y": {**ident, "x": 1.0, "z": -2.0}}))
    seen = {"posed": 0, "empty": 0}
    for extra in ([], ["--max-seconds", "3"]):  # the whole capture: all posed; its first 3 s: none yet
        poses, out = tmp_path / "poses.csv", tmp_path / "cell.csv"
        r = CliRunner().invoke(main, ["track", str(bundled_file("lh2-static.pcap.gz")), "-o", str(poses), *extra])
        assert r.exit_code == 0, r.output
        r = CliRunner().invoke(main, ["calibrate", "apply", str(poses), "-c", str(cal), "-o", str(out)])
        assert r.exit_code == 0, r.output
        a = list(csv.DictReader(poses.open()))
        b = list(csv.DictReader(out.open())) if out.stat().st_size else []
        posed = [x for x in a if x["x"]]
        empty = len(a) - len(posed)
        assert len(a) > 20 and len(b) == len(posed)
        if empty:
            assert f"{empty} rows without a pose left out" in r.stderr, r.stderr
        for x, y in zip(posed, b):
            assert x["timecode"] == y["timecode"] and x["status"] == y["status"] and x["device"] == y["device"]
            assert float(y["x"]) == pytest.approx(float(x["x"]) + 1.0, abs=1e-8)
            assert float(y["z"]) == pytest.approx(float(x["z"]) - 2.0, abs=1e-8)
        seen["posed"] += len(posed)
        seen["empty"] += empty
    assert seen["posed"] > 500 and seen["empty"] > 20


def test_track_summary_lines_before_any_ootx(tmp_path):
    """Half a second in, no station has sent its OOTX id: the summary says so (no 'id None'), and
    the library's warning about saving such stations is one plain line (no Python source text)."""
    r = CliRunner().invoke(main, ["track", str(bundled_file("lh2-static.pcap.gz")), "-o", str(tmp_path / "p.csv"),
                                  "--max-seconds", "0.5", "--save-stations", str(tmp_path / "s.json")])
    assert r.exit_code == 0, r.output
    lines = r.stderr.splitlines()
    assert lines and all(x.startswith("survive-py: ") for x in lines), lines
    assert not any("None" in x or "UserWarning" in x for x in lines), lines
    assert sum("id unknown (no OOTX yet)" in x for x in lines) == 2
    assert sum(x.startswith("survive-py: warning: lighthouse") and "saved with id 0" in x for x in lines) == 2


def test_info_text_shows_the_warning_texts(tmp_path):
    """One damaged record: the text output names the skipped bytes, not only a count."""
    from survive_py.sources.pcap_writer import usb_record, write_pcap

    recs = [usb_record(bytes([0x20]) + bytes(51), t=0.001 * i, urb=i + 1, dev=5) for i in range(40)]
    blob = b"".join(recs)
    off = 24 + sum(len(x) for x in recs[:20])
    damaged = bytearray(blob)
    damaged[off - 24 + 9] ^= 0x01  # the incl_len of record 20
    p = tmp_path / "d.pcap.gz"
    write_pcap(p, [bytes(damaged)])
    Path(f"{p}.usbdevs").write_text("10462 8960 1 5 T2\n")
    r = CliRunner().invoke(main, ["info", str(p)])
    assert r.exit_code == 0, r.output
    assert "SkippedBytesWarning=1" in r.stdout
    assert f"bytes skipped at bytes {off}-{off + len(recs[20])}" in r.stdout


def test_decode_kinds_takes_the_recording_kinds_the_readme_names():
    p = shared_capture("index-yank-up-down.rec.gz")
    r = CliRunner().invoke(main, ["decode", str(p), "--kinds", "recorded_pose", "--format", "csv"])
    assert r.exit_code == 0, r.output
    rows = list(csv.DictReader(r.stdout.splitlines()))
    assert len(rows) > 1000 and {x["kind"] for x in rows} == {"recorded_pose"}
    assert {x["what"] for x in rows} >= {"POSE"}
    q = [float(v) for v in next(x for x in rows if x["what"] == "POSE")["quat_wxyz"].split(";")]
    assert abs(sum(v * v for v in q) - 1) < 1e-3


def test_a_missing_stations_file_is_one_line_and_exit_1(tmp_path):
    """``--load-stations`` naming no file: every command that takes it says so in one line (exit 1),
    before any work (no usage block, no traceback)."""
    from pathlib import Path

    cap = str(Path(__file__).resolve().parents[1] / "captures" / "scenes" / "lh2-robot.pcap.gz")
    missing = str(tmp_path / "nope.json")
    for args in (["track", cap, "-o", str(tmp_path / "p.csv"), "--load-stations", missing],
                 ["health", cap, "-o", str(tmp_path / "h"), "--load-stations", missing]):
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 1, (args, r.output)
        lines = [x for x in r.output.splitlines() if x.strip()]
        assert lines == [f"Error: --load-stations {missing}: no such file"], lines
        assert r.exception is None or isinstance(r.exception, SystemExit)
