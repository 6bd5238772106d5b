"""survive_py.context: iterating a context yields every pose (the low-latency records) and the
button events of each device, then ends; libsurvive's SimpleContext names work."""

from __future__ import annotations

import math

import numpy as np

from survive_py.context import BUTTON_NAMES, Context, SimpleContext
from tests.conftest import REPO, shared_capture


def test_iteration_yields_poses_and_devices_until_the_stream_ends():
    cap = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"
    kinds: dict = {}
    poses = []
    with Context(cap, speed=math.inf) as ctx:
        for u in ctx:
            kinds[u.kind] = kinds.get(u.kind, 0) + 1
            if u.kind == "pose":
                poses.append(u)
            elif u.kind == "device":
                assert u.device == "T20" and u.serial.startswith("LHR-") and u.device_class == "generic_tracker"
        assert not ctx.running() and ctx.dropped == 0
    assert kinds["device"] == 2 and kinds["pose"] > 1000  # connected, then gone at the end
    for u in poses:
        assert abs(np.linalg.norm(u.quaternion_wxyz) - 1) < 1e-9
        assert np.allclose(u.position, u.record.T_world_device.t)
        assert u.status in ("filtered", "predicted")
    tcs = [u.timecode for u in poses]
    assert tcs[-1] >= tcs[0]


def test_button_updates_of_a_real_wand():
    from survive_py.pipeline import open_capture

    cap = shared_capture("wand-wired-all-buttons.pcap.gz")
    want = [(b.device, b.timecode, BUTTON_NAMES[b.button], b.action) for b in open_capture(cap, light=False).events(["button"])]
    with Context(cap, speed=math.inf, kinds=("button",)) as ctx:
        got = [(u.device, u.timecode, u.button_name, u.action) for u in ctx]
    assert got == want and len(got) == 50


def test_simple_context_names():
    cap = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"
    ctx = SimpleContext([], source=cap, speed=math.inf)
    assert [o.Name() for o in ctx.Objects()] == ["T20"]
    assert ctx.Objects()[0].Serial().startswith("LHR-")
    seen = 0
    while ctx.Running():
        obj = ctx.NextUpdated(timeout=0.5)
        if obj is not None:
            pose, t = obj.Pose()
            assert len(pose.Pos) == 3 and abs(sum(q * q for q in pose.Rot) - 1) < 1e-9 and t > 0
            seen += 1
    assert seen > 1000 and ctx.NextEvent() is None
    ctx.Close()
