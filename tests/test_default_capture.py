"""The bundled default capture decodes to exactly what its generator wrote."""

from pathlib import Path

from survive_py.pipeline import open_capture

DEFAULT = Path(__file__).resolve().parents[1] / "captures" / "default-static.pcap.gz"


def test_default_capture_decodes_exactly():
    cap = open_capture(DEFAULT, light=False)
    evs = list(cap.events())
    kinds = [e.kind for e in evs]
    assert kinds.count("config") == 1 and kinds.count("imu") == 501
    assert kinds.count("sync") == 100 and kinds.count("sweep") == 800
    assert cap.fault is None and not cap.warnings
    imu = [e for e in evs if e.kind == "imu"]
    assert all(e.accel_g == (0.0, 0.0, 1.0) for e in imu)
    # 250 Hz: 192 000 ticks apart, monotonic
    assert {b.timecode - a.timecode for a, b in zip(imu, imu[1:])} == {192_000}
    sweeps = [e for e in evs if e.kind == "sweep"]
    # channelMap [3, 1, 2, 0]: hardware id 3 is model sensor 0
    assert {(e.hw_sensor, e.sensor) for e in sweeps} == {(3, 0), (1, 1), (2, 2), (0, 3)}
    syncs = [e for e in evs if e.kind == "sync"]
    assert {b.timecode - a.timecode for a, b in zip(syncs, syncs[1:])} == {959_000}
