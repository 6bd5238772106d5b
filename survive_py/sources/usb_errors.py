"""What a failed USB/HID call means for a live reader: the device is gone (unplugged, reset), it
refused one request, or nothing arrived in time.  One rule, shared by the pyusb and hidapi readers."""

from __future__ import annotations

import errno

# errno values that mean the device left the bus (libusb: LIBUSB_ERROR_NO_DEVICE / IO on unplug)
GONE_ERRNOS = frozenset({errno.ENODEV, errno.ESHUTDOWN, errno.EPROTO, errno.EIO, errno.ENXIO})
LIBUSB_NO_DEVICE = -4
LIBUSB_TIMEOUT = -7


class LiveDeviceWarning(UserWarning):
    """Something happened to a live device (it went away, came back, refused its start-up)."""

    def __init__(self, device: str, message: str) -> None:
        super().__init__(f"{device}: {message}")
        self.device = device


class DeviceGoneWarning(LiveDeviceWarning):
    """A device's stream stopped: a transfer failed because the device went away (URB status
    ``status``, -errno)."""

    def __init__(self, device: str, status: int, detail: str = "") -> None:
        super().__init__(device, f"device gone (URB status {status}){': ' + detail if detail else ''}")
        self.status = status


class DeviceBackWarning(LiveDeviceWarning):
    """A device that had gone away is read again (re-plugged, or its RF link is back)."""


def is_timeout(exc: BaseException) -> bool:
    import usb.core

    if isinstance(exc, usb.core.USBTimeoutError):
        return True
    return getattr(exc, "errno", None) == errno.ETIMEDOUT or getattr(exc, "backend_error_code", None) == LIBUSB_TIMEOUT


def gone_status(exc: BaseException) -> int | None:
    """``-errno`` (a usbmon URB status) when ``exc`` says the device is gone, else None."""
    code = getattr(exc, "errno", None)
    if code in GONE_ERRNOS:
        return -19 if code in (errno.EIO, errno.ENXIO) else -int(code)
    if getattr(exc, "backend_error_code", None) == LIBUSB_NO_DEVICE:
        return -19
    return None
