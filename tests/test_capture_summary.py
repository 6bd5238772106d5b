"""survive_py.capture_summary: the ``info --json`` document, built by the library."""

from __future__ import annotations

import json

from survive_py.capture_summary import capture_summary
from survive_py.commands.common import bundled_file
from survive_py.pipeline import open_capture


def test_the_default_capture_summary():
    cap = open_capture(bundled_file("lh2-static.pcap.gz"))
    seen: list[int] = []
    s = capture_summary(cap, on_progress=seen.append)
    assert json.loads(json.dumps(s)) == s  # JSON-able as it is
    assert seen and seen == sorted(seen) and seen[-1] == cap.bytes_read
    [dev] = s["devices"]
    assert dev["device"] == "T20" and dev["serial"] == "LHR-5EED0201" and dev["generation"] == "LH2"
    assert dev["counts"]["angle"] == dev["counts"]["sweep"] > 10000
    assert s["events"] == sum(dev["counts"].values())
    assert [(b["gen"], b["channel"]) for b in s["base_stations"]] == [(2, 0), (2, 5)]
    assert all(b["decoded_by"] == ["T20"] and b["id"] for b in s["base_stations"])
    assert s["truncated"] is False and s["warnings"] == {}
