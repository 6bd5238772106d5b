"""A SteamVR tracking script in the style of triad_openvr (written for these tests).

It uses pyopenvr's API only; ``import survive_py.openvr as openvr`` is the one line that differs
from the same script on SteamVR.  Run: ``python3 triad_style_script.py SECONDS``.  It lists the
devices it finds, samples every device's pose until no device is left (or SECONDS pass), polls the
events, and prints one JSON object per line: ``{"found": ...}`` per device, ``{"sample": ...}``
per pose, ``{"event": ...}`` per event, ``{"inputs": ...}`` per controller read.
"""

import json
import math
import sys
import time

from survive_py import openvr


def convert_to_quaternion(pose_mat):
    r_w = math.sqrt(abs(1 + pose_mat[0][0] + pose_mat[1][1] + pose_mat[2][2])) / 2
    r_x = (pose_mat[2][1] - pose_mat[1][2]) / (4 * r_w)
    r_y = (pose_mat[0][2] - pose_mat[2][0]) / (4 * r_w)
    r_z = (pose_mat[1][0] - pose_mat[0][1]) / (4 * r_w)
    return [pose_mat[0][3], pose_mat[1][3], pose_mat[2][3], r_w, r_x, r_y, r_z]


class tracked_device:
    def __init__(self, vr_obj, index, device_class):
        self.vr = vr_obj
        self.index = index
        self.device_class = device_class

    def get_serial(self):
        return self.vr.getStringTrackedDeviceProperty(self.index, openvr.Prop_SerialNumber_String)

    def get_model(self):
        return self.vr.getStringTrackedDeviceProperty(self.index, openvr.Prop_ModelNumber_String)

    def get_pose_matrix(self, pose):
        if pose[self.index].bPoseIsValid:
            return pose[self.index].mDeviceToAbsoluteTracking
        return None

    def get_controller_inputs(self):
        result, state = self.vr.getControllerState(self.index)
        return {"ok": bool(result), "unPacketNum": state.unPacketNum, "trigger": state.rAxis[1].x,
                "trackpad_x": state.rAxis[0].x, "trackpad_y": state.rAxis[0].y,
                "ulButtonPressed": state.ulButtonPressed, "ulButtonTouched": state.ulButtonTouched,
                "menu_button": bool(state.ulButtonPressed >> 1 & 1),
                "trackpad_pressed": bool(state.ulButtonPressed >> 32 & 1)}


class tracking_reference(tracked_device):
    def get_mode(self):
        return self.vr.getStringTrackedDeviceProperty(self.index, openvr.Prop_ModeLabel_String).decode("utf-8").upper()


class triad_style_vr:
    def __init__(self):
        self.vr = openvr.init(openvr.VRApplication_Other)
        self.vrsystem = openvr.VRSystem()
        self.object_names = {"Tracking Reference": [], "HMD": [], "Controller": [], "Tracker": []}
        self.devices = {}
        self.device_index_map = {}
        poses = self.vr.getDeviceToAbsoluteTrackingPose(openvr.TrackingUniverseStanding, 0,
                                                        openvr.k_unMaxTrackedDeviceCount)
        for i in range(openvr.k_unMaxTrackedDeviceCount):
            if poses[i].bDeviceIsConnected:
                self.add_tracked_device(i)

    def get_pose(self):
        return self.vr.getDeviceToAbsoluteTrackingPose(openvr.TrackingUniverseStanding, 0,
                                                       openvr.k_unMaxTrackedDeviceCount)

    def poll_vr_events(self):
        out = []
        event = openvr.VREvent_t()
        while self.vrsystem.pollNextEvent(event):
            out.append((event.eventType, event.trackedDeviceIndex, event.data.controller.button))
            if event.eventType == openvr.VREvent_TrackedDeviceActivated:
                self.add_tracked_device(event.trackedDeviceIndex)
            elif event.eventType == openvr.VREvent_TrackedDeviceDeactivated:
                if event.trackedDeviceIndex in self.device_index_map:
                    self.remove_tracked_device(event.trackedDeviceIndex)
        return out

    def add_tracked_device(self, i):
        device_class = self.vr.getTrackedDeviceClass(i)
        for cls, kind, prefix, obj in ((openvr.TrackedDeviceClass_Controller, "Controller", "controller_", tracked_device),
                                       (openvr.TrackedDeviceClass_HMD, "HMD", "hmd_", tracked_device),
                                       (openvr.TrackedDeviceClass_GenericTracker, "Tracker", "tracker_", tracked_device),
                                       (openvr.TrackedDeviceClass_TrackingReference, "Tracking Reference",
                                        "tracking_reference_", tracking_reference)):
            if device_class == cls:
                name = prefix + str(len(self.object_names[kind]) + 1)
                self.object_names[kind].append(name)
                self.devices[name] = obj(self.vr, i, kind)
                self.device_index_map[i] = name

    def remove_tracked_device(self, i):
        name = self.device_index_map.pop(i)
        self.object_names[self.devices[name].device_class].remove(name)
        del self.devices[name]


def main():
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    v = triad_style_vr()
    for name, dev in v.devices.items():
        found = {"name": name, "index": dev.index, "class": dev.device_class, "serial": dev.get_serial(),
                 "model": dev.get_model()}
        if isinstance(dev, tracking_reference):
            found["mode"] = dev.get_mode()
        print(json.dumps({"found": found}), flush=True)
    deadline = time.time() + seconds
    while v.devices and time.time() < deadline:
        poses = v.get_pose()
        stamps = getattr(poses, "survive_timecodes", None)  # survive-py's extension, absent on SteamVR
        for name, dev in list(v.devices.items()):
            if isinstance(dev, tracking_reference):
                continue
            m = dev.get_pose_matrix(poses)
            if m is None:
                continue
            p = poses[dev.index]
            print(json.dumps({"sample": {"name": name, "index": dev.index,
                                         "timecode": None if stamps is None else stamps[dev.index],
                                         "matrix": [[m[r][c] for c in range(4)] for r in range(3)],
                                         "quaternion": convert_to_quaternion(m),
                                         "velocity": list(p.vVelocity), "angular_velocity": list(p.vAngularVelocity),
                                         "result": p.eTrackingResult}}))
            if dev.device_class == "Controller":
                print(json.dumps({"inputs": {"name": name, **dev.get_controller_inputs()}}))
        for ev in v.poll_vr_events():
            print(json.dumps({"event": list(ev)}))
        time.sleep(0.002)
    openvr.shutdown()


if __name__ == "__main__":
    main()
