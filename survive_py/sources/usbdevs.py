"""The ``.usbdevs`` companion of a usbmon capture: one device a line, ``vid pid bus device codename``
(decimal), naming the devices whose traffic the capture holds."""

from __future__ import annotations

import os
from typing import NamedTuple


class UsbDeviceEntry(NamedTuple):
    vid: int
    pid: int
    bus: int
    address: int
    codename: str


def companion_path(capture: str | os.PathLike[str]) -> str:
    return os.fspath(capture) + ".usbdevs"


def read_usbdevs(path: str | os.PathLike[str]) -> list[UsbDeviceEntry]:
    """Parse a ``.usbdevs`` file; malformed lines raise ``ValueError`` naming the line."""
    entries = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            if len(parts) < 4:
                raise ValueError(f"{path}:{lineno}: expected 'vid pid bus device [codename]', got {line!r}")
            try:
                vid, pid, bus, addr = (int(p) for p in parts[:4])
            except ValueError:
                raise ValueError(f"{path}:{lineno}: non-numeric field in {line!r}") from None
            entries.append(UsbDeviceEntry(vid, pid, bus, addr, parts[4] if len(parts) > 4 else ""))
    return entries
