"""The USB report layer against libsurvive's own decoding of the same packets (the oracle).

For every shared pcap with an oracle recording: IMU sample counts within 1 % of the ``i`` lines and
identical raw counts for samples at the same timecode; raw LH1 pulses (``C``) and LH2 sweeps
(``W``) / syncs (``Y``) within 1 %, with identical sensor, timecode and length / channel for the
matched ones; the button presses of the ``BUTTON`` lines; serial and sensor count of ``CONFIG``.
Timecodes are compared modulo 2**32 (the recording's width).
"""

from __future__ import annotations

import warnings
from collections import Counter, defaultdict

import pytest

from survive_py.pipeline import open_capture
from survive_py.sources.rec import RecLineWarning, RecordingReader
from tests.conftest import shared_capture

ORACLE_PCAPS = ["index-lhv1", "lh2_test_cal", "tracker-gen2-wired-buttons", "vive_cal", "wand-wired-all-buttons",
                "wireless-tracker"]
# devices of which libsurvive 1.1.21 decodes nothing past the handshake, so the oracle has no line
# of them: index-lhv1's Knuckles on the RF dongle (its configuration arrives, then no IMU, light or
# CONFIG line is recorded)
ORACLE_SILENT = {"index-lhv1": {"KN0"}}
# capture -> share of the oracle's count that ours may differ by (1 % unless named)
COUNT_TOLERANCE = {"index-lhv1": 0.005}
M32 = 0xFFFFFFFF


def _key(e):
    k = e.kind
    if k == "imu":
        return (e.timecode & M32, e.raw)
    if k == "pulse":
        return (e.timecode & M32, e.hw_sensor, e.length)
    if k == "sweep":
        return (e.timecode & M32, e.channel, e.sensor, e.half_clock)
    if k == "sync":
        return (e.timecode & M32, e.channel, e.ootx, e.gen)
    if k == "button":
        return (e.button, e.action)
    return None


def _collect(events):
    out = defaultdict(list)
    configs = {}
    for e in events:
        if e.kind == "config":
            configs[e.device] = e.config
        k = _key(e)
        if k is not None:
            out[(e.device, e.kind)].append(k)
    return out, configs


_cache: dict[str, tuple] = {}


def _decoded(name):
    if name not in _cache:
        pcap = shared_capture(f"{name}.pcap.gz")
        oracle = shared_capture(f"oracle/{name}.libsurvive.rec.gz")
        ours = _collect(open_capture(pcap, light=False).events())
        with warnings.catch_warnings():  # the oracle's own faults (a line with a NUL byte in vive_cal)
            warnings.simplefilter("ignore", RecLineWarning)
            theirs = _collect(RecordingReader(oracle))
        _cache[name] = (ours, theirs)
    return _cache[name]


@pytest.mark.parametrize("name", ORACLE_PCAPS)
@pytest.mark.parametrize("kind", ["imu", "pulse", "sweep", "sync"])
def test_counts_within_one_percent_and_matched_events_identical(name, kind):
    (ours, _), (theirs, _) = _decoded(name)
    devices = {d for d, k in theirs if k == kind} | {d for d, k in ours if k == kind}
    devices -= ORACLE_SILENT.get(name, set())
    tol = COUNT_TOLERANCE.get(name, 0.01)
    for dev in devices:
        a, b = ours.get((dev, kind), []), theirs.get((dev, kind), [])
        assert abs(len(a) - len(b)) <= tol * max(len(b), 1), f"{dev} {kind}: ours {len(a)} vs oracle {len(b)}"
        # every oracle event at a timecode we also have must carry identical values
        by_tc = defaultdict(set)
        for k in a:
            by_tc[k[0]].add(k)
        matched = [k for k in b if k[0] in by_tc]
        same = [k for k in matched if k in by_tc[k[0]]]
        assert len(matched) >= 0.99 * len(b), f"{dev} {kind}: only {len(matched)} of {len(b)} timecodes matched"
        assert len(same) == len(matched), f"{dev} {kind}: {len(matched) - len(same)} matched events differ"


@pytest.mark.parametrize("name", ["wand-wired-all-buttons", "tracker-gen2-wired-buttons"])
def test_button_presses_equal_the_oracle(name):
    (ours, _), (theirs, _) = _decoded(name)
    for (dev, kind), b in theirs.items():
        if kind != "button":
            continue
        assert Counter(ours[(dev, kind)]) == Counter(b)
        assert ours[(dev, kind)] == b  # and in the same order


@pytest.mark.parametrize("name", ORACLE_PCAPS)
def test_configuration_serial_and_sensor_count(name):
    (_, ours), (_, theirs) = _decoded(name)
    assert theirs, "the oracle has CONFIG lines"
    for dev, cfg in theirs.items():
        assert dev in ours, f"no configuration decoded for {dev}"
        assert ours[dev].serial == cfg.serial
        assert ours[dev].sensor_count == cfg.sensor_count
        assert ours[dev].channel_map == cfg.channel_map
        assert ours[dev].sensor_positions_m == pytest.approx(cfg.sensor_positions_m, abs=1e-9)
