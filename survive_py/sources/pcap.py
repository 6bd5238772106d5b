"""usbmon packet captures (libpcap format, linktype 220 "USB Linux mmapped" or 189 "USB Linux"),
plain or gzip-compressed, streamed in constant memory into ``decoder.frames.RawFrame`` values.

Every completed transfer becomes one frame:

* interrupt IN: the completion ('C') record with its data;
* control transfers: the submission ('S') carries the setup packet and, for an OUT (SET) request,
  the data; the completion carries the reply of an IN (GET) request. They are paired by URB id, and
  a frame is emitted when the transfer completes (status 0).
* other transfers (bulk, isochronous, submissions of interrupt IN) are skipped.

Frames name their device ``"bus:address"``; the ``.usbdevs`` companion, when it exists, gives each
address its VID:PID and codename (``devices``).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator

from decoder.frames import Direction, RawFrame, TransferType
from survive_py.sources.byte_stream import iter_chunks
from survive_py.sources.errors import CorruptCaptureError, NotACaptureError, TruncatedCaptureError
from survive_py.sources.usbdevs import UsbDeviceEntry, companion_path, read_usbdevs

LINKTYPE_USB_LINUX = 189  # 48-byte usbmon header
LINKTYPE_USB_LINUX_MMAPPED = 220  # 64-byte usbmon header
_HEADER_LEN = {LINKTYPE_USB_LINUX: 48, LINKTYPE_USB_LINUX_MMAPPED: 64}
_MAGICS = {
    b"\xd4\xc3\xb2\xa1": ("<", 1e-6),
    b"\xa1\xb2\xc3\xd4": (">", 1e-6),
    b"\x4d\x3c\xb2\xa1": ("<", 1e-9),
    b"\xa1\xb2\x3c\x4d": (">", 1e-9),
}
PCAP_MAGICS = tuple(_MAGICS)
_MAX_RECORD = 1 << 20
GONE_STATUSES = frozenset({-19, -108, -71})  # ENODEV, ESHUTDOWN, EPROTO: the device went away  # a record larger than this is corruption, not a USB transfer


def is_pcap_header(head: bytes) -> bool:
    return head[:4] in _MAGICS


class UsbmonCapture:
    """A usbmon capture file. Iterate it for ``RawFrame`` values.

    After (or during) iteration, ``frames``, ``records`` and ``skipped`` count what was read and
    ``first_time_s`` / ``last_time_s`` give the host time span.  A fault at the end raises
    ``TruncatedCaptureError`` / ``CorruptCaptureError`` after every good frame was yielded.
    """

    def __init__(self, path: str | os.PathLike[str], devices: list[UsbDeviceEntry] | None = None) -> None:
        self.path = os.fspath(path)
        if devices is None:
            comp = companion_path(self.path)
            devices = read_usbdevs(comp) if os.path.exists(comp) else []
        self.devices = devices
        self._names = {(d.bus, d.address): d for d in devices}
        self.linktype = -1
        self.records = 0
        self.frames = 0
        self.skipped = 0
        self.first_time_s: float | None = None
        self.last_time_s: float | None = None
        self.bytes_read = 0

    def device_entry(self, bus: int, address: int) -> UsbDeviceEntry | None:
        return self._names.get((bus, address))

    def __iter__(self) -> Iterator[RawFrame]:
        chunks = iter_chunks(self.path)
        buf = bytearray()
        pos = 0
        base = 0  # stream offset of buf[0]
        header_done = False
        endian = "<"
        tscale = 1e-6
        hdr_len = 64
        rec_hdr = struct.Struct("<IIII")
        pending: dict[int, tuple[bytes, int, int]] = {}  # urb id -> (setup, devnum, busnum)
        usb_hdr = struct.Struct("<QBBBBHbbqiiII8s")
        names = self._names
        try:
            for chunk in chunks:
                if pos:
                    del buf[:pos]
                    base += pos
                    pos = 0
                buf += chunk
                n = len(buf)
                if not header_done:
                    if n < 24:
                        continue
                    magic = bytes(buf[:4])
                    if magic not in _MAGICS:
                        raise NotACaptureError(self.path, 0, "not a pcap file (bad magic)")
                    endian, tscale = _MAGICS[magic]
                    rec_hdr = struct.Struct(endian + "IIII")
                    usb_hdr = struct.Struct(endian + "QBBBBHbbqiiII8s")
                    (self.linktype,) = struct.unpack_from(endian + "I", buf, 20)
                    if self.linktype not in _HEADER_LEN:
                        raise NotACaptureError(self.path, 20, f"pcap linktype {self.linktype} is not usbmon (189/220)")
                    hdr_len = _HEADER_LEN[self.linktype]
                    pos = 24
                    header_done = True
                while n - pos >= 16:
                    ts_sec, ts_frac, incl, _orig = rec_hdr.unpack_from(buf, pos)
                    if incl > _MAX_RECORD:
                        raise CorruptCaptureError(self.path, base + pos, f"impossible pcap record length {incl}")
                    end = pos + 16 + incl
                    if end > n:
                        break
                    self.records += 1
                    t = ts_sec + ts_frac * tscale
                    if self.first_time_s is None:
                        self.first_time_s = t
                    self.last_time_s = t
                    if incl < hdr_len:
                        self.skipped += 1
                        pos = end
                        continue
                    p = pos + 16
                    (urb, ev, xfer, epnum, devnum, busnum, flag_setup, _flag_data, _s, _us, status,
                     _length, len_cap, setup) = usb_hdr.unpack_from(buf, p)
                    data = bytes(buf[p + hdr_len:p + hdr_len + len_cap]) if len_cap else b""
                    rec_off = base + pos
                    pos = end
                    ep = epnum & 0x7F
                    direction = Direction.IN if epnum & 0x80 else Direction.OUT
                    if xfer == 2:  # control
                        if ev == 0x53:  # 'S'
                            if flag_setup == 0:
                                pending[urb] = (bytes(setup), devnum, busnum)
                                if not setup[0] & 0x80:  # host-to-device: data goes with the submission
                                    pending[urb] = (bytes(setup), devnum, busnum, data)  # type: ignore[assignment]
                            continue
                        if ev != 0x43:  # 'C'
                            pending.pop(urb, None)
                            continue
                        sub = pending.pop(urb, None)
                        if sub is None or status != 0:
                            self.skipped += 1
                            continue
                        setup_b = sub[0]
                        if setup_b[0] & 0x80:
                            direction = Direction.IN
                            payload = data
                        else:
                            direction = Direction.OUT
                            payload = sub[3] if len(sub) > 3 else b""
                        ttype = TransferType.CONTROL
                    elif xfer == 1:  # interrupt
                        if ev != 0x43 or direction != Direction.IN:
                            if not (ev == 0x53 and direction == Direction.OUT and data):
                                continue
                        if status != 0 and status not in GONE_STATUSES:
                            self.skipped += 1
                            continue
                        payload = data
                        ttype = TransferType.INTERRUPT
                    else:
                        continue
                    entry = names.get((busnum, devnum))
                    frame = RawFrame(f"{busnum}:{devnum}", ep, direction, ttype, t, payload,
                                     setup_b if ttype == TransferType.CONTROL else None, rec_off,
                                     entry.vid if entry else 0, entry.pid if entry else 0, status)
                    self.frames += 1
                    yield frame
                self.bytes_read = base + pos
        except (TruncatedCaptureError, CorruptCaptureError):
            self.bytes_read = base + pos
            raise
        self.bytes_read = base + pos
        if not header_done:
            raise NotACaptureError(self.path, 0, "too short for a pcap file")
        if len(buf) - pos:
            raise TruncatedCaptureError(self.path, base + pos,
                                        f"pcap record cut short ({len(buf) - pos} bytes of a record)")
