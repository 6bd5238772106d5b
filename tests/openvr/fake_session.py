"""A stand-in for TrackingSession with state set by the test (the parts IVRSystem reads)."""

from __future__ import annotations

import threading
from dataclasses import replace

from survive_py.session.tracking_session import DeviceState, SessionEvent, Subscription


class FakeSession:
    def __init__(self) -> None:
        self._devices: dict[str, DeviceState] = {}
        self._stations: list = []
        self._subs: list[Subscription] = []
        self.error = None
        self.finished = threading.Event()

    def add(self, name: str, config, **kw) -> DeviceState:
        d = self._devices[name] = DeviceState(name, config=config, connected=True, order=len(self._devices), **kw)
        self.emit(SessionEvent("connected", name, 0))
        return d

    def emit(self, *evs: SessionEvent) -> None:
        for s in self._subs:
            s._put(list(evs))

    def devices(self):
        return {k: replace(v) for k, v in self._devices.items()}

    def device(self, name):
        d = self._devices.get(name)
        return None if d is None else replace(d)

    def stations(self):
        return list(self._stations)

    def subscribe(self, kinds, limit: int = 1000) -> Subscription:
        s = Subscription(kinds, limit)
        self._subs.append(s)
        return s
