"""The host's side of a lighthouse device's start-up, as libsurvive's driver runs it
(``../shared/docs/lighthouse-protocol.md`` section 1.2-1.3), over any feature-report channel.

A channel is what the USB (pyusb) and HID (hidapi) readers both offer: ``get(report_id, length)``
returns a feature report's bytes (report id first) and ``set(data)`` sends one (``data[0]`` is the
report id); both raise ``FeatureReportError`` when the device refuses (a STALL, a time-out) and
``DeviceGoneError`` when it is gone.  Every exchange that succeeds is also handed, as a CONTROL
``RawFrame``, to the decoder by the channel itself, so the decoder learns the configuration, the IMU
range and the light mode exactly as it does from a capture.

The sequence (``run_startup``): the configuration read (GET 0x10: its length, big-endian in bytes
1-2; then GET 0x11 until a chunk of length 0; started again once when the bytes fall short of the
announced length), the magics (wired: ``04 00 00 00 00`` raw0 light, ``07 03 00 00 00``; RF:
``ff 96 ...``, ``ff 87 06 01 00 00 02 00 00`` raw0, ``ff 87 03 00 01 00``; the Vive mainboard: the
power-on report), the firmware version (GET 0x05) and the IMU range (GET 0x01).  Only the
configuration is required for decoding (a device without one is retried: an RF dongle whose paired
device is off answers no configuration); version and IMU range are optional.  ``light_mode_report``
gives the report that switches to raw0/raw1 light.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field

from decoder.devices import DeviceClass

REPORT_IMU_SCALES = 0x01
REPORT_CHANGE_MODE = 0x04
REPORT_VERSION = 0x05
REPORT_CONFIG_READMODE = 0x10
REPORT_CONFIG_READ = 0x11
REPORT_RF = 0xFF

# HID class requests on endpoint 0 (bmRequestType, bRequest): GET_REPORT / SET_REPORT
GET_FEATURE = (0xA1, 0x01)
SET_FEATURE = (0x21, 0x09)
FEATURE_REPORT_TYPE = 0x03  # wValue high byte
GET_LENGTH = 64  # wLength of a GET: one interrupt-sized report (libsurvive asks for 64 or 257)

MAGIC_WIRED_RAW0 = bytes([0x04, 0x00, 0x00, 0x00, 0x00])
MAGIC_WIRED_7 = bytes([0x07, 0x03, 0x00, 0x00, 0x00])
MAGIC_RF_96 = bytes.fromhex("ff9610be5b325411cf8375538a086a5358d0b1")
MAGIC_RF_RAW0 = bytes.fromhex("ff8706010000020000")
MAGIC_RF_87_03 = bytes.fromhex("ff8703000100")
MAGIC_MAINBOARD_POWER_ON = bytes([0x04, 0x78, 0x29, 0x38, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x02, 0x00, 0x01]
                                 ).ljust(64, b"\x00")
CONFIG_MAX_CHUNKS = 4096  # a configuration is a few kB in <= 62-byte chunks; more is a device fault


class FeatureReportError(Exception):
    """The device refused a feature report (STALL, time-out, short reply)."""


class DeviceGoneError(Exception):
    """The device went away (ENODEV and the like) during an exchange."""

    def __init__(self, message: str, status: int = -19) -> None:
        super().__init__(message)
        self.status = status  # -errno, as a usbmon URB status


def feature_setup(get: bool, report_id: int, length: int, interface: int = 0) -> bytes:
    """The 8-byte setup packet of a HID GET_REPORT / SET_REPORT for feature report ``report_id``."""
    rt, req = GET_FEATURE if get else SET_FEATURE
    return struct.pack("<BBHHH", rt, req, FEATURE_REPORT_TYPE << 8 | report_id, interface, length)


def light_mode_report(cls: DeviceClass, raw1: bool) -> bytes:
    """The SET report that switches the device's light to raw1 (LH2) or raw0 (LH1)."""
    if cls.is_rf:
        return bytes([0xFF, 0x87, 0x06, 0x01, 1 if raw1 else 0, 0x00, 0x02, 0x00, 0x00])
    return bytes([REPORT_CHANGE_MODE, 1 if raw1 else 0, 0x00, 0x00, 0x00])


def magics(cls: DeviceClass) -> list[bytes]:
    """The SET reports of the start-up, in order."""
    if cls.is_rf:
        return [MAGIC_RF_96, MAGIC_RF_RAW0, MAGIC_RF_87_03]
    if cls.prefix == "HMD_MB":
        return [MAGIC_MAINBOARD_POWER_ON]
    return [MAGIC_WIRED_RAW0, MAGIC_WIRED_7]


class FeatureChannel:
    """What a reader offers the start-up (see the module docstring)."""

    def get(self, report_id: int, length: int = GET_LENGTH) -> bytes:  # pragma: no cover - interface
        raise NotImplementedError

    def set(self, data: bytes) -> None:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass
class StartupResult:
    config_bytes: int = 0  # compressed configuration bytes read (0: none)
    have_config: bool = False
    version: bool = False
    imu_scales: bool = False
    problems: list[str] = field(default_factory=list)


def read_config(ch: FeatureChannel, attempts: int = 2) -> int:
    """Read the device's compressed configuration (0x10, then 0x11 chunks); the number of bytes read.
    Raises ``FeatureReportError`` when the device gives none."""
    for attempt in range(attempts):
        head = ch.get(REPORT_CONFIG_READMODE)
        if len(head) < 3 or head[0] != REPORT_CONFIG_READMODE:
            raise FeatureReportError(f"configuration header: {head[:4].hex()} is no 0x10 report")
        expected = head[1] << 8 | head[2]
        got = 0
        for _ in range(CONFIG_MAX_CHUNKS):
            chunk = ch.get(REPORT_CONFIG_READ)
            if len(chunk) < 2 or chunk[0] != REPORT_CONFIG_READ:
                raise FeatureReportError(f"configuration chunk: {chunk[:4].hex()} is no 0x11 report")
            n = chunk[1]
            if n == 0:
                break
            got += min(n, len(chunk) - 2)
        else:
            raise FeatureReportError(f"configuration longer than {CONFIG_MAX_CHUNKS} chunks")
        if got >= expected or attempt == attempts - 1:
            return got
    return got  # pragma: no cover - the loop always returns


def run_startup(ch: FeatureChannel, cls: DeviceClass, *, config: bool = True,
                on_problem: Callable[[str], None] | None = None) -> StartupResult:
    """The start-up sequence (module docstring).  ``DeviceGoneError`` propagates; everything else
    is a problem noted in the result (and passed to ``on_problem``)."""
    res = StartupResult()

    def problem(text: str) -> None:
        res.problems.append(text)
        if on_problem is not None:
            on_problem(text)

    if config and cls.needs_config:
        try:
            res.config_bytes = read_config(ch)
            res.have_config = res.config_bytes > 0
        except FeatureReportError as exc:
            problem(f"no configuration ({exc})")
    for m in magics(cls):
        try:
            ch.set(m)
        except FeatureReportError as exc:
            problem(f"magic {m[:2].hex()} not acknowledged ({exc})")
    if cls.prefix != "HMD_MB":
        for rid, attr in ((REPORT_VERSION, "version"), (REPORT_IMU_SCALES, "imu_scales")):
            try:
                ch.get(rid)
                setattr(res, attr, True)
            except FeatureReportError as exc:
                problem(f"report {rid:#04x} not read ({exc})")
    return res
