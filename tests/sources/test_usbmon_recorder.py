"""The usbmon recorder: what it writes reads back as the same frames, and the file on disk is a
valid capture at every moment, missing at most the last ``flush_s`` of frames."""

from __future__ import annotations

import gzip

from decoder.frames import Direction, RawFrame, TransferType
from survive_py.sources.pcap import UsbmonCapture
from survive_py.sources.usbdevs import read_usbdevs
from survive_py.sources.usbmon_recorder import UsbmonRecorder
from tests.conftest import shared_capture


def _strip(f: RawFrame):
    return (f.device, f.endpoint, f.direction, f.transfer, f.data, f.setup, f.status, round(f.host_time_s, 6))


def test_round_trip_of_a_capture(tmp_path):
    src = shared_capture("lh2_test_cal.pcap.gz")
    frames = list(UsbmonCapture(src))
    out = tmp_path / "rt.pcap.gz"
    with UsbmonRecorder(out, background=False) as rec:
        for e in UsbmonCapture(src).devices:
            rec.add_device(e.vid, e.pid, e.bus, e.address, e.codename)
        rec.write_many(frames)
    back = list(UsbmonCapture(out))
    assert [_strip(f) for f in back] == [_strip(f) for f in frames]
    assert read_usbdevs(str(out) + ".usbdevs") == UsbmonCapture(src).devices


def test_hidapi_feature_reports_get_their_setup_packet(tmp_path):
    out = tmp_path / "hid.pcap.gz"
    with UsbmonRecorder(out, background=False) as rec:
        rec.write(RawFrame("1:9", 0, Direction.IN, TransferType.CONTROL, 1.0, b"\x01\x03\x02"))
        rec.write(RawFrame("1:9", 0, Direction.OUT, TransferType.CONTROL, 1.0, b"\x04\x01\x00\x00\x00"))
    a, b = list(UsbmonCapture(out))
    assert a.setup[:4] == bytes([0xA1, 0x01, 0x01, 0x03]) and a.data == b"\x01\x03\x02"
    assert b.setup[:4] == bytes([0x21, 0x09, 0x04, 0x03]) and b.data == b"\x04\x01\x00\x00\x00"


def test_file_is_readable_at_every_moment_up_to_the_last_flush(tmp_path):
    """No close: what is on disk after each write is a complete gzip capture holding every frame
    written more than ``flush_s`` (device-clock-free fake time) before."""
    src = shared_capture("wireless-tracker.pcap.gz")
    frames = [f for f in UsbmonCapture(src)][:600]
    now = [0.0]
    out = tmp_path / "crash.pcap.gz"
    rec = UsbmonRecorder(out, background=False, clock=lambda: now[0], flush_s=0.05)
    written_at = []
    for i, f in enumerate(frames):
        now[0] = i * 0.004  # a frame every 4 ms
        rec.write(f)
        written_at.append(now[0])
        if i % 97 == 0:
            gzip.decompress(out.read_bytes())  # a valid gzip file (every member complete)
            back = list(UsbmonCapture(out))  # and a capture without fault
            assert [_strip(b) for b in back] == [_strip(x) for x in frames[:len(back)]]
            missing = written_at[len(back):]
            assert not missing or now[0] - missing[0] <= 0.05
    rec._f.close()  # as a killed process leaves it: no final flush
