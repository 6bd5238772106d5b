"""The OpenVR constants SteamVR Python code uses, with the values of Valve's ``openvr.h`` (as
pyopenvr exposes them): application types, tracking universes, device classes, tracking results,
device properties, event types, button ids, property errors.  Plain ints, like pyopenvr's."""

from __future__ import annotations

k_unTrackedDeviceIndex_Hmd = 0
k_unMaxTrackedDeviceCount = 64
k_unTrackedDeviceIndexOther = 0xFFFFFFFE
k_unTrackedDeviceIndexInvalid = 0xFFFFFFFF
k_unControllerStateAxisCount = 5
k_unMaxPropertyStringSize = 32 * 1024

# EVRApplicationType
VRApplication_Other = 0
VRApplication_Scene = 1
VRApplication_Overlay = 2
VRApplication_Background = 3
VRApplication_Utility = 4

# ETrackingUniverseOrigin
TrackingUniverseSeated = 0
TrackingUniverseStanding = 1
TrackingUniverseRawAndUncalibrated = 2

# ETrackedDeviceClass
TrackedDeviceClass_Invalid = 0
TrackedDeviceClass_HMD = 1
TrackedDeviceClass_Controller = 2
TrackedDeviceClass_GenericTracker = 3
TrackedDeviceClass_TrackingReference = 4
TrackedDeviceClass_DisplayRedirect = 5
TrackedDeviceClass_Max = 6

# ETrackedControllerRole
TrackedControllerRole_Invalid = 0
TrackedControllerRole_LeftHand = 1
TrackedControllerRole_RightHand = 2
TrackedControllerRole_OptOut = 3

# ETrackingResult
TrackingResult_Uninitialized = 1
TrackingResult_Calibrating_InProgress = 100
TrackingResult_Calibrating_OutOfRange = 101
TrackingResult_Running_OK = 200
TrackingResult_Running_OutOfRange = 201
TrackingResult_Fallback_RotationOnly = 300

# ETrackedDeviceProperty (the ones this runtime answers; see survive_py.openvr.system)
Prop_Invalid = 0
Prop_TrackingSystemName_String = 1000
Prop_ModelNumber_String = 1001
Prop_SerialNumber_String = 1002
Prop_RenderModelName_String = 1003
Prop_ManufacturerName_String = 1005
Prop_TrackingFirmwareVersion_String = 1006
Prop_HardwareRevision_String = 1007
Prop_DeviceIsWireless_Bool = 1010
Prop_DeviceIsCharging_Bool = 1011
Prop_DeviceBatteryPercentage_Float = 1012
Prop_DeviceProvidesBatteryStatus_Bool = 1026
Prop_DeviceClass_Int32 = 1029
Prop_RegisteredDeviceType_String = 1036
Prop_ControllerRoleHint_Int32 = 3007
Prop_ModeLabel_String = 4006
Prop_ControllerType_String = 7000

# ETrackedPropertyError
TrackedProp_Success = 0
TrackedProp_WrongDataType = 1
TrackedProp_WrongDeviceClass = 2
TrackedProp_BufferTooSmall = 3
TrackedProp_UnknownProperty = 4
TrackedProp_InvalidDevice = 5
TrackedProp_ValueNotProvidedByDevice = 7
TrackedProp_NotYetAvailable = 9

# EVREventType
VREvent_None = 0
VREvent_TrackedDeviceActivated = 100
VREvent_TrackedDeviceDeactivated = 101
VREvent_TrackedDeviceUpdated = 102
VREvent_ButtonPress = 200
VREvent_ButtonUnpress = 201
VREvent_ButtonTouch = 202
VREvent_ButtonUntouch = 203
VREvent_Quit = 700

# EVRButtonId
k_EButton_System = 0
k_EButton_ApplicationMenu = 1
k_EButton_Grip = 2
k_EButton_DPad_Left = 3
k_EButton_DPad_Up = 4
k_EButton_DPad_Right = 5
k_EButton_DPad_Down = 6
k_EButton_A = 7
k_EButton_ProximitySensor = 31
k_EButton_Axis0 = 32
k_EButton_Axis1 = 33
k_EButton_Axis2 = 34
k_EButton_Axis3 = 35
k_EButton_Axis4 = 36
k_EButton_SteamVR_Touchpad = 32
k_EButton_SteamVR_Trigger = 33
k_EButton_Dashboard_Back = 2
k_EButton_IndexController_A = 2
k_EButton_IndexController_B = 1
k_EButton_IndexController_JoyStick = 35
k_EButton_Max = 64

# EVRControllerAxisType
k_eControllerAxis_None = 0
k_eControllerAxis_TrackPad = 1
k_eControllerAxis_Joystick = 2
k_eControllerAxis_Trigger = 3

# EVRInitError (the ones this runtime raises)
VRInitError_None = 0
VRInitError_Init_HmdNotFound = 108
VRInitError_Init_NotInitialized = 109
VRInitError_Driver_Failed = 200


def ButtonMaskFromId(button_id: int) -> int:
    """The ``ulButtonPressed`` / ``ulButtonTouched`` bit of an ``EVRButtonId``."""
    return 1 << int(button_id)


__all__ = [k for k in list(globals()) if not k.startswith("_") and k != "annotations"]
