"""A pysurvive-like Python API: a context whose iteration yields the poses and button events of
every device, for code written against libsurvive's Python bindings.

::

    from survive_py.context import Context

    with Context() as ctx:                     # SURVIVE_PY_SOURCE: live USB (default) or a capture
        for u in ctx:                          # until the stream ends (or ctx.close())
            if u.kind == "pose":
                print(u.device, u.timecode, u.position, u.quaternion_wxyz)
            elif u.kind == "button":
                print(u.device, u.button_name, u.action)

``Context(source=CAPTURE, speed=S)`` replays a capture instead (``speed=math.inf``: as fast as the
tracking runs).  Updates (:class:`PoseUpdate`, :class:`ButtonUpdate`, :class:`DeviceUpdate`) come
in the order the tracking produced them.  Poses are every record of the fusion estimator's
low-latency output (``survive-py track --low-latency``: each keyframe as first estimated and an IMU
prediction at every IMU sample).  Frames: the tracking world (z up from gravity, metres; see
``docs/tracking.md``); the device's ``modelPoints`` frame, as in ``track``'s output; quaternions
w-first.

libsurvive's own ``SimpleContext`` names (``Running()``, ``NextUpdated()``, ``Objects()``,
``NextEvent()``; objects with ``Name()``, ``Serial()``, ``Pose()``) are in :class:`SimpleContext`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from survive_py.session.sources import CaptureReplaySource, EventSource, source_from_env
from survive_py.session.tracking_session import (
    DeviceState,
    SessionOptions,
    TrackingSession,
    session_options_from_env,
)

BUTTON_NAMES = {0: "trigger", 1: "trackpad", 2: "thumbstick", 3: "system", 4: "a", 5: "b", 6: "menu", 7: "grip"}
"""The decoder's button ids (``decoder.events.ButtonEvent.button``) by name."""


class PoseUpdate(NamedTuple):
    """A device's pose: ``position`` (m) and ``quaternion_wxyz`` of its ``modelPoints`` frame in the
    tracking world; ``velocity`` (m/s, world axes) and ``angular_velocity`` (rad/s, body axes), None
    when not estimated; ``status`` (``filtered``, ``predicted``, ``imu_only``...); ``timecode``
    device clock, 48 MHz ticks; ``record`` the full ``PoseRecord``."""

    device: str
    timecode: int
    position: np.ndarray
    quaternion_wxyz: np.ndarray
    velocity: np.ndarray | None
    angular_velocity: np.ndarray | None
    status: str
    record: object
    kind: str = "pose"


class ButtonUpdate(NamedTuple):
    """A button changed: ``button`` the decoder's id, ``button_name`` (:data:`BUTTON_NAMES`),
    ``action`` ``down`` / ``up`` / ``touch`` / ``untouch``."""

    device: str
    timecode: int
    button: int
    button_name: str
    action: str
    kind: str = "button"


class DeviceUpdate(NamedTuple):
    """A device came (its configuration arrived) or went (``connected`` False; also at the end of
    the stream, ``timecode`` -1 then)."""

    device: str
    timecode: int
    connected: bool
    serial: str
    model: str
    device_class: str
    kind: str = "device"


Update = PoseUpdate | ButtonUpdate | DeviceUpdate


class Context:
    """A tracking session to iterate (see the module docstring).

    :param source: None (``SURVIVE_PY_SOURCE``), a capture path, or an
        :class:`~survive_py.session.sources.EventSource`.
    :param speed: replay speed for a capture (None: ``SURVIVE_PY_REPLAY_SPEED``, default 1).
    :param kinds: which updates to yield (``pose``, ``button``, ``device``).
    :param options: the session's options (pipeline, survey, stations); default: a stations file
        from ``SURVIVE_PY_STATIONS`` if set.
    """

    def __init__(self, source: str | os.PathLike[str] | EventSource | None = None, speed: float | None = None,
                 kinds: tuple[str, ...] = ("pose", "button", "device"), options: SessionOptions | None = None) -> None:
        src: EventSource
        if source is None:
            src = source_from_env(speed)
        elif isinstance(source, (str, os.PathLike)):
            src = CaptureReplaySource(source, 1.0 if speed is None else speed)
        else:
            src = source
        want = {"pose": ("pose",), "button": ("button",), "device": ("connected", "disconnected")}
        unknown = set(kinds) - set(want)
        if unknown:
            raise ValueError(f"unknown update kinds {sorted(unknown)}; known: pose, button, device")
        self.session = TrackingSession(src, options or session_options_from_env())
        self._sub = self.session.subscribe([k for kind in kinds for k in want[kind]])
        self.session.start()

    # -- iteration
    def __iter__(self) -> Iterator[Update]:
        while True:
            u = self.next_update(timeout=None)
            if u is None:
                return
            yield u

    def next_update(self, timeout: float | None = 0.0) -> Update | None:
        """The next update, waiting up to ``timeout`` seconds (None: until one comes); None when
        there is none (yet, or any more: see :meth:`running`)."""
        while True:
            ev = self._sub.get(timeout)
            if ev is None:
                self._raise_error()
                return None
            u = self._update(ev)
            if u is not None:
                return u

    def _update(self, ev) -> Update | None:
        if ev.kind == "pose":
            r = ev.data
            T = r.T_world_device
            return PoseUpdate(r.device, int(r.timecode), T.t.copy(), T.quat.copy(), r.velocity_world,
                              r.angular_velocity_body, r.status, r)
        if ev.kind == "button":
            b = ev.data
            return ButtonUpdate(b.device, int(b.timecode), int(b.button), BUTTON_NAMES.get(int(b.button), "unknown"),
                                b.action)
        d = self.session.device(ev.device)
        cfg = d.config if d is not None else None
        return DeviceUpdate(ev.device, int(ev.timecode), ev.kind == "connected", getattr(cfg, "serial", ""),
                            getattr(cfg, "model", ""), getattr(cfg, "device_class", ""))

    def _raise_error(self) -> None:
        err = self.session.error
        if err is not None and self.session.finished.is_set() and not getattr(self, "_raised", False):
            self._raised = True
            raise RuntimeError(f"survive-py tracking stopped: {type(err).__name__}: {err}") from err

    # -- state
    def running(self) -> bool:
        """True while the stream goes on or updates are still queued."""
        return not self.session.finished.is_set() or bool(self._sub._q)

    @property
    def dropped(self) -> int:
        """Updates dropped because they were not taken in time (the queue holds 200 000)."""
        return self._sub.dropped

    def devices(self) -> dict[str, DeviceState]:
        """Every configured device's state now."""
        return self.session.devices()

    def close(self) -> None:
        self.session.close()

    def __enter__(self) -> Context:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------- libsurvive's names
@dataclass
class SimplePose:
    """libsurvive's ``SurvivePose``: ``Pos`` [x, y, z] (m), ``Rot`` [w, x, y, z]."""

    Pos: list[float]
    Rot: list[float]


class SimpleObject:
    """One device, as libsurvive's ``SimpleObject``."""

    def __init__(self, ctx: SimpleContext, name: str) -> None:
        self._ctx = ctx
        self._name = name

    def Name(self) -> str:
        return self._name

    def Serial(self) -> str:
        d = self._ctx.context.session.device(self._name)
        return getattr(d.config, "serial", "") if d is not None else ""

    def Pose(self) -> tuple[SimplePose, float] | None:
        """``(pose, time in seconds of the device clock)`` of the newest pose, or None."""
        d = self._ctx.context.session.device(self._name)
        if d is None or d.record is None:
            return None
        T = d.record.T_world_device
        assert T is not None  # a record kept as the newest pose has one
        return SimplePose([float(v) for v in T.t], [float(v) for v in T.quat]), d.record.timecode / 48e6


class SimpleContext:
    """libsurvive's ``SimpleContext`` calls over a :class:`Context`.  ``args`` (libsurvive's
    command line) is accepted and ignored: the source comes from ``SURVIVE_PY_SOURCE`` or
    ``source``."""

    def __init__(self, args=None, source=None, speed: float | None = None) -> None:
        self.context = Context(source, speed)
        self._objects: dict[str, SimpleObject] = {}
        self._events: list[ButtonUpdate] = []
        self.context.session.wait_started()

    def Running(self) -> bool:
        return self.context.running()

    def Objects(self) -> list[SimpleObject]:
        for name in self.context.devices():
            self._objects.setdefault(name, SimpleObject(self, name))
        return list(self._objects.values())

    def NextUpdated(self, timeout: float = 0.05) -> SimpleObject | None:
        """The device of the next pose update (waits up to ``timeout`` s), or None; button
        updates met on the way are kept for :meth:`NextEvent`."""
        while True:
            u = self.context.next_update(timeout)
            if u is None:
                return None
            if isinstance(u, ButtonUpdate):
                self._events.append(u)
                continue
            if u.kind == "pose":
                return self._objects.setdefault(u.device, SimpleObject(self, u.device))

    def NextEvent(self) -> ButtonUpdate | None:
        """The oldest button update not yet taken, or None (does not wait; pose updates met on
        the way are passed over: ``Pose()`` gives the newest pose anyway)."""
        while not self._events:
            u = self.context.next_update(0.0)
            if u is None:
                return None
            if isinstance(u, ButtonUpdate):
                return u
        return self._events.pop(0)

    def Close(self) -> None:
        self.context.close()


__all__ = [
    "BUTTON_NAMES",
    "ButtonUpdate",
    "Context",
    "DeviceUpdate",
    "PoseUpdate",
    "SimpleContext",
    "SimpleObject",
    "SimplePose",
]
