"""Progress bars on stderr (tqdm), shown only when stderr is a terminal."""

from __future__ import annotations

import os
import struct
import sys

from tqdm import tqdm


def estimated_size(path: str) -> int:
    """Decompressed size of a file: the gzip trailer's ISIZE (mod 2**32) or the file size."""
    size = os.path.getsize(path)
    try:
        with open(path, "rb") as f:
            if f.read(2) == b"\x1f\x8b" and size >= 18:
                f.seek(-4, os.SEEK_END)
                isize = struct.unpack("<I", f.read(4))[0]
                return max(isize, size)
    except OSError:
        pass
    return size


def byte_bar(path: str, desc: str, enabled: bool | None = None) -> tqdm:
    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=estimated_size(path), unit="B", unit_scale=True, desc=desc, disable=not enabled,
                file=sys.stderr, leave=False)
