"""Reading back what ``survive-py track`` writes (:mod:`survive_py.tracking.pose_output`): poses as
CSV (header :data:`~survive_py.tracking.pose_output.CSV_COLUMNS`) or JSON lines.

The format is told from the content (a JSON object on the first line, else a CSV header).  Every row
becomes a :class:`PoseRow`; rows without a pose (failed solves) have ``T_world_device`` None.  A
row that cannot be read (a missing or non-numeric field, a zero quaternion) is left out with a
:class:`PoseFileWarning` naming the file and line, and reading goes on; a file that is no pose file
at all (no ``timecode``/``device`` columns) raises :class:`PoseFileError`.

Units and frames as written: ``timecode`` 48 MHz device ticks; ``T_world_device`` maps the
``modelPoints`` frame into the tracking world (z up, metres); ``cov_position_world`` m^2 (world
axes), ``cov_rotation_body`` rad^2 (body axes, right perturbation); ``cov_tangent`` (JSONL only)
the 6x6 of ``[omega (rad), v (m)]``; ``velocity_world`` m/s, ``angular_velocity_body`` rad/s.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from solver.se3 import Transform, quat_to_matrix
from survive_py.tracking.pose_output import POSE_COLUMNS

_NAMES = ("xx", "xy", "xz", "yy", "yz", "zz")
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


class PoseFileError(ValueError):
    """The file is not a pose file (or cannot be read at all)."""


class PoseFileWarning(UserWarning):
    """One row could not be read; it was left out."""


@dataclass(frozen=True)
class PoseRow:
    """One row of a pose file (see the module docstring)."""

    timecode: int
    device: str
    status: str
    T_world_device: Transform | None
    cov_position_world: np.ndarray | None = None
    cov_rotation_body: np.ndarray | None = None
    cov_tangent: np.ndarray | None = None
    velocity_world: np.ndarray | None = None
    angular_velocity_body: np.ndarray | None = None
    line: int = 0


def _float(v) -> float | None:
    if v is None or v == "":
        return None
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"not a finite number: {v!r}")
    return f


def _sym3(d: dict, prefix: str) -> np.ndarray | None:
    vals = [_float(d.get(f"{prefix}_{n}")) for n in _NAMES]
    if any(v is None for v in vals):
        return None
    C = np.zeros((3, 3))
    for (i, j), v in zip(_UPPER, vals):
        C[i, j] = C[j, i] = v
    return C


def _vec3(d: dict, keys: tuple[str, str, str]) -> np.ndarray | None:
    vals = [_float(d.get(k)) for k in keys]
    return None if any(v is None for v in vals) else np.array(vals)


def _row(d: dict, line: int) -> PoseRow:
    tc, dev = d.get("timecode"), d.get("device")
    if tc in (None, "") or not dev:
        raise ValueError("no timecode or device")
    pose_vals = [_float(d.get(k)) for k in POSE_COLUMNS[2:]]
    T = None
    if all(v is not None for v in pose_vals):
        q = np.array(pose_vals[3:])
        n = float(np.linalg.norm(q))
        if not n > 0.5:
            raise ValueError(f"the quaternion {q.tolist()} is not a unit quaternion")
        T = Transform(quat_to_matrix(q / n), np.array(pose_vals[:3]))
    elif any(v is not None for v in pose_vals):
        raise ValueError("some pose columns are empty and others are not")
    ct = d.get("cov_tangent")
    cov_t = None
    if ct:
        cov_t = np.asarray(ct, float)
        if cov_t.shape != (6, 6):
            raise ValueError(f"cov_tangent is {cov_t.shape}, not 6x6")
    return PoseRow(int(tc), str(dev), str(d.get("status") or ""), T, _sym3(d, "cov_pos"), _sym3(d, "cov_rot"), cov_t,
                   _vec3(d, ("vx", "vy", "vz")), _vec3(d, ("wx", "wy", "wz")), line)


def read_poses(path: str | os.PathLike[str]) -> Iterator[PoseRow]:
    """Every readable row of a pose file, in file order (see the module docstring)."""
    path = os.fspath(path)
    try:
        f = open(path, newline="", encoding="utf-8")
    except OSError as exc:
        raise PoseFileError(f"{path}: {exc.strerror or exc}") from None
    with f:
        try:
            first = f.readline()
            if not first.strip():
                raise PoseFileError(f"{path}: empty file, not a survive-py pose file")
            if first.lstrip().startswith("{"):
                yield from _jsonl(path, first, f)
            else:
                yield from _csv(path, first, f)
        except UnicodeDecodeError:
            raise PoseFileError(f"{path}: not UTF-8 text (a binary file?): not a survive-py pose file") from None


def _warn(path: str, line: int, exc: Exception) -> None:
    warnings.warn(PoseFileWarning(f"{path}:{line}: row left out: {exc}"), stacklevel=3)


def _jsonl(path: str, first: str, f) -> Iterator[PoseRow]:
    for n, text in enumerate(itertools.chain([first], f), start=1):
        if not text.strip():
            continue
        try:
            d = json.loads(text)
            if not isinstance(d, dict):
                raise ValueError("not a JSON object")
            if n == 1 and not ("timecode" in d and "device" in d):
                raise PoseFileError(f"{path}: the first line has no timecode and device: not a survive-py pose file")
            yield _row(d, n)
        except PoseFileError:
            raise
        except (ValueError, TypeError) as exc:
            _warn(path, n, exc)


def _csv(path: str, first: str, f) -> Iterator[PoseRow]:
    header = next(csv.reader([first]))
    if "timecode" not in header or "device" not in header:
        raise PoseFileError(f"{path}: the header has no timecode and device columns: not a survive-py pose file")
    for n, cells in enumerate(csv.reader(f), start=2):
        if not cells:
            continue
        try:
            if len(cells) != len(header):
                raise ValueError(f"{len(cells)} fields, the header has {len(header)}")
            yield _row(dict(zip(header, cells)), n)
        except ValueError as exc:
            _warn(path, n, exc)
