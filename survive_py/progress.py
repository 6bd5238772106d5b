"""Progress bars on stderr (tqdm), shown only when stderr is a terminal; the one-time notice that
numba is compiling the kernels."""

from __future__ import annotations

import os
import struct
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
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


class NoBar:
    """A progress bar that shows nothing: the part of tqdm's interface the commands use (``n``,
    ``update``, ``close``), without importing tqdm (a start-up cost) when stderr is no terminal."""

    def __init__(self) -> None:
        self.n = 0

    def update(self, n: int = 1) -> None:
        self.n += n

    def close(self) -> None:
        pass


def byte_bar(path: str, desc: str, enabled: bool | None = None) -> tqdm | NoBar:
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return NoBar()
    from tqdm import tqdm

    return tqdm(total=estimated_size(path), unit="B", unit_scale=True, desc=desc, file=sys.stderr, leave=False)


COMPILE_NOTICE = "survive-py: compiling kernels, first run only (10-30 s) ..."

_compile_listener = None


def announce_kernel_compiles() -> None:
    """Say once on stderr, when the first numba kernel with an on-disk cache is compiled rather than
    loaded from that cache, that the kernels are being compiled (a cold cache: the first run after an
    install or an upgrade takes 10-20 s more).  Numba's ``numba:compile`` event fires only on a cache
    miss, so a warm run says nothing; kernels without a cache (compiled on every run) are ignored.
    Idempotent; needs numba, so call it only where numba is imported anyway."""
    global _compile_listener
    if _compile_listener is not None:
        return
    from numba.core import event

    class _Announce(event.Listener):
        said = False

        def on_start(self, ev) -> None:
            if self.said:
                return
            data = ev.data if isinstance(ev.data, dict) else {}
            cache = getattr(data.get("dispatcher"), "_cache", None)
            if cache is None or type(cache).__name__ == "NullCache":
                return
            self.said = True
            if "tqdm" in sys.modules:  # a bar may be on the line: print above it
                sys.modules["tqdm"].tqdm.write(COMPILE_NOTICE, file=sys.stderr)
            else:
                print(COMPILE_NOTICE, file=sys.stderr)
            sys.stderr.flush()

        def on_end(self, ev) -> None:
            pass

    _compile_listener = _Announce()
    event.register("numba:compile", _compile_listener)
