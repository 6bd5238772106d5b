"""A station moved between two still stops (``survive_py.tracking.station_change``), found by the survey.

Facts checked:

* the change-point test on per-stop rotations: a step is found at the right stop; noise alone, a step
  below the floor or one within the stop-to-stop scatter is not called a move; stops without light
  are skipped and the cut still names the right stop;
* end to end on a simulated robot cell whose second station is raised by 3 cm between two stops (late
  in the run, and early) and
  re-aimed at the cell's centre (each hit moves by a fraction of a milliradian: the tracking's
  per-sweep monitor does not see it): the survey names the station (gravity decides between the
  two), puts the switch between the right stops and re-solves the station's 30 mm shift within 3 mm;
  the tracking records a ``station_moved`` event from the survey; ``calibrate cell`` then meets the
  issue's bounds (X within 0.15 mm and 0.025 deg, the cell-frame pose within 0.3 mm RMS; without the
  repair: 0.20 mm, 0.056 deg, 0.44 mm), using the stops before the move and leaving out, with the
  move as the reason, those tracked with the re-solved pose;
* the bundled clean cell capture has no change.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from calibration.capture_clock import capture_host_clock
from calibration.cell_run import calibrate_cell
from calibration.robot_log import read_robot_log
from calibration.tracked_poses import host_seconds, track_poses
from solver.se3 import Transform
from survive_py.simulate.engine import simulate
from survive_py.simulate.robot_cell import cell_truth_path, robot_log_path
from survive_py.simulate.scene import parse_scene
from survive_py.tracking.station_change import MIN_STEP_RAD, find_change
from survive_py.tracking.station_survey import survey_capture
from survive_py.tracking.tracker_pipeline import TrackOptions

SCENES = Path(__file__).resolve().parents[2] / "captures" / "scenes"
STOPS = 12
BUMPED = {"position": [-2.0, 1.9, 2.23], "look_at": [0.0, 0.0, 1.0]}  # station 1 (channel 5), 3 cm up


def _noise(n: int, sigma: float, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, sigma, (n, 3)) + np.array([3e-3, -2e-3, 0.0])


def test_a_step_is_found_at_its_stop() -> None:
    d = _noise(24, 0.8e-3, 1)
    d[17:] += np.array([-4e-3, 7e-3, 0.5e-3])
    step = find_change({0: d, 5: -d})
    assert step is not None and step.cut == 17
    assert abs(step.step_rad - np.linalg.norm([-4e-3, 7e-3, 0.5e-3])) < 1.5e-3


def test_noise_alone_is_no_move() -> None:
    found = [s for s in range(50) if find_change({0: (d := _noise(24, 0.8e-3, s)), 5: -d}) is not None]
    assert not found, f"seeds with a false change: {found}"


def test_a_step_below_the_floor_or_within_the_scatter_is_no_move() -> None:
    d = _noise(24, 1e-5, 2)
    d[12:, 0] += 0.8 * MIN_STEP_RAD  # far beyond its tiny scatter, but below the floor
    assert find_change({0: d}) is None
    d = _noise(24, 6e-3, 3)
    d[12:, 0] += 3e-3  # above the floor, within the scatter
    assert find_change({0: d}) is None


def test_stops_without_light_are_skipped() -> None:
    d = _noise(20, 0.5e-3, 4)
    d[11:] += np.array([0.0, 0.0, 6e-3])
    d[[3, 10, 15]] = np.nan
    step = find_change({1: d})
    assert step is not None and step.cut == 11


def _pose(v: list[float]) -> Transform:
    return Transform.from_xyz_qwxyz(np.array(v, dtype=float))


@pytest.fixture(scope="module", params=[8, 4], ids=["late", "early"])
def bumped_cell(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    """(capture, first stop after the bump): late, the stations come from the stops before it; early,
    from those after it."""
    before_stop = int(request.param)
    doc = tomllib.loads((SCENES / "cell.toml").read_text())
    tr = doc["trajectory"]
    tr.update(stops=STOPS, sample_seed=7)
    at = tr["start_s"] + before_stop * (tr["move_s"] + tr["dwell_s"]) - 0.5  # during the move to that stop
    doc["fault"] = [{"kind": "station_move", "station": 1, "at_s": at, "duration_s": 0.3, **BUMPED}]
    out = tmp_path_factory.mktemp("bumped-cell") / "cell-bump.pcap.gz"
    simulate(parse_scene(doc, "cell-bump", 7), out)
    return out, before_stop


def test_the_survey_finds_and_repairs_the_move(bumped_cell: tuple[Path, int]) -> None:
    bumped_cell, before_stop = bumped_cell
    res = survey_capture(bumped_cell, TrackOptions())
    assert len(res.changes) == 1, res.note
    ch = res.changes[0]
    assert ch.lighthouse == 5 and not ch.ambiguous, (ch.lighthouse, ch.note)
    assert abs(ch.shift_m - 0.03) < 3e-3, f"shift {ch.shift_m * 1e3:.1f} mm, truth 30 mm"
    stops = json.loads(cell_truth_path(bumped_cell).read_text())["stops"]
    log = read_robot_log(robot_log_path(bumped_cell))
    t_end_before = log[before_stop - 1].t_end_s
    t_start_after = log[before_stop].t_start_s
    assert len(stops) == STOPS
    t_switch = float(host_seconds(capture_host_clock(bumped_cell, res.device), ch.timecode))
    assert t_end_before < t_switch < t_start_after, (t_end_before, t_switch, t_start_after)


def test_calibrate_cell_after_a_move_between_stops(bumped_cell: tuple[Path, int]) -> None:
    bumped_cell, before_stop = bumped_cell
    tp = track_poses(bumped_cell)
    ev = [e for e in tp.events if e.kind == "station_moved" and e.extra.get("source") == "survey"]
    assert len(ev) == 1 and ev[0].lighthouse == 5, [e.message() for e in tp.events]
    res = calibrate_cell(tp, read_robot_log(robot_log_path(bumped_cell)))
    truth = json.loads(cell_truth_path(bumped_cell).read_text())
    X_true = _pose(truth["X"])
    assert res.X.distance_to(X_true) < 0.15e-3, f"X {res.X.distance_to(X_true) * 1e3:.3f} mm"
    assert math.degrees(res.X.rotation_angle_to(X_true)) < 0.025
    e = [(res.Y @ s.tracker).distance_to(_pose(st["tool"]) @ X_true)  # type: ignore[operator]
         for s, st in zip(res.stops, truth["stops"], strict=True) if s.used]
    assert len(e) >= min(before_stop, STOPS - before_stop) and float(np.sqrt(np.mean(np.square(e)))) < 0.3e-3, e
    t_switch = float(host_seconds(tp.clock, ev[0].timecode))
    late = before_stop > STOPS // 2  # the larger side is solved whole; the other is left out, with the move
    for s in res.stops:
        if (s.t_start_s > t_switch) == late:
            assert not s.used and "station_moved" in s.reason, (s.index, s.reason)
        elif s.used:
            assert not (s.t_start_s < t_switch < s.t_end_s), (s.index, s.t_start_s, s.t_end_s, t_switch)


def test_a_clean_cell_has_no_change() -> None:
    res = survey_capture(SCENES / "cell.pcap.gz", TrackOptions())
    assert res.solution is not None and res.changes == (), res.note
