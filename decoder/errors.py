"""Typed errors and warnings of the decoder.

A malformed report never stops decoding: the decoder emits a ``MalformedReportWarning`` (with the
device, the report id and where the frame came from) and goes on with the next frame.
"""

from __future__ import annotations


class DecodeError(Exception):
    """Base of the decoder's errors."""


class ConfigError(DecodeError):
    """A device configuration that does not inflate or parse."""


class DecodeWarning(UserWarning):
    """Base of the decoder's warnings."""


class MalformedReportWarning(DecodeWarning):
    """A report that is too short, holds impossible values or has an unknown id."""

    def __init__(self, device: str, report_id: int, reason: str, offset: int = -1) -> None:
        self.device = device
        self.report_id = report_id
        self.reason = reason
        self.offset = offset
        where = f" (capture byte {offset})" if offset >= 0 else ""
        super().__init__(f"{device}: report 0x{report_id:02x}: {reason}{where}")


class UnknownReportWarning(MalformedReportWarning):
    """A report id the decoder does not know for this device class."""
