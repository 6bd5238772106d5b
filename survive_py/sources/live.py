"""The interface live USB/HID readers implement, so that a device on the desk and a capture on disk
go through the very same decoder.

A live source yields ``decoder.frames.RawFrame`` values exactly as ``UsbmonCapture`` does:
interrupt IN reports as they arrive, and the feature-report exchanges it performs (the
configuration read 0x10/0x11, IMU range 0x01, version 0x05, mode switches 0x04 / ``ff 87``) as
CONTROL frames with their setup packet, so that ``decoder.router.FrameRouter`` sees the same
traffic it sees in a usbmon capture.  A device that goes away mid-stream ends with a frame whose
``status`` is negative (``-errno``, e.g. -19 ENODEV), which the decoder turns into a
``Disconnect`` event.

``UsbLiveSource`` is the one for devices on the bus: a pyusb reader per device
(``usb_reader.UsbDeviceReader``; hidapi's ``hid_reader.HidDeviceReader`` where libusb cannot claim
the device), found again every ``hotplug_poll_s`` so devices plugged in later are read, and devices
that went away are read again when they come back (under the same key, told by their serial).
``open_live_source(usb_replay=CAPTURE)`` gives one over the capture-replaying pyusb backend
(``usb_replay_backend.ReplayBackend``): the same readers, the same frames, no hardware.

The decoded form (events, the tracker's input) is ``survive_py.pipeline.open_live`` /
``survive_py.pipeline.live_events``.
"""

from __future__ import annotations

import abc
import queue
import threading
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Self

from decoder.frames import RawFrame
from survive_py.sources.usb_errors import LiveDeviceWarning


@dataclass(frozen=True)
class LiveDevice:
    """A lighthouse device found on the bus."""

    vid: int
    pid: int
    bus: int
    address: int
    serial: str = ""
    codename: str = ""  # libsurvive's codename prefix for the VID:PID (HMD, WM, T2, ...)
    reached: str = ""  # "libusb" or "hidapi"

    @property
    def key(self) -> str:
        """The frame ``device`` key, as usbmon captures name devices."""
        return f"{self.bus}:{self.address}"


class LiveSource(abc.ABC):
    """A source of raw frames from devices attached now.  Use as an iterator; ``close()`` stops."""

    @abc.abstractmethod
    def devices(self) -> list[LiveDevice]:
        """The devices this source reads."""

    @abc.abstractmethod
    def __iter__(self) -> Iterator[RawFrame]:
        """Frames in arrival order, starting with each device's configuration exchange."""

    def close(self) -> None:  # pragma: no cover - trivial default
        """Release the devices."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class UsbLiveSource(LiveSource):
    """The lighthouse devices on the bus, read through pyusb (module docstring).

    Iterate for frames (``RawFrame``, arrival order; per device in the order the device sent them),
    or take what has arrived with ``poll(timeout_s)``.  The iteration ends after ``close()``, or,
    over a replay backend, once the capture is played out.  ``warnings`` keeps the
    ``LiveDeviceWarning`` values (device gone, back, start-up problems); ``on_warning`` (default:
    ``warnings.warn``) is called with each as it happens."""

    def __init__(self, backend=None, *, hotplug_poll_s: float = 1.0, use_hidapi: bool = True,
                 config_retry_s: float = 2.0, on_warning=None) -> None:
        from survive_py.sources.usb_devices import usb_backend

        if backend is None:
            backend = usb_backend()
        self.backend = backend
        self.replay = hasattr(backend, "finished")
        self.hotplug_poll_s = min(hotplug_poll_s, 0.01) if self.replay else hotplug_poll_s
        self.use_hidapi = use_hidapi
        self.config_retry_s = config_retry_s
        self.on_warning = on_warning
        self.warnings: list[Warning] = []
        self._queue: queue.SimpleQueue[RawFrame] = queue.SimpleQueue()
        self._lock = threading.Lock()
        # key -> reader (UsbDeviceReader or HidDeviceReader) of the device's current plug-in
        self._readers: dict[str, Any] = {}
        self._devices: list[LiveDevice] = []
        self._key_by_serial: dict[tuple[int, int, str], str] = {}
        self._done_keys: set[str] = set()  # replay: played out
        self._gone_keys: set[str] = set()
        self._stop = threading.Event()
        self._monitor: threading.Thread | None = None
        self._scan()  # the devices there now, in enumeration order, before any frame
        self._monitor = threading.Thread(target=self._watch, name="usb-hotplug", daemon=True)
        self._monitor.start()

    # -- devices ------------------------------------------------------------------------------
    def devices(self) -> list[LiveDevice]:
        with self._lock:
            return list(self._devices)

    def _warn(self, w: Warning) -> None:
        self.warnings.append(w)
        if self.on_warning is not None:
            self.on_warning(w)
        else:
            warnings.warn(w, stacklevel=2)

    def _key(self, dev, serial: str) -> str:
        k = (int(dev.idVendor), int(dev.idProduct), serial)
        if serial and k in self._key_by_serial:
            return self._key_by_serial[k]
        key = f"{dev.bus}:{dev.address}"
        if serial:
            self._key_by_serial[k] = key
        return key

    def _scan(self) -> None:
        import usb.core

        from decoder.devices import device_class
        from survive_py.sources.usb_devices import find_usb_devices
        from survive_py.sources.usb_errors import DeviceBackWarning
        from survive_py.sources.usb_reader import UsbDeviceReader

        try:
            found = find_usb_devices(self.backend)
        except usb.core.USBError as exc:
            self._warn(LiveDeviceWarning("usb", f"enumeration failed: {exc}"))
            return
        for dev in found:
            cls = device_class(int(dev.idVendor), int(dev.idProduct))
            if cls is None:
                continue
            with self._lock:  # being read already (told by bus and address, before asking its serial)
                if any(not r.finished and r.bus_address == (dev.bus, dev.address) for r in self._readers.values()):
                    continue
            serial = ""
            if not getattr(self.backend, "sequential", False):
                from survive_py.sources.usb_devices import _string

                serial = _string(dev, dev.iSerialNumber)
            key = self._key(dev, serial)
            with self._lock:
                r = self._readers.get(key)
                if key in self._done_keys or (r is not None and not r.finished):
                    continue
            reader = UsbDeviceReader(dev, key, cls, self._queue.put, config_retry_s=self.config_retry_s,
                                     on_warning=self._warn)
            try:
                reader.open()
            except (usb.core.USBError, NotImplementedError) as exc:
                reader = self._hid_fallback(dev, key, cls, serial, exc)
                if reader is None:
                    continue
            with self._lock:
                if key in self._gone_keys:
                    self._gone_keys.discard(key)
                    self._warn(DeviceBackWarning(key, "device back; reading it again"))
                if all(d.key != key for d in self._devices):
                    self._devices.append(LiveDevice(int(dev.idVendor), int(dev.idProduct), int(dev.bus or 0),
                                                    int(dev.address or 0), serial, cls.prefix,
                                                    "hidapi" if not isinstance(reader, UsbDeviceReader) else "libusb"))
                self._readers[key] = reader
            reader.start()

    def _hid_fallback(self, dev, key, cls, serial, exc):
        """The device through hidapi when libusb cannot claim it (``hid_reader``), else a warning."""
        if self.use_hidapi and not self.replay:
            from survive_py.sources.hid_reader import (
                HidDeviceReader,
                open_hid_interfaces,
            )

            try:
                ifaces = open_hid_interfaces(int(dev.idVendor), int(dev.idProduct), serial)
            except OSError as hid_exc:
                self._warn(LiveDeviceWarning(key, f"cannot open through libusb ({exc}) nor hidapi ({hid_exc}); "
                                                  "see `survive-py udev-rules`"))
                return None
            if ifaces:
                hr = HidDeviceReader(ifaces, key, cls, self._queue.put, int(dev.idVendor), int(dev.idProduct),
                                     on_warning=self._warn)
                hr.bus_address = (dev.bus, dev.address)
                return hr
        self._warn(LiveDeviceWarning(key, f"cannot open through libusb: {exc}; see `survive-py udev-rules`"))
        return None

    def _watch(self) -> None:
        while not self._stop.wait(self.hotplug_poll_s):
            with self._lock:
                for key, r in list(self._readers.items()):
                    if r.finished:
                        if r.gone_status is not None:
                            self._gone_keys.add(key)
                        elif self.replay:
                            self._done_keys.add(key)
            self._scan()

    def request_light_mode(self, key: str, raw1: bool) -> None:
        """Ask device ``key`` to switch its light to raw1 (LH2) or raw0."""
        with self._lock:
            r = self._readers.get(key)
        if r is not None:
            r.request_light_mode(raw1)

    def unplugged(self, key: str) -> bool:
        """Whether ``key``'s last stream ended because the device went away."""
        with self._lock:
            r = self._readers.get(key)
        return r is not None and r.finished and r.gone_status is not None

    # -- frames -------------------------------------------------------------------------------
    def played_out(self) -> bool:
        """A replay whose capture has been served in full and whose readers have stopped."""
        if not self.replay or not self.backend.finished():
            return False
        with self._lock:
            return all(r.finished for r in self._readers.values())

    def poll(self, timeout_s: float = 0.05, max_frames: int = 4096) -> list[RawFrame]:
        """The frames that have arrived (waiting up to ``timeout_s`` for the first)."""
        out: list[RawFrame] = []
        try:
            out.append(self._queue.get(timeout=timeout_s))
        except queue.Empty:
            return out
        get = self._queue.get_nowait
        while len(out) < max_frames:
            try:
                out.append(get())
            except queue.Empty:
                break
        return out

    @property
    def ended(self) -> bool:
        return self._stop.is_set() or self.played_out()

    def __iter__(self) -> Iterator[RawFrame]:
        while True:
            ended = self.ended  # read before polling: nothing arrives after a played-out replay
            frames = self.poll()
            yield from frames
            if not frames and ended:
                return

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            readers = list(self._readers.values())
        for r in readers:
            r.close()
        if self._monitor is not None and self._monitor is not threading.current_thread():
            self._monitor.join(timeout=2.0)


def open_live_source(usb_replay: str | None = None, *, speed: float = 0.0, host: str = "script",
                     **kw) -> UsbLiveSource:
    """Live devices (``usb_replay=None``), or a capture played back through the pyusb replay
    backend (``usb_replay=CAPTURE``; ``speed`` 0 = as fast as it is read, 1 = real time)."""
    backend = None
    if usb_replay is not None:
        from survive_py.sources.usb_replay_backend import ReplayBackend

        backend = ReplayBackend(usb_replay, host=host, speed=speed)
    return UsbLiveSource(backend, **kw)
