"""survive_py.session.sources: the replay clock paces device time to wall time (per-device anchors,
speed, jumps), the environment picks the source, and a replayed capture yields its events."""

from __future__ import annotations

import math
import warnings

import pytest

from survive_py.session import sources
from survive_py.session.sources import (
    CaptureReplaySource,
    ReplayClock,
    SourceError,
    source_from_env,
)
from tests.conftest import REPO

T = sources.TICKS_PER_SECOND


class FakeTime:
    def __init__(self) -> None:
        self.now = 100.0
        self.waits: list[float] = []

    def clock(self) -> float:
        return self.now

    def wait(self, s: float) -> None:
        self.waits.append(s)
        self.now += s


def test_events_are_released_at_device_time_over_speed():
    ft = FakeTime()
    c = ReplayClock(4.0, ft.wait, ft.clock)
    assert c.release("T20", 10 * T) == 0.0  # the first event anchors the device at replay time 0
    assert c.release("T20", 12 * T) == 2.0
    assert ft.now == pytest.approx(100.5)  # 2 s of device time at 4x: half a second of wall time
    ft.now += 1.0  # the consumer was slow: nothing to wait for while behind
    c.release("T20", 13 * T)
    assert len(ft.waits) == 1


def test_a_device_joining_later_starts_at_the_replay_time_it_appears():
    ft = FakeTime()
    c = ReplayClock(1.0, ft.wait, ft.clock)
    c.release("HMD", 500 * T)
    c.release("HMD", 503 * T)
    assert c.release("WM0", 7 * T) == pytest.approx(3.0)  # its own clock, anchored now
    assert c.release("WM0", 8 * T) == pytest.approx(4.0)
    assert c.release("HMD", 503.5 * T) == pytest.approx(3.5)  # an event behind the clock does not wait
    assert ft.now == pytest.approx(104.0)


def test_a_device_clock_jumping_ahead_is_anchored_again_not_slept_on():
    ft = FakeTime()
    c = ReplayClock(1.0, ft.wait, ft.clock)
    c.release("T20", 1 * T)
    c.release("T20", 2 * T)
    assert c.release("T20", 7 * T) == pytest.approx(6.0)  # a pause of 5 s is replayed as it was
    assert ft.now == pytest.approx(106.0)
    t = c.release("T20", 1000 * T)  # a reconnected device, a new clock
    assert t == pytest.approx(6.0) and ft.now == pytest.approx(106.0)


def test_infinite_speed_never_waits_and_bad_speeds_are_refused():
    ft = FakeTime()
    c = ReplayClock(math.inf, ft.wait, ft.clock)
    for k in range(100):
        c.release("T20", k * T)
    assert ft.waits == [] and c.replay_s == 99.0
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            ReplayClock(bad)


def test_environment_chooses_the_source(monkeypatch):
    cap = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"
    monkeypatch.setenv(sources.SOURCE_ENV, str(cap))
    monkeypatch.setenv(sources.SPEED_ENV, "8")
    src = source_from_env()
    assert isinstance(src, CaptureReplaySource) and src.clock.speed == 8.0 and src.capture_path == str(cap)
    monkeypatch.setenv(sources.SPEED_ENV, "inf")
    assert source_from_env().clock.speed == math.inf
    monkeypatch.delenv(sources.SPEED_ENV)
    assert source_from_env().clock.speed == 1.0
    monkeypatch.setenv(sources.SPEED_ENV, "0")
    with pytest.raises(SourceError, match=sources.SPEED_ENV):
        source_from_env()
    monkeypatch.setenv(sources.SOURCE_ENV, str(cap) + ".missing")
    with pytest.raises(SourceError, match="no such capture file"):
        source_from_env()


def test_a_replayed_capture_yields_the_captures_events_and_close_stops_it():
    cap = REPO / "captures" / "scenes" / "lh2-static.pcap.gz"
    from survive_py.pipeline import open_capture

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        want = [e for e in open_capture(cap).events()]
        src = CaptureReplaySource(cap, math.inf)
        got = list(src.events())
    def key(e):
        return (e.kind, e.device, getattr(e, "timecode", None), getattr(e, "angle", None))

    assert len(got) == len(want) > 10_000
    assert [key(e) for e in got] == [key(e) for e in want]
    src = CaptureReplaySource(cap, math.inf)
    it = src.events()
    first = [next(it) for _ in range(10)]
    src.close()
    assert len(first) == 10 and list(it) == []
