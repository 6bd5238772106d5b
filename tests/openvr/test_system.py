"""survive_py.openvr.system (IVRSystem) over a session whose state the test sets: indices and
classes, properties and their errors, poses in the standing universe, controller state, events."""

from __future__ import annotations

import ctypes
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from solver.se3 import Transform, so3_exp
from survive_py import openvr
from survive_py.session.tracking_session import SessionEvent, StationState
from survive_py.tracking.pose_record import PoseRecord

sys.path.insert(0, str(Path(__file__).parent))
from fake_session import FakeSession

HEAD = Transform(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.04, 0.05]))  # a tracker's head block


def config(serial, model, device_class, **raw):
    return SimpleNamespace(serial=serial, model=model, device_class=device_class, T_trackref_head=HEAD, raw=raw)


@pytest.fixture
def setup():
    s = FakeSession()
    s.add("T20", config("LHR-1", "VIVE Tracker Pro MV", "generic_tracker", manufacturer="HTC"))
    s.add("HMD", config("LHR-2", "Vive MV", "hmd", manufacturer="HTC", render_model="vr_hmd"))
    s.add("WM0", config("LHR-3", "Vive Controller MV", "controller"))
    vr = openvr.IVRSystem(s)
    return s, vr


def test_the_hmd_takes_index_zero_and_classes_come_from_the_configuration(setup):
    _s, vr = setup
    classes = {i: vr.getTrackedDeviceClass(i) for i in range(openvr.k_unMaxTrackedDeviceCount)}
    assert classes[0] == openvr.TrackedDeviceClass_HMD
    assert classes[1] == openvr.TrackedDeviceClass_GenericTracker  # first configured, first free index
    assert classes[2] == openvr.TrackedDeviceClass_Controller
    assert set(classes.values()) - {0} == {1, 2, 3} and sum(1 for c in classes.values() if c) == 3
    assert [vr.isTrackedDeviceConnected(i) for i in range(4)] == [True, True, True, False]
    n, arr = vr.getSortedTrackedDeviceIndicesOfClass(openvr.TrackedDeviceClass_Controller)
    assert n == 1 and arr[0] == 2


def test_properties_and_their_errors(setup):
    _s, vr = setup
    assert vr.getStringTrackedDeviceProperty(1, openvr.Prop_SerialNumber_String) == "LHR-1"
    assert vr.getStringTrackedDeviceProperty(0, openvr.Prop_ModelNumber_String) == "Vive MV"
    assert vr.getStringTrackedDeviceProperty(0, openvr.Prop_ManufacturerName_String) == "HTC"
    serial = vr.getStringTrackedDeviceProperty(1, openvr.Prop_SerialNumber_String)
    assert serial.decode("utf-8") == "LHR-1"  # code written for old pyopenvr's bytes runs too
    assert vr.getInt32TrackedDeviceProperty(2, openvr.Prop_DeviceClass_Int32) == openvr.TrackedDeviceClass_Controller
    assert vr.getBoolTrackedDeviceProperty(2, openvr.Prop_DeviceIsWireless_Bool) is True  # WM: through an RF dongle
    assert vr.getBoolTrackedDeviceProperty(1, openvr.Prop_DeviceIsWireless_Bool) is False
    with pytest.raises(openvr.error_code.TrackedProp_InvalidDevice):
        vr.getStringTrackedDeviceProperty(7, openvr.Prop_SerialNumber_String)
    with pytest.raises(openvr.error_code.TrackedProp_WrongDataType):
        vr.getFloatTrackedDeviceProperty(1, openvr.Prop_SerialNumber_String)
    with pytest.raises(openvr.error_code.TrackedProp_UnknownProperty):
        vr.getStringTrackedDeviceProperty(1, 123456)
    with pytest.raises(openvr.error_code.TrackedPropertyError):  # the WM0 configuration names none
        vr.getStringTrackedDeviceProperty(2, openvr.Prop_ManufacturerName_String)
    with pytest.raises(openvr.OpenVRError):  # a wired tracker sends no battery report
        vr.getFloatTrackedDeviceProperty(1, openvr.Prop_DeviceBatteryPercentage_Float)


def test_pose_is_the_head_frame_in_the_standing_universe(setup):
    s, vr = setup
    poses = vr.getDeviceToAbsoluteTrackingPose(openvr.TrackingUniverseStanding, 0, openvr.k_unMaxTrackedDeviceCount)
    assert len(poses) == 64 and not poses[1].bPoseIsValid and poses[1].bDeviceIsConnected
    assert poses[1].eTrackingResult == openvr.TrackingResult_Uninitialized
    R = so3_exp([0.3, -0.2, 1.1])
    T = Transform(R, np.array([1.0, 2.0, 0.5]))  # world z up
    v = np.array([0.1, 0.0, -0.2])
    w_body = np.array([0.0, 0.0, 0.5])
    s._devices["T20"].record = PoseRecord("T20", 4800, "predicted", True, T, velocity_world=v,
                                          angular_velocity_body=w_body, estimator="fusion")
    s._devices["T20"].status = "predicted"
    poses = vr.getDeviceToAbsoluteTrackingPose(openvr.TrackingUniverseStanding, 0, openvr.k_unMaxTrackedDeviceCount)
    p = poses[1]
    assert p.bPoseIsValid and p.eTrackingResult == openvr.TrackingResult_Running_OK
    m = np.array([[p.mDeviceToAbsoluteTracking[r][c] for c in range(4)] for r in range(3)])
    head_w = T @ HEAD
    # universe (x, y, z) = world (x, z, -y): up is +y
    M = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    assert np.abs(m[:, 3] - M @ head_w.t).max() < 1e-6
    assert np.abs(m[:, :3] - M @ head_w.R).max() < 1e-6
    w_world = R @ w_body
    v_head = v + np.cross(w_world, R @ HEAD.t)
    assert np.abs(np.array(list(p.vVelocity)) - M @ v_head).max() < 1e-6
    assert np.abs(np.array(list(p.vAngularVelocity)) - M @ w_world).max() < 1e-6
    assert poses.survive_timecodes[1] == 4800 and poses.survive_names[1] == "T20"
    # predicted 20 ms ahead: moved by the velocity, turned by the angular velocity
    ahead = vr.getDeviceToAbsoluteTrackingPose(openvr.TrackingUniverseStanding, 0.02, None)[1]
    m2 = np.array([[ahead.mDeviceToAbsoluteTracking[r][c] for c in range(4)] for r in range(3)])
    assert np.abs(m2[:, 3] - M @ (head_w.t + 0.02 * v_head)).max() < 1e-6
    assert np.abs(m2[:, :3] - M @ so3_exp(0.02 * w_world) @ head_w.R).max() < 1e-6
    # raw universe: the tracking world itself; a caller's own array is filled in place
    mine = (openvr.TrackedDevicePose_t * 3)()
    got = vr.getDeviceToAbsoluteTrackingPose(openvr.TrackingUniverseRawAndUncalibrated, 0, mine)
    assert got is mine and abs(mine[1].mDeviceToAbsoluteTracking[2][3] - head_w.t[2]) < 1e-6
    # lost: the last pose stays, no longer valid
    s._devices["T20"].status = "lost"
    p = vr.getDeviceToAbsoluteTrackingPose(openvr.TrackingUniverseStanding, 0, 64)[1]
    assert not p.bPoseIsValid and p.eTrackingResult == openvr.TrackingResult_Running_OutOfRange


def test_controller_state_maps_buttons_and_axes(setup):
    s, vr = setup
    ok, st = vr.getControllerState(2)
    assert ok and st.ulButtonPressed == 0 and st.unPacketNum == 0
    # decoder bits: 0 trigger, 1 trackpad, 6 menu
    s._devices["WM0"].input = SimpleNamespace(buttons=0b1000011, touches=0b10, trigger=0.75, pad_x=-0.5, pad_y=0.25,
                                              grip_force=None)
    s._devices["WM0"].input_count = 7
    ok, st = vr.getControllerState(2)
    assert ok and st.unPacketNum == 7
    assert st.ulButtonPressed == (openvr.ButtonMaskFromId(openvr.k_EButton_SteamVR_Trigger)
                                  | openvr.ButtonMaskFromId(openvr.k_EButton_SteamVR_Touchpad)
                                  | openvr.ButtonMaskFromId(openvr.k_EButton_ApplicationMenu))
    assert bool(st.ulButtonPressed >> 1 & 1) and bool(st.ulButtonTouched >> 32 & 1)  # as triad_openvr reads them
    assert (st.rAxis[1].x, st.rAxis[0].x, st.rAxis[0].y) == (0.75, -0.5, 0.25)
    assert vr.getControllerState(9)[0] is False


def test_events_activation_buttons_and_the_end(setup):
    s, vr = setup
    ev = openvr.VREvent_t()
    assert not vr.pollNextEvent(ev)  # devices there at start are not announced
    s.add("WM1", config("LHR-4", "Vive Controller MV", "controller"))
    s.emit(SessionEvent("button", "WM1", 100, SimpleNamespace(button=0, action="down")),
           SessionEvent("button", "WM1", 200, SimpleNamespace(button=0, action="up")),
           SessionEvent("button", "WM0", 300, SimpleNamespace(button=7, action="touch")))
    s._stations = [StationState(5, 0x1234ABCD, 2, Transform.identity())]
    got = []
    while vr.pollNextEvent(ev):
        got.append((ev.eventType, ev.trackedDeviceIndex, ev.data.controller.button))
    assert got == [(openvr.VREvent_TrackedDeviceActivated, 3, 0),
                   (openvr.VREvent_ButtonPress, 3, openvr.k_EButton_SteamVR_Trigger),
                   (openvr.VREvent_ButtonUnpress, 3, openvr.k_EButton_SteamVR_Trigger),
                   (openvr.VREvent_ButtonTouch, 2, openvr.k_EButton_Grip),
                   (openvr.VREvent_TrackedDeviceActivated, 4, 0)]
    assert vr.getTrackedDeviceClass(4) == openvr.TrackedDeviceClass_TrackingReference
    assert vr.getStringTrackedDeviceProperty(4, openvr.Prop_SerialNumber_String) == "LHB-1234ABCD"
    assert vr.getStringTrackedDeviceProperty(4, openvr.Prop_ModeLabel_String) == "6"  # LH2 channel 5, shown from 1
    p = vr.getDeviceToAbsoluteTrackingPose(openvr.TrackingUniverseStanding, 0, 64)[4]
    assert p.bPoseIsValid and p.eTrackingResult == openvr.TrackingResult_Running_OK
    # the stream ends: devices and stations go
    for name in ("T20", "HMD", "WM0", "WM1"):
        s._devices[name].connected = False
        s.emit(SessionEvent("disconnected", name, -1))
    s.finished.set()
    gone = set()
    while vr.pollNextEvent(ev):
        assert ev.eventType == openvr.VREvent_TrackedDeviceDeactivated
        gone.add(ev.trackedDeviceIndex)
    assert gone == {0, 1, 2, 3, 4}
    assert not any(vr.isTrackedDeviceConnected(i) for i in range(5))
    assert vr.getTrackedDeviceClass(4) == openvr.TrackedDeviceClass_TrackingReference  # still known


def test_haptics_warn_and_names(setup):
    _s, vr = setup
    with pytest.warns(openvr.HapticsNotSupportedWarning):
        vr.triggerHapticPulse(2, 0, 1000)
    assert vr.getEventTypeNameFromEnum(openvr.VREvent_ButtonPress) == "VREvent_ButtonPress"
    assert vr.getButtonIdNameFromEnum(openvr.k_EButton_Grip) in ("k_EButton_Grip", "k_EButton_Dashboard_Back",
                                                                  "k_EButton_IndexController_A")


def test_types_index_and_print_as_pyopenvr_does():
    m = openvr.HmdMatrix34_t()
    m[1][3] = 2.5
    assert m.m[1][3] == 2.5 and len(m) == 3 and len(m[0]) == 4
    assert str(m) == "[[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 2.5], [0.0, 0.0, 0.0, 0.0]]"
    v = openvr.HmdVector3_t()
    v[2] = 1.0
    assert list(v) == [0.0, 0.0, 1.0]
    assert ctypes.sizeof(openvr.VRControllerState_t) >= 4 + 8 + 8 + 5 * 8
