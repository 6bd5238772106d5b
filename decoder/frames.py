"""The decoder's input: one raw USB transfer, as a live device or a capture delivers it.

Every source (usbmon pcap replay, a live pyusb/hidapi device) yields ``RawFrame`` values, and the
decoder sees nothing else, so replay and live devices share every line of decoding.
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple


class TransferType(IntEnum):
    """USB transfer type, numbered as usbmon numbers them."""

    ISOCHRONOUS = 0
    INTERRUPT = 1
    CONTROL = 2
    BULK = 3


class Direction(IntEnum):
    OUT = 0  # host to device
    IN = 1  # device to host


class RawFrame(NamedTuple):
    """One completed USB transfer.

    ``device`` is the source's name for the device (a codename from ``.usbdevs`` such as ``WM``,
    ``T2``, ``HMD``, or ``bus:address`` when none is known). ``endpoint`` is the endpoint number
    without the direction bit. ``host_time_s`` is the host's capture clock in seconds (not the
    device's 48 MHz clock). For control transfers ``setup`` holds the 8-byte setup packet of the
    request (``bmRequestType, bRequest, wValue, wIndex, wLength``) and ``data`` the payload: the
    reply for a GET (direction IN), the sent bytes for a SET (direction OUT).
    ``offset`` is where the record starts in the (decompressed) capture stream, for error messages.
    ``status`` is the transfer's completion status (``-errno``); a device that went away completes
    its pending transfers with -19 (ENODEV), -108 (ESHUTDOWN) or -71 (EPROTO).
    """

    device: str
    endpoint: int
    direction: Direction
    transfer: TransferType
    host_time_s: float
    data: bytes
    setup: bytes | None = None
    offset: int = -1
    vid: int = 0
    pid: int = 0
    status: int = 0  # usbmon URB status: 0 ok, -errno on failure (-19 ENODEV: device gone)
