"""survive_py.openvr.runtime: init / shutdown / VRSystem with SURVIVE_PY_SOURCE, its errors, and
the button events of a real capture arriving through pollNextEvent."""

from __future__ import annotations

import time
import warnings

import pytest

from survive_py import openvr
from survive_py.openvr.device_table import BUTTON_ACTIONS, BUTTON_IDS
from survive_py.session import sources
from tests.conftest import shared_capture


@pytest.fixture(autouse=True)
def _clean(monkeypatch):
    monkeypatch.delenv(sources.SOURCE_ENV, raising=False)
    monkeypatch.delenv(sources.SPEED_ENV, raising=False)
    yield
    openvr.shutdown()


def test_interfaces_before_init_raise_not_initialized():
    with pytest.raises(openvr.error_code.InitError_Init_NotInitialized):
        openvr.VRSystem()


@pytest.mark.parametrize("env, words", [
    ({sources.SOURCE_ENV: "/nonexistent/capture.pcap.gz"}, "no such capture file"),
    ({sources.SOURCE_ENV: __file__}, "neither a usbmon pcap nor a libsurvive recording"),
    ({sources.SOURCE_ENV: __file__, sources.SPEED_ENV: "fast"}, "must be a positive number"),
    ({sources.SOURCE_ENV: __file__, sources.SPEED_ENV: "-2"}, "must be a positive number"),
    ({}, sources.SOURCE_ENV),  # live: no reader on this branch / no device here; says how to replay instead
])
def test_init_errors_are_init_errors_with_one_line(monkeypatch, env, words):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    with pytest.raises(openvr.error_code.InitError) as info:
        openvr.init(openvr.VRApplication_Other)
    msg = str(info.value)
    assert words in msg and "\n" not in msg
    assert isinstance(info.value, openvr.OpenVRError)


def test_live_without_a_reader_says_so(monkeypatch):
    monkeypatch.setattr(sources, "LIVE_ENTRY_POINT", ("survive_py.sources.no_such_reader", "open_live"))
    with pytest.raises(openvr.error_code.InitError_Driver_Failed, match="live USB reading is not available"):
        openvr.init(openvr.VRApplication_Other)


def test_live_without_devices_is_hmd_not_found(monkeypatch):
    class Empty:
        def devices(self):
            return []

        def close(self):
            pass

    from survive_py.sources import live

    monkeypatch.setattr(live, "open_live", lambda **kw: Empty(), raising=False)
    with pytest.raises(openvr.error_code.InitError_Init_HmdNotFound, match="no lighthouse device found"):
        openvr.init(openvr.VRApplication_Other)


def _decoder_buttons(path):
    from survive_py.pipeline import open_capture

    cap = open_capture(path, light=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [ev for ev in cap.events(["button"])]


def test_button_events_of_a_real_wand_arrive_in_order(monkeypatch):
    cap = shared_capture("wand-wired-all-buttons.pcap.gz")
    monkeypatch.setenv(sources.SOURCE_ENV, str(cap))
    monkeypatch.setenv(sources.SPEED_ENV, "inf")
    vr = openvr.init(openvr.VRApplication_Other)
    assert vr is openvr.VRSystem() and openvr.init(openvr.VRApplication_Other) is vr
    idx = [i for i in range(openvr.k_unMaxTrackedDeviceCount) if vr.isTrackedDeviceConnected(i)]
    assert len(idx) == 1 and vr.getTrackedDeviceClass(idx[0]) == openvr.TrackedDeviceClass_Controller
    ok, _state = vr.getControllerState(idx[0])
    assert ok
    got = []
    ev = openvr.VREvent_t()
    session = openvr.session()
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        done = session.finished.is_set()
        while vr.pollNextEvent(ev):
            got.append((ev.eventType, ev.trackedDeviceIndex, ev.data.controller.button))
        if done:
            break
        time.sleep(0.01)
    want = [(BUTTON_ACTIONS[b.action], idx[0], BUTTON_IDS[b.button]) for b in _decoder_buttons(cap)]
    assert len(want) == 50
    buttons = [g for g in got if g[0] in BUTTON_ACTIONS.values()]
    assert buttons == want
    assert got[-1] == (openvr.VREvent_TrackedDeviceDeactivated, idx[0], 0)  # the stream ended
    openvr.shutdown()
    with pytest.raises(openvr.error_code.InitError_Init_NotInitialized):
        vr.getTrackedDeviceClass(0)
