"""Columnar events: one kind of event of one device as numpy arrays, the fast form of
``decoder.events`` for whole captures.

``EventColumns(kind, device, order, cols)``: ``cols`` maps each field name of the event class in
``decoder.events`` (same names, same units) to an array of length ``n``; vector fields are 2-D
(``accel_g`` (n, 3), ``raw`` (n, 6)).  ``order`` (int64) is the index, in capture order, of the
USB frame (or recording line) that produced each event, so that columns of several kinds can be
merged back into capture order; events of one frame keep their order within a kind.

Column dtypes: ``timecode`` int64 (48 MHz ticks, 64-bit extended); ids and flags int16/int32;
``angle``, ``accel_g``, ``gyro_rad_s`` float64.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from decoder.events import EVENT_KINDS


@dataclass
class EventColumns:
    kind: str
    device: str
    order: np.ndarray
    cols: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.order)

    def events(self) -> Iterator[object]:
        """The events as ``decoder.events`` objects, in column order."""
        cls = EVENT_KINDS[self.kind]
        fields = cls._fields
        columns = []
        for f in fields:
            if f == "device":
                continue
            a = self.cols[f]
            columns.append([tuple(r) for r in a.tolist()] if a.ndim == 2 else a.tolist())
        dev = self.device
        for row in zip(*columns):
            yield cls(dev, *row)


def merge_in_order(batches: Iterable[EventColumns]) -> Iterator[object]:
    """Events of several column batches as objects, in capture order (stable within a frame)."""
    batches = [b for b in batches if len(b)]
    if not batches:
        return
    if len(batches) == 1:
        yield from batches[0].events()
        return
    objs: list[object] = []
    keys = []
    for i, b in enumerate(batches):
        objs.extend(b.events())
        keys.append(b.order * 64 + i)  # ties within a frame: by batch position
    order = np.argsort(np.concatenate(keys), kind="stable")
    for j in order.tolist():
        yield objs[j]
