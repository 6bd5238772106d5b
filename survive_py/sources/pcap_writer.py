"""Writing usbmon captures (libpcap, linktype 220 or 189): the simulator and the tests write the very
bytes that ``survive_py.sources.pcap`` reads.  Timestamps are host seconds."""

from __future__ import annotations

import gzip
import struct


def pcap_header(linktype: int = 220) -> bytes:
    return struct.pack("<IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 256, linktype)


def usb_record(data: bytes, *, t: float = 0.0, urb: int = 1, ev: bytes = b"C", xfer: int = 1, ep: int = 0x81,
               dev: int = 5, bus: int = 1, setup: bytes | None = None, status: int = 0, linktype: int = 220,
               urb_len: int | None = None) -> bytes:
    """One pcap record of a usbmon event.  ``t`` is host seconds (rounded to the microsecond);
    ``urb_len`` is the URB's transfer length when it differs from the captured data (a GET
    submission asks for ``wLength`` bytes and carries none)."""
    flag_setup = 0 if setup is not None else ord("-")
    total_us = int(round(t * 1e6))
    sec, usec = divmod(total_us, 1_000_000)
    hdr = struct.pack("<QBBBBHbbqiiII8s", urb, ev[0], xfer, ep, dev, bus, flag_setup, 0, sec, usec, status,
                      len(data) if urb_len is None else urb_len, len(data), setup or b"\x00" * 8)
    if linktype == 220:
        hdr += struct.pack("<iiII", 0, 0, 0, 0)
    body = hdr + data
    return struct.pack("<IIII", sec, usec, len(body), len(body)) + body


def write_pcap(path, records: list[bytes], linktype: int = 220, compress: bool = True) -> None:
    """Write the records as a pcap (gzip-compressed when ``compress``).  The gzip header carries no
    file name and a zero time stamp, so equal records give equal bytes."""
    blob = pcap_header(linktype) + b"".join(records)
    if compress:
        with open(path, "wb") as raw, gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as f:
            f.write(blob)
    else:
        with open(path, "wb") as f:
            f.write(blob)
