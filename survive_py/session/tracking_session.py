"""The background thread of a tracking session and the state it keeps per device.

:class:`TrackingSession` reads an :class:`~survive_py.session.sources.EventSource` in a thread and
feeds every event to :meth:`survive_py.tracking.tracker_pipeline.TrackerPipeline.push` (the
per-event path) with the fusion estimator's ``low_latency`` output: each keyframe as soon as it is
estimated (``filtered``) and an IMU prediction at every IMU sample (``predicted``), exactly the
records ``survive-py track --low-latency`` writes for the same capture.  When the source names a
capture, its stations are first surveyed from every still stop, as ``survive-py track`` does.

Kept per device (:class:`DeviceState`, read with :meth:`TrackingSession.devices`): the
configuration (serial, model, class), whether it is connected (a configuration seen and no
``disconnect`` since), the newest record with a pose and the newest status, the newest input state
(buttons, trigger, pad) and battery report.  :meth:`TrackingSession.subscribe` gives a queue of
:class:`SessionEvent` values: ``connected`` / ``disconnected`` / ``button`` / ``pose``.

When the stream ends every device is disconnected (a ``disconnected`` event each), as if unplugged.
"""

from __future__ import annotations

import atexit
import os
import threading
import time
import warnings
import weakref
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from survive_py.session.sources import TICKS_PER_SECOND, EventSource, SourceError
from survive_py.tracking.fusion_estimator import FusionOptions
from survive_py.tracking.pose_record import PoseRecord
from survive_py.tracking.tracker_pipeline import TrackerPipeline, TrackOptions

STARTUP_S = 1.0
"""The session counts as started (``wait_started`` returns) once any device's clock has advanced
this far (seconds) past its first event: by then the devices present at start have sent their
configurations (or the stream ended)."""

STARTUP_WALL_S = 10.0
"""... or after this much wall time of streaming (not counting the survey), whichever comes first."""

QUEUE_LIMIT = 200_000
"""Events a subscriber's queue holds; beyond it the oldest are dropped (``Subscription.dropped``)."""

EVENT_KINDS = ("connected", "disconnected", "button", "pose")


def low_latency_options(**overrides) -> TrackOptions:
    """The pipeline options of a session: fusion with the low-latency output (``track --low-latency``)."""
    return TrackOptions(fusion=FusionOptions(output="low_latency"), **overrides)


@dataclass(frozen=True)
class SessionOptions:
    """:param track: the tracker pipeline's options (default: ``track --low-latency``'s).
    :param survey: survey a capture source's stations first (as ``survive-py track``).
    :param stations: a loaded stations file (``solver.station_config.StationSet``) or None."""

    track: TrackOptions = field(default_factory=low_latency_options)
    survey: bool = True
    stations: object | None = None


STATIONS_ENV = "SURVIVE_PY_STATIONS"


def session_options_from_env() -> SessionOptions:
    """The default options, with the stations file ``SURVIVE_PY_STATIONS`` names (a survive-py
    stations file, ``track --save-stations``): its calibrations and poses are used from the start,
    as ``track --load-stations`` does (SteamVR's room set-up; without it a live session solves the
    stations from the first still stretch)."""
    path = os.environ.get(STATIONS_ENV, "").strip()
    if not path:
        return SessionOptions()
    from solver.station_config import StationConfigError, load_stations

    try:
        return SessionOptions(stations=load_stations(path))
    except (OSError, StationConfigError) as exc:
        raise SourceError(f"{STATIONS_ENV}={path}: {exc}") from None


@dataclass
class DeviceState:
    """One device as the session last saw it (a copy; see the module docstring).  ``record``: the
    newest record with a pose (``T_world_device`` maps the ``modelPoints`` frame into the tracking
    world, z up); ``status``: the newest record's status, pose or not; ``input``: the newest
    ``decoder.events.InputState``; ``input_count``: input reports so far; ``battery``: the newest
    ``decoder.events.Battery``."""

    name: str
    config: object | None = field(default=None, repr=False)
    connected: bool = False
    record: PoseRecord | None = None
    status: str = "no_pose_yet"
    input: object | None = None
    input_count: int = 0
    battery: object | None = None
    order: int = 0  # position in the order devices were first configured


@dataclass(frozen=True)
class StationState:
    """A base station with a pose: ``lighthouse`` key (LH1 0/1, LH2 channel), OOTX ``station_id``,
    ``generation``, ``T_world_station`` (station frame -> tracking world)."""

    lighthouse: int
    station_id: int | None
    generation: int
    T_world_station: object = field(repr=False)


class SessionEvent(NamedTuple):
    """``kind``: connected / disconnected / button / pose; ``timecode``: device clock, 48 MHz
    ticks (-1 when the stream ended); ``data``: the ``decoder.events.ButtonEvent`` or the
    ``PoseRecord`` (None otherwise)."""

    kind: str
    device: str
    timecode: int
    data: object = None


class Subscription:
    """A queue of :class:`SessionEvent` of some kinds, filled by the session thread."""

    def __init__(self, kinds: Iterable[str], limit: int = QUEUE_LIMIT) -> None:
        self.kinds = frozenset(kinds)
        unknown = self.kinds - set(EVENT_KINDS)
        if unknown:
            raise ValueError(f"unknown session event kinds {sorted(unknown)}; known: {EVENT_KINDS}")
        self._q: deque[SessionEvent] = deque()
        self._limit = limit
        self._cv = threading.Condition()
        self.dropped = 0
        self.closed = False

    def _put(self, evs: list[SessionEvent]) -> None:
        with self._cv:
            for e in evs:
                if e.kind in self.kinds:
                    if len(self._q) >= self._limit:
                        self._q.popleft()
                        self.dropped += 1
                    self._q.append(e)
            self._cv.notify_all()

    def _close(self) -> None:
        with self._cv:
            self.closed = True
            self._cv.notify_all()

    def get(self, timeout: float | None = None) -> SessionEvent | None:
        """The next event; waits up to ``timeout`` seconds (None: until one comes or the stream
        ends); None when there is none."""
        with self._cv:
            if not self._q and not self.closed and (timeout is None or timeout > 0):
                self._cv.wait_for(lambda: self._q or self.closed, timeout)
            return self._q.popleft() if self._q else None

    def get_nowait(self) -> SessionEvent | None:
        with self._cv:
            return self._q.popleft() if self._q else None


class TrackingSession:
    """Tracking over ``source`` in a background thread (see the module docstring).  ``start()``,
    then ``wait_started()``; ``close()`` stops.  ``error`` holds an exception that ended the thread,
    ``messages`` the pipeline's messages at the end, ``finished`` is set when the stream ended."""

    def __init__(self, source: EventSource, options: SessionOptions = SessionOptions()) -> None:
        self.source = source
        self.options = options
        self.error: BaseException | None = None
        self.messages: list[str] = []
        self.finished = threading.Event()
        self.started = threading.Event()
        self.pipeline: TrackerPipeline | None = None
        self._lock = threading.Lock()
        self._devices: dict[str, DeviceState] = {}
        self._stations: list[StationState] = []
        self._subs: list[Subscription] = []
        self._thread: threading.Thread | None = None
        self._first_tc: dict[str, int] = {}
        self._stream_t0: float | None = None
        self._stations_refreshed = 0.0
        self._closing = False

    # ------------------------------------------------------------------ control
    def start(self) -> TrackingSession:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="survive-py tracking", daemon=True)
            _RUNNING_SESSIONS.add(self)
            self._thread.start()
        return self

    def wait_started(self, timeout: float | None = None) -> bool:
        """Wait until the devices present at start are known (:data:`STARTUP_S`), the stream ended
        or failed; True unless ``timeout`` ran out first."""
        return self.started.wait(timeout)

    def close(self, timeout: float = 10.0) -> None:
        """Stop reading (the pipeline is not finished: what is still in the lag window is dropped)
        and wait up to ``timeout`` seconds for the thread to end."""
        self._closing = True
        self.source.close()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def join(self, timeout: float | None = None) -> bool:
        """Wait for the stream to end; True if it did."""
        return self.finished.wait(timeout)

    # ------------------------------------------------------------------ state (any thread)
    def devices(self) -> dict[str, DeviceState]:
        """A copy of every configured device's state, in the order they were first configured."""
        with self._lock:
            return {k: replace(v) for k, v in sorted(self._devices.items(), key=lambda kv: kv[1].order)}

    def device(self, name: str) -> DeviceState | None:
        with self._lock:
            d = self._devices.get(name)
            return None if d is None else replace(d)

    def stations(self) -> list[StationState]:
        """The base stations with a pose, by ``lighthouse`` key."""
        with self._lock:
            return list(self._stations)

    def subscribe(self, kinds: Iterable[str] = EVENT_KINDS, limit: int = QUEUE_LIMIT) -> Subscription:
        s = Subscription(kinds, limit)
        with self._lock:
            self._subs.append(s)
            if self.finished.is_set():
                s._close()
        return s

    # ------------------------------------------------------------------ the thread
    def _emit(self, evs: list[SessionEvent]) -> None:
        for s in self._subs:
            s._put(evs)

    def _run(self) -> None:
        try:
            src = self.source
            o = self.options
            pipe = TrackerPipeline(o.track, src.capture_path, o.stations)  # type: ignore[arg-type]
            if src.capture_path is not None and o.survey:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    pipe.survey(src.capture_path, o.stations)  # type: ignore[arg-type]
            self.pipeline = pipe
            self._stream_t0 = time.monotonic()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for ev in src.events():
                    kind = getattr(ev, "kind", None)
                    if kind in _STATE_KINDS:
                        self._on_state_event(kind, ev)
                    recs = pipe.push(ev)
                    if recs:
                        self._on_records(recs)
                    if not self.started.is_set():
                        self._check_started(ev)
                    if pipe.stopped or self._closing:
                        break
                if not self._closing:
                    self._on_records(pipe.finish())
            self.messages = list(pipe.messages)
            self._refresh_stations(force=True)
        except Exception as exc:  # reported through .error; the caller's thread decides
            self.error = exc
        finally:
            self._end_of_stream()

    def _check_started(self, ev) -> None:
        tc = getattr(ev, "timecode", None)
        if tc is not None:
            first = self._first_tc.setdefault(ev.device, tc)
            if tc - first >= STARTUP_S * TICKS_PER_SECOND:
                self.started.set()
                return
        if self._stream_t0 is not None and time.monotonic() - self._stream_t0 > STARTUP_WALL_S:
            self.started.set()

    def _on_state_event(self, kind: str, ev) -> None:
        name = ev.device
        out: list[SessionEvent] = []
        with self._lock:
            d = self._devices.get(name)
            if kind == "config":
                if d is None:
                    d = self._devices[name] = DeviceState(name, order=len(self._devices))
                d.config = ev.config
                if not d.connected:
                    d.connected = True
                    out.append(SessionEvent("connected", name, self._first_tc.get(name, -1)))
            elif d is None:
                return  # a device without a configuration is no tracked device (e.g. the HMD mainboard)
            elif kind == "disconnect":
                if d.connected:
                    d.connected = False
                    d.status = "disconnected"
                    out.append(SessionEvent("disconnected", name, ev.timecode))
            elif kind == "button":
                out.append(SessionEvent("button", name, ev.timecode, ev))
            elif kind == "input":
                d.input = ev
                d.input_count += 1
            elif kind == "battery":
                d.battery = ev
        if out:
            self._emit(out)
        if kind == "config":
            self._refresh_stations(force=True)

    def _on_records(self, recs: list[PoseRecord]) -> None:
        out: list[SessionEvent] = []
        with self._lock:
            for r in recs:
                d = self._devices.get(r.device)
                if d is None:
                    continue
                d.status = r.status
                if r.ok and r.T_world_device is not None:
                    d.record = r
                    out.append(SessionEvent("pose", r.device, int(r.timecode), r))
        if out:
            self._emit(out)
        self._refresh_stations()

    def _refresh_stations(self, force: bool = False) -> None:
        now = time.monotonic()
        pipe = self.pipeline
        if pipe is None or (not force and now - self._stations_refreshed < 0.5):
            return
        self._stations_refreshed = now
        st = [StationState(k, e.station_id, e.generation, e.T_world_station)
              for k, e in sorted(pipe.registry.entries.items()) if e.T_world_station is not None]
        with self._lock:
            self._stations = st

    def _end_of_stream(self) -> None:
        out: list[SessionEvent] = []
        with self._lock:
            for d in self._devices.values():
                if d.connected:
                    d.connected = False
                    d.status = "stream_ended"
                    out.append(SessionEvent("disconnected", d.name, -1))
        self._emit(out)
        with self._lock:
            subs = list(self._subs)
            self.finished.set()
        for s in subs:
            s._close()
        self.started.set()


_STATE_KINDS = frozenset({"config", "disconnect", "button", "input", "battery"})

_RUNNING_SESSIONS: weakref.WeakSet[TrackingSession] = weakref.WeakSet()


@atexit.register
def _close_running_sessions() -> None:
    """At interpreter exit, stop every session's thread first: a daemon thread killed inside
    GTSAM's C++ code would abort the process."""
    for s in list(_RUNNING_SESSIONS):
        s.close()
