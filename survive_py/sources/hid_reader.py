"""Reading one lighthouse device through hidapi: the fallback where the kernel's HID driver owns
the interfaces and libusb may not claim them (Windows, macOS, Linux without detaching).

hidapi opens each HID interface of the device as its own path; feature reports go through
interface 0.  Its frames carry no setup packet: a feature report read is a CONTROL ``RawFrame``
with direction IN and ``setup=None``, one sent is direction OUT, which the decoder takes as the same
exchanges a capture's control transfers are.  Interrupt reports are tagged with the endpoint of the
interface (the device class's endpoints in ascending order, one per interface, as libsurvive's
endpoint table lists them).  hidapi reports no URB status: a read that fails with an OS error ends
the stream as a device gone (-19).
"""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable
from typing import Any

from decoder.devices import DeviceClass
from decoder.frames import Direction, RawFrame, TransferType
from survive_py.sources import startup
from survive_py.sources.usb_errors import DeviceGoneWarning, LiveDeviceWarning

READ_TIMEOUT_MS = 100


def open_hid_interfaces(vid: int, pid: int, serial: str = "") -> dict[int, Any]:
    """hidapi handles of the device's interfaces, by interface number (``OSError`` when one of
    them cannot be opened)."""
    import hid  # type: ignore[import-not-found]

    out: dict[int, Any] = {}
    for info in hid.enumerate(vid, pid):
        if serial and str(info.get("serial_number") or "") != serial:
            continue
        num = max(int(info.get("interface_number", 0)), 0)
        if num in out:
            continue
        h = hid.device()
        h.open_path(info["path"])
        out[num] = h
    return out


class _HidChannel(startup.FeatureChannel):
    def __init__(self, reader: HidDeviceReader) -> None:
        self.r = reader

    def get(self, report_id: int, length: int = startup.GET_LENGTH) -> bytes:
        try:
            data = bytes(self.r.feature.get_feature_report(report_id, length + 1))
        except (OSError, ValueError) as exc:
            raise startup.FeatureReportError(f"get feature report {report_id:#04x}: {exc}") from None
        if not data:
            raise startup.FeatureReportError(f"get feature report {report_id:#04x}: no reply")
        self.r.emit_control(Direction.IN, data)
        return data

    def set(self, data: bytes) -> None:
        try:
            n = self.r.feature.send_feature_report(bytes(data))
        except (OSError, ValueError) as exc:
            raise startup.FeatureReportError(f"send feature report {data[:2].hex()}: {exc}") from None
        if n is not None and n < 0:
            raise startup.FeatureReportError(f"send feature report {data[:2].hex()}: refused")
        self.r.emit_control(Direction.OUT, bytes(data))


class HidDeviceReader:
    """The hidapi counterpart of ``usb_reader.UsbDeviceReader`` (same ``start``/``stop``/
    ``close``/``finished``/``gone_status``/``request_light_mode``).  ``interfaces`` maps interface
    numbers to objects with hidapi's ``read(n, timeout_ms)``, ``get_feature_report`` and
    ``send_feature_report``."""

    def __init__(self, interfaces: dict[int, Any], key: str, cls: DeviceClass, emit: Callable[[RawFrame], None],
                 vid: int, pid: int, *, clock: Callable[[], float] | None = None,
                 on_warning: Callable[[Warning], None] | None = None) -> None:
        if not interfaces:
            raise ValueError("no HID interfaces")
        self.interfaces: dict[int, Any] = dict(sorted(interfaces.items()))
        self.feature: Any = self.interfaces.get(0) or next(iter(self.interfaces.values()))
        self.key, self.cls, self.emit, self.vid, self.pid = key, cls, emit, vid, pid
        self.bus_address: tuple[int | None, int | None] = (None, None)  # set by the source that found it
        eps = sorted(cls.endpoints)
        self.endpoint_of = {num: (eps[i] if i < len(eps) else num + 1) for i, num in enumerate(self.interfaces)}
        self._clock = clock or time.time
        self.on_warning = on_warning or (lambda w: warnings.warn(w, stacklevel=2))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._modes: list[bool] = []
        self.startup: startup.StartupResult | None = None
        self.gone_status: int | None = None
        self.finished = False

    def _emit(self, f: RawFrame) -> None:
        with self._lock:
            self.emit(f)

    def emit_control(self, direction: Direction, data: bytes) -> None:
        self._emit(RawFrame(self.key, 0, direction, TransferType.CONTROL, self._clock(), data, None, -1, self.vid,
                            self.pid))

    def start(self) -> None:
        t = threading.Thread(target=self.run, name=f"hid-{self.key}", daemon=True)
        self._threads.append(t)
        t.start()

    def run(self) -> None:
        try:
            self.startup = startup.run_startup(
                _HidChannel(self), self.cls,
                on_problem=lambda p: self.on_warning(LiveDeviceWarning(self.key, f"start-up: {p}")))
            for num, h in self.interfaces.items():
                t = threading.Thread(target=self._loop, args=(num, h), name=f"hid-{self.key}-{num}", daemon=True)
                self._threads.append(t)
                t.start()
            while not self._stop.wait(0.02):
                while self._modes:
                    raw1 = self._modes.pop(0)
                    try:
                        _HidChannel(self).set(startup.light_mode_report(self.cls, raw1))
                    except startup.FeatureReportError as exc:
                        self.on_warning(LiveDeviceWarning(self.key, f"light mode switch refused: {exc}"))
        finally:
            self.finished = True

    def _loop(self, num: int, h) -> None:
        ep = self.endpoint_of[num]
        while not self._stop.is_set():
            try:
                data = h.read(64, READ_TIMEOUT_MS)
            except (OSError, ValueError) as exc:
                self._gone(ep, str(exc))
                return
            if data:
                self._emit(RawFrame(self.key, ep, Direction.IN, TransferType.INTERRUPT, self._clock(), bytes(data),
                                    None, -1, self.vid, self.pid))

    def _gone(self, ep: int, detail: str) -> None:
        with self._lock:
            if self.gone_status is not None:
                return
            self.gone_status = -19
        self._stop.set()
        self._emit(RawFrame(self.key, ep, Direction.IN, TransferType.INTERRUPT, self._clock(), b"", None, -1, self.vid,
                            self.pid, -19))
        self.on_warning(DeviceGoneWarning(self.key, -19, detail))

    def request_light_mode(self, raw1: bool) -> None:
        self._modes.append(raw1)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self.stop()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        for h in self.interfaces.values():
            try:
                h.close()
            except (OSError, AttributeError):
                pass
