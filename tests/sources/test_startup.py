"""The host's start-up sequence over a feature-report channel: the order of the requests per device
kind, the configuration read with its re-read when it falls short, and what a refusal costs."""

from __future__ import annotations

import pytest

from decoder.devices import device_class
from survive_py.sources import startup


class Channel(startup.FeatureChannel):
    def __init__(self, replies: dict[int, list[bytes]]) -> None:
        self.replies = {k: list(v) for k, v in replies.items()}
        self.log: list[tuple[str, str]] = []

    def get(self, report_id, length=startup.GET_LENGTH):
        self.log.append(("get", f"{report_id:02x}"))
        q = self.replies.get(report_id)
        if not q:
            raise startup.FeatureReportError("stall")
        return q.pop(0)

    def set(self, data):
        self.log.append(("set", bytes(data[:2]).hex()))


def _chunks(payload: bytes) -> list[bytes]:
    out = [bytes([0x11, len(payload[i:i + 62])]) + payload[i:i + 62] for i in range(0, len(payload), 62)]
    return out + [b"\x11\x00"]


def test_wired_sequence_and_config_length():
    payload = bytes(range(200))
    ch = Channel({0x10: [bytes([0x10, 0, 200])], 0x11: _chunks(payload), 0x05: [b"\x05" + bytes(60)],
                  0x01: [b"\x01\x03\x02"]})
    res = startup.run_startup(ch, device_class(0x28DE, 0x2300))
    assert res.config_bytes == 200 and res.have_config and res.version and res.imu_scales and not res.problems
    assert ch.log == [("get", "10")] + [("get", "11")] * 5 + [("set", "0400"), ("set", "0703"), ("get", "05"),
                                                               ("get", "01")]


def test_short_config_is_read_again():
    payload = bytes(100)
    ch = Channel({0x10: [bytes([0x10, 0, 150]), bytes([0x10, 0, 100])], 0x11: _chunks(payload) + _chunks(payload)})
    assert startup.read_config(ch) == 100
    assert ch.log.count(("get", "10")) == 2


def test_rf_dongle_without_paired_device_still_gets_its_magics():
    ch = Channel({})
    res = startup.run_startup(ch, device_class(0x28DE, 0x2101))
    assert not res.have_config and len(res.problems) == 3  # configuration, version, IMU range
    assert [x for x in ch.log if x[0] == "set"] == [("set", "ff96"), ("set", "ff87"), ("set", "ff87")]


@pytest.mark.parametrize("pid,raw1,expect", [(0x2300, True, "0401000000"), (0x2300, False, "0400000000"),
                                             (0x2101, True, "ff8706010100020000")])
def test_light_mode_reports(pid, raw1, expect):
    assert startup.light_mode_report(device_class(0x28DE, pid), raw1).hex() == expect
