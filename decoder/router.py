"""Routes raw frames of many USB devices to one ``DeviceDecoder`` each, naming devices as
libsurvive does.  Frames of devices that are not lighthouse hardware are counted and dropped."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from decoder.device_decoder import DeviceDecoder
from decoder.devices import DeviceNamer, device_class, device_class_for_codename
from decoder.errors import MalformedReportWarning
import numpy as np

from decoder.columns import EventColumns
from decoder.frames import FrameBatch, RawFrame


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

    def _decoder(self, key: str, vid: int = 0, pid: int = 0) -> DeviceDecoder | None:
        dec = self.decoders.get(key, False)
        if dec is False:
            dec = self.add_device(key, vid, pid, key)
        return dec  # type: ignore[return-value]

    def feed_batch(self, batch: FrameBatch, controls: list[tuple[int, RawFrame]]
                   ) -> tuple[list[EventColumns], list[tuple[int, object]]]:
        """Decode a batch and its control frames (see ``DeviceDecoder.feed_batch``)."""
        cols: list[EventColumns] = []
        objs: list[tuple[int, object]] = []
        by_dev: dict[str, list[tuple[int, RawFrame]]] = {}
        for item in controls:
            by_dev.setdefault(item[1].device, []).append(item)
        keys = set(by_dev)
        rows_by_key: dict[str, np.ndarray] = {}
        if len(batch):
            for k, key in enumerate(batch.keys):
                rows_by_key[key] = np.nonzero(batch.device == k)[0]
            keys |= set(batch.keys)
        for key in keys:
            ctl = by_dev.get(key, [])
            vid, pid = (ctl[0][1].vid, ctl[0][1].pid) if ctl else (0, 0)
            dec = self._decoder(key, vid, pid)
            rows = rows_by_key.get(key, np.zeros(0, np.int64))
            if dec is None:
                self.unknown_devices[key] += len(rows) + len(ctl)
                continue
            c, o = dec.feed_batch(batch, rows, ctl)
            cols.extend(c)
            objs.extend(o)
        return cols, objs

    def feed(self, frame: RawFrame) -> list:
        dec = self.decoders.get(frame.device, False)
        if dec is False:
            dec = self.add_device(frame.device, frame.vid, frame.pid, frame.device)
        if dec is None:
            self.unknown_devices[frame.device] += 1
            return []
        return dec.feed(frame)
