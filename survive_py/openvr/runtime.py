"""``init`` / ``shutdown`` / ``VRSystem()``: one tracking session per process, as one SteamVR runtime.

``init(applicationType)`` opens the source (``SURVIVE_PY_SOURCE``: live USB by default, or a
capture replayed at ``SURVIVE_PY_REPLAY_SPEED``), starts tracking in a background thread and
returns once the devices present at start are known (about one second of device time; a capture
is first surveyed for its stations, as ``survive-py track`` does).  ``SURVIVE_PY_DEVICE_FRAME``
(``head``, the default, or ``model``) picks the device frame poses are given in
(:mod:`survive_py.openvr.universe`); ``SURVIVE_PY_STATIONS`` names a stations file to start from.

Errors are pyopenvr's: ``error_code.InitError_Driver_Failed`` when the source cannot be opened
(live USB unavailable, no such capture), ``InitError_Init_HmdNotFound`` when it holds no device,
each with a one-line message saying what to do.
"""

from __future__ import annotations

import os
import threading

from survive_py.openvr import error_code as E
from survive_py.openvr.system import IVRSystem
from survive_py.openvr.universe import DEVICE_FRAMES

DEVICE_FRAME_ENV = "SURVIVE_PY_DEVICE_FRAME"

_lock = threading.Lock()
_session = None
_system: IVRSystem | None = None


def _device_frame() -> str:
    v = os.environ.get(DEVICE_FRAME_ENV, "head").strip().lower() or "head"
    if v not in DEVICE_FRAMES:
        raise E.InitError_Driver_Failed(f"{DEVICE_FRAME_ENV}={v!r}: must be one of {', '.join(DEVICE_FRAMES)}")
    return v


def init(applicationType, pStartupInfo=None) -> IVRSystem:
    """Start tracking (see the module docstring) and return the ``IVRSystem``.  A second ``init``
    without ``shutdown`` returns the running one."""
    global _session, _system
    from survive_py.session.sources import NoDeviceError, SourceError, source_from_env
    from survive_py.session.tracking_session import TrackingSession, session_options_from_env

    with _lock:
        if _system is not None:
            return _system
        frame = _device_frame()
        try:
            options = session_options_from_env()
            source = source_from_env()
        except NoDeviceError as exc:
            raise E.InitError_Init_HmdNotFound(str(exc)) from None
        except SourceError as exc:
            raise E.InitError_Driver_Failed(str(exc)) from None
        session = TrackingSession(source, options)
        system = IVRSystem(session, frame)  # subscribed before the first event
        session.start()
        session.wait_started()
        if session.error is not None and not session.devices():
            session.close()
            raise E.InitError_Driver_Failed(f"survive-py could not read {source.description}: "
                                            f"{type(session.error).__name__}: {session.error}")
        if not session.devices():
            session.close()
            raise E.InitError_Init_HmdNotFound(f"survive-py found no tracked device in {source.description}")
        system._sync(queue_events=False)
        _session, _system = session, system
        return system


def shutdown() -> None:
    """Stop tracking; interfaces handed out before raise ``InitError_Init_NotInitialized`` after."""
    global _session, _system
    with _lock:
        if _system is not None:
            _system._close()
        if _session is not None:
            _session.close()
        _session = _system = None


def VRSystem() -> IVRSystem:
    """The running ``IVRSystem`` (after ``init``)."""
    if _system is None:
        raise E.InitError_Init_NotInitialized("survive_py.openvr.init() has not been called")
    return _system


def session():
    """The running :class:`survive_py.session.tracking_session.TrackingSession` (a survive-py
    extension: its ``finished`` event, ``stations()``, ``messages``), or None."""
    return _session
