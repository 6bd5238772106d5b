"""Health report pieces: tracking events from pose records (and their schema), the report of a
simulated capture with mirrors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from solver.se3 import Transform
from survive_py.tracking.health_report import (
    build_report,
    collect,
    station_maps,
    summary_text,
    tracking_events,
)
from survive_py.tracking.pose_record import PoseRecord
from survive_py.tracking.tracking_events import EVENT_KINDS, TrackingEvent

REPO = Path(__file__).resolve().parents[2]
TPS = 48_000_000


def _ok(dev, t_s):
    return PoseRecord(dev, int(t_s * TPS), "ok", True, Transform(np.eye(3), np.zeros(3)))


def _bad(dev, t_s, status="not_converged"):
    return PoseRecord.failed(dev, int(t_s * TPS), status)


def test_lost_and_regained_from_statuses():
    recs = [_bad("A", 0.0, "initialising"), _bad("A", 0.5, "initialising")]  # start-up: not a loss
    recs += [_ok("A", 1.0 + 0.01 * i) for i in range(50)]                   # 1.0 .. 1.49
    recs += [_bad("A", 1.5 + 0.1 * i) for i in range(10)]                   # 1.0 s without a pose
    recs += [_ok("A", 2.6), _ok("A", 2.61)]
    recs += [_bad("A", 2.7)]                                                # a 0.1 s gap: no event
    recs += [_ok("A", 2.8)]
    recs += [_bad("A", 2.9, "lost")]                                        # 'lost' counts at once
    recs += [_ok("A", 3.0)]
    recs += [_ok("B", 0.0), _bad("B", 1.0)]                                 # lost until the end
    ev = tracking_events(recs)
    got = [(e.kind, e.device, round(e.timecode / TPS, 2)) for e in ev]
    assert got == [("tracking_lost", "B", 1.0), ("tracking_lost", "A", 1.5), ("tracking_regained", "A", 2.6),
                   ("tracking_lost", "A", 2.9), ("tracking_regained", "A", 3.0)]
    assert ev == sorted(ev, key=lambda e: e.timecode)


def test_event_schema():
    ev = tracking_events([_ok("A", 0.0), _bad("A", 0.2), _bad("A", 1.0), _ok("A", 1.2)])
    for e in ev:
        d = e.as_dict()
        assert isinstance(d["kind"], str) and d["kind"] in EVENT_KINDS
        assert isinstance(d["timecode"], int)
        assert d["device"] == "A"
        json.dumps(d)
    moved = TrackingEvent("station_moved", 123, lighthouse=5, shift_m=0.04, rotation_deg=1.5).as_dict()
    assert {"kind", "timecode", "lighthouse", "shift_m", "rotation_deg"} <= set(moved)


def test_decode_only_report_of_the_mirror_scene():
    """captures/scenes/lh2-reflections (a ceiling panel and a window, 4 s): both stations' reflective
    regions lie where the simulator put the reflected hits."""
    from survive_py.simulate.truth import read_json

    path = REPO / "captures" / "scenes" / "lh2-reflections.pcap.gz"
    data = collect(path, track=False)
    maps = station_maps(data.hit_log)
    rep = build_report(data, maps)
    json.dumps(rep, allow_nan=False)
    assert rep["mode"] == "decode-only" and rep["hits"] == len(data.hit_log)
    doc = read_json(path.with_name("lh2-reflections.truth.json"))
    H = {k: np.asarray(v) for k, v in doc["hits"].items() if k in ("kind", "station", "axis", "flags", "angle_model_rad")}
    for st in rep["stations"]:
        assert st["flagged"] > 100 and 0 < st["flagged_share"] < 0.5
        assert st["ootx"]["status"] in ("decoded", "not_decoded")
        assert st["sensors"] and sum(s["hits"] for s in st["sensors"]) == st["hits"]
        # the station's reflected hits (truth), in its angle space
        idx = [s["index"] for s in doc["stations"] if s["lighthouse"] == st["lighthouse"]][0]
        refl = (H["kind"] == 0) & (H["station"] == idx) & ((H["flags"].astype(int) & 1) > 0)
        assert refl.sum() > 50
        regs = st["reflective_regions"]
        assert regs, st["lighthouse"]
        # the largest region's box holds a good part of the truth's reflected angles on each axis
        r = regs[0]
        for axis, box in ((0, r["axis0_rad"]), (1, r["axis1_rad"])):
            a = H["angle_model_rad"][refl & (H["axis"] == axis)].astype(float)
            inside = (a >= box[0] - 0.03) & (a <= box[1] + 0.03)
            assert inside.mean() > 0.3, (st["lighthouse"], axis, box)
    txt = summary_text(rep)
    assert "reflective region" in txt and "lighthouse 0" in txt


def test_ootx_changed_only_when_the_calibration_changes():
    from types import SimpleNamespace as NS

    from survive_py.tracking.health_report import ootx_events

    a, b = NS(id=1, phase=(0.0, 0.1)), NS(id=2, phase=(0.0, 0.1))
    ev = ootx_events([("T20", 0, a, 10), ("T20", 0, a, 20), ("WM0", 0, b, 25), ("T20", 0, b, 30), ("T20", 5, a, 40)])
    assert [(e.kind, e.device, e.lighthouse, e.timecode) for e in ev] == [("ootx_changed", "T20", 0, 30)]
    assert "1 -> 2" in ev[0].detail


def test_lost_and_regained_on_a_simulated_loss(tmp_path):
    """A static LH2 tracker loses all light for 2.5 s: one tracking_lost after the fusion gives up
    (1 s without light), one tracking_regained right after the light returns."""
    from simhelp import calibration_file_from_truth, simulate

    from solver.station_config import load_stations

    toml = (REPO / "captures" / "scenes" / "lh2-static.toml").read_text()
    toml += '\n[[fault]]\nkind = "tracking_loss"\nstart_s = 3.0\nend_s = 5.5\n'
    cap = simulate(toml, tmp_path / "loss.pcap.gz", duration_s=7.0)
    st = load_stations(calibration_file_from_truth(cap, tmp_path / "st.json"))
    data = collect(cap, track=True, loaded_stations=st)
    rep = build_report(data)
    kinds = [(e["kind"], e["device"]) for e in rep["events"]]
    assert kinds == [("tracking_lost", "T20"), ("tracking_regained", "T20")]
    t0 = read_first_tick(cap)
    lost_s, back_s = ((e["timecode"] - t0) / TPS for e in rep["events"])
    assert 3.0 < lost_s < 4.6 and 5.5 < back_s < 6.0, (lost_s, back_s)


def read_first_tick(cap: Path) -> int:
    from survive_py.simulate.truth import read_json

    return int(read_json(cap.with_name(cap.name.replace(".pcap.gz", ".truth.json")))["clock"]["tick0"])
