"""``DeviceDecoder``: the same events however the stream is cut into batches (one frame at a time,
as a live device delivers it, or a file's chunks), and the configuration learnt from feature
reports with or without their setup packet."""

from __future__ import annotations

import json

import pytest

from decoder.frames import Direction, RawFrame, TransferType
from decoder.router import FrameRouter
from survive_py.event_format import event_to_dict
from survive_py.pipeline import open_capture
from survive_py.sources.pcap import UsbmonCapture
from tests.conftest import shared_capture


def _one_by_one(path, strip_setup=False):
    cap = UsbmonCapture(path)
    router = FrameRouter(on_warning=lambda w: None)
    for d in cap.devices:
        router.add_device(f"{d.bus}:{d.address}", d.vid, d.pid, d.codename)
    out = []
    for f in cap:
        if strip_setup and f.setup is not None:
            f = f._replace(setup=None)
        out.extend(router.feed(f))
    return out


def _dicts(events):
    return [json.dumps(event_to_dict(e), sort_keys=True) for e in events]


@pytest.mark.parametrize("name", ["wand-wired-all-buttons.pcap.gz", "wireless-tracker.pcap.gz", "vive_cal.pcap.gz"])
def test_frame_by_frame_equals_batched(name):
    """Buttons, battery and input states carry the device clock at their report, not wherever a
    batch happened to end."""
    path = shared_capture(name)
    batched = list(open_capture(path, light=False).events())
    single = _one_by_one(path)
    kinds = {e.kind for e in batched}
    assert {"button", "battery"} & kinds or "input" in kinds
    by_dev = lambda evs: {d: _dicts(e for e in evs if e.device == d) for d in {e.device for e in evs}}
    assert by_dev(single) == by_dev(batched)


def test_configuration_from_feature_reports_without_setup_packets():
    """hidapi's exchanges (no setup packet): the same configuration and IMU as the capture's."""
    path = shared_capture("lh2_test_cal.pcap.gz")
    with_setup = [e for e in _one_by_one(path) if e.kind in ("config", "imu")]
    without = [e for e in _one_by_one(path, strip_setup=True) if e.kind in ("config", "imu")]
    assert without[0].kind == "config"
    assert _dicts(without) == _dicts(with_setup)


def test_standard_requests_are_not_taken_for_feature_reports():
    """A string descriptor whose first byte (bLength) happens to be 0x10 is no configuration read."""
    path = shared_capture("lh2_test_cal.pcap.gz")
    frames = list(UsbmonCapture(path))
    router = FrameRouter(on_warning=lambda w: None)
    router.add_device("1:8", 0x28DE, 0x2300, "T2")
    bogus = RawFrame("1:8", 0, Direction.IN, TransferType.CONTROL, 0.0, bytes([0x10, 0x03]) + b"A\x00" * 7,
                     bytes([0x80, 0x06, 0x03, 0x03, 0x09, 0x04, 0xFF, 0x00]))
    evs = router.feed(bogus)
    for f in frames:
        evs.extend(router.feed(f))
    assert [e.kind for e in evs].count("config") == 1
    assert router.decoders["1:8"].counters["bad_config"] == 0
