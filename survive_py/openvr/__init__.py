"""survive-py as an OpenVR runtime for Python: the pyopenvr API that SteamVR Python code calls.

``import survive_py.openvr as openvr`` in place of ``import openvr`` is the only change a script
such as triad_openvr needs::

    import survive_py.openvr as openvr

    vr = openvr.init(openvr.VRApplication_Other)
    poses = vr.getDeviceToAbsoluteTrackingPose(openvr.TrackingUniverseStanding, 0, openvr.k_unMaxTrackedDeviceCount)
    for i in range(openvr.k_unMaxTrackedDeviceCount):
        if poses[i].bDeviceIsConnected:
            print(vr.getTrackedDeviceClass(i), vr.getStringTrackedDeviceProperty(i, openvr.Prop_SerialNumber_String))
    openvr.shutdown()

The devices come from live USB (the default) or, with ``SURVIVE_PY_SOURCE=CAPTURE``, from a capture
replayed in real time times ``SURVIVE_PY_REPLAY_SPEED``.  Frames, units and what each call returns:
``docs/openvr.md``; the modules: :mod:`~survive_py.openvr.runtime` (init), :mod:`~survive_py.openvr.system`
(``IVRSystem``), :mod:`~survive_py.openvr.types`, :mod:`~survive_py.openvr.constants`,
:mod:`~survive_py.openvr.universe` (the frames), :mod:`~survive_py.openvr.device_table` (indices,
classes, properties), :mod:`~survive_py.openvr.error_code`.
"""

from __future__ import annotations

from survive_py.openvr import error_code
from survive_py.openvr.constants import *
from survive_py.openvr.error_code import OpenVRError
from survive_py.openvr.runtime import VRSystem, init, session, shutdown
from survive_py.openvr.system import HapticsNotSupportedWarning, IVRSystem
from survive_py.openvr.types import (
                                     HmdMatrix33_t,
                                     HmdMatrix34_t,
                                     HmdQuaternion_t,
                                     HmdVector3_t,
                                     TrackedDeviceIndex_t,
                                     TrackedDevicePose_t,
                                     VRControllerAxis_t,
                                     VRControllerState_t,
                                     VREvent_Controller_t,
                                     VREvent_Data_t,
                                     VREvent_t,
)

__all__ = [
                                     "HapticsNotSupportedWarning",
                                     "HmdMatrix33_t",
                                     "HmdMatrix34_t",
                                     "HmdQuaternion_t",
                                     "HmdVector3_t",
                                     "IVRSystem",
                                     "OpenVRError",
                                     "TrackedDeviceIndex_t",
                                     "TrackedDevicePose_t",
                                     "VRControllerAxis_t",
                                     "VRControllerState_t",
                                     "VREvent_Controller_t",
                                     "VREvent_Data_t",
                                     "VREvent_t",
                                     "VRSystem",
                                     "error_code",
                                     "init",
                                     "session",
                                     "shutdown",
]
