"""Reading one lighthouse USB device through pyusb (libusb): its interrupt IN endpoints, its start-up
and light-mode switches as feature reports on endpoint 0, and its going away.

``UsbDeviceReader(device, key, cls, emit)`` opens the device, finds one interrupt IN endpoint per
HID interface, detaches the kernel's HID driver where it holds an interface (Linux), claims the
interfaces and runs ``survive_py.sources.startup.run_startup`` over endpoint 0 (GET_REPORT /
SET_REPORT), then reads the endpoints until it is stopped or the device goes away.  Every transfer
that completes is handed to ``emit`` as a ``RawFrame`` (interrupt data, and the control exchanges
with their setup packet), so the decoder sees what it sees in a usbmon capture.  A transfer that
fails because the device left (ENODEV and the like) ends the stream with one frame whose ``status``
is that -errno (the decoder's ``disconnect`` event) and a ``DeviceGoneWarning``.

Against real hardware one thread reads each endpoint (a device does not wait for a host that polls
another endpoint).  A backend that says ``sequential`` (the capture replay,
``usb_replay_backend``) is read by one thread in its timeline's order; with ``host="script"`` the
reader repeats the capture's own requests where the capture made them (``next_step``), otherwise it
runs its own start-up.

Light mode: ``request_light_mode(raw1)`` queues the switch (report 0x04 wired, ``ff 87 06 ...`` RF);
the live pipeline asks for raw1 when the decoder finds LH2 light on a device in raw0, as libsurvive
does.  An RF dongle without a configuration (its paired device is off) is asked again every
``config_retry_s`` while its interrupt stream is read; so a device turned on later is decoded.
"""

from __future__ import annotations

import queue
import threading
import time
import warnings
from collections.abc import Callable

import usb.core
import usb.util

from decoder.devices import DeviceClass
from decoder.frames import Direction, RawFrame, TransferType
from survive_py.sources import startup
from survive_py.sources.usb_errors import (
    DeviceGoneWarning,
    LiveDeviceWarning,
    gone_status,
    is_timeout,
)

READ_TIMEOUT_MS = 100
CONTROL_TIMEOUT_MS = 1000
SEQUENTIAL_TIMEOUT_MS = 0


def backend_handle(dev: usb.core.Device):
    """The backend's handle of an opened pyusb device (for the replay backend's hooks)."""
    dev._ctx.managed_open()
    return dev._ctx.handle


class _UsbChannel(startup.FeatureChannel):
    def __init__(self, reader: UsbDeviceReader) -> None:
        self.r = reader

    def _fail(self, exc: usb.core.USBError, what: str):
        st = gone_status(exc)
        if st is not None:
            return startup.DeviceGoneError(f"{what}: {exc}", st)
        return startup.FeatureReportError(f"{what}: {exc}")

    def get(self, report_id: int, length: int = startup.GET_LENGTH) -> bytes:
        setup = startup.feature_setup(True, report_id, length)
        return self.r.control(setup, b"")

    def set(self, data: bytes) -> None:
        setup = startup.feature_setup(False, data[0], len(data))
        self.r.control(setup, data)


class UsbDeviceReader:
    """See the module docstring.  ``key`` names the device in its frames (``bus:address``)."""

    def __init__(self, device: usb.core.Device, key: str, cls: DeviceClass, emit: Callable[[RawFrame], None], *,
                 clock: Callable[[], float] | None = None, config_retry_s: float = 2.0,
                 on_warning: Callable[[Warning], None] | None = None) -> None:
        self.dev = device
        self.key = key
        self.cls = cls
        self.emit = emit
        self.vid, self.pid = int(device.idVendor), int(device.idProduct)
        self.bus_address = (device.bus, device.address)
        self.config_retry_s = config_retry_s
        self.on_warning = on_warning or (lambda w: warnings.warn(w, stacklevel=2))
        be = device.backend
        self.sequential = bool(getattr(be, "sequential", False))
        self.script = self.sequential and getattr(be, "host", "") == "script"
        self._be = be
        self._handle = None
        self._clock = clock or time.time
        self.endpoints: list[tuple[int, int]] = []  # (interface number, endpoint address)
        self.detached: list[int] = []
        self.startup: startup.StartupResult | None = None
        self.gone_status: int | None = None
        self.finished = False  # the stream ended (device gone, replay played out, stopped)
        self._stop = threading.Event()
        self._mode_requests: queue.SimpleQueue[bool] = queue.SimpleQueue()
        self._emit_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self.frames = 0

    # -- set-up ---------------------------------------------------------------------------------
    def open(self) -> None:
        """Find the interrupt IN endpoints, detach the kernel driver, claim the interfaces."""
        dev = self.dev
        self._handle = backend_handle(dev)
        if self.sequential and hasattr(self._be, "time_of"):
            h = self._handle
            self._clock = lambda: self._be.time_of(h)
        cfg = dev.get_active_configuration()
        for intf in cfg:
            for ep in intf:
                if (usb.util.endpoint_direction(ep.bEndpointAddress) == usb.util.ENDPOINT_IN
                        and usb.util.endpoint_type(ep.bmAttributes) == usb.util.ENDPOINT_TYPE_INTR):
                    self.endpoints.append((intf.bInterfaceNumber, ep.bEndpointAddress))
        for num in sorted({i for i, _ in self.endpoints} | {0}):
            try:
                if dev.is_kernel_driver_active(num):
                    dev.detach_kernel_driver(num)
                    self.detached.append(num)
            except NotImplementedError:  # Windows / macOS backends: nothing to detach
                pass
            usb.util.claim_interface(dev, num)

    def close(self) -> None:
        self.stop()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        try:
            usb.util.dispose_resources(self.dev)
        except usb.core.USBError:
            pass

    def stop(self) -> None:
        self._stop.set()

    def request_light_mode(self, raw1: bool) -> None:
        """Queue a switch of the light mode (raw1 = LH2); sent by the reader's control thread."""
        if not self.script:
            self._mode_requests.put(raw1)

    # -- frames ---------------------------------------------------------------------------------
    def _emit(self, f: RawFrame) -> None:
        with self._emit_lock:
            self.frames += 1
            self.emit(f)

    def control(self, setup: bytes, out: bytes) -> bytes:
        """One control transfer of ``setup`` (8 bytes) on endpoint 0; its frame is emitted.  A GET
        returns the reply, a SET ``out`` and returns b"".  Raises ``FeatureReportError`` /
        ``DeviceGoneError``."""
        rt, req, wvalue, windex, wlength = (setup[0], setup[1], setup[2] | setup[3] << 8, setup[4] | setup[5] << 8,
                                            setup[6] | setup[7] << 8)
        is_in = bool(rt & 0x80)
        try:
            res = self.dev.ctrl_transfer(rt, req, wvalue, windex, wlength if is_in else out, CONTROL_TIMEOUT_MS)
        except usb.core.USBError as exc:
            st = gone_status(exc)
            if st is not None:
                raise startup.DeviceGoneError(f"control {setup.hex()}: {exc}", st) from None
            raise startup.FeatureReportError(f"control {setup.hex()}: {exc}") from None
        data = bytes(res) if is_in else bytes(out)
        self._emit(RawFrame(self.key, 0, Direction.IN if is_in else Direction.OUT, TransferType.CONTROL,
                            self._clock(), data, bytes(setup), -1, self.vid, self.pid))
        return data if is_in else b""

    def _gone(self, ep: int, status: int, detail: str) -> None:
        if self.gone_status is not None:
            return
        self.gone_status = status
        self._stop.set()
        self._emit(RawFrame(self.key, ep & 0x7F, Direction.IN, TransferType.INTERRUPT, self._clock(), b"", None, -1,
                            self.vid, self.pid, status))
        self.on_warning(DeviceGoneWarning(self.key, status, detail))

    def _read(self, intf: int, ep: int, timeout_ms: int) -> bool:
        """One interrupt read; True when a frame came.  Device-gone errors end the stream."""
        try:
            data = self.dev.read(ep, 64, timeout_ms)
        except usb.core.USBError as exc:
            if is_timeout(exc):
                return False
            st = gone_status(exc)
            if st is None:
                self.on_warning(LiveDeviceWarning(self.key, f"endpoint {ep:#04x}: {exc}"))
                return False
            self._gone(ep, st, str(exc))
            return False
        self._emit(RawFrame(self.key, ep & 0x7F, Direction.IN, TransferType.INTERRUPT, self._clock(), bytes(data),
                            None, -1, self.vid, self.pid))
        return True

    # -- running --------------------------------------------------------------------------------
    def start(self) -> None:
        """Run the reader in threads (``finished`` once its stream has ended)."""
        t = threading.Thread(target=self.run, name=f"usb-{self.key}", daemon=True)
        self._threads.append(t)
        t.start()

    def run(self) -> None:
        try:
            if self.script:
                self._run_script()
            else:
                self._run_host()
        except startup.DeviceGoneError as exc:
            self._gone(0, exc.status, str(exc))
        finally:
            self.finished = True

    def _startup(self) -> None:
        self.startup = startup.run_startup(
            _UsbChannel(self), self.cls,
            on_problem=lambda p: self.on_warning(LiveDeviceWarning(self.key, f"start-up: {p}")))

    def _run_host(self) -> None:
        self._startup()
        if self.sequential:
            self._run_sequential()
            return
        for intf, ep in self.endpoints:
            t = threading.Thread(target=self._endpoint_loop, args=(intf, ep), name=f"usb-{self.key}-{ep:#04x}",
                                 daemon=True)
            self._threads.append(t)
            t.start()
        next_config = time.monotonic() + self.config_retry_s
        played_out = getattr(self._be, "next_step", None)  # a replay: its device can run out of data
        while not self._stop.is_set():
            if played_out is not None and played_out(self._handle) is None:
                self._stop.set()
                break
            self._send_mode_requests()
            if (self.cls.needs_config and self.startup is not None and not self.startup.have_config
                    and time.monotonic() >= next_config):
                self._retry_config()
                next_config = time.monotonic() + self.config_retry_s
            self._stop.wait(0.02)

    def _retry_config(self) -> None:
        try:
            n = startup.read_config(_UsbChannel(self))
            if self.startup is not None:
                self.startup.have_config = n > 0
                self.startup.config_bytes = n
        except startup.FeatureReportError:
            pass

    def _send_mode_requests(self) -> None:
        while True:
            try:
                raw1 = self._mode_requests.get_nowait()
            except queue.Empty:
                return
            try:
                _UsbChannel(self).set(startup.light_mode_report(self.cls, raw1))
            except startup.FeatureReportError as exc:
                self.on_warning(LiveDeviceWarning(self.key, f"light mode switch refused: {exc}"))

    def _endpoint_loop(self, intf: int, ep: int) -> None:
        while not self._stop.is_set():
            self._read(intf, ep, READ_TIMEOUT_MS)

    def _run_sequential(self) -> None:
        """One thread, the backend's timeline order (a free host: its own start-up already ran)."""
        by_num = {ep & 0x7F: (i, ep) for i, ep in self.endpoints}
        while not self._stop.is_set():
            self._send_mode_requests()
            step = self._be.next_step(self._handle)
            if step is None:
                return
            if step[0] in ("interrupt", "error"):
                found = by_num.get(step[1])
                if found is None:
                    raise startup.DeviceGoneError(f"the capture has data on endpoint {step[1]}, which has no "
                                                  "interface", -19)
                self._read(found[0], found[1], SEQUENTIAL_TIMEOUT_MS)

    def _run_script(self) -> None:
        """Repeat the capture's requests where it made them (``host="script"`` replay)."""
        by_num = {ep & 0x7F: (i, ep) for i, ep in self.endpoints}
        while not self._stop.is_set():
            step = self._be.next_step(self._handle)
            if step is None:
                return
            if step[0] == "control":
                setup, data = step[1], step[2]
                try:
                    self.control(setup, b"" if setup[0] & 0x80 else data)
                except startup.FeatureReportError as exc:  # pragma: no cover - the script is the capture's
                    self.on_warning(LiveDeviceWarning(self.key, f"replayed request refused: {exc}"))
                continue
            found = by_num.get(step[1])
            if found is None:
                raise startup.DeviceGoneError(f"the capture has data on endpoint {step[1]}, which has no interface",
                                              -19)
            self._read(found[0], found[1], SEQUENTIAL_TIMEOUT_MS)
