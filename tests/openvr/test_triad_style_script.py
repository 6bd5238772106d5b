"""A triad_openvr-style script runs unchanged on survive_py.openvr with SURVIVE_PY_SOURCE set.

The script (``triad_style_script.py`` beside this file) is run as its own process on a capture at a
high replay speed.  Checked: the devices it lists (class from the capture's configuration, serial),
that every pose it read is valid and a rotation, and that the poses are those of ``survive-py track``
on the same capture: equal (to float32) to ``track --low-latency``'s record of the same device time
(the session runs the same low-latency path), and within a bound of the default, smoothed output.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from solver.se3 import so3_log
from survive_py.openvr import constants as C
from survive_py.openvr.universe import R_STANDING_WORLD
from survive_py.tracking.pose_reader import read_poses
from tests.conftest import REPO, shared_capture

SCRIPT = Path(__file__).with_name("triad_style_script.py")
CLASS_NAMES = {"hmd": "HMD", "controller": "Controller", "generic_tracker": "Tracker"}


def run_script(capture: Path, speed: str = "inf", seconds: float = 240.0) -> dict:
    env = dict(os.environ, SURVIVE_PY_SOURCE=str(capture), SURVIVE_PY_REPLAY_SPEED=speed,
               PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, str(SCRIPT), str(seconds)], env=env, capture_output=True, text=True,
                         timeout=seconds + 120, check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    out: dict = {"found": [], "sample": [], "event": [], "inputs": []}
    for line in res.stdout.splitlines():
        d = json.loads(line)
        (k, v), = d.items()
        out[k].append(v)
    return out


def run_track(capture: Path, out: Path, *extra: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, "-m", "survive_py.cli", "track", str(capture), "-o", str(out), *extra],
                         env=env, capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    table: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every row written must read back
        for r in read_poses(out):
            if r.T_world_device is not None:
                table[(r.device, r.timecode)] = r  # the last record of a time, as the session keeps
    return table


def capture_configs(capture: Path) -> dict:
    """Each device's configuration, decoded from the capture itself."""
    from survive_py.pipeline import open_capture

    configs: dict = {}
    cap = open_capture(capture, light=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _cols, objs in cap.batches():
            for _, ev in objs:
                if ev.kind == "config":
                    configs.setdefault(ev.device, ev.config)
    return configs


def universe_pose(rec, config):
    """A track record as the OpenVR pose: the configuration's head frame, standing universe."""
    T = rec.T_world_device @ config.T_trackref_head
    return R_STANDING_WORLD @ T.R, R_STANDING_WORLD @ T.t


def rotation_deg(Ra, Rb) -> float:
    return float(np.degrees(np.linalg.norm(so3_log(Ra.T @ Rb))))


def match_samples(samples, found, configs, table_exact, table_smooth=None):
    """Per sample: (device, position error m, rotation error deg) against the low-latency record of
    the same device time, and, with ``table_smooth``, against the nearest smoothed record."""
    by_index = {f["index"]: f for f in found}
    serial_to_dev = {c.serial: d for d, c in configs.items()}
    exact, smooth = [], []
    per_dev: dict = {}
    for s in samples:
        dev = serial_to_dev[by_index[s["index"]]["serial"]]
        m = np.array(s["matrix"])
        rec = table_exact[(dev, s["timecode"])]
        R, t = universe_pose(rec, configs[dev])
        exact.append((dev, float(np.linalg.norm(m[:, 3] - t)), rotation_deg(R, m[:, :3])))
        if table_smooth is not None:
            keys = per_dev.setdefault(dev, sorted(k for k in table_smooth if k[0] == dev))
            tcs = np.array([k[1] for k in keys])
            j = int(np.argmin(np.abs(tcs - s["timecode"])))
            R2, t2 = universe_pose(table_smooth[keys[j]], configs[dev])
            smooth.append((dev, float(np.linalg.norm(m[:, 3] - t2)), rotation_deg(R2, m[:, :3]),
                           abs(int(tcs[j]) - s["timecode"]) / 48e6))
    return exact, smooth


def check_valid_orthonormal(samples) -> None:
    assert samples, "the script read no valid pose"
    for s in samples:
        R = np.array(s["matrix"])[:, :3]
        assert np.abs(R @ R.T - np.eye(3)).max() < 1e-5
        assert abs(np.linalg.det(R) - 1) < 1e-5
        assert s["result"] in (C.TrackingResult_Running_OK, C.TrackingResult_Running_OutOfRange)


@pytest.fixture(scope="module")
def lh2_static(tmp_path_factory):
    cap = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"
    tmp = tmp_path_factory.mktemp("lh2static")
    return (cap, run_script(cap, speed="100"), run_track(cap, tmp / "ll.csv", "--low-latency"),
            run_track(cap, tmp / "smooth.csv"), capture_configs(cap))


def test_simulated_tracker_is_listed_with_its_class_and_serial(lh2_static):
    _cap, out, _ll, _sm, configs = lh2_static
    assert [(f["class"], f["serial"]) for f in out["found"]] == [
        (CLASS_NAMES[c.device_class], c.serial) for c in configs.values()]
    assert out["found"][0]["model"] == configs["T20"].model


def test_simulated_poses_are_valid_rotations_and_equal_track_low_latency(lh2_static):
    _cap, out, ll, sm, configs = lh2_static
    check_valid_orthonormal(out["sample"])
    exact, smooth = match_samples(out["sample"], out["found"], configs, ll, sm)
    assert len({s["timecode"] for s in out["sample"]}) >= 10  # poses from along the replay, not one
    assert max(e[1] for e in exact) < 1e-5  # metres: float32 rounding only
    assert max(e[2] for e in exact) < 1e-3  # degrees
    # the smoothed estimate of the nearest keyframe of a static device (keyframes are placed at the
    # light, at least 10 ms apart: the nearest is within a sweep period or two, 14 ms seen)
    assert max(s[3] for s in smooth) < 0.03
    assert max(s[1] for s in smooth) < 0.5e-3  # 0.5 mm (measured 0.04 mm)
    assert max(s[2] for s in smooth) < 0.1  # degrees (measured 0.02)


def test_stations_appear_and_every_device_goes_at_the_end(lh2_static):
    _cap, out, _ll, _sm, _configs = lh2_static
    ev = [tuple(e) for e in out["event"]]
    activated = [i for t, i, _ in ev if t == C.VREvent_TrackedDeviceActivated]
    deactivated = {i for t, i, _ in ev if t == C.VREvent_TrackedDeviceDeactivated}
    tracker = out["found"][0]["index"]
    # the two stations get their pose once the geometry is solved (no survey: one still stop)
    assert len(activated) == 2 and tracker not in activated
    assert deactivated == {tracker, *activated}  # the stream ended: everything went


@pytest.fixture(scope="module")
def wm1_wand(tmp_path_factory):
    cap = shared_capture("WM1-wand.pcap.gz")
    tmp = tmp_path_factory.mktemp("wm1")
    return cap, run_script(cap), run_track(cap, tmp / "ll.csv", "--low-latency"), capture_configs(cap)


def test_real_three_devices_listed_with_class_and_serial(wm1_wand):
    _cap, out, _ll, configs = wm1_wand
    got = sorted((f["class"], f["serial"]) for f in out["found"])
    assert got == sorted((CLASS_NAMES[c.device_class], c.serial) for c in configs.values())
    hmd = [f for f in out["found"] if f["class"] == "HMD"]
    assert len(hmd) == 1 and hmd[0]["index"] == C.k_unTrackedDeviceIndex_Hmd


def test_real_poses_are_valid_and_equal_track_low_latency(wm1_wand):
    _cap, out, ll, configs = wm1_wand
    check_valid_orthonormal(out["sample"])
    exact, _ = match_samples(out["sample"], out["found"], configs, ll)
    assert {e[0] for e in exact} == set(configs)  # every device was sampled
    assert max(e[1] for e in exact) < 1e-5
    assert max(e[2] for e in exact) < 1e-3
    ctrl = [i for i in out["inputs"] if i["ok"]]
    assert ctrl and max(i["unPacketNum"] for i in ctrl) > 0  # the wand's input reports reached getControllerState
