"""Relative station moves (bumps) in the simulator's faults (``survive_py.simulate.faults``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver.se3 import Transform, so3_exp
from survive_py.simulate.faults import Faults
from survive_py.simulate.scene import SceneError, load_scene

SCENES = Path(__file__).resolve().parents[2] / "captures" / "scenes"


def test_bump_scene_truth_records_the_relative_move():
    sc = load_scene(SCENES / "lh2-bump.toml")
    f = Faults(sc.faults, sc.stations)
    st = sc.stations[0]
    T0 = st.T_world_station
    expect = Transform(so3_exp(np.radians(1.5) * np.array([0.0, 0.0, 1.0])) @ T0.R, T0.t + [0.0, 0.04, 0.0])
    after = f.station_pose(st, 11.2)
    assert after.distance_to(expect) < 1e-12 and after.rotation_angle_to(expect) < 1e-12
    assert f.station_pose(st, 10.99).distance_to(T0) == 0.0
    mid = f.station_pose(st, 11.025)  # minimum jerk: half-way at half the duration
    assert abs(mid.distance_to(T0) - 0.02) < 1e-9
    doc = json.loads((SCENES / "lh2-bump.truth.json").read_text())
    hist = doc["stations"][0]["pose_history"]
    assert len(hist) == 2 and np.allclose(hist[1]["T_world_station"], expect.as_xyz_qwxyz(), atol=1e-8)


def test_relative_moves_chain_and_do_not_mix_with_absolute_keys():
    sc = load_scene(SCENES / "lh2-bump.toml")
    st = sc.stations[0]
    spec = sc.faults[0]
    second = type(spec)("station_move", {"station": 0, "at_s": 15.0, "offset_m": [0.01, 0.0, 0.0]})
    f = Faults((second, spec), sc.stations)  # listed out of time order: applied in time order
    end = f.station_pose(st, 19.0)
    assert np.allclose(end.t, st.T_world_station.t + [0.01, 0.04, 0.0])
    bad = type(spec)("station_move", {"station": 0, "at_s": 1.0, "offset_m": [0, 0, 0.1], "position": [0, 0, 1]})
    with pytest.raises(SceneError, match="do not mix"):
        Faults((bad,), sc.stations)
    with pytest.raises(SceneError, match="rotation_axis"):
        Faults((type(spec)("station_move", {"station": 0, "at_s": 1.0, "rotation_deg": 1, "rotation_axis": [0, 0, 0]}),),
               sc.stations)
