"""The exceptions OpenVR calls raise, named as pyopenvr's ``openvr.error_code`` names them, so that
``except openvr.error_code.TrackedPropertyError`` (or ``openvr.OpenVRError``) works unchanged.

Each carries ``error_value`` (the OpenVR error number) and a one-line message."""

from __future__ import annotations

from survive_py.openvr import constants as C


class OpenVRError(Exception):
    """An OpenVR call failed."""


class ErrorCode(OpenVRError):
    error_value = -1

    def __init__(self, message: str = "", error_value: int | None = None) -> None:
        super().__init__(message)
        if error_value is not None:
            self.error_value = error_value


class BufferTooSmallError(ErrorCode):
    pass


class TrackedPropertyError(ErrorCode):
    """A device property could not be read (``error_value``: an ``ETrackedPropertyError``)."""


class TrackedProp_WrongDataType(TrackedPropertyError):
    error_value = C.TrackedProp_WrongDataType


class TrackedProp_WrongDeviceClass(TrackedPropertyError):
    error_value = C.TrackedProp_WrongDeviceClass


class TrackedProp_UnknownProperty(TrackedPropertyError):
    error_value = C.TrackedProp_UnknownProperty


class TrackedProp_InvalidDevice(TrackedPropertyError):
    error_value = C.TrackedProp_InvalidDevice


class TrackedProp_ValueNotProvidedByDevice(TrackedPropertyError):
    error_value = C.TrackedProp_ValueNotProvidedByDevice


class TrackedProp_NotYetAvailable(TrackedPropertyError):
    error_value = C.TrackedProp_NotYetAvailable


class InitError(ErrorCode):
    """``init`` failed (``error_value``: an ``EVRInitError``)."""


class InitError_Init_HmdNotFound(InitError):
    """No device to track: no live device attached, or the capture holds none."""

    error_value = C.VRInitError_Init_HmdNotFound


class InitError_Init_NotInitialized(InitError):
    """An interface was asked for before ``init`` (or after ``shutdown``)."""

    error_value = C.VRInitError_Init_NotInitialized


class InitError_Driver_Failed(InitError):
    """The source could not be read: live USB unavailable, or the capture unreadable."""

    error_value = C.VRInitError_Driver_Failed
