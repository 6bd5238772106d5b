"""A pyusb backend (``usb.backend.IBackend``) that plays a usbmon capture back as the USB devices it
recorded, so the whole live path (enumeration, descriptors, kernel-driver detach, interface
claims, the start-up's feature reports, interrupt reads, unplug and re-plug) runs without hardware:
``survive-py decode --live --usb-replay CAPTURE``.

What it serves, per device of the capture's ``.usbdevs`` (in that order, so the decoder names them
as it names the capture's devices):

* descriptors: a device descriptor with the recorded VID:PID, bus and address; one configuration
  with one HID interface per interrupt IN endpoint (those of ``decoder.devices`` for its class,
  plus any other the capture shows data on), 64-byte interrupt IN endpoints; string indices 1-3
  (manufacturer, product, serial) when the capture recorded those string descriptors.  Every HID
  interface starts bound to the kernel's HID driver: claiming it before
  ``detach_kernel_driver`` fails with EBUSY, as on Linux.
* the device's timeline: its control transfers (setup, reply), interrupt IN completions and failed
  transfers in capture order.

Two ways to be driven (``host=``):

* ``"script"`` (the default): the host repeats the capture's own requests.  ``next_step(handle)``
  says what the capture did next on that device (``("control", setup, data)``,
  ``("interrupt", endpoint)``, ``("error", endpoint, status)`` or None at its end); a control
  transfer must be the one at the head of the timeline and an interrupt read returns the head
  record when it is that endpoint's (else it times out at once).  Driven so, the live path sees the
  capture's frames in the capture's order per device, so it decodes to the capture's events.
* ``"free"``: the host runs its own start-up; a GET is answered with the next recorded reply to the
  same request (bmRequestType, bRequest, wValue, wIndex), a SET is acknowledged, an unrecorded GET
  STALLs (EPIPE), and interrupt reads play the recorded interrupt data in order.

A failed interrupt transfer in the capture (status -19, -108, -71) raises ENODEV (or that errno) on
the read, and the device leaves the bus; it comes back (re-plug) on the next enumeration when the
capture holds more of it.  Tests also unplug and re-plug by hand (``unplug`` / ``replug``, or
``schedule_unplug`` at a given record).  With
``speed > 0`` records are served no sooner than their capture time divided by ``speed`` (1 = real
time); 0 serves them at once.  ``time_of(handle)`` is the capture time of the device's last served
record (host seconds), which the live readers take as the frames' host time.
"""

from __future__ import annotations

import errno
import os
import struct
import threading
import time
import warnings
from dataclasses import dataclass, field

import usb.backend
import usb.core
import usb.util

from decoder.devices import DeviceClass, device_class, device_class_for_codename
from decoder.frames import Direction, TransferType
from survive_py.sources.errors import CaptureError, CaptureWarning
from survive_py.sources.pcap import UsbmonCapture

CTL, INT, ERR = 0, 1, 2
_GET_DESCRIPTOR = 6
_STRING = 3
_STRING_INDICES = {1: "iManufacturer", 2: "iProduct", 3: "iSerialNumber"}


@dataclass
class _Record:
    kind: int
    endpoint: int
    data: bytes
    setup: bytes | None
    time_s: float
    status: int = 0


class _Desc:
    """A descriptor: plain attributes, as pyusb reads them."""

    def __init__(self, **kw) -> None:
        self.__dict__.update(kw)


@dataclass
class ReplayDevice:
    key: str  # "bus:address"
    vid: int
    pid: int
    bus: int
    address: int
    cls: DeviceClass | None
    records: list[_Record]
    endpoints: list[int]  # interrupt IN endpoint numbers, one interface each
    strings: dict[int, bytes] = field(default_factory=dict)  # index -> recorded string descriptor
    head: int = 0
    present: bool = True
    kernel_driver: dict[int, bool] = field(default_factory=dict)
    free_pos: dict[bytes, int] = field(default_factory=dict)  # "free" host: next reply per request
    last_time_s: float = 0.0
    unplug_at: int | None = None  # pulled out when the timeline reaches this record (schedule_unplug)
    generation: int = 0  # bumped on each unplug: handles of an earlier plug-in are dead

    @property
    def exhausted(self) -> bool:
        return self.head >= len(self.records)


class _Handle:
    def __init__(self, dev: ReplayDevice) -> None:
        self.dev = dev
        self.generation = dev.generation
        self.claimed: set[int] = set()  # claims belong to the handle, as in libusb


def _gone(status: int = -19) -> usb.core.USBError:
    code = -status if status < 0 else errno.ENODEV
    return usb.core.USBError(f"{os.strerror(code)} (replayed device gone)", -4, code)


def _timeout() -> usb.core.USBTimeoutError:
    return usb.core.USBTimeoutError("Operation timed out (replay: no such record now)", -7, errno.ETIMEDOUT)


def _stall(what: str) -> usb.core.USBError:
    return usb.core.USBError(f"Pipe error: the capture holds no reply to {what}", -9, errno.EPIPE)


class ReplayBackend(usb.backend.IBackend):
    """See the module docstring.  ``fault`` holds the capture's truncation error, if any (everything
    before it is served)."""

    sequential = True  # readers poll one device's endpoints in one thread (the timeline's order)

    def __init__(self, capture: str | os.PathLike[str], *, host: str = "script", speed: float = 0.0) -> None:
        if host not in ("script", "free"):
            raise ValueError(f"host must be 'script' or 'free', not {host!r}")
        self.path = os.fspath(capture)
        self.host = host
        self.speed = float(speed)
        self.fault: CaptureError | None = None
        self._lock = threading.RLock()
        self._wall0: float | None = None
        self._t0: float | None = None
        self.devices: list[ReplayDevice] = self._load()

    # -- loading ---------------------------------------------------------------------------------
    def _load(self) -> list[ReplayDevice]:
        cap = UsbmonCapture(self.path)
        per: dict[str, list[_Record]] = {e: [] for e in (f"{d.bus}:{d.address}" for d in cap.devices)}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CaptureWarning)
            try:
                for f in cap:
                    recs = per.get(f.device)
                    if recs is None:
                        continue
                    if self._t0 is None:
                        self._t0 = f.host_time_s
                    if f.transfer == TransferType.CONTROL:
                        recs.append(_Record(CTL, 0, f.data, f.setup, f.host_time_s))
                    elif f.status < 0:
                        recs.append(_Record(ERR, f.endpoint, b"", None, f.host_time_s, f.status))
                    elif f.direction == Direction.IN:
                        recs.append(_Record(INT, f.endpoint, f.data, None, f.host_time_s))
            except CaptureError as exc:
                self.fault = exc
        out = []
        for d in cap.devices:
            key = f"{d.bus}:{d.address}"
            cls = device_class(d.vid, d.pid) or device_class_for_codename(d.codename)
            recs = per[key]
            eps = set(cls.endpoints) if cls is not None else set()
            eps |= {r.endpoint for r in recs if r.kind != CTL}
            strings: dict[int, bytes] = {}
            for r in recs:
                s = r.setup
                if r.kind == CTL and s is not None and s[0] == 0x80 and s[1] == _GET_DESCRIPTOR and s[3] == _STRING:
                    strings.setdefault(s[2], r.data)
            dev = ReplayDevice(key, d.vid, d.pid, d.bus, d.address, cls, recs, sorted(eps), strings)
            dev.kernel_driver = {i: True for i in range(len(dev.endpoints))}
            out.append(dev)
        return out

    # -- test and pacing hooks (not part of IBackend) -------------------------------------------
    def device(self, key: str) -> ReplayDevice:
        for d in self.devices:
            if d.key == key:
                return d
        raise KeyError(f"no device {key} in {self.path} (has {', '.join(d.key for d in self.devices)})")

    def unplug(self, key: str) -> None:
        """Pull the device out: its reads fail with ENODEV, it leaves the enumeration."""
        with self._lock:
            d = self.device(key)
            d.present = False
            d.generation += 1

    def schedule_unplug(self, key: str, at_record: int) -> None:
        """Pull the device out when its timeline reaches record ``at_record`` (a fixed point of the
        stream, whatever the threads' timing)."""
        with self._lock:
            self.device(key).unplug_at = at_record

    def replug(self, key: str) -> None:
        """Plug it back in (bound to the kernel's HID driver again); its timeline goes on."""
        with self._lock:
            d = self.device(key)
            d.present = True
            d.kernel_driver = {i: True for i in range(len(d.endpoints))}

    def finished(self) -> bool:
        """Every device's timeline has been played out."""
        return all(d.exhausted for d in self.devices)

    def time_of(self, handle: _Handle) -> float:
        return handle.dev.last_time_s

    def next_step(self, handle: _Handle):
        """What the capture did next on this device (see the module docstring); None at its end.
        A ``"free"`` host is told only the interrupt endpoints (it runs its own controls)."""
        with self._lock:
            d = handle.dev
            if self.host == "free":
                while not d.exhausted and d.records[d.head].kind == CTL:
                    d.head += 1
            if d.exhausted:
                return None
            r = d.records[d.head]
            if r.kind == CTL:
                return ("control", r.setup, r.data)
            if r.kind == ERR:
                return ("error", r.endpoint, r.status)
            return ("interrupt", r.endpoint)

    def _pace(self, t: float) -> None:
        if self.speed <= 0 or self._t0 is None:
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0 = now - 0.0
        wait = self._wall0 + (t - self._t0) / self.speed - now
        if wait > 0:
            time.sleep(min(wait, 5.0))

    def _live(self, handle: _Handle) -> ReplayDevice:
        d = handle.dev
        if d.unplug_at is not None and d.head >= d.unplug_at:
            d.unplug_at = None
            d.present = False
            d.generation += 1
        if not d.present or handle.generation != d.generation:
            raise _gone()
        return d

    # -- IBackend: enumeration and descriptors --------------------------------------------------
    def enumerate_devices(self):
        with self._lock:
            for d in self.devices:
                if not d.present and not d.exhausted and d.head > 0 and d.records[d.head - 1].kind == ERR:
                    d.present = True  # the capture holds more of it: it came back
                    d.kernel_driver = {i: True for i in range(len(d.endpoints))}
            return [d for d in self.devices if d.present]

    def get_parent(self, dev):
        return None

    def get_device_descriptor(self, dev: ReplayDevice):
        has = {i for i in _STRING_INDICES if i in dev.strings}
        return _Desc(bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0, bDeviceSubClass=0,
                     bDeviceProtocol=0, bMaxPacketSize0=64, idVendor=dev.vid, idProduct=dev.pid, bcdDevice=0x0100,
                     iManufacturer=1 if 1 in has else 0, iProduct=2 if 2 in has else 0,
                     iSerialNumber=3 if 3 in has else 0, bNumConfigurations=1, address=dev.address, bus=dev.bus,
                     port_number=None, port_numbers=None, speed=usb.util.SPEED_FULL)

    def get_configuration_descriptor(self, dev: ReplayDevice, config: int):
        if config != 0:
            raise IndexError(config)
        n = len(dev.endpoints)
        return _Desc(bLength=9, bDescriptorType=2, wTotalLength=9 + n * (9 + 9 + 7), bNumInterfaces=n,
                     bConfigurationValue=1, iConfiguration=0, bmAttributes=0x80, bMaxPower=250, extra_descriptors=[])

    def get_interface_descriptor(self, dev: ReplayDevice, intf: int, alt: int, config: int):
        if config != 0 or alt != 0 or not 0 <= intf < len(dev.endpoints):
            raise IndexError((intf, alt, config))
        return _Desc(bLength=9, bDescriptorType=4, bInterfaceNumber=intf, bAlternateSetting=0, bNumEndpoints=1,
                     bInterfaceClass=3, bInterfaceSubClass=0, bInterfaceProtocol=0, iInterface=0,
                     extra_descriptors=[])

    def get_endpoint_descriptor(self, dev: ReplayDevice, ep: int, intf: int, alt: int, config: int):
        if ep != 0 or config != 0 or alt != 0 or not 0 <= intf < len(dev.endpoints):
            raise IndexError((ep, intf, alt, config))
        return _Desc(bLength=7, bDescriptorType=5, bEndpointAddress=0x80 | dev.endpoints[intf], bmAttributes=3,
                     wMaxPacketSize=64, bInterval=1, bRefresh=0, bSynchAddress=0, extra_descriptors=[])

    # -- IBackend: handles, interfaces, kernel drivers ------------------------------------------
    def open_device(self, dev: ReplayDevice):
        with self._lock:
            if not dev.present:
                raise _gone()
            return _Handle(dev)

    def close_device(self, dev_handle: _Handle) -> None:
        dev_handle.claimed.clear()

    def set_configuration(self, dev_handle: _Handle, config_value: int) -> None:
        self._live(dev_handle)

    def get_configuration(self, dev_handle: _Handle) -> int:
        self._live(dev_handle)
        return 1

    def set_interface_altsetting(self, dev_handle: _Handle, intf: int, altsetting: int) -> None:
        self._live(dev_handle)

    def claim_interface(self, dev_handle: _Handle, intf: int) -> None:
        with self._lock:
            d = self._live(dev_handle)
            if d.kernel_driver.get(intf, False):
                raise usb.core.USBError("Resource busy (the kernel's HID driver holds the interface)", -6,
                                        errno.EBUSY)
            dev_handle.claimed.add(intf)

    def release_interface(self, dev_handle: _Handle, intf: int) -> None:
        dev_handle.claimed.discard(intf)

    def is_kernel_driver_active(self, dev_handle: _Handle, intf: int) -> bool:
        return bool(self._live(dev_handle).kernel_driver.get(intf, False))

    def detach_kernel_driver(self, dev_handle: _Handle, intf: int) -> None:
        with self._lock:
            d = self._live(dev_handle)
            if not d.kernel_driver.get(intf, False):
                raise usb.core.USBError("Entity not found (no kernel driver bound)", -5, errno.ENOENT)
            d.kernel_driver[intf] = False

    def attach_kernel_driver(self, dev_handle: _Handle, intf: int) -> None:
        dev_handle.dev.kernel_driver[intf] = True

    def reset_device(self, dev_handle: _Handle) -> None:
        self._live(dev_handle)

    def clear_halt(self, dev_handle: _Handle, ep: int) -> None:
        self._live(dev_handle)

    # -- IBackend: transfers ----------------------------------------------------------------------
    def intr_read(self, dev_handle: _Handle, ep: int, intf: int, buff, timeout: int) -> int:
        with self._lock:
            d = self._live(dev_handle)
            if intf not in dev_handle.claimed:
                raise usb.core.USBError("interface not claimed", -5, errno.ENOENT)
            num = ep & 0x7F
            while not d.exhausted:
                r = d.records[d.head]
                if r.kind == CTL and self.host == "free":
                    d.head += 1  # a free host runs its own controls
                    continue
                break
            if d.exhausted:
                raise _timeout()
            r = d.records[d.head]
            if r.kind == ERR:
                d.head += 1
                d.last_time_s = r.time_s
                d.present = False
                d.generation += 1
                raise _gone(r.status)
            if r.kind != INT or r.endpoint != num:
                raise _timeout()
            d.head += 1
        self._pace(r.time_s)
        d.last_time_s = r.time_s
        n = min(len(r.data), len(buff))
        buff[:n] = type(buff)(buff.typecode, r.data[:n]) if hasattr(buff, "typecode") else r.data[:n]
        return n

    def intr_write(self, dev_handle: _Handle, ep: int, intf: int, data, timeout: int) -> int:
        self._live(dev_handle)
        return len(data)

    def ctrl_transfer(self, dev_handle: _Handle, bmRequestType: int, bRequest: int, wValue: int, wIndex: int,
                      data, timeout: int):
        with self._lock:
            d = self._live(dev_handle)
            is_in = bool(bmRequestType & 0x80)
            length = len(data) if data is not None else 0
            key = struct.pack("<BBHH", bmRequestType, bRequest, wValue, wIndex)
            what = f"{key.hex()} on {d.key}"
            if self.host == "script":
                head = None if d.exhausted else d.records[d.head]
                if head is None or head.kind != CTL or head.setup is None or head.setup[:6] != key:
                    raise _stall(what + " at this point of the capture")
                r = d.records[d.head]
                d.head += 1
            else:
                if not is_in:
                    r = None
                else:
                    r = None
                    start = d.free_pos.get(key, 0)
                    for i in range(start, len(d.records)):
                        c = d.records[i]
                        if c.kind == CTL and c.setup is not None and c.setup[:6] == key:
                            r = c
                            d.free_pos[key] = i + 1
                            break
                    if r is None:
                        raise _stall(what)
        if r is not None:
            self._pace(r.time_s)
            d.last_time_s = r.time_s
        if not is_in or r is None:
            return length
        reply = r.data[:length]
        for i, b in enumerate(reply):
            data[i] = b
        return len(reply)
