"""``survive-py record --live``: the capture it writes replays to the events of what it recorded,
and a recording killed with SIGKILL is a readable capture of a prefix of the stream."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from click.testing import CliRunner

from survive_py.cli import main
from survive_py.pipeline import open_capture
from survive_py.sources.usbdevs import read_usbdevs
from tests.conftest import REPO, shared_capture
from tests.sources.live_helpers import events_by_device, jsonl_by_device


def test_record_replays_to_the_same_events(tmp_path):
    src = str(shared_capture("WM1-wand.pcap.gz"))
    out = tmp_path / "rec.pcap.gz"
    r = CliRunner().invoke(main, ["record", "--live", "--usb-replay", src, "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert [e.codename for e in read_usbdevs(str(out) + ".usbdevs")] == ["T2", "WM", "WM", "HMD"]
    a = CliRunner().invoke(main, ["decode", src]).stdout
    b = CliRunner().invoke(main, ["decode", str(out)]).stdout
    assert jsonl_by_device(b) == jsonl_by_device(a)


def test_record_needs_live():
    r = CliRunner().invoke(main, ["record", "-o", "x.pcap.gz"])
    assert r.exit_code == 2 and "--live" in r.output


def test_kill_9_leaves_a_readable_prefix(tmp_path):
    src = shared_capture("tracker-cal-attempt.pcap.gz")  # 61 s, replayed in real time
    out = tmp_path / "killed.pcap.gz"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "survive_py.cli", "record", "--live", "--usb-replay", str(src),
                             "--replay-speed", "1", "-o", str(out)], env=env, cwd=str(REPO),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:  # wait until it is well into the stream
            if out.exists() and out.stat().st_size > 40_000:
                break
            time.sleep(0.1)
        assert proc.poll() is None, "the recorder ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    cap = open_capture(out)
    got = events_by_device(cap.events())
    assert cap.fault is None  # a complete gzip file: every member written whole
    want = events_by_device(open_capture(src).events())
    assert list(got) == ["WM0"]
    n = len(got["WM0"])
    assert 1000 < n < len(want["WM0"])
    assert got["WM0"] == want["WM0"][:n]  # exactly the stream's beginning, nothing damaged
