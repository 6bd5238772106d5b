"""The decoder's input: one raw USB transfer, as a live device or a capture delivers it.

Every source (usbmon pcap replay, a live pyusb/hidapi device) yields ``RawFrame`` values, and the
decoder sees nothing else, so replay and live devices share every line of decoding.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np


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


@dataclass
class FrameBatch:
    """The completed interrupt transfers of a stretch of capture, as arrays over one byte buffer
    (the fast form of many ``RawFrame`` values).

    Frame ``i`` carries ``buf[data_off[i] : data_off[i] + data_len[i]]`` from device
    ``keys[device[i]]`` (``"bus:address"``) on ``endpoint[i]`` (with the direction bit), at
    ``host_time_s[i]``; ``index[i]`` is its position in the capture's frame order (shared with the
    control frames, which travel as ``RawFrame`` values beside the batch) and ``offset[i]`` where its
    record starts in the decompressed stream.
    """

    buf: np.ndarray
    keys: list[str]
    device: np.ndarray
    endpoint: np.ndarray
    data_off: np.ndarray
    data_len: np.ndarray
    host_time_s: np.ndarray
    offset: np.ndarray
    index: np.ndarray
    status: np.ndarray

    def __len__(self) -> int:
        return len(self.index)

    def data_of(self, i: int) -> bytes:
        o = int(self.data_off[i])
        return self.buf[o:o + int(self.data_len[i])].tobytes()

    def frame(self, i: int, vid: int = 0, pid: int = 0) -> RawFrame:
        return RawFrame(self.keys[int(self.device[i])], int(self.endpoint[i]) & 0x7F,
                        Direction.IN if self.endpoint[i] & 0x80 else Direction.OUT, TransferType.INTERRUPT,
                        float(self.host_time_s[i]), self.data_of(i), None, int(self.offset[i]), vid, pid,
                        int(self.status[i]))

    @staticmethod
    def single(frame: RawFrame) -> FrameBatch:
        """A batch of one interrupt frame (live devices)."""
        z = np.zeros(1, np.int64)
        return FrameBatch(np.frombuffer(frame.data, np.uint8), [frame.device], np.zeros(1, np.int32),
                          np.array([frame.endpoint | (0x80 if frame.direction == Direction.IN else 0)], np.int16),
                          z, np.array([len(frame.data)], np.int64), np.array([frame.host_time_s]),
                          np.array([frame.offset], np.int64), z, np.array([frame.status], np.int32))

    @staticmethod
    def empty() -> FrameBatch:
        z = np.zeros(0, np.int64)
        return FrameBatch(np.zeros(0, np.uint8), [], z.astype(np.int32), z.astype(np.int16), z, z,
                          z.astype(np.float64), z, z, z.astype(np.int32))
