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

Damage inside the file costs only the records it touches (``_scan_records``, compiled).  Reading on
from a good record, the next is taken when its lengths agree (incl_len is the usbmon header plus the
data usbmon says it captured): a flipped bit elsewhere in its header leaves its extent known, and
the record is kept or dropped by what it then says.  When they disagree, the reader looks byte by
byte for the next record whose whole header is plausible (URB and transfer types, device and bus
numbers, status, the usbmon header's copy of the time stamp equal to the pcap record's, and a time
near the last good record's or confirmed by the record after it), reports the bytes in between as a
``SkippedBytesWarning`` and goes on from there.  A record whose two time stamps disagree keeps the one
nearer its predecessor's.  A pcap file header with its magic or linktype one bit off is read as the
capture it evidently is (with a ``CaptureWarning``).  Faults are kept for what cannot be read: a
broken gzip stream, or a plausible record cut short by the end of the file.
"""

from __future__ import annotations

import os
import struct
import warnings
from collections.abc import Callable, Iterator

import numpy as np
from numba import njit

from decoder.frames import Direction, FrameBatch, RawFrame, TransferType
from survive_py.sources.byte_stream import iter_chunks
from survive_py.sources.errors import (
    CaptureWarning,
    CorruptCaptureError,
    NotACaptureError,
    SkippedBytesWarning,
    TruncatedCaptureError,
)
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
_MAX_RECORD = 1 << 20  # a record larger than this is corruption, not a USB transfer
GONE_STATUSES = frozenset({-19, -108, -71})  # ENODEV, ESHUTDOWN, EPROTO: the device went away
_GONE_ARRAY = np.array(sorted(GONE_STATUSES), np.int64)
# A record found by resynchronisation must lie this close in time to the last good one (µs): at most
# 1 s before it (usbmon's clock runs forward) and an hour after, unless the record after it confirms it.
_RESYNC_BEFORE_US = 1_000_000
_RESYNC_AFTER_US = 3600 * 1_000_000
_NO_SETUP = (0x2D, 0x5A)  # usbmon's setup flag when a submission has no setup packet: '-' or 'Z'
_WARN_LIMIT = 20  # skipped ranges reported one by one; the rest in one summary at the end


def _gather_u32(b: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Little-endian u32 at each offset of ``at`` (int64 result)."""
    return (b[at].astype(np.int64) | (b[at + 1].astype(np.int64) << 8) | (b[at + 2].astype(np.int64) << 16)
            | (b[at + 3].astype(np.int64) << 24))


def _one_bit_from(value: bytes, choices) -> bytes | None:
    """The one of ``choices`` that ``value`` differs from in exactly one bit, if any."""
    v = int.from_bytes(value, "big")
    for c in choices:
        if (v ^ int.from_bytes(c, "big")).bit_count() == 1:
            return c
    return None


def _file_header(head: bytes) -> tuple[str, float, int, str] | None:
    """``(endian, time scale, linktype, repair note)`` of a pcap file header (24 bytes), or None when
    it is none.  A magic one bit off a known one is taken as that one when the linktype is exactly
    usbmon's, and a linktype one bit off 220 or 189 as that one when the magic is exact: one flipped
    bit does not turn a capture into a non-capture.  Any other linktype is returned as it is."""
    magic = head[:4]
    exact = magic in _MAGICS
    if not exact:
        near = _one_bit_from(magic, _MAGICS)
        if near is None or len(head) < 24:
            return None
        endian, tscale = _MAGICS[near]
        (lt,) = struct.unpack_from(endian + "I", head, 20)
        if lt not in _HEADER_LEN:
            return None
        return endian, tscale, lt, f"pcap magic {magic.hex()} is one bit off {near.hex()}"
    endian, tscale = _MAGICS[magic]
    if len(head) < 24:
        return endian, tscale, -1, ""
    (lt,) = struct.unpack_from(endian + "I", head, 20)
    if lt in _HEADER_LEN:
        return endian, tscale, lt, ""
    fmt = endian + "I"
    near = _one_bit_from(struct.pack(fmt, lt), [struct.pack(fmt, k) for k in _HEADER_LEN])
    if near is None:
        return endian, tscale, lt, ""
    (fixed,) = struct.unpack(fmt, near)
    return endian, tscale, fixed, f"pcap linktype {lt} is one bit off {fixed}"


def is_pcap_header(head: bytes) -> bool:
    """Whether ``head`` starts like a libpcap file (a known magic, or one a bit off it before the
    usbmon linktype)."""
    return head[:4] in _MAGICS or (len(head) >= 24 and _file_header(head) is not None)


def non_usbmon_linktype(head: bytes) -> str | None:
    """Why a pcap file header (``head``: the first bytes, decompressed) is not a usbmon capture (a
    linktype other than 189/220, e.g. 1 = Ethernet), or None when it is one (or no pcap at all)."""
    fh = _file_header(head) if len(head) >= 24 else None
    if fh is None or fh[2] in _HEADER_LEN:
        return None
    return f"pcap linktype {fh[2]} is not usbmon (189/220): not a USB capture"


# -- the record scan (compiled) -------------------------------------------------------------------------
@njit(cache=True, nogil=True, _nrt=False)
def _rd32(b, i, big):
    if big:
        return (np.int64(b[i]) << 24) | (np.int64(b[i + 1]) << 16) | (np.int64(b[i + 2]) << 8) | np.int64(b[i + 3])
    return np.int64(b[i]) | (np.int64(b[i + 1]) << 8) | (np.int64(b[i + 2]) << 16) | (np.int64(b[i + 3]) << 24)


@njit(cache=True, nogil=True, _nrt=False)
def _wr32(b, i, v, big):
    for j in range(4):
        b[i + (3 - j if big else j)] = (v >> (8 * j)) & 0xFF


@njit(cache=True, nogil=True, _nrt=False)
def _extent_at(b, p, hdr_len, big, snaplen, max_record):
    """incl_len of the record at ``p`` when its lengths agree, so that where it ends can be believed,
    else -1: incl_len is the usbmon header plus the data it says it captured (plus isochronous
    descriptors, or cut at the snap length).  ``b[p : p + 16 + hdr_len]`` must be there."""
    incl = _rd32(b, p + 8, big)
    if incl < hdr_len or incl > max_record:
        return -1
    h = p + 16
    len_cap = _rd32(b, h + 36, big)
    if incl != hdr_len + len_cap:
        iso = hdr_len == 64 and b[h + 9] == 0 and incl == 64 + 16 * _rd32(b, h + 60, big) + len_cap
        if not iso and not (incl == snaplen and incl < hdr_len + len_cap):
            return -1
    return incl


@njit(cache=True, nogil=True, _nrt=False)
def _pcap_time(b, p, big, frac_div):
    """The pcap record's time stamp in µs, -1 if its fraction is out of range."""
    frac = _rd32(b, p + 4, big)
    if frac >= 1_000_000 * frac_div:
        return -1
    return _rd32(b, p, big) * 1_000_000 + frac // frac_div


@njit(cache=True, nogil=True, _nrt=False)
def _usbmon_time(b, h, big):
    """The usbmon header's own copy of the time stamp (s64 seconds, s32 µs) in µs, -1 if impossible."""
    sec_lo = _rd32(b, h + 20 if big else h + 16, big)
    sec_hi = _rd32(b, h + 16 if big else h + 20, big)
    usec = _rd32(b, h + 24, big)
    if sec_hi != 0 or usec >= 1_000_000:
        return -1
    return sec_lo * 1_000_000 + usec


@njit(cache=True, nogil=True, _nrt=False)
def _plausible_at(b, p, hdr_len, big, frac_div, snaplen, max_record, clock_off):
    """``(incl_len, time in µs)`` of the record at ``p`` if everything in its header is consistent,
    else ``(-1, 0)``: its extent (``_extent_at``), orig_len >= incl_len, a URB type 'S', 'C' or 'E',
    a transfer type 0-3, a device address below 128 and a bus below 256, a setup flag usbmon writes
    (0, '-', 'Z'), a status 0 or -errno, and the pcap record's time equal to the usbmon header's
    copy of it (plus ``clock_off``, 0 unless the file's pcap time stamps were shifted).  What
    resynchronisation asks of a record before it believes it."""
    incl = _extent_at(b, p, hdr_len, big, snaplen, max_record)
    if incl < 0 or _rd32(b, p + 12, big) < incl:
        return -1, 0
    h = p + 16
    ev = b[h + 8]
    if (ev != 0x53 and ev != 0x43 and ev != 0x45) or b[h + 9] > 3 or b[h + 11] > 127:
        return -1, 0
    bus_hi = b[h + 12] if big else b[h + 13]
    flag_setup = b[h + 14]
    if bus_hi != 0 or (flag_setup != 0 and flag_setup != 0x2D and flag_setup != 0x5A):
        return -1, 0
    status = _rd32(b, h + 28, big)
    if status != 0 and status < (1 << 32) - 4095:
        return -1, 0
    t = _pcap_time(b, p, big, frac_div)
    tu = _usbmon_time(b, h, big)
    if t < 0 or tu < 0 or t != tu + clock_off:
        return -1, 0
    return incl, t


# the state _scan_records carries from one call to the next (an int64 array)
_S_LAST_T = 0  # time (µs) of the last good record, -1 before the first
_S_CLOCK_OFF = 1  # pcap time minus usbmon time, as the file shows it (0 unless it was shifted)
_S_PREV_OFF = 2  # that difference in the last record
_S_RESYNC = 3  # 1 while a skipped range is open
_STATE_LEN = 4


@njit(cache=True, nogil=True)
def _scan_records(b, pos, n, hdr_len, big, frac_div, snaplen, max_record, state, final):
    """The records of ``b[pos:n]``: ``(starts, end, skips, retimed)``, updating ``state``.

    Reading on from a good record, a record is taken when its lengths agree (``_extent_at``): a
    flipped bit elsewhere in its header leaves where it ends, and the record, usable.  When they do
    not, a range is skipped, byte by byte, up to the next record that ``_plausible_at`` believes and
    whose time lies within [-1 s, +1 h] of the last good record's (or that the record after it
    confirms).  When a record's two copies of its time stamp disagree, the one nearer the last good
    record's is kept (written into the pcap header; ``retimed`` lists the records rewritten).  Two
    records in a row that disagree alike set the file's clock offset instead.

    ``starts`` are the complete records taken, ``end`` where reading stops (the start of an
    incomplete record, or of the last bytes too few for a header), ``skips`` the ranges skipped as
    flat ``[lo, hi, ...]`` (``hi = -1`` for one still open at the end).  Called while a range is
    open (``state[_S_RESYNC]``), it goes on from ``pos``.  With ``final`` (no more bytes to come) an
    open range runs to ``n``."""
    last_t = state[_S_LAST_T]
    clock_off = state[_S_CLOCK_OFF]
    prev_off = state[_S_PREV_OFF]
    resync = state[_S_RESYNC] != 0
    need = 16 + hdr_len
    cap = (n - pos) // need + 2
    starts = np.empty(cap, np.int64)
    retimed = np.empty(cap, np.int64)
    skips = np.empty(2 * cap + 2, np.int64)
    k = 0
    r = 0
    m = 0
    if resync:
        skips[0] = pos
        skips[1] = -1
        m = 1
    while pos + need <= n:
        if resync:
            incl, t = _plausible_at(b, pos, hdr_len, big, frac_div, snaplen, max_record, clock_off)
            if incl >= 0 and last_t >= 0 and not (last_t - _RESYNC_BEFORE_US <= t <= last_t + _RESYNC_AFTER_US):
                # far in time from the last good record: believe it only if the next record confirms it
                nxt = pos + 16 + incl
                if nxt + need <= n:
                    incl2, t2 = _plausible_at(b, nxt, hdr_len, big, frac_div, snaplen, max_record, clock_off)
                    if incl2 < 0 or not (t - _RESYNC_BEFORE_US <= t2 <= t + _RESYNC_AFTER_US):
                        incl = -1
                elif not final:
                    break  # wait for the bytes of the next record
                elif nxt != n:
                    incl = -1
            if incl < 0:
                pos += 1
                continue
            skips[2 * m - 1] = pos
            resync = False
        else:
            incl = _extent_at(b, pos, hdr_len, big, snaplen, max_record)
            if incl < 0:
                resync = True
                skips[2 * m] = pos
                skips[2 * m + 1] = -1
                m += 1
                pos += 1
                continue
        if pos + 16 + incl > n:
            break  # a record not complete yet
        t = _pcap_time(b, pos, big, frac_div)
        tu = _usbmon_time(b, pos + 16, big)
        if tu >= 0:
            use_usbmon = t < 0  # the pcap time stamp is impossible
            if t >= 0:
                off = t - tu
                if off != clock_off:
                    if off == prev_off:  # two records alike: the file's time stamps were shifted, not damaged
                        clock_off = off
                    elif last_t >= 0:  # one copy is damaged: keep the one nearer the last good record's
                        use_usbmon = abs(tu + clock_off - last_t) < abs(t - last_t)
                prev_off = off
            if use_usbmon and tu + clock_off >= 0:
                t = tu + clock_off
                _wr32(b, pos, t // 1_000_000, big)
                _wr32(b, pos + 4, (t % 1_000_000) * frac_div, big)
                retimed[r] = pos
                r += 1
        starts[k] = pos
        k += 1
        if t >= 0:
            last_t = t
        pos += 16 + incl
    if final and resync:
        skips[2 * m - 1] = n
        pos = n
        resync = False
    state[_S_LAST_T] = last_t
    state[_S_CLOCK_OFF] = clock_off
    state[_S_PREV_OFF] = prev_off
    state[_S_RESYNC] = 1 if resync else 0
    return starts[:k], pos, skips[:2 * m], retimed[:r]


class UsbmonCapture:
    """A usbmon capture file. Iterate it for ``RawFrame`` values.

    After (or during) iteration, ``frames``, ``records`` and ``skipped`` count what was read,
    ``first_time_s`` / ``last_time_s`` give the host time span, and ``skipped_ranges`` (the first
    1000) and ``bytes_skipped`` what held no plausible record (each range is also reported as a
    ``SkippedBytesWarning``), ``retimed`` the records whose pcap time stamp was damaged (taken from
    usbmon's copy).  A fault at the end raises ``TruncatedCaptureError`` /
    ``CorruptCaptureError`` after every good frame was yielded.
    """

    def __init__(self, path: str | os.PathLike[str], devices: list[UsbDeviceEntry] | None = None,
                 on_warning: Callable[[Warning], None] | None = None) -> None:
        self.path = os.fspath(path)
        self.on_warning = on_warning or (lambda w: warnings.warn(w, stacklevel=5))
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
        self.skipped_ranges: list[tuple[int, int]] = []
        self.skipped_range_count = 0
        self.bytes_skipped = 0
        self.retimed = 0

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
        capture order.  Bytes without a plausible record are skipped (``SkippedBytesWarning``);
        faults raise after every complete record before them was delivered."""
        self._buf = bytearray()
        self._base = 0  # stream offset of _buf[0]
        self._pos = 0
        self._state = np.zeros(_STATE_LEN, np.int64)  # what the record scan carries between chunks
        self._state[_S_LAST_T] = -1
        self._skip_lo = -1  # stream offset where the skipped range still open began
        self._pending: dict[int, tuple] = {}
        self._record_no = 0
        header_done = False
        buf = self._buf
        try:
            for chunk in iter_chunks(self.path):
                if self._pos:
                    del buf[:self._pos]
                    self._base += self._pos
                    self._pos = 0
                buf += chunk
                if not header_done:
                    if len(buf) < 24:
                        continue
                    self._read_file_header(bytes(buf[:24]))
                    self._pos = 24
                    header_done = True
                out = self._scan(final=False)
                if out is not None:
                    yield out
        except (TruncatedCaptureError, CorruptCaptureError):
            if self._skip_lo >= 0:  # the range being skipped runs into the unreadable part
                self._report_skip(self._skip_lo, self._base + len(buf), "up to the fault")
            self.bytes_read = self._base + self._pos
            self._report_summary()
            raise
        if not header_done:
            self.bytes_read = self._base + self._pos
            raise NotACaptureError(self.path, 0, "too short for a pcap file")
        out = self._scan(final=True)
        if out is not None:
            yield out
        self._report_summary()
        self.bytes_read = self._base + self._pos
        if len(buf) - self._pos:
            raise TruncatedCaptureError(self.path, self._base + self._pos,
                                        f"pcap record cut short ({len(buf) - self._pos} bytes of a record)")

    def _read_file_header(self, head: bytes) -> None:
        fh = _file_header(head)
        if fh is None:
            raise NotACaptureError(self.path, 0, "not a pcap file (bad magic)")
        endian, tscale, self.linktype, note = fh
        if self.linktype not in _HEADER_LEN:
            raise NotACaptureError(self.path, 20, f"pcap linktype {self.linktype} is not usbmon (189/220)")
        if note:
            self.on_warning(CaptureWarning(f"{self.path}: damaged pcap file header ({note}); read as usbmon "
                                         f"linktype {self.linktype}"))
        self._big = endian == ">"
        self._tscale = tscale
        self._frac_div = 1000 if tscale < 1e-6 else 1
        (self._snaplen,) = struct.unpack_from(endian + "I", head, 16)
        self._hdr_len = _HEADER_LEN[self.linktype]
        self._rec_hdr = struct.Struct(endian + "IIII")
        self._usb_hdr = struct.Struct(endian + "QBBBBHbbqiiII8s")

    def _scan(self, final: bool):
        """Scan ``_buf`` from ``_pos``: report what was skipped, and return the batch of the good
        records (None when there are none)."""
        buf = self._buf
        arr = np.frombuffer(buf, np.uint8)
        was_open = self._skip_lo >= 0
        starts, end, skips, retimed = _scan_records(arr, self._pos, len(arr), self._hdr_len, self._big, self._frac_div,
                                                    self._snaplen, _MAX_RECORD, self._state, final)
        base = self._base
        for off in retimed.tolist():
            self.retimed += 1
            if self.retimed <= _WARN_LIMIT:
                self.on_warning(CaptureWarning(f"{self.path}: the pcap time stamp of the record at byte {base + off} "
                                             "is damaged; usbmon's copy of it is used"))
        for j in range(0, len(skips), 2):
            lo = self._skip_lo if (j == 0 and was_open) else base + int(skips[j])
            hi = int(skips[j + 1])
            if hi < 0:
                self._skip_lo = lo
            else:
                self._skip_lo = -1
                self._report_skip(lo, base + hi, "to the end of the capture" if final and hi == len(arr)
                                  else f"resynchronised at the next plausible record, byte {base + hi}")
        if len(starts) == 0:
            self._pos = end
            self.bytes_read = base + end
            return None
        if self._big:  # rare: parse record by record
            batch, controls = self._batch_slow(buf, starts)
        else:
            batch, controls = self._batch_fast(arr, starts, end)
        self._pos = end
        self.bytes_read = base + end
        return (batch, controls) if len(batch) or controls else None

    def _report_skip(self, lo: int, hi: int, note: str) -> None:
        self.bytes_skipped += hi - lo
        self.skipped_range_count += 1
        if len(self.skipped_ranges) < 1000:
            self.skipped_ranges.append((lo, hi))
        if self.skipped_range_count <= _WARN_LIMIT:
            self.on_warning(SkippedBytesWarning(self.path, lo, hi, f"no plausible usbmon record; {note}"))

    def _report_summary(self) -> None:
        more = self.skipped_range_count - _WARN_LIMIT
        if more > 0:
            self.on_warning(CaptureWarning(f"{self.path}: {self.skipped_range_count} ranges without a plausible usbmon "
                                         f"record skipped ({self.bytes_skipped} bytes in all); {more} of them not "
                                         "reported one by one"))

    # -- per-chunk parsing ----------------------------------------------------------------------
    def _key_index(self, keys: list[str], key_ix: dict[int, int], pair: int) -> int:
        k = key_ix.get(pair)
        if k is None:
            k = key_ix[pair] = len(keys)
            keys.append(f"{pair >> 8}:{pair & 0xFF}")
        return k

    def _batch_fast(self, b: np.ndarray, starts: np.ndarray, end: int):
        hdr_len, base, pending, record_no = self._hdr_len, self._base, self._pending, self._record_no
        n = len(starts)
        incl = _gather_u32(b, starts + 8)
        h = starts + 16
        ev = b[h + 8]
        xfer = b[h + 9]
        epnum = b[h + 10]
        devnum = b[h + 11].astype(np.int64)
        busnum = b[h + 12].astype(np.int64) | (b[h + 13].astype(np.int64) << 8)
        status = _gather_u32(b, h + 28)
        status = np.where(status >= 1 << 31, status - (1 << 32), status)
        len_cap = _gather_u32(b, h + 36)
        t = _gather_u32(b, starts) + _gather_u32(b, starts + 4) * self._tscale
        self.records += n
        if self.first_time_s is None:
            self.first_time_s = float(t[0])
        self.last_time_s = float(t[-1])
        index = record_no + np.arange(n, dtype=np.int64)
        self._record_no = record_no + n
        gone = np.isin(status, _GONE_ARRAY)
        intr = (xfer == 1) & (ev == 0x43) & ((epnum & 0x80) != 0)
        good = intr & (status == 0)
        failed = intr & gone
        self.skipped += int((intr & ~good & ~failed).sum())
        ctrl = np.nonzero((xfer == 2) | failed)[0]
        keys: list[str] = []
        key_ix: dict[int, int] = {}
        pair = (busnum << 8) | devnum
        controls: list[tuple[int, RawFrame]] = []
        for i in ctrl.tolist():
            f = self._control_record(b, int(starts[i]), int(h[i]), hdr_len, float(t[i]), base, pending,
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
        batch = FrameBatch(b[lo:end].copy(), keys, dev_ix, epnum[g].astype(np.int16), data_off - lo, data_len,
                           t[g], starts[g] + base, index[g], status[g].astype(np.int32))
        return batch, controls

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
            if arr[h + 14] not in _NO_SETUP:  # setup present (usbmon writes 0; a flipped bit still says so)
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

    def _batch_slow(self, buf: bytearray, starts: np.ndarray):
        """Big-endian captures: the same records through struct, one by one."""
        rec_hdr, usb_hdr, hdr_len, tscale = self._rec_hdr, self._usb_hdr, self._hdr_len, self._tscale
        base, pending = self._base, self._pending
        controls = []
        for pos in starts.tolist():
            ts_sec, ts_frac, incl, _orig = rec_hdr.unpack_from(buf, pos)
            t = ts_sec + ts_frac * tscale
            self.records += 1
            self.first_time_s = t if self.first_time_s is None else self.first_time_s
            self.last_time_s = t
            idx = self._record_no
            self._record_no += 1
            (urb, ev, xfer, epnum, devnum, busnum, flag_setup, _fd, _s, _us, status, _l, len_cap,
             setup) = usb_hdr.unpack_from(buf, pos + 16)
            data = bytes(buf[pos + 16 + hdr_len:pos + 16 + hdr_len + min(len_cap, incl - hdr_len)])
            key = f"{busnum}:{devnum}"
            e = self._by_key.get(key)
            vid, pid = (e.vid, e.pid) if e else (0, 0)
            if xfer == 1 and ev == 0x43 and epnum & 0x80 and (status == 0 or status in GONE_STATUSES):
                controls.append((idx, RawFrame(key, epnum & 0x7F, Direction.IN, TransferType.INTERRUPT, t,
                                               data if status == 0 else b"", None, base + pos, vid, pid, status)))
            elif xfer == 2:
                if ev == 0x53 and flag_setup not in _NO_SETUP:
                    pending[urb] = (bytes(setup), data if not setup[0] & 0x80 else b"")
                elif ev == 0x43 and urb in pending and status == 0:
                    stp, out_data = pending.pop(urb)
                    d = Direction.IN if stp[0] & 0x80 else Direction.OUT
                    controls.append((idx, RawFrame(key, 0, d, TransferType.CONTROL, t,
                                                   data if d == Direction.IN else out_data, stp, base + pos,
                                                   vid, pid)))
        self.frames += len(controls)
        return FrameBatch.empty(), controls
