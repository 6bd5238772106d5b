"""Recording live frames as a usbmon capture (libpcap, linktype 220, gzip) with its ``.usbdevs``,
readable by ``survive_py.sources.pcap`` and by Wireshark, and replaying to the same events.

Crash-safe: the records are written as a run of complete gzip members, one every ``flush_s``
(50 ms by default) that anything arrived in, each in one ``write`` to the file, so a process
killed at any moment (``kill -9``) leaves a valid gzip file holding everything up to the last
member: at most the last ``flush_s`` of data is lost, well inside 100 ms.  The file is also
``fsync``-ed every ``fsync_s`` (a power cut loses at most that).  The ``.usbdevs`` companion is
rewritten (atomically, by rename) whenever a device appears.

Every frame becomes the usbmon records its transfer leaves: an interrupt IN completion ('C'), a
failed transfer as a completion with its status, a control transfer as its submission ('S', with
the setup packet and, for a SET, the data) and its completion ('C', with the reply of a GET).
hidapi's feature-report frames (no setup packet) get the setup packet of the HID GET_REPORT /
SET_REPORT request they stand for.
"""

from __future__ import annotations

import gzip
import os
import threading
import time
from collections.abc import Callable, Iterable
from typing import Self

from decoder.frames import Direction, RawFrame, TransferType
from survive_py.sources.pcap_writer import pcap_header, usb_record
from survive_py.sources.startup import feature_setup
from survive_py.sources.usbdevs import companion_path

FLUSH_S = 0.05
FSYNC_S = 1.0


class UsbmonRecorder:
    """``write(frame)`` / ``write_many(frames)``, ``add_device(...)``, ``close()`` (module
    docstring).  ``clock`` (monotonic seconds) decides when a member is due; with ``background``
    a thread flushes while no frames arrive."""

    def __init__(self, path: str | os.PathLike[str], *, flush_s: float = FLUSH_S, fsync_s: float = FSYNC_S,
                 clock: Callable[[], float] = time.monotonic, background: bool = True,
                 compresslevel: int = 6) -> None:
        self.path = os.fspath(path)
        self.flush_s = flush_s
        self.fsync_s = fsync_s
        self.clock = clock
        self.compresslevel = compresslevel
        self._f = open(self.path, "wb")  # noqa: SIM115 - open for the recording's life, closed by close()
        self._lock = threading.Lock()
        self._pending: list[bytes] = []
        self._devices: list[tuple[int, int, int, int, str]] = []
        self._addr: dict[str, tuple[int, int]] = {}
        self._urb = 0
        self.frames = 0
        self.members = 0
        self.bytes_written = 0
        self._closed = False
        self._write_member(pcap_header(220))
        self._last_flush = self._last_sync = clock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        if background:
            self._thread = threading.Thread(target=self._flusher, name="pcap-flush", daemon=True)
            self._thread.start()

    # -- devices ----------------------------------------------------------------------------------
    def add_device(self, vid: int, pid: int, bus: int, address: int, codename: str) -> None:
        """Name a device in the ``.usbdevs`` companion (rewritten at once)."""
        entry = (vid, pid, bus, address, codename)
        with self._lock:
            if any(d[2:4] == (bus, address) for d in self._devices):
                return
            self._devices.append(entry)
            text = "".join(f"{v} {p} {b} {a} {c}\n" for v, p, b, a, c in self._devices)
        comp = companion_path(self.path)
        tmp = comp + ".tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, comp)

    def _bus_address(self, key: str) -> tuple[int, int]:
        ba = self._addr.get(key)
        if ba is None:
            try:
                b, a = (int(x) for x in key.split(":"))
            except ValueError:  # a key that is no bus:address: give it one on a bus of its own
                b, a = 250, len(self._addr) + 1
            ba = self._addr[key] = (b, a)
        return ba

    # -- records ----------------------------------------------------------------------------------
    def _records(self, f: RawFrame) -> bytes:
        bus, dev = self._bus_address(f.device)
        t = f.host_time_s
        self._urb += 1
        urb = self._urb
        if f.transfer == TransferType.CONTROL:
            is_in = f.direction == Direction.IN
            setup = f.setup
            if setup is None:
                setup = feature_setup(is_in, f.data[0] if f.data else 0, 64 if is_in else len(f.data))
            wlength = setup[6] | setup[7] << 8
            if is_in:
                return (usb_record(b"", t=t, urb=urb, ev=b"S", xfer=2, ep=0x80, dev=dev, bus=bus, setup=setup,
                                   urb_len=wlength)
                        + usb_record(f.data, t=t, urb=urb, ev=b"C", xfer=2, ep=0x80, dev=dev, bus=bus))
            return (usb_record(f.data, t=t, urb=urb, ev=b"S", xfer=2, ep=0x00, dev=dev, bus=bus, setup=setup)
                    + usb_record(b"", t=t, urb=urb, ev=b"C", xfer=2, ep=0x00, dev=dev, bus=bus, urb_len=len(f.data)))
        ep = f.endpoint | (0x80 if f.direction == Direction.IN else 0)
        return usb_record(f.data, t=t, urb=urb, ev=b"C", xfer=int(f.transfer), ep=ep, dev=dev, bus=bus,
                          status=f.status)

    def write(self, frame: RawFrame) -> None:
        self.write_many((frame,))

    def write_many(self, frames: Iterable[RawFrame]) -> None:
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path}: the recording is closed")
            for f in frames:
                self._pending.append(self._records(f))
                self.frames += 1
        if self.clock() - self._last_flush >= self.flush_s:
            self.flush()

    # -- members ----------------------------------------------------------------------------------
    def _write_member(self, blob: bytes) -> None:
        member = gzip.compress(blob, compresslevel=self.compresslevel, mtime=0)
        self._f.write(member)  # one write: the member is on the file whole, or not at all
        self._f.flush()
        self.members += 1
        self.bytes_written += len(member)

    def flush(self, sync: bool = False) -> None:
        """Write what is pending as one gzip member (and ``fsync`` when due or asked)."""
        with self._lock:
            if self._closed:
                return
            now = self.clock()
            if self._pending:
                blob = b"".join(self._pending)
                self._pending.clear()
                self._write_member(blob)
            self._last_flush = now
            if sync or now - self._last_sync >= self.fsync_s:
                os.fsync(self._f.fileno())
                self._last_sync = now

    def _flusher(self) -> None:
        while not self._stop.wait(self.flush_s / 2):
            if self.clock() - self._last_flush >= self.flush_s:
                self.flush()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self.flush(sync=True)
        with self._lock:
            self._closed = True
            self._f.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
