"""``IVRSystem``: the calls SteamVR Python code makes, answered from a running tracking session.

Signatures and return values follow pyopenvr: ``getDeviceToAbsoluteTrackingPose(origin,
predictedSecondsToPhotonsFromNow, trackedDevicePoseArray)`` fills a ctypes array of
``TrackedDevicePose_t`` you pass, or returns a new one of ``k_unMaxTrackedDeviceCount`` when you
pass anything else (a count, None); ``getControllerState(i)`` returns ``(ok, VRControllerState_t)``;
``pollNextEvent(event)`` fills a ``VREvent_t`` and returns True while events are queued; property
getters raise ``error_code.TrackedPropertyError`` subclasses as pyopenvr does.

The pose is the device's newest estimate (the newest IMU prediction or keyframe of the fusion
estimator's low-latency output, normally under 2 ms old), carried ``predictedSeconds`` ahead.  A
survive-py extension: the returned array carries ``survive_timecodes`` (per index, the device time
of the estimate, 48 MHz ticks, -1 for none) and ``survive_names`` (the device codename or
``lighthouse N``, None for an empty index).
"""

from __future__ import annotations

import ctypes
import threading
import warnings
from collections import deque

import numpy as np

from solver.se3 import Transform
from survive_py.openvr import constants as C
from survive_py.openvr import error_code as E
from survive_py.openvr.device_table import (
    BUTTON_ACTIONS,
    BUTTON_IDS,
    DeviceTable,
    button_mask,
    check_property_type,
    device_property,
    station_property,
)
from survive_py.openvr.types import (
    TrackedDeviceIndex_t,
    TrackedDevicePose_t,
    VRControllerState_t,
)
from survive_py.openvr.universe import device_state_in_universe, universe_rotation
from survive_py.tracking.pose_record import POSE_STATUSES

EVENT_QUEUE_LIMIT = 10_000  # VREvents kept for pollNextEvent; beyond it the oldest go

_RUNNING = frozenset(POSE_STATUSES) - {"imu_only"}
_IDENTITY = Transform.identity()


class HapticsNotSupportedWarning(UserWarning):
    """``triggerHapticPulse`` was called: survive-py sends nothing to the device."""


class IVRSystem:
    """See the module docstring.  Made by :func:`survive_py.openvr.init` / ``VRSystem()``."""

    def __init__(self, session, device_frame: str = "head") -> None:
        self._session = session
        self._device_frame = device_frame
        self._table = DeviceTable()
        self._sub = session.subscribe(("connected", "disconnected", "button"))
        self._events: deque[tuple[int, int, int]] = deque(maxlen=EVENT_QUEUE_LIMIT)  # (type, index, button)
        self._lock = threading.RLock()
        self._closed = False
        self._warned_error = False
        self._stations_known: set[int] = set()
        self._stations_gone = False  # the stream ended: stations are no longer connected
        self._sync(queue_events=False)  # what is there at start is there, not activated

    # ------------------------------------------------------------------ state
    def _sync(self, queue_events: bool = True) -> None:
        """Take the session's new connection and button events into the index table and queue."""
        s = self._session
        if s.error is not None and not self._warned_error:
            self._warned_error = True
            warnings.warn(f"survive-py: tracking stopped: {type(s.error).__name__}: {s.error}", RuntimeWarning,
                          stacklevel=3)
        devices = s.devices()
        for name, d in devices.items():  # in the order they were configured
            if self._table.index_of_device(name) is None:
                self._table.device_index(name, d.config)
        while (ev := self._sub.get_nowait()) is not None:
            i = self._table.index_of_device(ev.device)
            if i is None:
                d = devices.get(ev.device) or s.device(ev.device)
                i = self._table.device_index(ev.device, d.config if d is not None else None)
            if i is None:
                continue
            if ev.kind != "button" and not queue_events:  # present at start: there, not activated
                continue
            if ev.kind == "connected":
                self._events.append((C.VREvent_TrackedDeviceActivated, i, 0))
            elif ev.kind == "disconnected":
                self._events.append((C.VREvent_TrackedDeviceDeactivated, i, 0))
            elif ev.kind == "button":
                vr = BUTTON_IDS.get(int(ev.data.button))
                act = BUTTON_ACTIONS.get(ev.data.action)
                if vr is not None and act is not None:
                    self._events.append((act, i, vr))
        if self._stations_gone:
            return
        finished = s.finished.is_set()  # read first: the stations below are then the final ones
        for st in s.stations():
            if st.lighthouse not in self._stations_known:
                self._stations_known.add(st.lighthouse)
                i = self._table.station_index(st.lighthouse)
                if i is not None and queue_events:
                    self._events.append((C.VREvent_TrackedDeviceActivated, i, 0))
        if finished:  # the stream ended: the stations go too
            self._stations_gone = True
            if queue_events:
                for k in sorted(self._stations_known):
                    i = self._table.station_index(k)
                    if i is not None:
                        self._events.append((C.VREvent_TrackedDeviceDeactivated, i, 0))

    def _check_open(self) -> None:
        if self._closed:
            raise E.InitError_Init_NotInitialized("survive_py.openvr was shut down; call init() again")

    def _close(self) -> None:
        self._closed = True

    # ------------------------------------------------------------------ poses
    def getDeviceToAbsoluteTrackingPose(self, origin, predictedSecondsToPhotonsFromNow, trackedDevicePoseArray):
        """Poses of every index into ``trackedDevicePoseArray`` (a ctypes array of
        ``TrackedDevicePose_t``, any length up to 64), or a new array of 64; returns the array."""
        with self._lock:
            self._check_open()
            self._sync()
            M = universe_rotation(int(origin))
            dt = float(predictedSecondsToPhotonsFromNow or 0.0)
            if isinstance(trackedDevicePoseArray, ctypes.Array):
                poses = trackedDevicePoseArray
            else:
                poses = (TrackedDevicePose_t * C.k_unMaxTrackedDeviceCount)()
            n = min(len(poses), C.k_unMaxTrackedDeviceCount)
            devices = self._session.devices()
            stations = {st.lighthouse: st for st in self._session.stations()}
            timecodes = [-1] * n
            names: list[str | None] = [None] * n
            for i in range(n):
                p = poses[i]
                slot = self._table.slot(i)
                if slot is None:
                    ctypes.memset(ctypes.addressof(p), 0, ctypes.sizeof(p))
                    continue
                if slot.lighthouse is not None:
                    names[i] = f"lighthouse {slot.lighthouse}"
                    st = None if self._stations_gone else stations.get(slot.lighthouse)
                    self._fill_station(p, st, M)
                    continue
                names[i] = slot.name
                d = devices.get(slot.name)
                timecodes[i] = self._fill_device(p, d, M, dt)
            poses.survive_timecodes = timecodes
            poses.survive_names = names
            return poses

    @staticmethod
    def _set(p, R: np.ndarray, t: np.ndarray, v: np.ndarray, w: np.ndarray) -> None:
        m = p.mDeviceToAbsoluteTracking.m
        for r in range(3):
            row = m[r]
            row[0], row[1], row[2], row[3] = float(R[r, 0]), float(R[r, 1]), float(R[r, 2]), float(t[r])
            p.vVelocity.v[r] = float(v[r])
            p.vAngularVelocity.v[r] = float(w[r])

    def _fill_station(self, p, st, M: np.ndarray) -> None:
        if st is None or st.T_world_station is None:
            ctypes.memset(ctypes.addressof(p), 0, ctypes.sizeof(p))
            p.eTrackingResult = C.TrackingResult_Uninitialized
            p.bDeviceIsConnected = int(not self._stations_gone)
            return
        z = np.zeros(3)
        self._set(p, M @ st.T_world_station.R, M @ st.T_world_station.t, z, z)
        p.eTrackingResult = C.TrackingResult_Running_OK
        p.bPoseIsValid = 1
        p.bDeviceIsConnected = 1

    def _fill_device(self, p, d, M: np.ndarray, dt: float) -> int:
        """Fill one device's pose; returns the estimate's timecode (-1: none)."""
        rec = d.record if d is not None else None
        connected = d is not None and d.connected
        if rec is None:
            ctypes.memset(ctypes.addressof(p), 0, ctypes.sizeof(p))
            p.eTrackingResult = (C.TrackingResult_Uninitialized if d is None or d.status == "no_pose_yet"
                                 else C.TrackingResult_Calibrating_InProgress)
            p.bDeviceIsConnected = int(connected)
            return -1
        frame = d.config.T_trackref_head if self._device_frame == "head" and d.config is not None else _IDENTITY
        R, t, v, w = device_state_in_universe(rec.T_world_device, frame, rec.velocity_world, rec.angular_velocity_body,
                                              M, dt)
        self._set(p, R, t, v, w)
        running = d.status in _RUNNING
        p.bPoseIsValid = int(connected and d.status in POSE_STATUSES)
        p.eTrackingResult = C.TrackingResult_Running_OK if running and connected else C.TrackingResult_Running_OutOfRange
        p.bDeviceIsConnected = int(connected)
        return int(rec.timecode)

    # ------------------------------------------------------------------ devices
    def getTrackedDeviceClass(self, deviceIndex) -> int:
        """The index's ``ETrackedDeviceClass`` (``TrackedDeviceClass_Invalid`` if nothing was ever there)."""
        with self._lock:
            self._check_open()
            self._sync()
            slot = self._table.slot(deviceIndex)
            return C.TrackedDeviceClass_Invalid if slot is None else slot.device_class

    def isTrackedDeviceConnected(self, deviceIndex) -> bool:
        with self._lock:
            self._check_open()
            self._sync()
            slot = self._table.slot(deviceIndex)
            if slot is None:
                return False
            if slot.lighthouse is not None:
                return not self._stations_gone
            d = self._session.device(slot.name)
            return bool(d is not None and d.connected)

    def getSortedTrackedDeviceIndicesOfClass(self, trackedDeviceClass, trackedDeviceIndexArray=None,
                                             relativeToTrackedDeviceIndex=C.k_unTrackedDeviceIndex_Hmd):
        """``(count, array)`` of the connected indices of a class, by index (not sorted left to
        right: the relative device is ignored)."""
        with self._lock:
            self._check_open()
            self._sync()
            found = [i for i, s in sorted(self._table.slots.items()) if s.device_class == int(trackedDeviceClass)
                     and self.isTrackedDeviceConnected(i)]
            if not isinstance(trackedDeviceIndexArray, ctypes.Array):
                trackedDeviceIndexArray = (TrackedDeviceIndex_t * C.k_unMaxTrackedDeviceCount)()
            for k, i in enumerate(found[:len(trackedDeviceIndexArray)]):
                trackedDeviceIndexArray[k] = i
            return len(found), trackedDeviceIndexArray

    def getTrackedDeviceIndexForControllerRole(self, deviceType) -> int:
        with self._lock:
            self._check_open()
            self._sync()
            for i, s in sorted(self._table.slots.items()):
                if s.device_class == C.TrackedDeviceClass_Controller:
                    try:
                        if self.getInt32TrackedDeviceProperty(i, C.Prop_ControllerRoleHint_Int32) == int(deviceType):
                            return i
                    except E.TrackedPropertyError:
                        continue
            return C.k_unTrackedDeviceIndexInvalid

    def getControllerRoleForTrackedDeviceIndex(self, deviceIndex) -> int:
        try:
            return self.getInt32TrackedDeviceProperty(deviceIndex, C.Prop_ControllerRoleHint_Int32)
        except E.TrackedPropertyError:
            return C.TrackedControllerRole_Invalid

    # ------------------------------------------------------------------ properties
    def _property(self, deviceIndex, prop, kind: str):
        with self._lock:
            self._check_open()
            self._sync()
            slot = self._table.slot(deviceIndex)
            if slot is None:
                raise E.TrackedProp_InvalidDevice(f"no device at index {deviceIndex}")
            check_property_type(prop, kind)
            if slot.lighthouse is not None:
                st = next((s for s in self._session.stations() if s.lighthouse == slot.lighthouse), None)
                return station_property(slot, st, int(prop))
            d = self._session.device(slot.name)
            return device_property(slot, d, int(prop))

    def getStringTrackedDeviceProperty(self, deviceIndex, prop) -> str:
        """``Prop_*_String``: serial, model, manufacturer, render model, tracking system, mode label."""
        return self._property(deviceIndex, prop, "String")

    def getFloatTrackedDeviceProperty(self, deviceIndex, prop) -> float:
        return self._property(deviceIndex, prop, "Float")

    def getBoolTrackedDeviceProperty(self, deviceIndex, prop) -> bool:
        return self._property(deviceIndex, prop, "Bool")

    def getInt32TrackedDeviceProperty(self, deviceIndex, prop) -> int:
        return self._property(deviceIndex, prop, "Int32")

    # ------------------------------------------------------------------ input
    def getControllerState(self, controllerDeviceIndex):
        """``(ok, VRControllerState_t)``: ok is False for an index without a connected device.
        Buttons and touches as ``1 << EVRButtonId`` bits, ``rAxis[0]`` the pad or stick,
        ``rAxis[1].x`` the trigger, ``rAxis[2].x`` the grip force; ``unPacketNum`` counts the
        device's input reports."""
        with self._lock:
            self._check_open()
            self._sync()
            state = VRControllerState_t()
            slot = self._table.slot(controllerDeviceIndex)
            if slot is None or slot.name is None:
                return False, state
            d = self._session.device(slot.name)
            if d is None or not d.connected:
                return False, state
            inp = d.input
            state.unPacketNum = d.input_count
            if inp is not None:
                state.ulButtonPressed = button_mask(int(inp.buttons))
                state.ulButtonTouched = button_mask(int(inp.touches))
                if inp.pad_x is not None:
                    state.rAxis[0].x = float(inp.pad_x)
                if inp.pad_y is not None:
                    state.rAxis[0].y = float(inp.pad_y)
                if inp.trigger is not None:
                    state.rAxis[1].x = float(inp.trigger)
                if inp.grip_force is not None:
                    state.rAxis[2].x = float(inp.grip_force)
            return True, state

    def getControllerStateWithPose(self, origin, controllerDeviceIndex):
        """``(ok, state, pose)``: the state and the device's newest pose."""
        ok, state = self.getControllerState(controllerDeviceIndex)
        poses = self.getDeviceToAbsoluteTrackingPose(origin, 0.0, None)
        pose = TrackedDevicePose_t()
        i = int(controllerDeviceIndex)
        if 0 <= i < len(poses):
            ctypes.memmove(ctypes.addressof(pose), ctypes.addressof(poses[i]), ctypes.sizeof(pose))
        return ok, state, pose

    def pollNextEvent(self, event) -> bool:
        """Fill ``event`` (a ``VREvent_t``) with the next queued event; False when none is left.
        Events: ``VREvent_TrackedDeviceActivated`` / ``Deactivated`` (a device's configuration
        arrived / it went away or the stream ended; a station got its pose) and
        ``VREvent_ButtonPress`` / ``Unpress`` / ``Touch`` / ``Untouch`` (``data.controller.button``
        an ``EVRButtonId``).  Devices present when ``init`` returned are not announced; button
        events from the start of the stream are all queued."""
        with self._lock:
            self._check_open()
            self._sync()
            if not self._events:
                return False
            etype, index, button = self._events.popleft()
            ctypes.memset(ctypes.addressof(event), 0, ctypes.sizeof(event))
            event.eventType = etype
            event.trackedDeviceIndex = index
            event.eventAgeSeconds = 0.0
            event.data.controller.button = button
            return True

    def triggerHapticPulse(self, controllerDeviceIndex, axisId, durationMicroSec) -> None:
        """Not supported: survive-py sends nothing to the device (a warning says so, once)."""
        warnings.warn("survive_py.openvr: triggerHapticPulse does nothing (haptics are not supported)",
                      HapticsNotSupportedWarning, stacklevel=2)

    # ------------------------------------------------------------------ names
    @staticmethod
    def getEventTypeNameFromEnum(type_) -> str:
        return _name_of("VREvent_", int(type_))

    @staticmethod
    def getButtonIdNameFromEnum(buttonId) -> str:
        return _name_of("k_EButton_", int(buttonId))


def _name_of(prefix: str, value: int) -> str:
    for k, v in vars(C).items():
        if k.startswith(prefix) and v == value:
            return k
    return f"{prefix}Unknown_{value}"
