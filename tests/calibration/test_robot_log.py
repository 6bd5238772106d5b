"""The robot log parser: good rows with and without times, bad rows with their line numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibration.errors import CalibrationError, InvalidPoseError, PoseFileError
from calibration.robot_log import read_robot_log

HEADER = "t_start_s,t_end_s,tool_x,tool_y,tool_z,tool_qw,tool_qx,tool_qy,tool_qz\n"
POSE = "0.4,-0.5,1.4,1,0,0,0"


def _log(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "log.csv"
    p.write_text(text)
    return p


def test_timed_and_untimed_rows(tmp_path: Path) -> None:
    p = _log(tmp_path, HEADER + f"1.0,3.5,{POSE}\n\n,,0.5,-0.4,1.3,0.7071068,0.7071068,0,0\n6.0,8.25,{POSE}\n")
    stops = read_robot_log(p)
    assert [s.line for s in stops] == [2, 4, 5]
    assert (stops[0].t_start_s, stops[0].t_end_s) == (1.0, 3.5)
    assert not stops[1].timed and stops[1].t_start_s is None and stops[1].t_end_s is None
    assert np.allclose(stops[1].T_base_tool.t, [0.5, -0.4, 1.3])
    assert np.allclose(stops[1].T_base_tool.R @ [0, 1, 0], [0, 0, 1], atol=1e-6)  # 90 deg about x
    assert stops[2].t_end_s == 8.25


def test_log_without_time_columns(tmp_path: Path) -> None:
    p = _log(tmp_path, "tool_x,tool_y,tool_z,tool_qw,tool_qx,tool_qy,tool_qz,comment\n" + POSE + ",first\n")
    [s] = read_robot_log(p)
    assert not s.timed and s.line == 2


@pytest.mark.parametrize("rows, line, words", [
    (f"1.0,abc,{POSE}\n", 2, "t_end_s 'abc' is not a number"),
    (f"1.0,,{POSE}\n", 2, "give both t_start_s and t_end_s"),
    (f"1.0,2.0,{POSE}\n3.0,3.0,{POSE}\n", 3, "must be after t_start_s"),
    (f"1.0,2.0,{POSE}\n1.5,3.0,{POSE}\n", 3, "before the previous one ends"),
    ("1.0,2.0,0.4,-0.5,1.4,1,0,0\n", 2, "8 fields, header has 9"),
    ("1.0,2.0,0.4,-0.5,x,1,0,0,0\n", 2, "non-numeric"),
    (f"1.0,2.0,{POSE}\n4.0,5.0,0.4,-0.5,1.4,2,0,0,0\n", 3, "unit quaternion"),
    (f"1.0,inf,{POSE}\n", 2, "must be finite"),
])
def test_bad_rows_name_their_line(tmp_path: Path, rows: str, line: int, words: str) -> None:
    p = _log(tmp_path, HEADER + rows)
    with pytest.raises(CalibrationError, match=words) as exc:
        read_robot_log(p)
    assert f"{p} line {line}:" in str(exc.value)
    assert isinstance(exc.value, (PoseFileError, InvalidPoseError))


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(PoseFileError, match="no stops"):
        read_robot_log(_log(tmp_path, HEADER))
    with pytest.raises(PoseFileError, match="header lacks tool_qz"):
        read_robot_log(_log(tmp_path, "t_start_s,t_end_s,tool_x,tool_y,tool_z,tool_qw,tool_qx,tool_qy\n"))
    with pytest.raises(PoseFileError, match="cannot open"):
        read_robot_log(tmp_path / "missing.csv")
