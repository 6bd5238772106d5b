import gzip
import json

import pytest

from survive_py.pipeline import CaptureFormat, detect_format, open_capture
from survive_py.sources.errors import NotACaptureError, TruncatedCaptureError
from survive_py.sources.rec import RecLineWarning, RecordingReader

CONFIG = {"device_serial_number": "LHR-TEST0001", "model_number": "Vive Tracker MV",
          "lighthouse_config": {"modelPoints": [[0, 0, 0], [0.01, 0, 0]], "modelNormals": [[0, 0, 1], [0, 0, 1]],
                                "channelMap": [5, 3]}}

LINES = [
    "0.000001 INFO LOG hello",
    "0.100000 OPTION v i 100",
    f"0.200000 T20 CONFIG {json.dumps(CONFIG)}",
    "0.300000 T20 IMU_SCALES 3 2",
    "0.310000 T20 i 3 1000 100 -200 4096 1 2 3 0 0 0 7",  # new: with magnetometer
    "0.320000 T20 i 3 2000 101 -201 4097 1 2 3 8",  # old: no magnetometer
    "0.330000 T20 C 5 4294967000 300",
    "0.340000 T20 C 3 200 310",  # wrapped: 2**32 + 200
    "0.350000 T20 W 10 1 5000 1",
    "0.360000 T20 Y 10 6000 1 1",
    "0.370000 T20 B 10 1 5000 0 +2.862861e-01",
    "0.380000 T20 A 0 1 7000 0.000100 -0.25 1",
    "0.390000 T20 BUTTON 3 3",
    "0.400000 T20 POSE 1 2 3 1 0 0 0",
    "0.410000 0 LH_POSE 0 0 2 1 0 0 0 123",
    "0.420000 1 LH_POSE 0 0 2 1 0 0 0",  # old: no id
    "0x1.b333333333333p-2 T20 C 3 400 320",  # hex float run time
    "0.440000 T20 C notanumber 400 320",  # bad line: skipped with a warning
    "0.450000 T20 DISCONNECT",
]


def _write(tmp_path, lines, gz=True, name="t.rec.gz"):
    p = tmp_path / name
    blob = ("\r\n".join(lines) + "\r\n").encode()
    p.write_bytes(gzip.compress(blob) if gz else blob)
    return p


def test_every_line_type(tmp_path):
    p = _write(tmp_path, LINES)
    r = RecordingReader(p)
    with pytest.warns(RecLineWarning, match="notanumber"):
        evs = list(r)
    kinds = [e.kind for e in evs]
    assert kinds.count("imu") == 2 and kinds.count("pulse") == 3 and kinds.count("angle") == 2
    cfg = next(e for e in evs if e.kind == "config").config
    assert cfg.serial == "LHR-TEST0001" and cfg.sensor_count == 2
    imu = [e for e in evs if e.kind == "imu"]
    assert imu[0].raw == (100, -200, 4096, 1, 2, 3) and imu[0].seq == 7 and imu[1].seq == 8
    # IMU_SCALES 3 2: gyro 2000 deg/s and acc 8 g full scale over 32768 counts
    assert imu[0].accel_g[2] == pytest.approx(4096 * 8 / 32768)
    pulses = [e for e in evs if e.kind == "pulse"]
    assert [p.hw_sensor for p in pulses] == [5, 3, 3]
    assert [p.sensor for p in pulses] == [0, 1, 1]  # mapped through channelMap [5, 3]
    assert pulses[1].timecode == 2**32 + 200  # extended across the wrap
    sweep = next(e for e in evs if e.kind == "sweep")
    assert (sweep.sensor, sweep.hw_sensor, sweep.channel, sweep.half_clock) == (1, 3, 10, 1)
    b = next(e for e in evs if e.kind == "angle" and e.gen == 2)
    assert (b.lighthouse, b.sensor, b.axis) == (10, 1, 0) and b.angle == pytest.approx(0.2862861)
    a = next(e for e in evs if e.kind == "angle" and e.gen == 1)
    assert (a.lighthouse, a.sensor, a.axis, a.angle) == (1, 0, 1, -0.25)
    poses = [e for e in evs if e.kind == "recorded_pose"]
    assert [p.lighthouse_id for p in poses] == [-1, 123, -1]
    assert next(e for e in evs if e.kind == "button").action == "down"
    assert kinds[-1] == "disconnect"
    assert r.bad_lines == 1


def test_detection_by_content_not_name(tmp_path):
    rec_named_pcap = _write(tmp_path, LINES, name="really-a-rec.pcap.gz")
    assert detect_format(rec_named_pcap) is CaptureFormat.LIBSURVIVE_REC
    from survive_py.sources.pcap_writer import write_pcap
    pcap_named_rec = tmp_path / "really-a-pcap.rec.gz"
    write_pcap(pcap_named_rec, [])
    assert detect_format(pcap_named_rec) is CaptureFormat.USBMON_PCAP
    junk = tmp_path / "junk.rec"
    junk.write_bytes(b"\x00\x01\x02 no capture")
    with pytest.raises(NotACaptureError):
        detect_format(junk)


def test_truncated_recording_delivers_all_lines_before_the_cut(tmp_path):
    full = gzip.compress(("\n".join(LINES * 200) + "\n").encode())
    p = tmp_path / "cut.rec.gz"
    p.write_bytes(full[: int(len(full) * 0.7)])
    cap = open_capture(p, light=False)
    n = sum(1 for _ in cap.events())
    assert cap.truncated and cap.fault.offset > 0
    assert 0 < n < 200 * 17


def test_hex_float_recording_and_malformed_fast_lines(tmp_path):
    lines = [
        f"{0.25.hex()} T20 CONFIG {json.dumps(CONFIG)}",
        f"{0.5.hex()} T20 C 5 1000 300",
        f"{0.75.hex()} T20 B 10 1 5000 1 {(-0.125).hex()}",
        "1.000000 T20 i 3 2000 101 -201",  # too few fields: skipped with a warning
        "1.100000 T20 B 10 1 5000 1 nan",  # NaN angle: skipped with a warning
        "1.200000 T20 C 3 2000 310",
    ]
    r = RecordingReader(_write(tmp_path, lines))
    with pytest.warns(RecLineWarning) as caught:
        evs = list(r)
    assert len(caught) == r.bad_lines > 0
    assert [e.kind for e in evs] == ["config", "pulse", "angle", "pulse"]
    assert evs[2].angle == -0.125 and evs[2].gen == 2
    assert r.bad_lines == 2
    assert r.first_time_s == 0.25 and r.last_time_s == 1.2


def test_chunked_and_object_paths_agree_on_a_real_recording():
    from decoder.columns import in_order
    from tests.conftest import shared_capture

    p = shared_capture("lh2_test_cal.rec.gz")
    a = RecordingReader(p)
    objs = []
    with pytest.raises(TruncatedCaptureError):  # this gzip stream is cut short at its end
        for cols, o in a.batches():
            objs.extend(in_order(cols, o))
    kinds = [e.kind for e in objs]
    # the oracle figures for this file: W lines, B lines, i lines and Y lines
    assert kinds.count("sweep") == 22099 and kinds.count("angle") == 22098
    assert kinds.count("imu") == 4108 and kinds.count("sync") == 1679
    sweeps = [e for e in objs if e.kind == "sweep"]
    assert all(b.timecode >= a.timecode - 2**23 for a, b in zip(sweeps, sweeps[1:]))
