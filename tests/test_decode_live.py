"""``survive-py decode --live --usb-replay X`` gives the events ``survive-py decode X`` gives, on
every shared usbmon capture (counts per device and kind, and the events themselves, in order per
device); ``track --live --usb-replay`` tracks like ``track --low-latency`` does (the live output)."""

from __future__ import annotations

import collections
import json

import pytest
from click.testing import CliRunner

from survive_py.cli import main
from tests.conftest import REPO, shared_capture
from tests.sources.live_helpers import SHARED_PCAPS, jsonl_by_device


def _decode(args):
    res = CliRunner().invoke(main, ["decode", *args])
    assert res.exit_code == 0, res.output
    return res.stdout


@pytest.mark.parametrize("name", SHARED_PCAPS)
def test_live_replay_decode_equals_file_decode(name):
    path = str(shared_capture(name))
    from_file = _decode([path])
    live = _decode(["--live", "--usb-replay", path])
    a, b = jsonl_by_device(from_file), jsonl_by_device(live)
    counts = lambda d: {dev: collections.Counter(json.loads(e)["kind"] for e in evs) for dev, evs in d.items()}
    assert counts(b) == counts(a)
    assert b == a
    assert sum(len(v) for v in a.values()) > 0


def test_live_decode_without_live_flag_or_with_a_file_is_a_usage_error():
    path = str(REPO / "captures" / "scenes" / "lh2-static.pcap.gz")
    r = CliRunner().invoke(main, ["decode", "--usb-replay", path])
    assert r.exit_code == 2 and "--usb-replay needs --live" in r.output
    r = CliRunner().invoke(main, ["decode", "--live", path])
    assert r.exit_code == 2 and "--live reads devices" in r.output


def test_usb_replay_of_a_recording_is_refused_in_one_line():
    rec = shared_capture("lh1_test_cal.rec.gz")
    r = CliRunner().invoke(main, ["decode", "--live", "--usb-replay", str(rec)])
    assert r.exit_code == 2
    assert r.stderr.count("\n") == 1 and "usbmon capture" in r.stderr


def test_track_live_replay_agrees_with_track(tmp_path):
    path = str(shared_capture("lh2_test_cal.pcap.gz"))
    live_out, file_out = tmp_path / "live.csv", tmp_path / "file.csv"
    r1 = CliRunner().invoke(main, ["track", "--live", "--usb-replay", path, "-o", str(live_out)])
    r2 = CliRunner().invoke(main, ["track", "--no-survey", "--low-latency", path, "-o", str(file_out)])
    assert r1.exit_code == 0 and r2.exit_code == 0, (r1.output, r2.output)
    import numpy as np

    a = np.genfromtxt(live_out, delimiter=",", names=True, dtype=None, encoding=None)
    b = np.genfromtxt(file_out, delimiter=",", names=True, dtype=None, encoding=None)
    assert len(a) == len(b) > 100
    assert list(a["timecode"]) == list(b["timecode"])
    for c in ("x", "y", "z"):  # the same poses (the solver's batches differ: a few µm of rounding)
        assert np.abs(a[c] - b[c]).max() < 1e-4
