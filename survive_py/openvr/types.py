"""The OpenVR value types as ctypes structures with OpenVR's field names and types, indexable as
pyopenvr's are: ``m[r][c]`` on an ``HmdMatrix34_t`` (3 rows, 4 columns: rotation | translation),
``v[i]`` on an ``HmdVector3_t``; ``str()`` prints the nested lists.  Arrays of them are ctypes
arrays (``(TrackedDevicePose_t * n)()``), as pyopenvr hands them out."""

from __future__ import annotations

from ctypes import Structure, Union, c_float, c_ubyte, c_uint32, c_uint64

openvr_bool = c_ubyte  # pyopenvr's choice: plays with Python's True / False
ENUM_TYPE = c_uint32
TrackedDeviceIndex_t = c_uint32
ETrackingResult = ENUM_TYPE
ETrackedDeviceClass = ENUM_TYPE
ETrackingUniverseOrigin = ENUM_TYPE
EVREventType = ENUM_TYPE


class _Indexable:
    """``obj[i]`` reads the structure's array field (``_array``); ``len``; ``str`` as lists."""

    _array = "v"

    def __getitem__(self, key):
        return getattr(self, self._array)[key]

    def __setitem__(self, key, value) -> None:
        getattr(self, self._array)[key] = value

    def __len__(self) -> int:
        return len(getattr(self, self._array))

    def __iter__(self):
        return iter(getattr(self, self._array))

    def _as_lists(self):
        a = getattr(self, self._array)
        return [list(r) for r in a] if hasattr(a[0], "__len__") else list(a)

    def __str__(self) -> str:
        return str(self._as_lists())

    __repr__ = __str__


class HmdMatrix34_t(_Indexable, Structure):
    """Row-major 3x4: ``m[r][0:3]`` the rotation's row r, ``m[r][3]`` the translation (metres).
    OpenVR: right-handed, +y up, +x right, -z forward."""

    _array = "m"
    _fields_ = [("m", (c_float * 4) * 3)]


class HmdMatrix33_t(_Indexable, Structure):
    _array = "m"
    _fields_ = [("m", (c_float * 3) * 3)]


class HmdVector3_t(_Indexable, Structure):
    _fields_ = [("v", c_float * 3)]


class HmdQuaternion_t(Structure):
    _fields_ = [("w", c_float), ("x", c_float), ("y", c_float), ("z", c_float)]


class TrackedDevicePose_t(Structure):
    """One device's pose: ``mDeviceToAbsoluteTracking`` (device frame -> universe), ``vVelocity``
    (m/s) and ``vAngularVelocity`` (rad/s), both in universe axes, ``eTrackingResult``,
    ``bPoseIsValid``, ``bDeviceIsConnected``."""

    _fields_ = [
        ("mDeviceToAbsoluteTracking", HmdMatrix34_t),
        ("vVelocity", HmdVector3_t),
        ("vAngularVelocity", HmdVector3_t),
        ("eTrackingResult", ETrackingResult),
        ("bPoseIsValid", openvr_bool),
        ("bDeviceIsConnected", openvr_bool),
    ]


class VRControllerAxis_t(Structure):
    _fields_ = [("x", c_float), ("y", c_float)]


class VRControllerState_t(Structure):
    """``ulButtonPressed`` / ``ulButtonTouched``: bit ``1 << EVRButtonId``; ``rAxis[0]`` pad or
    stick (x, y in [-1, 1]), ``rAxis[1].x`` trigger [0, 1], ``rAxis[2].x`` grip force [0, 1]."""

    _fields_ = [
        ("unPacketNum", c_uint32),
        ("ulButtonPressed", c_uint64),
        ("ulButtonTouched", c_uint64),
        ("rAxis", VRControllerAxis_t * 5),
    ]


class VREvent_Controller_t(Structure):
    _fields_ = [("button", c_uint32)]


class VREvent_Reserved_t(Structure):
    _fields_ = [(f"reserved{i}", c_uint64) for i in range(6)]


class VREvent_Data_t(Union):
    _fields_ = [("reserved", VREvent_Reserved_t), ("controller", VREvent_Controller_t)]


class VREvent_t(Structure):
    """``eventType`` (``VREvent_*``), ``trackedDeviceIndex``, ``eventAgeSeconds`` and ``data``
    (``data.controller.button`` for button events)."""

    _fields_ = [
        ("eventType", c_uint32),
        ("trackedDeviceIndex", TrackedDeviceIndex_t),
        ("eventAgeSeconds", c_float),
        ("data", VREvent_Data_t),
    ]
