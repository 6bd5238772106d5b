"""Property-based robustness: thousands of mutated reports and files reach the decoder, and only
typed errors and warnings come out (never another exception, never a hang)."""

from __future__ import annotations

import gzip
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from decoder.config import parse_config
from decoder.device_decoder import DeviceDecoder
from decoder.devices import KNOWN_DEVICES
from decoder.errors import MalformedReportWarning
from decoder.frames import Direction, RawFrame, TransferType
from survive_py.pipeline import open_capture
from survive_py.sources.byte_stream import iter_chunks
from survive_py.sources.errors import NotACaptureError
from tests.conftest import SHARED_CAPTURES

CFG = parse_config(b'{"device_serial_number": "LHR-F", "model_number": "Vive Tracker MV", '
                   b'"lighthouse_config": {"modelPoints": [[0,0,0],[0,0,0.01]], "modelNormals": [[0,0,1],[0,0,1]]}}')
REPORT_IDS = [0x20, 0x21, 0x23, 0x24, 0x25, 0x26, 0x27, 0x28, 0x01, 0x00, 0xFF]
CLASSES = sorted(KNOWN_DEVICES.values(), key=lambda c: (c.vid, c.pid))


def _decoder(cls, mode_raw1: bool):
    seen = []
    dec = DeviceDecoder("X0", cls, on_warning=seen.append)
    dec._set_config(CFG)
    if mode_raw1:
        dec._switch_mode(1, host=True)
    return dec, seen


@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cls_i=st.integers(0, len(CLASSES) - 1), ep=st.integers(0, 5), rid=st.sampled_from(REPORT_IDS),
       body=st.binary(max_size=70), raw1=st.booleans())
def test_garbage_reports_give_only_typed_warnings(cls_i, ep, rid, body, raw1):
    dec, seen = _decoder(CLASSES[cls_i], raw1)
    frame = RawFrame("1:1", ep, Direction.IN, TransferType.INTERRUPT, 0.0, bytes([rid]) + body)
    events = dec.feed(frame)
    assert isinstance(events, list)
    assert all(isinstance(w, MalformedReportWarning) for w in seen)
    for e in events:
        assert e.device == "X0" and getattr(e, "timecode", 0) >= 0


@settings(max_examples=500, deadline=None)
@given(body=st.binary(max_size=300), rid=st.sampled_from([0x10, 0x11, 0x01, 0x05]))
def test_garbage_feature_replies(body, rid):
    dec, seen = _decoder(CLASSES[0], False)
    setup = struct.pack("<BBHHH", 0xA1, 1, 0x0300 | rid, 0, 256)
    dec.feed(RawFrame("1:1", 0, Direction.IN, TransferType.CONTROL, 0.0, bytes([rid]) + body, setup))
    assert all(isinstance(w, MalformedReportWarning) for w in seen)


def _seed_capture(tmp_path_factory) -> bytes:
    src = SHARED_CAPTURES / "wireless-tracker.pcap.gz"
    if not src.exists():
        pytest.skip(f"shared capture {src} not found")
    out = bytearray()
    for c in iter_chunks(src):
        out += c
        if len(out) > 120_000:
            break
    return bytes(out[:120_000])


@pytest.fixture(scope="module")
def seed_pcap(tmp_path_factory):
    return _seed_capture(tmp_path_factory)


def test_the_unmutated_seed_decodes(seed_pcap, tmp_path):
    p = tmp_path / "s.pcap"
    p.write_bytes(seed_pcap)
    (tmp_path / "s.pcap.usbdevs").write_bytes((SHARED_CAPTURES / "wireless-tracker.pcap.gz.usbdevs").read_bytes())
    cap = open_capture(p)
    kinds = {e.kind for e in cap.events()}
    assert {"config", "imu", "pulse"} <= kinds  # the fuzzed files below start from real, decodable data


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_capture_files(seed_pcap, tmp_path, data):
    blob = bytearray(seed_pcap)
    for _ in range(data.draw(st.integers(0, 20))):
        i = data.draw(st.integers(0, len(blob) - 1))
        blob[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(24, len(blob)))
    blob = bytes(blob[:cut])
    if data.draw(st.booleans()):
        gz = gzip.compress(blob)
        blob = gz[: data.draw(st.integers(10, len(gz)))]
    p = tmp_path / "m.pcap.gz"
    p.write_bytes(blob)
    (tmp_path / "m.pcap.gz.usbdevs").write_bytes((SHARED_CAPTURES / "wireless-tracker.pcap.gz.usbdevs").read_bytes())
    try:
        cap = open_capture(p)
    except NotACaptureError:
        return
    events = list(cap.events())  # never raises: faults end up in cap.fault
    # whatever survives is well formed: devices named by the decoder, non-negative 64-bit timecodes
    assert all(e.device == "WM0" for e in events)
    assert all(e.timecode >= 0 for e in events if hasattr(e, "timecode"))
    if cap.fault is not None:
        assert cap.fault.offset >= -1 and str(p) in str(cap.fault)
