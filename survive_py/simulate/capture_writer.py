"""The host's side of the USB traffic and the files: usbmon records (``survive_py.sources.pcap_writer``),
sorted by host time, written as ``OUT.pcap.gz`` with ``OUT.pcap.gz.usbdevs``.

Control transfers are recorded as usbmon shows them: a submission ('S') with the setup packet
(and, for a SET, the data) and a completion ('C') with the reply (GET) or nothing (SET).  Interrupt
IN reports are completions on endpoint ``0x80 | n``.

The start-up exchange follows the real captures in ``../shared/captures``:

* wired (28de:2300): SET ``04 00 00 00 00``, SET ``07 03 00 00 00``, GET 0x10, GET 0x11 until an
  empty chunk, the magics again, then the light mode (``04 01 ..`` for raw1 / LH2);
* RF (28de:2101): SET ``ff 96 10 ...``, ``ff 87 06 01 00 00 02 00 00`` (raw0), ``ff 87 03 00 01 00``,
  GET 0x01 (IMU range modes ``01 03 02``), GET 0x10/0x11, the magics again and, for LH2,
  ``ff 87 06 01 01 00 02 00 00`` (raw1).
"""

from __future__ import annotations

import struct
from pathlib import Path

from survive_py.sources.pcap_writer import usb_record, write_pcap

WIRED_VID_PID = (0x28DE, 0x2300)
RF_VID_PID = (0x28DE, 0x2101)
RF_MAGIC_POWER = bytes.fromhex("ff9610be5b325411cf8375538a086a5358d0b1")
RF_MAGIC_RAW0 = bytes.fromhex("ff8706010000020000")
RF_MAGIC_RAW1 = bytes.fromhex("ff8706010100020000")
RF_MAGIC_3 = bytes.fromhex("ff8703000100")
WIRED_MAGIC_1 = bytes.fromhex("0400000000")
WIRED_MAGIC_2 = bytes.fromhex("0703000000")
WIRED_RAW1 = bytes.fromhex("0401000000")


class CaptureWriter:
    """Collects usbmon records of one device (``bus``, ``address``) and writes them in time order."""

    def __init__(self, bus: int = 1, address: int = 7) -> None:
        self.bus = bus
        self.address = address
        self._recs: list[tuple[float, int, bytes]] = []
        self._urb = 0xFFFF888004000000
        self._n = 0

    def _add(self, t: float, rec: bytes) -> None:
        self._recs.append((round(t, 6), self._n, rec))
        self._n += 1

    def _next_urb(self) -> int:
        self._urb += 0xC0
        return self._urb

    def control_in(self, t: float, report_id: int, reply: bytes) -> float:
        """GET feature report ``report_id`` at host time ``t``; returns the time after it."""
        urb = self._next_urb()
        setup = struct.pack("<BBHHH", 0xA1, 1, 0x0300 | report_id, 0, 256)
        self._add(t, usb_record(b"", t=t, urb=urb, ev=b"S", xfer=2, ep=0x80, dev=self.address, bus=self.bus,
                                setup=setup, status=-115, urb_len=256))
        t += 0.00012
        self._add(t, usb_record(reply, t=t, urb=urb, ev=b"C", xfer=2, ep=0x80, dev=self.address, bus=self.bus))
        return t + 0.0012

    def control_out(self, t: float, data: bytes) -> float:
        """SET feature report ``data`` (its first byte is the report id)."""
        urb = self._next_urb()
        setup = struct.pack("<BBHHH", 0x21, 9, 0x0300 | data[0], 0, len(data))
        self._add(t, usb_record(data, t=t, urb=urb, ev=b"S", xfer=2, ep=0x00, dev=self.address, bus=self.bus,
                                setup=setup, status=-115))
        t += 0.0001
        self._add(t, usb_record(b"", t=t, urb=urb, ev=b"C", xfer=2, ep=0x00, dev=self.address, bus=self.bus,
                                urb_len=len(data)))
        return t + 0.0002

    def interrupt(self, t: float, endpoint: int, data: bytes) -> None:
        self._add(t, usb_record(data, t=t, urb=self._next_urb(), ev=b"C", xfer=1, ep=0x80 | endpoint,
                                dev=self.address, bus=self.bus))

    def __len__(self) -> int:
        return len(self._recs)

    def first_time_s(self) -> float:
        """Host time (s) of the earliest record: the pcap's first packet."""
        return min(t for t, _, _ in self._recs)

    def write(self, path: str | Path, vid_pid: tuple[int, int], codename: str) -> None:
        recs = [r for _, _, r in sorted(self._recs, key=lambda x: (x[0], x[1]))]
        write_pcap(path, recs, compress=str(path).endswith(".gz"))
        Path(str(path) + ".usbdevs").write_text(f"{vid_pid[0]} {vid_pid[1]} {self.bus} {self.address} {codename}\n")


def startup_exchange(w: CaptureWriter, t: float, blob: bytes, *, rf: bool, raw1: bool) -> float:
    """The host's start-up traffic from ``t``; returns the host time when it is done."""
    from survive_py.simulate.reports import config_chunks, config_first

    if rf:
        t = w.control_out(t, RF_MAGIC_POWER)
        t = w.control_out(t, RF_MAGIC_RAW0)
        t = w.control_out(t, RF_MAGIC_3)
        t = w.control_in(t, 0x01, b"\x01\x03\x02" + bytes(61))
    else:
        t = w.control_out(t, WIRED_MAGIC_1)
        t = w.control_out(t, WIRED_MAGIC_2)
    t = w.control_in(t, 0x10, config_first(len(blob)))
    for chunk in config_chunks(blob):
        t = w.control_in(t, 0x11, chunk)
    if rf:
        t = w.control_out(t, RF_MAGIC_POWER)
        t = w.control_out(t, RF_MAGIC_RAW0)
        t = w.control_out(t, RF_MAGIC_3)
        if raw1:
            t = w.control_out(t + 0.03, RF_MAGIC_RAW1)
    else:
        t = w.control_out(t, WIRED_MAGIC_1)
        t = w.control_out(t, WIRED_MAGIC_2)
        if raw1:
            t = w.control_out(t, WIRED_RAW1)
            t = w.control_out(t, WIRED_MAGIC_2)
    return t
