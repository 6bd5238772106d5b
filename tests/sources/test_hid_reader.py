"""The hidapi reader over a stand-in for hidapi that serves a capture's feature-report replies and
interrupt reports: its frames carry no setup packets, and the decoder still learns the
configuration from them and decodes the IMU stream as the file decode does."""

from __future__ import annotations

import collections
import threading

from decoder.devices import device_class
from decoder.frames import TransferType
from survive_py.pipeline import open_capture, open_live
from survive_py.sources.hid_reader import HidDeviceReader
from survive_py.sources.live import LiveDevice
from survive_py.sources.pcap import UsbmonCapture
from tests.conftest import shared_capture
from tests.sources.live_helpers import events_by_device


class FakeHid:
    """hidapi's device API over recorded data; a read times out (returns nothing) while other
    interfaces still have data and fails (device gone) once all of them are used up."""

    def __init__(self, replies: dict[int, list[bytes]], reports: list[bytes], group: list) -> None:
        self.replies = replies
        self.reports = collections.deque(reports)
        self.sent: list[bytes] = []
        self.group = group
        group.append(self)

    def get_feature_report(self, report_id: int, length: int) -> list[int]:
        q = self.replies.get(report_id)
        if not q:
            raise OSError(f"no reply to {report_id:#x}")
        return list(q.pop(0))

    def send_feature_report(self, data: bytes) -> int:
        self.sent.append(bytes(data))
        return len(data)

    def read(self, n: int, timeout_ms: int) -> list[int]:
        if not self.reports:
            if any(f.reports for f in self.group):
                return []
            raise OSError("read error (device disconnected)")
        return list(self.reports.popleft())

    def close(self) -> None:
        pass


class _ListSource:
    def __init__(self, dev: LiveDevice, frames: list, done: threading.Event) -> None:
        self._dev, self._frames, self._done = dev, frames, done

    def devices(self):
        return [self._dev]

    @property
    def ended(self):
        return self._done.is_set()

    def poll(self, timeout_s=0.05, max_frames=4096):
        if not self._done.wait(timeout_s):
            return []
        out, self._frames[:] = list(self._frames), []
        return out


def test_hid_frames_without_setup_packets_decode_like_the_file():
    path = shared_capture("lh2_test_cal.pcap.gz")
    frames = list(UsbmonCapture(path))
    replies: dict[int, list[bytes]] = collections.defaultdict(list)
    by_ep: dict[int, list[bytes]] = collections.defaultdict(list)
    for f in frames:
        if f.setup is not None and f.setup[0] == 0xA1:
            replies[f.setup[2]].append(f.data)
        elif f.setup is None and f.status == 0:
            by_ep[f.endpoint].append(f.data)
    cls = device_class(0x28DE, 0x2300)
    group: list = []
    ifaces = {0: FakeHid(replies, by_ep[1], group), 1: FakeHid({}, by_ep[3], group), 2: FakeHid({}, by_ep[4], group)}
    got: list = []
    done = threading.Event()
    reader = HidDeviceReader(ifaces, "1:8", cls, got.append, 0x28DE, 0x2300, on_warning=lambda w: None)
    assert reader.endpoint_of == {0: 1, 1: 3, 2: 4}
    reader.start()
    reader._threads[0].join(timeout=60)
    done.set()
    assert reader.gone_status == -19  # the stand-in ran dry: the device is gone
    controls = [f for f in got if f.transfer == TransferType.CONTROL]
    assert controls and all(f.setup is None for f in controls)
    assert ifaces[0].sent[:2] == [bytes.fromhex("0400000000"), bytes.fromhex("0703000000")]  # the wired magics
    cap = open_live(_ListSource(LiveDevice(0x28DE, 0x2300, 1, 8, "", "T2", "hidapi"), got, done))
    live = events_by_device(cap.events(["config", "imu", "disconnect"]))
    file_ev = events_by_device(open_capture(path).events(["config", "imu"]))
    assert live["T20"][0] == file_ev["T20"][0]  # the configuration, learnt without a setup packet
    live_imu = [e for e in live["T20"] if '"kind": "imu"' in e]
    file_imu = [e for e in file_ev["T20"] if '"kind": "imu"' in e]
    # the file decode drops the IMU reports that came while its host was still reading the
    # configuration; this host read it first, so it has those too: the file's IMU is its tail
    assert len(live_imu) >= len(file_imu) > 1000
    assert live_imu[-len(file_imu):] == file_imu
    assert sum('"kind": "disconnect"' in e for e in live["T20"]) == 1
