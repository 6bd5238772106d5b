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

import numpy as np

from decoder.frames import Direction, FrameBatch, RawFrame, TransferType
from decoder.kernels_usb import scan_usbmon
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
GONE_STATUSES = frozenset({-19, -108, -71})  # ENODEV, ESHUTDOWN, EPROTO: the device went away
_GONE_ARRAY = np.array(sorted(GONE_STATUSES), np.int64)


def _gather_u32(b: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Little-endian u32 at each offset of ``at`` (int64 result)."""
    return (b[at].astype(np.int64) | (b[at + 1].astype(np.int64) << 8) | (b[at + 2].astype(np.int64) << 16)
            | (b[at + 3].astype(np.int64) << 24))  # a record larger than this is corruption, not a USB transfer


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
        self._by_key = {f"{d.bus}:{d.address}": d for d in devices}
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
        """Every frame as a ``RawFrame``, in capture order (built from ``batches``)."""
        for batch, controls in self.batches():
            ci = 0
            for i in range(len(batch)):
                idx = int(batch.index[i])
                while ci < len(controls) and controls[ci][0] < idx:
                    yield controls[ci][1]
                    ci += 1
                key = batch.keys[int(batch.device[i])]
                e = self._by_key.get(key)
                yield batch.frame(i, e.vid if e else 0, e.pid if e else 0)
            for _, f in controls[ci:]:
                yield f

    def batches(self) -> Iterator[tuple[FrameBatch, list[tuple[int, RawFrame]]]]:
        """The capture in stretches: a ``FrameBatch`` of its completed interrupt IN transfers and,
        beside it, ``(frame index, RawFrame)`` for its control transfers and failed transfers, in
        capture order.  Faults raise after every complete record before them was delivered."""
        buf = bytearray()
        base = 0  # stream offset of buf[0]
        pos = 0
        header_done = False
        big = False
        tscale = 1e-6
        hdr_len = 64
        pending: dict[int, tuple] = {}
        rec_hdr = struct.Struct("<IIII")
        usb_hdr = struct.Struct("<QBBBBHbbqiiII8s")
        record_no = 0
        try:
            for chunk in iter_chunks(self.path):
                if pos:
                    del buf[:pos]
                    base += pos
                    pos = 0
                buf += chunk
                if not header_done:
                    if len(buf) < 24:
                        continue
                    magic = bytes(buf[:4])
                    if magic not in _MAGICS:
                        raise NotACaptureError(self.path, 0, "not a pcap file (bad magic)")
                    endian, tscale = _MAGICS[magic]
                    big = endian == ">"
                    rec_hdr = struct.Struct(endian + "IIII")
                    usb_hdr = struct.Struct(endian + "QBBBBHbbqiiII8s")
                    (self.linktype,) = struct.unpack_from(endian + "I", buf, 20)
                    if self.linktype not in _HEADER_LEN:
                        raise NotACaptureError(self.path, 20, f"pcap linktype {self.linktype} is not usbmon (189/220)")
                    hdr_len = _HEADER_LEN[self.linktype]
                    pos = 24
                    header_done = True
                if big:  # rare: parse record by record
                    out = self._batch_slow(buf, pos, base, rec_hdr, usb_hdr, hdr_len, tscale, pending, record_no)
                else:
                    out = self._batch_fast(buf, pos, base, hdr_len, tscale, pending, record_no)
                batch, controls, pos, record_no, bad = out
                self.bytes_read = base + pos
                if len(batch) or controls:
                    yield batch, controls
                if bad >= 0:
                    raise CorruptCaptureError(self.path, base + bad, "impossible pcap record length")
        except (TruncatedCaptureError, CorruptCaptureError):
            self.bytes_read = base + pos
            raise
        self.bytes_read = base + pos
        if not header_done:
            raise NotACaptureError(self.path, 0, "too short for a pcap file")
        if len(buf) - pos:
            raise TruncatedCaptureError(self.path, base + pos,
                                        f"pcap record cut short ({len(buf) - pos} bytes of a record)")

    # -- per-chunk parsing ----------------------------------------------------------------------
    def _key_index(self, keys: list[str], key_ix: dict[int, int], pair: int) -> int:
        k = key_ix.get(pair)
        if k is None:
            k = key_ix[pair] = len(keys)
            keys.append(f"{pair >> 8}:{pair & 0xFF}")
        return k

    def _batch_fast(self, buf: bytearray, pos: int, base: int, hdr_len: int, tscale: float,
                    pending: dict, record_no: int):
        arr = np.frombuffer(buf, np.uint8)
        starts, end, bad = scan_usbmon(arr, pos, len(arr), _MAX_RECORD)
        n = len(starts)
        if n == 0:
            return FrameBatch.empty(), [], end, record_no, bad
        b = arr.astype(np.int64, copy=False) if False else arr
        incl = _gather_u32(b, starts + 8)
        ok = incl >= hdr_len
        self.skipped += int(n - ok.sum())
        h = starts + 16
        hh = np.where(ok, h, 0)
        ev = b[hh + 8]
        xfer = b[hh + 9]
        epnum = b[hh + 10]
        devnum = b[hh + 11].astype(np.int64)
        busnum = b[hh + 12].astype(np.int64) | (b[hh + 13].astype(np.int64) << 8)
        status = _gather_u32(b, hh + 28)
        status = np.where(status >= 1 << 31, status - (1 << 32), status)
        len_cap = _gather_u32(b, hh + 36)
        t = _gather_u32(b, starts) + _gather_u32(b, starts + 4) * tscale
        self.records += n
        if self.first_time_s is None:
            self.first_time_s = float(t[0])
        self.last_time_s = float(t[-1])
        index = record_no + np.arange(n, dtype=np.int64)
        gone = np.isin(status, _GONE_ARRAY)
        intr = ok & (xfer == 1) & (ev == 0x43) & ((epnum & 0x80) != 0)
        good = intr & ((status == 0) | gone) & ~gone
        failed = intr & gone
        self.skipped += int((intr & ~good & ~failed).sum())
        ctrl = np.nonzero(ok & ((xfer == 2) | failed))[0]
        keys: list[str] = []
        key_ix: dict[int, int] = {}
        pair = (busnum << 8) | devnum
        controls: list[tuple[int, RawFrame]] = []
        for i in ctrl.tolist():
            f = self._control_record(arr, int(starts[i]), int(h[i]), hdr_len, float(t[i]), base, pending,
                                     int(ev[i]), int(xfer[i]), int(epnum[i]), int(pair[i]), int(status[i]),
                                     int(len_cap[i]), int(incl[i]))
            if f is not None:
                controls.append((int(index[i]), f))
        g = np.nonzero(good)[0]
        self.frames += len(g) + len(controls)
        if len(g):
            pg = pair[g]
            uniq, inv = np.unique(pg, return_inverse=True)
            dev_ix = np.array([self._key_index(keys, key_ix, int(u)) for u in uniq.tolist()], np.int32)[inv]
        else:
            dev_ix = np.zeros(0, np.int32)
        data_off = h[g] + hdr_len
        data_len = np.minimum(len_cap[g], incl[g] - hdr_len)
        lo = int(starts[0])
        batch = FrameBatch(arr[lo:end].copy(), keys, dev_ix, epnum[g].astype(np.int16), data_off - lo, data_len,
                           t[g], starts[g] + base, index[g], status[g].astype(np.int32))
        return batch, controls, end, record_no + n, bad

    def _control_record(self, arr, start, h, hdr_len, t, base, pending, ev, xfer, epnum, pair, status, len_cap,
                        incl) -> RawFrame | None:
        key = f"{pair >> 8}:{pair & 0xFF}"
        e = self._by_key.get(key)
        vid, pid = (e.vid, e.pid) if e else (0, 0)
        data = arr[h + hdr_len:h + hdr_len + min(len_cap, incl - hdr_len)].tobytes()
        if xfer == 1:  # an interrupt transfer that failed because the device went away
            return RawFrame(key, epnum & 0x7F, Direction.IN, TransferType.INTERRUPT, t, b"", None, base + start,
                            vid, pid, status)
        urb = int.from_bytes(arr[h:h + 8].tobytes(), "little")
        if ev == 0x53:  # 'S'
            if arr[h + 14] == 0:  # setup present
                setup = arr[h + 40:h + 48].tobytes()
                pending[urb] = (setup, data if not setup[0] & 0x80 else b"")
            return None
        sub = pending.pop(urb, None)
        if ev != 0x43 or sub is None or status != 0:
            self.skipped += 1
            return None
        setup, out_data = sub
        if setup[0] & 0x80:
            return RawFrame(key, 0, Direction.IN, TransferType.CONTROL, t, data, setup, base + start, vid, pid)
        return RawFrame(key, 0, Direction.OUT, TransferType.CONTROL, t, out_data, setup, base + start, vid, pid)

    def _batch_slow(self, buf, pos, base, rec_hdr, usb_hdr, hdr_len, tscale, pending, record_no):
        """Big-endian captures: the same records through struct, one by one."""
        rows = []
        controls = []
        n = len(buf)
        bad = -1
        while n - pos >= 16:
            ts_sec, ts_frac, incl, _orig = rec_hdr.unpack_from(buf, pos)
            if incl > _MAX_RECORD:
                bad = pos
                break
            end = pos + 16 + incl
            if end > n:
                break
            t = ts_sec + ts_frac * tscale
            self.records += 1
            self.first_time_s = t if self.first_time_s is None else self.first_time_s
            self.last_time_s = t
            idx = record_no
            record_no += 1
            if incl >= hdr_len:
                (urb, ev, xfer, epnum, devnum, busnum, flag_setup, _fd, _s, _us, status, _l, len_cap,
                 setup) = usb_hdr.unpack_from(buf, pos + 16)
                data = bytes(buf[pos + 16 + hdr_len:pos + 16 + hdr_len + len_cap])
                key = f"{busnum}:{devnum}"
                e = self._by_key.get(key)
                vid, pid = (e.vid, e.pid) if e else (0, 0)
                if xfer == 1 and ev == 0x43 and epnum & 0x80 and (status == 0 or status in GONE_STATUSES):
                    rows.append(RawFrame(key, epnum & 0x7F, Direction.IN, TransferType.INTERRUPT, t, data, None,
                                         base + pos, vid, pid, status))
                    controls.append((idx, rows[-1]))
                elif xfer == 2:
                    if ev == 0x53 and flag_setup == 0:
                        pending[urb] = (bytes(setup), data if not setup[0] & 0x80 else b"")
                    elif ev == 0x43 and urb in pending and status == 0:
                        stp, out_data = pending.pop(urb)
                        d = Direction.IN if stp[0] & 0x80 else Direction.OUT
                        controls.append((idx, RawFrame(key, 0, d, TransferType.CONTROL, t,
                                                       data if d == Direction.IN else out_data, stp, base + pos,
                                                       vid, pid)))
            pos = end
        self.frames += len(controls)
        return FrameBatch.empty(), controls, pos, record_no, bad
