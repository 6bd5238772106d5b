"""Helpers for the live-path tests: events per device, as JSON text, from a file or a live capture."""

from __future__ import annotations

import collections
import json

from survive_py.event_format import event_to_dict

SHARED_PCAPS = ["WM1-wand.pcap.gz", "index-lhv1.pcap.gz", "lh2_test_cal.pcap.gz", "tracker-cal-attempt.pcap.gz",
                "tracker-gen2-wired-buttons.pcap.gz", "vive_cal.pcap.gz", "wand-wired-all-buttons.pcap.gz",
                "wireless-tracker.pcap.gz"]


def events_by_device(events) -> dict[str, list[str]]:
    out: dict[str, list[str]] = collections.defaultdict(list)
    for ev in events:
        out[ev.device].append(json.dumps(event_to_dict(ev), sort_keys=True))
    return dict(out)


def jsonl_by_device(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = collections.defaultdict(list)
    for line in text.splitlines():
        d = json.loads(line)
        out[d["device"]].append(json.dumps(d, sort_keys=True))
    return dict(out)
