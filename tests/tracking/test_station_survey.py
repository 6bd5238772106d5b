"""The station survey (``survive_py.tracking.station_survey``) on the committed LH2 robot scene.

The survey solves the stations from every still stop of the capture after one pass over it.  A stop
that ended long ago must keep its accelerometer "up" (each stop's gravity constrains the world's
level and, across stops, the stations): it is taken when the stop ends, because the set-up's IMU
buffer keeps only the last ``IMU_KEEP_TICKS``.  (Before this was so, a 60 s capture lost the up of
every stop but the last, the survey did not converge, and tracking was 8.7 mm RMS off.)

Facts checked, with the IMU buffer shrunk to 2 s so that every stop but the last is older:
every merged stop sample has its accelerometer mean, and the solved constellation's shape (the
distance between the two stations) matches the truth within 2 mm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import survive_py.tracking.geometry_setup as geometry_setup
import survive_py.tracking.station_survey as station_survey
from simhelp import load_truth
from survive_py.tracking.tracker_pipeline import TrackOptions

CAPTURE = Path(__file__).resolve().parents[2] / "captures" / "scenes" / "lh2-robot.pcap.gz"


def test_old_stops_keep_their_gravity(monkeypatch):
    monkeypatch.setattr(geometry_setup, "IMU_KEEP_TICKS", 2 * 48_000_000)
    seen: list = []
    solve = station_survey.solve_station_geometry

    def spy(samples, *a, **k):
        seen.append(list(samples))
        return solve(samples, *a, **k)

    monkeypatch.setattr(station_survey, "solve_station_geometry", spy)
    res = station_survey.survey_capture(CAPTURE, TrackOptions())
    assert seen and len(seen[0]) >= 5, f"{len(seen[0]) if seen else 0} stops surveyed"
    missing = [i for i, s in enumerate(seen[0]) if s.accel_device is None]
    assert not missing, f"stops without an accelerometer mean: {missing} of {len(seen[0])}"
    sol = res.solution.T_world_station
    truth = load_truth(CAPTURE).stations
    assert set(sol) == set(truth), (sorted(sol), sorted(truth))
    a, b = sorted(sol)
    d_est = float(np.linalg.norm(sol[a].t - sol[b].t))
    d_true = float(np.linalg.norm(truth[a].t - truth[b].t))
    assert abs(d_est - d_true) <= 2e-3, f"station distance {d_est:.4f} m, truth {d_true:.4f} m"


def _stop_ups(monkeypatch, options: TrackOptions) -> list[float]:
    """Per surveyed stop: the angle (rad) between its merged accelerometer "up" and the truth's up in
    the device frame at the stop's middle."""
    got: list = []
    merged = station_survey._merged_sample

    def spy(geo, d, run, cap_windows):
        s = merged(geo, d, run, cap_windows)
        got.append(((int(run[0].timecode) + int(run[-1].timecode)) // 2, s.accel_device))
        return s

    monkeypatch.setattr(station_survey, "_merged_sample", spy)
    station_survey.survey_capture(CAPTURE, options)
    truth = load_truth(CAPTURE)
    out = []
    for tc, a in got:
        up = truth.pose_at(tc).R.T @ np.array([0.0, 0.0, 1.0])
        out.append(float(np.arccos(np.clip(up @ a / np.linalg.norm(a), -1.0, 1.0))))
    return out


def test_level_from_rest_leaves_the_moves_out_of_each_stops_up(monkeypatch):
    """A stop found from the light reaches into the moves around it: its plain mean "up" leans by
    several mrad (the robot's arrival ringing, the next move's first acceleration); from its part at
    rest by the accelerometer (``GeometryOptions.level_from_rest``, the default) it is within 1 mrad
    of the truth."""
    import dataclasses

    rest = _stop_ups(monkeypatch, TrackOptions())
    o = TrackOptions()
    plain = _stop_ups(monkeypatch, dataclasses.replace(o, geometry=dataclasses.replace(o.geometry,
                                                                                        level_from_rest=False)))
    assert len(rest) >= 5 and len(plain) >= 5
    assert max(plain) > 5e-3, plain
    assert max(rest) < 1e-3, rest
