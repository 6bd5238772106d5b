"""Typed errors and warnings of the capture sources. Each names the file and the byte offset."""

from __future__ import annotations


class CaptureError(Exception):
    """A capture could not be read (completely). ``offset`` is a byte offset into the
    decompressed stream (``-1`` when unknown), ``compressed_offset`` one into the file on disk."""

    def __init__(self, path: str, offset: int, reason: str, compressed_offset: int = -1) -> None:
        self.path = str(path)
        self.offset = offset
        self.compressed_offset = compressed_offset
        self.reason = reason
        where = f" at byte {offset}" if offset >= 0 else ""  # no offset: not a place in the stream
        if compressed_offset >= 0:
            where += f" (file byte {compressed_offset})"
        super().__init__(f"{self.path}: {reason}{where}")


class NotACaptureError(CaptureError):
    """The file is neither a usbmon pcap nor a libsurvive recording."""


class TruncatedCaptureError(CaptureError):
    """The stream ends early: a gzip stream without its end, or a record cut short.
    Every complete record before ``offset`` has been delivered."""


class CorruptCaptureError(CaptureError):
    """The stream holds bytes that cannot be decoded (bad gzip data or checksum, an impossible
    record header). Every complete record before ``offset`` has been delivered."""


class CompanionFileError(CaptureError):
    """A capture's companion file (its ``.usbdevs``) cannot be read: ``path`` is the companion,
    ``offset`` -1; the message names the line."""


class CaptureWarning(UserWarning):
    """A recoverable problem in a capture (a malformed record that was skipped)."""


class SkippedBytesWarning(CaptureWarning):
    """A stretch of the decompressed stream that held no plausible record (a damaged record header,
    say) was skipped, and reading went on at the next plausible record.  ``offset`` is its first
    byte, ``end`` the byte after it (both in the decompressed stream), ``n_bytes`` its length."""

    def __init__(self, path: str, offset: int, end: int, note: str = "") -> None:
        self.path = str(path)
        self.offset = offset
        self.end = end
        self.n_bytes = end - offset
        what = f"{self.n_bytes} bytes skipped at bytes {offset}-{end} of the decompressed stream"
        super().__init__(f"{self.path}: {what}" + (f" ({note})" if note else ""))
