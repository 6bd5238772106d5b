"""``UsbLiveSource`` over the pyusb replay backend: the live path's frames decode to the capture's
events; a device unplugged mid-stream (by hand, or by a failed URB in the capture) ends its stream
with a ``disconnect`` event and a ``DeviceGoneWarning`` and resumes when it is back; a device
plugged in later is read from then on."""

from __future__ import annotations

from pathlib import Path

import pytest

from decoder.frames import Direction, RawFrame, TransferType
from survive_py.pipeline import open_capture, open_live
from survive_py.sources.live import UsbLiveSource
from survive_py.sources.pcap import UsbmonCapture
from survive_py.sources.usb_errors import DeviceBackWarning, DeviceGoneWarning
from survive_py.sources.usb_replay_backend import ReplayBackend
from survive_py.sources.usbmon_recorder import UsbmonRecorder
from tests.conftest import REPO, shared_capture
from tests.sources.live_helpers import events_by_device

SCENE = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"


def _live_events(path, on_event=None, backend=None):
    be = backend or ReplayBackend(path)
    src = UsbLiveSource(be, on_warning=lambda w: None)
    cap = open_live(src)
    out = []
    try:
        for ev in cap.events():
            out.append(ev)
            if on_event is not None:
                on_event(ev, be)
    finally:
        src.close()
    return out, src


def test_live_replay_decodes_to_the_file_events():
    file_ev = events_by_device(open_capture(SCENE).events())
    live_ev, src = _live_events(SCENE)
    assert events_by_device(live_ev) == file_ev
    assert [d.codename for d in src.devices()] == ["T2"]


def test_unplug_mid_stream_stops_with_an_event_and_resumes():
    file_ev = events_by_device(open_capture(SCENE).events())
    be = ReplayBackend(SCENE)
    be.schedule_unplug("1:7", 2000)  # pulled out when its timeline reaches record 2000 (of 4404)
    state = {"replugged": False}

    def on_event(ev, b):
        if ev.kind == "disconnect" and not state["replugged"]:
            b.replug("1:7")
            state["replugged"] = True

    live_ev, src = _live_events(SCENE, on_event, be)
    kinds = [e.kind for e in live_ev]
    assert kinds.count("disconnect") == 1
    cut = kinds.index("disconnect")
    assert "imu" in kinds[cut + 1:]  # the stream resumed
    # nothing was lost or doubled around the unplug: without the disconnect, the file's events
    rest = [e for e in live_ev if e.kind != "disconnect"]
    assert events_by_device(rest) == file_ev
    assert any(isinstance(w, DeviceGoneWarning) and w.status == -19 for w in src.warnings)
    assert any(isinstance(w, DeviceBackWarning) for w in src.warnings)


def _with_urb_error(src_path: Path, out: Path, after: int) -> None:
    """The capture with a failed interrupt transfer (ENODEV) after its ``after``-th frame."""
    rec = UsbmonRecorder(out, background=False)
    for e in UsbmonCapture(src_path).devices:
        rec.add_device(e.vid, e.pid, e.bus, e.address, e.codename)
    for i, f in enumerate(UsbmonCapture(src_path)):
        rec.write(f)
        if i == after:
            rec.write(RawFrame(f.device, 1, Direction.IN, TransferType.INTERRUPT, f.host_time_s, b"", status=-19))
    rec.close()


def test_urb_error_in_the_capture_is_an_unplug_then_a_replug(tmp_path):
    path = tmp_path / "urb-error.pcap.gz"
    _with_urb_error(SCENE, path, 3000)  # of 4404 frames
    file_events = list(open_capture(path).events())
    assert [e.kind for e in file_events].count("disconnect") == 1
    live_ev, src = _live_events(path)
    assert events_by_device(live_ev) == events_by_device(file_events)
    assert any(isinstance(w, DeviceGoneWarning) for w in src.warnings)
    assert any(isinstance(w, DeviceBackWarning) for w in src.warnings)


def test_device_plugged_in_later_is_read_from_then_on():
    path = shared_capture("WM1-wand.pcap.gz")
    be = ReplayBackend(path)
    be.unplug("1:92")  # the second RF dongle (WM1) is not there at the start
    state = {"n": 0}

    def on_event(ev, b):
        state["n"] += 1
        if state["n"] == 2000:
            b.replug("1:92")

    live_ev, src = _live_events(path, on_event, be)
    by_dev = events_by_device(live_ev)
    file_ev = events_by_device(open_capture(path).events())
    # the late device is named after the others, so its codename is the next free one; its own
    # timeline was waiting, so all of its events arrive
    assert [d.key for d in src.devices()] == ["1:95", "1:93", "1:89", "1:92"]
    assert sorted(by_dev) == sorted(file_ev)
    assert by_dev["WM1"] == file_ev["WM1"]
    assert by_dev["T20"] == file_ev["T20"]


@pytest.mark.parametrize("name", ["WM1-wand.pcap.gz"])
def test_free_host_start_up_reads_the_recorded_configuration(name):
    """The host's own start-up (not the capture's script) gets each device's configuration from
    the recorded replies: the same configuration events as the file."""
    path = shared_capture(name)
    live_ev, _ = _live_events(path, backend=ReplayBackend(path, host="free"))
    live_cfg = {e.device: e.config.serial for e in live_ev if e.kind == "config"}
    file_cfg = {e.device: e.config.serial for e in open_capture(path).events(["config"])}
    assert live_cfg == file_cfg
    assert live_cfg  # at least one device has a configuration
