"""Where a tracking session's decoded events come from.

An :class:`EventSource` yields decoded events (``decoder.events`` objects, in arrival order) and may
name a capture file (``capture_path``) that the pipeline can survey for the station geometry and read
companions beside.  Two sources:

* :class:`CaptureReplaySource`: a capture replayed in real time, multiplied by ``speed`` (a large
  speed replays as fast as the pipeline takes the events).  Events are released by their device
  time: each device's 48 MHz clock is anchored to the replay clock when the device is first seen
  (device clocks are independent of each other), so a device that joins later joins at the replay
  time it appeared.
* :class:`LiveUsbSource`: devices on the USB bus, through the live reader's entry point
  :data:`LIVE_ENTRY_POINT` (imported lazily; built on another branch), whose frames go through the
  same decoder as a capture's.

:func:`source_from_env` chooses: ``SURVIVE_PY_SOURCE`` unset, empty or ``live`` is live USB;
anything else is a capture path, replayed at ``SURVIVE_PY_REPLAY_SPEED`` (default 1).
"""

from __future__ import annotations

import importlib
import math
import os
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from typing import Protocol

from solver.units import TICKS_PER_SECOND

SOURCE_ENV = "SURVIVE_PY_SOURCE"
SPEED_ENV = "SURVIVE_PY_REPLAY_SPEED"

LIVE_ENTRY_POINT = ("survive_py.pipeline", "open_live")
"""Module and function of the live USB reader (built on the ``wt-live`` branch):
``open_live(light=True)`` -> a ``Capture`` over the devices on the bus (``events()`` decoded,
``source.devices()``, ``source.close()``); it raises ``RuntimeError`` (no libusb backend) or
``OSError`` when the bus cannot be read."""

REANCHOR_S = 30.0
"""A device clock that jumps more than this (seconds) ahead of the replay clock is anchored again (a
device reconnected with a new clock, a damaged timecode): the replay does not sleep on it.  Shorter
gaps (a device that paused) are replayed as they happened."""


class SourceError(Exception):
    """The source cannot be opened (one line, saying what to do)."""


class LiveUnavailableError(SourceError):
    """Live USB reading is not available in this installation."""


class NoDeviceError(SourceError):
    """Live USB reading works but no lighthouse device is attached."""


class EventSource(Protocol):
    """Decoded events in arrival order.  ``capture_path``: a capture file behind the events (the
    pipeline surveys it and reads its companions), or None for a live source.  ``close()`` ends
    ``events()`` early (from another thread)."""

    description: str
    capture_path: str | None

    def events(self) -> Iterator[object]: ...

    def close(self) -> None: ...


class ReplayClock:
    """Device time to replay time (seconds since the replay started) and the pacing to wall time.

    ``release(device, timecode)`` returns the replay time of an event of ``device`` at ``timecode``
    (48 MHz ticks) and waits until ``wall start + replay time / speed`` (not at all when behind or
    less than 1 ms ahead)."""

    def __init__(self, speed: float, wait: Callable[[float], object] = time.sleep,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (speed > 0) or math.isnan(speed):
            raise ValueError(f"replay speed must be positive, got {speed!r}")
        self.speed = float(speed)
        self.replay_s = 0.0  # the newest event's replay time
        self._offset: dict[str, float] = {}  # device -> replay time minus device time, seconds
        self._wait = wait  # sleeps that long (seconds); an Event's wait() lets close() end it early
        self._clock = clock
        self._start = clock()

    def release(self, device: str, timecode: int) -> float:
        t_dev = timecode / TICKS_PER_SECOND
        off = self._offset.get(device)
        if off is None or t_dev + off > self.replay_s + REANCHOR_S:
            off = self._offset[device] = self.replay_s - t_dev
        t = t_dev + off
        if t > self.replay_s:
            self.replay_s = t
            if math.isfinite(self.speed):
                due = self._start + t / self.speed
                ahead = due - self._clock()
                if ahead > 1e-3:
                    self._wait(ahead)
        return t


class CaptureReplaySource:
    """A capture file replayed in real time times ``speed`` (``math.inf``: as fast as it is read)."""

    def __init__(self, path: str | os.PathLike[str], speed: float = 1.0) -> None:
        from survive_py.pipeline import open_capture
        from survive_py.sources.errors import NotACaptureError

        self.capture_path: str | None = os.fspath(path)
        self.description = f"capture {self.capture_path}"
        try:
            self.capture = open_capture(self.capture_path, light=True)
        except NotACaptureError as exc:
            raise SourceError(f"{SOURCE_ENV}: {exc}") from None
        self._stop = threading.Event()
        self.clock = ReplayClock(speed, self._stop.wait)

    @property
    def fault(self):
        """The capture's truncation or corruption error after the replay, or None."""
        return self.capture.fault

    def events(self) -> Iterator[object]:
        from survive_py.sources.errors import CaptureWarning

        release = self.clock.release
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CaptureWarning)
            for ev in self.capture.events():
                if self._stop.is_set():
                    return
                tc = getattr(ev, "timecode", None)
                if tc is not None:
                    release(ev.device, tc)  # type: ignore[attr-defined]
                yield ev

    def close(self) -> None:
        self._stop.set()


class LiveUsbSource:
    """Devices attached now, through the live reader's decoded form (:data:`LIVE_ENTRY_POINT`):
    ``open_live(light=True)`` gives a capture-like object whose ``events()`` are decoded (light
    included, as a file's) and whose ``source`` lists the devices (``devices()``) and stops
    (``close()``).  Devices plugged in later appear as they do in that reader."""

    capture_path: str | None = None

    def __init__(self) -> None:
        mod_name, fn_name = LIVE_ENTRY_POINT
        try:
            opener = getattr(importlib.import_module(mod_name), fn_name)
        except (ImportError, AttributeError):
            raise LiveUnavailableError(
                f"live USB reading is not available in this installation ({mod_name}.{fn_name} is missing); "
                f"set {SOURCE_ENV}=CAPTURE to replay a capture") from None
        try:
            self.capture = opener(light=True)
        except (OSError, RuntimeError) as exc:  # no libusb backend, no access
            raise LiveUnavailableError(f"live USB reading failed: {exc}; set {SOURCE_ENV}=CAPTURE to replay a "
                                       "capture") from None
        devices = self.capture.source.devices()
        if not devices:
            self.capture.source.close()
            raise NoDeviceError(f"no lighthouse device found on USB; set {SOURCE_ENV}=CAPTURE to replay a capture")
        self.devices = devices
        self.description = "live USB (" + ", ".join(f"{d.vid:04x}:{d.pid:04x}" for d in devices) + ")"
        self._stop = threading.Event()

    def events(self) -> Iterator[object]:
        for ev in self.capture.events():
            if self._stop.is_set():
                return
            yield ev

    def close(self) -> None:
        self._stop.set()
        self.capture.source.close()


def replay_speed_from_env() -> float:
    """``SURVIVE_PY_REPLAY_SPEED`` as a positive number (``inf`` allowed), default 1."""
    raw = os.environ.get(SPEED_ENV, "").strip()
    if not raw:
        return 1.0
    try:
        v = float(raw)
    except ValueError:
        v = float("nan")
    if not (v > 0):
        raise SourceError(f"{SPEED_ENV}={raw!r}: must be a positive number (e.g. 1, 10, inf)")
    return v


def source_from_env(speed: float | None = None) -> EventSource:
    """The source named by ``SURVIVE_PY_SOURCE`` (see the module docstring)."""
    name = os.environ.get(SOURCE_ENV, "").strip()
    if name.lower() in ("", "live", "usb"):
        return LiveUsbSource()
    if not os.path.isfile(name):
        raise SourceError(f"{SOURCE_ENV}={name}: no such capture file")
    return CaptureReplaySource(name, replay_speed_from_env() if speed is None else speed)
