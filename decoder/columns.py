"""Columnar events: one kind of event of one device as numpy arrays, the fast form of
``decoder.events`` for whole captures.

``EventColumns(kind, device, order, cols)``: ``cols`` maps each field name of the event class in
``decoder.events`` (same names, same units) to an array of length ``n``; vector fields are 2-D
(``accel_g`` (n, 3), ``raw`` (n, 6)).  ``order`` (int64) is the index, in capture order, of the
USB frame (or recording line) that produced each event, shifted left by 8 bits, plus the event's
position among that frame's events, so that columns of several kinds and the rare events that
travel as objects merge back into exact capture order (``in_order``).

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
    cls: type | None = None  # the event class, when it is not one of decoder.events


    def __len__(self) -> int:
        return len(self.order)

    def events(self) -> Iterator[object]:
        """The events as ``decoder.events`` objects, in column order."""
        cls = self.cls or EVENT_KINDS[self.kind]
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


def in_order(cols: Iterable[EventColumns], objs: Iterable[tuple[int, object]] = ()) -> list[object]:
    """Events of column batches and of ``(order key, event)`` pairs, as objects in capture order."""
    keyed: list[tuple[int, object]] = list(objs)
    for c in cols:
        if len(c):
            keyed.extend(zip(c.order.tolist(), c.events()))
    keyed.sort(key=lambda x: x[0])
    return [e for _, e in keyed]
