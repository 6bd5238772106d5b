"""Chunked, constant-memory reading of plain or gzip-compressed files.

``iter_chunks`` yields the decompressed bytes in chunks and raises a typed error *after* the
last good byte when the gzip stream is truncated or corrupt, so consumers deliver everything
before the fault.  Concatenated gzip members (as ``gzip`` writes on append) are followed.
Inflation uses ISA-L (the ``isal`` package, about 2.5x zlib's speed on these files, same stream
interface, GIL released) and falls back to the standard ``zlib`` where it is not installed.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Iterator

try:
    from isal import isal_zlib as _inflate
except ImportError:  # pragma: no cover - isal is a dependency; zlib gives the same bytes, slower
    _inflate = zlib

from survive_py.sources.errors import CorruptCaptureError, TruncatedCaptureError

GZIP_MAGIC = b"\x1f\x8b"
CHUNK_SIZE = 1 << 16


def is_gzip(path: str | os.PathLike[str]) -> bool:
    with open(path, "rb") as f:
        return f.read(2) == GZIP_MAGIC


def peek(path: str | os.PathLike[str], n: int = 64) -> bytes:
    """The first ``n`` decompressed bytes (fewer if the stream is shorter or broken early)."""
    out = bytearray()
    try:
        for chunk in iter_chunks(path, chunk_size=max(n, 4096)):
            out += chunk
            if len(out) >= n:
                break
    except (TruncatedCaptureError, CorruptCaptureError):
        pass
    return bytes(out[:n])


def iter_chunks(path: str | os.PathLike[str], chunk_size: int = CHUNK_SIZE,
                first_chunk_size: int | None = None) -> Iterator[bytes]:
    """Decompressed content of ``path``, read ``chunk_size`` file bytes at a time (the first read
    ``first_chunk_size``, if given: a consumer in another thread can start sooner)."""
    path = os.fspath(path)
    with open(path, "rb") as f:
        head = f.read(2)
        f.seek(0)
        if head != GZIP_MAGIC:
            size = first_chunk_size or chunk_size
            while chunk := f.read(size):
                yield chunk
                size = chunk_size
            return
        yield from _gunzip(f, path, chunk_size, first_chunk_size or chunk_size)


def _gunzip(f, path: str, chunk_size: int, first_chunk_size: int) -> Iterator[bytes]:
    dec = _inflate.decompressobj(wbits=31)
    produced = 0  # decompressed bytes delivered
    consumed = 0  # compressed bytes fed to finished members
    member_start = 0
    pending = f.read(first_chunk_size)
    while True:
        data = pending or f.read(chunk_size)
        pending = b""
        if not data:
            if dec.eof or (produced == 0 and consumed == 0 and member_start == 0 and not dec.unconsumed_tail):
                return
            raise TruncatedCaptureError(path, produced, "gzip stream ends before its end marker",
                                        compressed_offset=f.tell())
        try:
            out = dec.decompress(data)
        except (zlib.error, _inflate.error) as exc:
            raise CorruptCaptureError(path, produced, f"corrupt gzip data ({exc})",
                                      compressed_offset=member_start) from None
        if out:
            produced += len(out)
            yield out
        if dec.eof:
            rest = dec.unused_data
            consumed = f.tell() - len(rest)
            # Another member may follow (ignore trailing zero padding).
            if rest.strip(b"\x00") == b"":
                tail = f.read(chunk_size)
                if not tail.strip(b"\x00"):
                    return
                rest = tail
            if rest[:2] != GZIP_MAGIC:
                raise CorruptCaptureError(path, produced, "garbage after the gzip stream",
                                          compressed_offset=consumed)
            member_start = consumed
            dec = _inflate.decompressobj(wbits=31)
            pending = rest
