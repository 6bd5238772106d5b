"""survive_py.session.tracking_session: the session's pose events are the pipeline's low-latency
records of the capture, in order; devices come and go; a failing source ends the session with the
error kept; a full subscriber queue drops the oldest."""

from __future__ import annotations

import math

import pytest

from survive_py.session.sources import CaptureReplaySource
from survive_py.session.tracking_session import (
    SessionEvent,
    Subscription,
    TrackingSession,
    low_latency_options,
)
from survive_py.tracking.tracker_pipeline import TrackerPipeline
from tests.conftest import REPO

CAPTURE = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"


@pytest.fixture(scope="module")
def replayed():
    s = TrackingSession(CaptureReplaySource(CAPTURE, math.inf))
    sub = s.subscribe()
    s.start()
    assert s.join(600)
    events = []
    while (e := sub.get_nowait()) is not None:
        events.append(e)
    return s, events


def test_pose_events_are_the_low_latency_records_of_the_capture(replayed):
    s, events = replayed
    pipe, cap = TrackerPipeline.from_capture(CAPTURE, low_latency_options())
    pipe.survey(CAPTURE)
    want = [r for r in pipe.run_capture(cap) if r.ok]
    got = [e.data for e in events if e.kind == "pose"]
    assert len(got) == len(want) > 1000
    assert [(r.device, r.timecode, r.status) for r in got] == [(r.device, r.timecode, r.status) for r in want]
    assert max(abs(a.T_world_device.t - b.T_world_device.t).max() for a, b in zip(got, want)) == 0.0
    assert s.error is None


def test_devices_connect_and_go_at_the_end(replayed):
    s, events = replayed
    kinds = [e.kind for e in events if e.kind != "pose"]
    assert kinds == ["connected", "disconnected"]
    assert events[0].device == "T20" and events[-1] == SessionEvent("disconnected", "T20", -1)
    d = s.device("T20")
    assert not d.connected and d.record is not None and d.config.serial.startswith("LHR-")
    assert sorted(st.lighthouse for st in s.stations()) == [0, 5]


def test_a_failing_source_ends_the_session_with_its_error():
    class Broken:
        description = "broken"
        capture_path = None

        def events(self):
            yield from ()
            raise OSError("the device went away")

        def close(self):
            pass

    s = TrackingSession(Broken()).start()
    assert s.join(60) and s.started.is_set()
    assert isinstance(s.error, OSError)


def test_a_full_queue_drops_the_oldest():
    q = Subscription(["pose"], limit=3)
    q._put([SessionEvent("pose", "T20", i) for i in range(5)] + [SessionEvent("button", "T20", 9)])
    assert q.dropped == 2
    assert [q.get_nowait().timecode for _ in range(3)] == [2, 3, 4] and q.get_nowait() is None
    with pytest.raises(ValueError):
        Subscription(["nonsense"])
