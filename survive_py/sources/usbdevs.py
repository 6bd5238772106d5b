"""The ``.usbdevs`` companion of a usbmon capture: one device a line, ``vid pid bus device codename``
(decimal), naming the devices whose traffic the capture holds."""

from __future__ import annotations

import os
from typing import NamedTuple

from survive_py.sources.errors import CompanionFileError


class UsbDeviceEntry(NamedTuple):
    vid: int
    pid: int
    bus: int
    address: int
    codename: str


def companion_path(capture: str | os.PathLike[str]) -> str:
    return os.fspath(capture) + ".usbdevs"


def read_usbdevs(path: str | os.PathLike[str]) -> list[UsbDeviceEntry]:
    """Parse a ``.usbdevs`` file; a malformed line raises ``CompanionFileError`` naming it (a
    ``CaptureError``, as every unreadable input of a capture)."""
    entries = []
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError as exc:
        raise CompanionFileError(os.fspath(path), -1, f"cannot be read ({exc.strerror})") from None
    for lineno, line in enumerate(lines, 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        where = f"line {lineno}"
        if len(parts) < 4:
            raise CompanionFileError(os.fspath(path), -1,
                                     f"{where}: expected 'vid pid bus device [codename]', got {line.strip()!r}")
        try:
            vid, pid, bus, addr = (int(p) for p in parts[:4])
        except ValueError:
            raise CompanionFileError(os.fspath(path), -1, f"{where}: non-numeric field in {line.strip()!r} "
                                     "(expected 'vid pid bus device [codename]', decimal)") from None
        entries.append(UsbDeviceEntry(vid, pid, bus, addr, parts[4] if len(parts) > 4 else ""))
    return entries
