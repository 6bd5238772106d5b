"""Station-move detection during tracking (``survive_py.tracking.station_monitor``), through the
whole ``track`` pipeline on the committed bumped-station scene ``captures/scenes/lh2-bump``: the
robot moves of ``lh2-robot`` (20 s, two LH2 stations), station 0 shifted 4 cm and turned 1.5 deg
within 50 ms at 11.0 s (in a dwell), nothing else wrong.

What is measured (issue 11, "It must show"):

1. a ``station_moved`` event for lighthouse 0 within 1 s after the bump (device ticks against the
   truth's clock), the only event, and no event at all on ``lh2-robot`` (no bump);
2. a pose in >= 98 % of the 50 ms bins of the run (from the first pose on) and <= 1 mm position
   RMS over *all* pose records
   after one rigid alignment of the whole run to the truth (one world: the stations that did not
   move keep it);
3. the re-solved station against the truth's new pose, in the tracker's world (the same
   alignment): within 5 mm and 0.1 deg;
4. the same with the per-sweep estimator (its own accuracy is ~1 mm: bound 1.5 mm);
5. the stderr line and the ``OUTPUT.events.jsonl`` sidecar of ``survive-py track``.

Figures are carried in the assertion messages (``pytest -s`` prints them).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from simhelp import load_truth, rms, trajectory_errors

from solver.se3 import Transform
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture

SCENES = Path(__file__).resolve().parents[2] / "captures" / "scenes"
BUMP = SCENES / "lh2-bump.pcap.gz"
BIN_S = 0.05


def _truth_doc(cap: Path) -> dict:
    return json.loads(cap.with_name(cap.name.replace(".pcap.gz", ".truth.json")).read_text())


def _bump(cap: Path) -> tuple[int, int, Transform]:
    """(lighthouse, bump start in device ticks, T_world_station after it) of the scene's one move."""
    doc = _truth_doc(cap)
    tick0 = int(doc["clock"]["tick0"])
    for s in doc["stations"]:
        for h in s["pose_history"][1:]:
            return int(s["lighthouse"]), tick0 + round(h["at_s"] * 48e6), Transform.from_xyz_qwxyz(
                h["T_world_station"])
    raise AssertionError("the scene has no station move")


def _coverage(recs, truth) -> float:
    """Share of the 50 ms bins from the first pose (the light starts 0.2 s into a simulated
    capture) to the end of the truth that hold a pose record."""
    t0 = min(r.timecode for r in recs if r.ok)
    dur = (int(truth.timecode[-1]) - t0) / 48e6
    bins = np.zeros(int(np.ceil(dur / BIN_S)), bool)
    for r in recs:
        if r.ok:
            b = int((r.timecode - t0) / 48e6 // BIN_S)
            if 0 <= b < len(bins):
                bins[b] = True
    return float(bins.mean())


@pytest.fixture(scope="module")
def tracked():
    cache: dict = {}

    def get(scene: str, estimator: str = "fusion"):
        key = (scene, estimator)
        if key not in cache:
            cap = SCENES / f"{scene}.pcap.gz"
            p, recs = track_capture(cap, TrackOptions(estimator=estimator))
            cache[key] = (p, recs, load_truth(cap))
        return cache[key]

    return get


@pytest.mark.parametrize("estimator", ["fusion", "sweep"])
def test_bumped_station_is_detected_within_1s(tracked, estimator):
    p, _recs, _truth = tracked("lh2-bump", estimator)
    k, t_bump, _ = _bump(BUMP)
    moved = [e for e in p.events if e.kind == "station_moved"]
    assert len(moved) == 1 and len(p.events) == 1, [e.message() for e in p.events]
    ev = moved[0]
    delay = (ev.timecode - t_bump) / 48e6
    print(f"{estimator}: {ev.kind} {delay * 1e3:.0f} ms after the bump (first sweep off "
          f"{(ev.extra['first_off_timecode'] - t_bump) / 48e6 * 1e3:.0f} ms), first estimate "
          f"{ev.shift_m * 1e3:.1f} mm / {ev.rotation_deg:.2f} deg")
    assert ev.lighthouse == k and 0 <= delay <= 1.0, (ev.message(), delay)
    assert ev.shift_m is not None and 0.01 < ev.shift_m < 0.1, ev.message()  # a first estimate
    d = ev.as_dict()
    assert d["kind"] == "station_moved" and {"lighthouse", "shift_m", "rotation_deg", "timecode"} <= set(d)


@pytest.mark.parametrize("estimator,bound_mm", [("fusion", 1.0), ("sweep", 1.5)])
def test_tracking_goes_on_in_one_world(tracked, estimator, bound_mm):
    p, recs, truth = tracked("lh2-bump", estimator)
    cov = _coverage(recs, truth)
    e = trajectory_errors(recs, truth)
    k, t_bump, _T_new = _bump(BUMP)
    after = e.timecode > t_bump
    fig = (f"{estimator}: coverage {cov:.3f}, position RMS {e.pos_rms_m * 1e3:.3f} mm (max "
           f"{e.pos_err_m.max() * 1e3:.2f}), after the bump {rms(e.pos_err_m[after]) * 1e3:.3f} mm")
    print(fig)
    assert cov >= 0.98, fig
    assert e.pos_rms_m <= bound_mm * 1e-3, fig
    src = p.registry.entries[k].pose_source
    assert src == "re-solved after a move (others fixed)", src


def test_resolved_station_matches_the_truth(tracked):
    p, recs, truth = tracked("lh2-bump")
    k, _, T_new = _bump(BUMP)
    A = trajectory_errors(recs, truth).alignment  # truth world -> tracker world
    ours = p.registry.entries[k].T_world_station
    dp, dr = ours.distance_to(A @ T_new), np.degrees(ours.rotation_angle_to(A @ T_new))
    print(f"re-solved lighthouse {k}: {dp * 1e3:.2f} mm, {dr:.3f} deg from the truth")
    assert dp <= 5e-3 and dr <= 0.1, (dp, dr)


def test_no_event_without_a_bump(tracked):
    p, recs, truth = tracked("lh2-robot")
    assert p.events == [], [e.message() for e in p.events]
    assert trajectory_errors(recs, truth).pos_rms_m <= 0.3e-3


def test_track_prints_the_event_and_writes_the_sidecar(tmp_path):
    from survive_py.cli import main

    out = tmp_path / "poses.csv"
    res = CliRunner().invoke(main, ["track", str(BUMP), "-o", str(out), "--estimator", "sweep",
                                    "--max-seconds", "12.5"])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if "station_moved" in ln]
    assert len(lines) == 1 and "lighthouse 0" in lines[0], res.output
    side = [json.loads(x) for x in (tmp_path / "poses.csv.events.jsonl").read_text().splitlines()]
    assert [e["kind"] for e in side] == ["station_moved"] and side[0]["lighthouse"] == 0


def test_single_station_in_view_the_imu_tells(tmp_path):
    """Station 1 hidden from 2.5 s on, station 0 bumped at 3.5 s (4 cm, 1.5 deg), the device at rest
    (``single_station_bump.toml``): only the IMU's zero-velocity evidence says the station, not the
    device, moved.  Measured against the truth in the world of the first 2 s (a static device: the
    rigid alignment of positions is not defined, so the truth is anchored on one early pose)."""
    from simhelp import calibration_file_from_truth, simulate

    from solver.station_config import load_stations

    cap = simulate((Path(__file__).parent / "single_station_bump.toml").read_text(), tmp_path / "single.pcap.gz")
    truth = load_truth(cap)
    loaded = load_stations(calibration_file_from_truth(cap, tmp_path / "cal.json"))
    p, recs = track_capture(cap, TrackOptions(), loaded)
    k, t_bump, _ = _bump(cap)
    moved = [e for e in p.events if e.kind == "station_moved"]
    assert len(moved) == 1 and moved[0].lighthouse == k and moved[0].extra["single_station"], p.events
    delay = (moved[0].timecode - t_bump) / 48e6
    assert 0 <= delay <= 1.0, delay
    ok = [r for r in recs if r.ok]
    t0 = int(truth.timecode[0])
    ref = next(r for r in ok if r.timecode - t0 > 1.0 * 48e6)
    A = ref.T_world_device @ truth.pose_at(ref.timecode).inverse()
    err = np.array([r.T_world_device.distance_to(A @ truth.pose_at(r.timecode)) for r in ok])
    after = np.array([r.timecode > t_bump for r in ok])
    cov = _coverage(recs, truth)
    fig = (f"single station: event {delay * 1e3:.0f} ms after the bump, coverage {cov:.3f}, position RMS "
           f"{rms(err) * 1e3:.3f} mm, after the bump max {err[after].max() * 1e3:.3f} mm")
    print(fig)
    assert cov >= 0.98 and rms(err) <= 1e-3 and err[after].max() <= 1e-3, fig


def test_faults_scene_slow_push_late_station_and_loss(tmp_path):
    """``lh2-faults`` (6 s, the tracker at rest): station 1 powers on at 1.5 s (its first pose, from
    one stop, is re-solved without an event), station 0 is pushed 3 cm / 1 deg over 0.3 s from 3.0 s,
    all light is lost 4.2-4.7 s.  One ``station_moved`` within 1 s; after the push the position stays
    within 1 mm of the truth in the world of the both-station stretch before it (2.0-3.0 s; a static
    device: anchored on one pose there).  Without the monitor it ended ~13 mm off."""
    from simhelp import calibration_file_from_truth

    from solver.station_config import load_stations

    cap = SCENES / "lh2-faults.pcap.gz"
    truth = load_truth(cap)
    p, recs = track_capture(cap, TrackOptions(), load_stations(calibration_file_from_truth(cap, tmp_path / "c.json")))
    k, t_move, _ = _bump(cap)
    moved = [e for e in p.events if e.kind == "station_moved"]
    assert len(moved) == 1 and moved[0].lighthouse == k, [e.message() for e in p.events]
    assert 0 <= (moved[0].timecode - t_move) / 48e6 <= 1.0
    ok = [r for r in recs if r.ok]
    t0 = int(truth.timecode[0])
    ref = next(r for r in ok if r.timecode - t0 > 2.5 * 48e6)
    A = ref.T_world_device @ truth.pose_at(ref.timecode).inverse()
    after = [r for r in ok if r.timecode > t_move]
    err = np.array([r.T_world_device.distance_to(A @ truth.pose_at(r.timecode)) for r in after])
    cov = _coverage(recs, truth)
    print(f"faults: coverage {cov:.3f}, after the push max {err.max() * 1e3:.3f} mm")
    assert cov >= 0.98 and err.max() <= 1e-3, (cov, err.max())
