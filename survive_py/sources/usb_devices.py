"""Finding lighthouse devices on the bus: the pyusb backend (libusb, from the system or from
``libusb-package``), the devices it sees, and what hidapi sees where libusb cannot reach them.

The devices are those of ``decoder.devices.KNOWN_DEVICES``: the Vive HMD (28de:2000) and its
mainboard (0bb4:2c87), Watchman RF dongles (28de:2101, one per paired tracker or wand; several at
once) and the Knuckles dongle (28de:2102), wired trackers, controllers and the Index HMD (28de:2300,
28de:2022, 28de:2012).  ``list_devices()`` describes each (``DeviceListing``: serial, model,
codename prefix, USB id, bus/address, how it is reached) without opening a stream.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass

from decoder.devices import KNOWN_DEVICES, DeviceClass, device_class


class NoUsbBackendError(RuntimeError):
    """Neither the system's libusb nor libusb-package's could be loaded."""


def usb_backend():
    """The pyusb libusb-1.0 backend: the system's library, else the one ``libusb-package`` ships.
    Raises ``NoUsbBackendError`` when neither loads."""
    from usb.backend import libusb1

    be = libusb1.get_backend()
    if be is None:
        try:
            import libusb_package
        except ImportError:
            libusb_package = None
        if libusb_package is not None:
            be = libusb1.get_backend(find_library=libusb_package.find_library)
    if be is None:
        raise NoUsbBackendError("no libusb-1.0 found (install libusb, or the libusb-package wheel)")
    return be


def is_lighthouse(dev) -> bool:
    return device_class(int(dev.idVendor), int(dev.idProduct)) is not None


def find_usb_devices(backend) -> list:
    """The lighthouse devices the backend enumerates (pyusb ``Device`` objects), in its order."""
    import usb.core

    return list(usb.core.find(find_all=True, backend=backend, custom_match=is_lighthouse))


@dataclass(frozen=True)
class DeviceListing:
    serial: str  # the USB serial-number string ("" when it could not be read)
    model: str  # what the VID:PID is (decoder.devices)
    codename: str  # libsurvive's codename prefix: HMD, WM, T2, WW, TR, KN, HMD_MB
    usb_id: str  # "28de:2300"
    bus: int
    address: int
    reached: str  # "libusb", "libusb (kernel driver bound; will be detached)", "hidapi", ...
    product: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def _string(dev, index: int) -> str:
    import usb.core
    import usb.util

    if not index:
        return ""
    try:
        return usb.util.get_string(dev, index) or ""
    except (usb.core.USBError, ValueError, NotImplementedError):
        return ""


def _listing_usb(dev, cls: DeviceClass) -> DeviceListing:
    import usb.core

    reached = "libusb"
    try:
        if sys.platform.startswith("linux") and dev.is_kernel_driver_active(0):
            reached = "libusb (kernel HID driver bound; detached when read)"
    except (usb.core.USBError, NotImplementedError):
        reached = "libusb (no access: see `survive-py udev-rules`)"
    return DeviceListing(_string(dev, dev.iSerialNumber), cls.name, cls.prefix,
                         f"{cls.vid:04x}:{cls.pid:04x}", int(dev.bus or 0), int(dev.address or 0), reached,
                         _string(dev, dev.iProduct))


def hid_devices() -> list[dict]:
    """hidapi's enumeration of the lighthouse HID interfaces ([] when hidapi is missing)."""
    try:
        import hid  # type: ignore[import-not-found]
    except ImportError:
        return []
    out = []
    for vid, pid in KNOWN_DEVICES:
        try:
            out.extend(hid.enumerate(vid, pid))
        except (OSError, ValueError):
            continue
    return out


def list_devices(backend=None, *, use_hidapi: bool = True) -> list[DeviceListing]:
    """Every lighthouse device connected now, one listing each.  Devices libusb cannot list (no
    libusb, or a platform where the HID driver hides them) are taken from hidapi."""
    listings: list[DeviceListing] = []
    if backend is None:
        try:
            backend = usb_backend()
        except NoUsbBackendError:
            backend = None
    seen: set[tuple[int, int, str]] = set()
    if backend is not None:
        for dev in find_usb_devices(backend):
            cls = device_class(int(dev.idVendor), int(dev.idProduct))
            if cls is None:
                continue
            lst = _listing_usb(dev, cls)
            listings.append(lst)
            seen.add((cls.vid, cls.pid, lst.serial))
    if use_hidapi:
        by_dev: dict[tuple[int, int, str], dict] = {}
        for info in hid_devices():
            k = (int(info.get("vendor_id", 0)), int(info.get("product_id", 0)), str(info.get("serial_number") or ""))
            by_dev.setdefault(k, info)
        for (vid, pid, serial), info in by_dev.items():
            cls = device_class(vid, pid)
            if cls is None or (vid, pid, serial) in seen or (backend is not None and not serial and any(
                    lst.usb_id == f"{vid:04x}:{pid:04x}" for lst in listings)):
                continue
            listings.append(DeviceListing(serial, cls.name, cls.prefix, f"{vid:04x}:{pid:04x}", 0, 0, "hidapi",
                                          str(info.get("product_string") or "")))
    return listings
