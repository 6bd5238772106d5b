"""The robot's log of a calibration run: where the tool was and when it was still.

Format (CSV, header required, extra columns ignored)::

    t_start_s,t_end_s,tool_x,tool_y,tool_z,tool_qw,tool_qx,tool_qy,tool_qz

one row per stop: the robot held the tool (flange) pose ``T_base_tool`` (metres, w-first unit
quaternion, robot base frame) from ``t_start_s`` to ``t_end_s``. Times are seconds on the capture's
host clock: a libsurvive recording's first column, or a pcap's packet time since its first packet
(``calibration.capture_clock``). Both time cells of a row may be empty (or the two columns left out
altogether): such rows are paired, in order, with the dwells found in the tracking
(``calibration.dwell``).

Every bad row raises ``PoseFileError`` naming the file and line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from calibration.errors import PoseFileError
from calibration.pose_io import (
    POSE_COLUMNS,
    TOOL_COLUMNS,
    iter_csv_rows,
    pose_from_values,
)
from solver.se3 import Transform

TIME_COLUMNS: tuple[str, ...] = ("t_start_s", "t_end_s")
LOG_COLUMNS: tuple[str, ...] = TIME_COLUMNS + TOOL_COLUMNS


@dataclass(frozen=True)
class RobotStop:
    """One row of the robot log: ``line`` (1-based, in the file), the still interval (host seconds,
    None when the row gives no times) and the tool pose ``T_base_tool``."""

    line: int
    t_start_s: float | None
    t_end_s: float | None
    T_base_tool: Transform

    @property
    def timed(self) -> bool:
        return self.t_start_s is not None


def _time(cell: str, where: str, name: str) -> float | None:
    if cell == "":
        return None
    try:
        v = float(cell)
    except ValueError:
        raise PoseFileError(f"{where}: {name} {cell!r} is not a number (seconds)") from None
    if not math.isfinite(v):
        raise PoseFileError(f"{where}: {name} must be finite, got {cell!r}")
    return v


def read_robot_log(path: str | Path) -> list[RobotStop]:
    """The stops of a robot log (see the module docstring), in file order."""
    stops: list[RobotStop] = []
    last: RobotStop | None = None  # the latest timed stop
    for line, row in iter_csv_rows(path, TOOL_COLUMNS):
        where = f"{path} line {line}"
        t0 = _time(row.get("t_start_s", ""), where, "t_start_s")
        t1 = _time(row.get("t_end_s", ""), where, "t_end_s")
        if (t0 is None) != (t1 is None):
            raise PoseFileError(f"{where}: give both t_start_s and t_end_s, or leave both empty")
        if t0 is not None and t1 is not None and not t1 > t0:
            raise PoseFileError(f"{where}: t_end_s ({t1}) must be after t_start_s ({t0})")
        try:
            vals = [float(row[f"tool_{c}"]) for c in POSE_COLUMNS]
        except ValueError as exc:
            raise PoseFileError(f"{where}: non-numeric tool pose value ({exc})") from None
        T = pose_from_values(vals, where)
        if t0 is not None and last is not None and last.t_end_s is not None and t0 < last.t_end_s:
            raise PoseFileError(f"{where}: this stop starts at {t0} s, before the previous one ends "
                                f"({last.t_end_s} s, line {last.line}); rows must be in time order")
        stops.append(RobotStop(line, t0, t1, T))
        if t0 is not None:
            last = stops[-1]
    if not stops:
        raise PoseFileError(f"{path}: no stops (only a header)")
    return stops
