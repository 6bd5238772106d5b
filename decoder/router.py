"""Routes raw frames of many USB devices to one ``DeviceDecoder`` each, naming devices as
libsurvive does.  A device no ``.usbdevs`` entry (or VID:PID) names is identified from its own
traffic (``decoder.device_identify``: its configuration and what its endpoints carry) and decoded
from then on, its earlier control frames replayed; frames of devices that are not lighthouse
hardware, or that never identify themselves, are counted (``unknown_devices``) and dropped."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

import numpy as np

from decoder.columns import EventColumns
from decoder.device_decoder import DeviceDecoder
from decoder.device_identify import DeviceIdentifier
from decoder.devices import DeviceNamer, device_class, device_class_for_codename
from decoder.errors import MalformedReportWarning
from decoder.frames import FrameBatch, RawFrame


class FrameRouter:
    """``feed(frame)`` -> events.  ``decoders`` maps the frame's device key to its decoder."""

    def __init__(self, on_warning: Callable[[MalformedReportWarning], None] | None = None) -> None:
        self.decoders: dict[str, DeviceDecoder | None] = {}
        self.namer = DeviceNamer()
        self.on_warning = on_warning
        self.unknown_devices: Counter[str] = Counter()
        self.pending: dict[str, DeviceIdentifier] = {}  # unnamed devices being identified
        self.identified: dict[str, str] = {}  # device key -> name, for devices named from their data

    @property
    def unidentified(self) -> dict[str, int]:
        """Device key -> frames dropped, of devices still unnamed (no ``.usbdevs`` entry and no
        configuration in the capture)."""
        return {k: n for k, n in self.unknown_devices.items() if k in self.pending}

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
            if dec is None:
                self.pending[key] = DeviceIdentifier()
        return dec  # type: ignore[return-value]

    def _identify(self, key: str, batch: FrameBatch, rows: np.ndarray, ctl: list[tuple[int, RawFrame]],
                  objs: list[tuple[int, object]]) -> DeviceDecoder | None:
        """Feed an unnamed device's frames of one batch to its identifier; once it is known, its
        decoder, with the control frames of earlier batches replayed into it (their events, such
        as the IMU range modes, appended to ``objs``)."""
        ident = self.pending[key]
        earlier = list(ident.controls)
        n_earlier = ident.reports_before
        for item in ctl:
            ident.see_control(item)
        if len(rows):
            lens = batch.data_len[rows]
            rows_with_data = rows[lens > 0]
            codes = (batch.endpoint[rows_with_data].astype(np.int64) & 0x7F) << 8 | batch.buf[
                batch.data_off[rows_with_data]]
            for code, n in zip(*np.unique(codes, return_counts=True)):
                ident.see_report(int(code) >> 8, int(code) & 0xFF, int(n))
        cls = ident.decide()
        if cls is None:
            return None
        dec = DeviceDecoder(self.namer.name(key, cls), cls, self.on_warning)
        self.decoders[key] = dec
        del self.pending[key]
        self.unknown_devices.pop(key, None)
        self.identified[key] = dec.name
        if n_earlier:
            dec.counters["before_config"] += n_earlier
        if earlier:
            _, replayed = dec.feed_batch(FrameBatch.empty(), np.zeros(0, np.int64), earlier)
            objs.extend(replayed)
        return dec

    def feed_batch(self, batch: FrameBatch, controls: list[tuple[int, RawFrame]]
                   ) -> tuple[list[EventColumns], list[tuple[int, object]]]:
        """Decode a batch and its control frames (see ``DeviceDecoder.feed_batch``)."""
        cols: list[EventColumns] = []
        objs: list[tuple[int, object]] = []
        by_dev: dict[str, list[tuple[int, RawFrame]]] = {}
        for item in controls:
            by_dev.setdefault(item[1].device, []).append(item)
        rows_by_key: dict[str, np.ndarray] = {}
        if len(batch):
            for k, key in enumerate(batch.keys):
                rows_by_key[key] = np.nonzero(batch.device == k)[0]
        # the batch's devices in its own order, then those with control frames only: an order that
        # does not depend on the string hash's per-process seed (a set's did, and with it which
        # device's columns came first, hence which device's still run set up the geometry)
        keys = list(dict.fromkeys([*(batch.keys if len(batch) else ()), *by_dev]))
        for key in keys:
            ctl = by_dev.get(key, [])
            vid, pid = (ctl[0][1].vid, ctl[0][1].pid) if ctl else (0, 0)
            dec = self._decoder(key, vid, pid)
            rows = rows_by_key.get(key, np.zeros(0, np.int64))
            if dec is None and key in self.pending:
                dec = self._identify(key, batch, rows, ctl, objs)
            if dec is None:
                self.unknown_devices[key] += len(rows) + len(ctl)
                continue
            c, o = dec.feed_batch(batch, rows, ctl)
            cols.extend(c)
            objs.extend(o)
        return cols, objs

    def feed(self, frame: RawFrame) -> list:
        if frame.device in self.decoders:
            dec = self.decoders[frame.device]
        else:
            dec = self.add_device(frame.device, frame.vid, frame.pid, frame.device)
        if dec is None:
            self.unknown_devices[frame.device] += 1
            return []
        return dec.feed(frame)
