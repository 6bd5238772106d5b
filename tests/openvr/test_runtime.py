"""survive_py.openvr.runtime: init / shutdown / VRSystem with SURVIVE_PY_SOURCE, its errors, and
the button events of a real capture arriving through pollNextEvent."""

from __future__ import annotations

import time
import warnings
from types import SimpleNamespace

import pytest

from survive_py import openvr
from survive_py.openvr.device_table import BUTTON_ACTIONS, BUTTON_IDS
from survive_py.session import sources
from survive_py.session.tracking_session import STATIONS_ENV
from tests.conftest import REPO, shared_capture


@pytest.fixture(autouse=True)
def _clean(monkeypatch):
    monkeypatch.delenv(sources.SOURCE_ENV, raising=False)
    monkeypatch.delenv(sources.SPEED_ENV, raising=False)
    monkeypatch.delenv(STATIONS_ENV, raising=False)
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
    monkeypatch.setattr(sources, "LIVE_ENTRY_POINT", ("survive_py.no_such_module", "open_live"))
    with pytest.raises(openvr.error_code.InitError_Driver_Failed, match="live USB reading is not available"):
        openvr.init(openvr.VRApplication_Other)


class FakeLive:
    """What the live reader's ``open_live`` gives: decoded events and a source of devices."""

    def __init__(self, capture=None, devices=()) -> None:
        self.source = SimpleNamespace(devices=lambda: list(devices), close=lambda: None)
        self._capture = capture

    def events(self):
        from survive_py.pipeline import open_capture

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield from open_capture(self._capture).events()


def test_live_without_devices_is_hmd_not_found(monkeypatch):
    import survive_py.pipeline as pipeline

    monkeypatch.setattr(pipeline, "open_live", lambda **kw: FakeLive(), raising=False)
    with pytest.raises(openvr.error_code.InitError_Init_HmdNotFound, match="no lighthouse device found"):
        openvr.init(openvr.VRApplication_Other)


def test_live_source_plugs_in_and_a_stations_file_gives_poses_from_the_start(monkeypatch, tmp_path):
    import survive_py.pipeline as pipeline
    from click.testing import CliRunner

    from solver.station_config import load_stations
    from survive_py.cli import main

    cap = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"
    st = tmp_path / "stations.json"
    res = CliRunner().invoke(main, ["track", str(cap), "-o", str(tmp_path / "p.csv"), "--save-stations", str(st)])
    assert res.exit_code == 0, res.output
    dev = SimpleNamespace(vid=0x28DE, pid=0x2300)
    monkeypatch.setattr(pipeline, "open_live", lambda **kw: FakeLive(cap, [dev]), raising=False)
    monkeypatch.setenv(STATIONS_ENV, str(st))
    from survive_py.context import Context

    with Context(kinds=("pose",)) as ctx:  # the same source and stations as openvr.init takes
        assert ctx.session.source.capture_path is None  # live: nothing to survey
        first_pose = next(iter(ctx)).timecode
    first_tc = next(e.timecode for e in pipeline.open_capture(cap).events(["imu"]))
    assert (first_pose - first_tc) / 48e6 < 1.0  # no waiting for a still stretch (~6 s without the file)
    vr = openvr.init(openvr.VRApplication_Other)
    session = openvr.session()
    assert session.join(300)
    want = {s.channel: s.T_world_station for s in load_stations(st).stations}
    got = {s.lighthouse: s.T_world_station for s in session.stations()}
    assert set(got) == set(want)
    for k, T in got.items():
        assert T.distance_to(want[k]) < 1e-9
    assert vr.getTrackedDeviceClass(1) == openvr.TrackedDeviceClass_GenericTracker


def test_a_bad_stations_file_is_an_init_error(monkeypatch, tmp_path):
    bad = tmp_path / "st.json"
    bad.write_text("{nope")
    monkeypatch.setenv(STATIONS_ENV, str(bad))
    monkeypatch.setenv(sources.SOURCE_ENV, str(REPO / "captures" / "scenes" / "lh2-static.pcap.gz"))
    with pytest.raises(openvr.error_code.InitError_Driver_Failed, match=STATIONS_ENV):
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
