"""The interface live USB/HID readers implement, so that a device on the desk and a capture on disk
go through the very same decoder.

A live source yields ``decoder.frames.RawFrame`` values exactly as ``UsbmonCapture`` does:
interrupt IN reports as they arrive, and the feature-report exchanges it performs (the
configuration read 0x10/0x11, IMU range 0x01, version 0x05, mode switches 0x04 / ``ff 87``) as
CONTROL frames with their setup packet, so that ``decoder.router.FrameRouter`` sees the same
traffic it sees in a usbmon capture.  A device that goes away mid-stream ends with a frame whose
``status`` is negative (``-errno``, e.g. -19 ENODEV), which the decoder turns into a
``Disconnect`` event.

The pyusb and hidapi readers are a later issue; they subclass ``LiveSource``.
"""

from __future__ import annotations

import abc
from collections.abc import Iterator
from dataclasses import dataclass

from decoder.frames import RawFrame


@dataclass(frozen=True)
class LiveDevice:
    """A lighthouse device found on the bus."""

    vid: int
    pid: int
    bus: int
    address: int
    serial: str = ""

    @property
    def key(self) -> str:
        """The frame ``device`` key, as usbmon captures name devices."""
        return f"{self.bus}:{self.address}"


class LiveSource(abc.ABC):
    """A source of raw frames from devices attached now.  Use as an iterator; ``close()`` stops."""

    @abc.abstractmethod
    def devices(self) -> list[LiveDevice]:
        """The devices this source reads."""

    @abc.abstractmethod
    def __iter__(self) -> Iterator[RawFrame]:
        """Frames in arrival order, starting with each device's configuration exchange."""

    def close(self) -> None:  # pragma: no cover - trivial default
        """Release the devices."""

    def __enter__(self) -> LiveSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ReplaySource(LiveSource):
    """A ``LiveSource`` over already captured frames (tests, and re-running a capture as if live)."""

    def __init__(self, frames: list[RawFrame], devices: list[LiveDevice]) -> None:
        self._frames = frames
        self._devices = devices

    def devices(self) -> list[LiveDevice]:
        return list(self._devices)

    def __iter__(self) -> Iterator[RawFrame]:
        return iter(self._frames)
