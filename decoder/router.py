"""Routes raw frames of many USB devices to one ``DeviceDecoder`` each, naming devices as
libsurvive does.  Frames of devices that are not lighthouse hardware are counted and dropped."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from decoder.device_decoder import DeviceDecoder
from decoder.devices import DeviceNamer, device_class, device_class_for_codename
from decoder.errors import MalformedReportWarning
from decoder.frames import RawFrame


class FrameRouter:
    """``feed(frame)`` -> events.  ``decoders`` maps the frame's device key to its decoder."""

    def __init__(self, on_warning: Callable[[MalformedReportWarning], None] | None = None) -> None:
        self.decoders: dict[str, DeviceDecoder | None] = {}
        self.namer = DeviceNamer()
        self.on_warning = on_warning
        self.unknown_devices: Counter[str] = Counter()

    def add_device(self, key: str, vid: int, pid: int, codename: str = "") -> DeviceDecoder | None:
        cls = device_class(vid, pid) or (device_class_for_codename(codename) if codename else None)
        dec = None
        if cls is not None:
            dec = DeviceDecoder(self.namer.name(key, cls), cls, self.on_warning)
        self.decoders[key] = dec
        return dec

    def feed(self, frame: RawFrame) -> list:
        dec = self.decoders.get(frame.device, False)
        if dec is False:
            dec = self.add_device(frame.device, frame.vid, frame.pid, frame.device)
        if dec is None:
            self.unknown_devices[frame.device] += 1
            return []
        return dec.feed(frame)
