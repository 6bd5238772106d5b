"""The pyusb reader as it runs against hardware (one thread per endpoint, its own start-up), here
against the replay backend told to behave like a bus (not sequential, a free host): it detaches the
kernel driver, reads the configuration through feature reports, decodes the IMU stream as the file
decode does, and switches a device to raw1 once the decoder finds LH2 in its raw0 light."""

from __future__ import annotations

import time

import usb.core

from survive_py.pipeline import open_capture, open_live
from survive_py.sources.live import UsbLiveSource
from survive_py.sources.usb_replay_backend import ReplayBackend
from tests.conftest import REPO, shared_capture
from tests.sources.live_helpers import events_by_device

SCENE = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"


class BusLikeReplay(ReplayBackend):
    """Reads on an endpoint with no record due block a little, as on a bus, and threads read."""

    sequential = False

    def intr_read(self, dev_handle, ep, intf, buff, timeout):
        try:
            return super().intr_read(dev_handle, ep, intf, buff, timeout)
        except usb.core.USBTimeoutError:
            time.sleep(0.0005)
            raise


def _run(path, **kw):
    frames = []
    src = UsbLiveSource(BusLikeReplay(path, host="free", **kw), on_warning=lambda w: None)
    cap = open_live(src, tap=frames.extend)
    try:
        events = list(cap.events())
    finally:
        src.close()
    return events, frames, src


def test_threaded_reader_own_start_up_decodes_like_the_file():
    events, frames, src = _run(SCENE)
    reader = next(iter(src._readers.values()))
    assert reader.detached == [0, 1, 2]  # the kernel's HID driver let go of every interface
    assert len(reader._threads) == 1 + 3  # the control thread and one per interrupt IN endpoint
    setups = [f.setup[:4].hex() for f in frames if f.setup is not None]
    assert setups[:2] == ["a1011003", "a1011103"]  # the configuration read comes first
    live = events_by_device(events)["T20"]
    file_ev = events_by_device(open_capture(SCENE).events())["T20"]
    assert live[0] == file_ev[0]  # the configuration
    live_imu = [e for e in live if '"kind": "imu"' in e]
    file_imu = [e for e in file_ev if '"kind": "imu"' in e]
    assert len(file_imu) > 1000 and live_imu[-len(file_imu):] == file_imu


def test_device_in_raw0_is_switched_to_raw1_when_lh2_light_is_seen():
    """lh2_test_cal: a wired Index controller in an LH2 room, started in raw0 by our start-up; the
    decoder finds LH2 in its raw0 light and the reader sends the raw1 switch.  (Paced at 5x real time,
    so that the stream is still running when the decoder has seen enough light.)"""
    _, frames, _ = _run(shared_capture("lh2_test_cal.pcap.gz"), speed=5.0)
    sets = [f.data.hex() for f in frames if f.setup is not None and f.setup[0] == 0x21]
    assert sets == ["0400000000", "0703000000", "0401000000"]  # the magics (raw0), then raw1
