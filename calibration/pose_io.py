"""Reading and writing pose lists (CSV / JSON): robot programs, hand-eye samples, calibration results.

Formats (metres, unit quaternions w-first; ``T_a_b`` as in ``solver.se3``):

* **pose list** -- CSV with header ``x,y,z,qw,qx,qy,qz`` (extra columns are allowed and kept by the
  streaming reader), JSON lines (one object per line, as ``survive-py track -o poses.jsonl``), or
  JSON: a list of ``{"x","y","z","qw","qx","qy","qz"}`` objects, or an object
  ``{"frame": ..., "poses": [...]}``. The format follows the name: ``.json`` is JSON, ``.jsonl`` /
  ``.ndjson`` JSON lines, anything else CSV (standard input: JSON lines if it starts with ``{``).
  One reader, ``iter_pose_file``, serves every command. A row whose seven pose values are all empty
  (CSV) or null / absent (JSON) carries no pose (``survive-py track`` writes such rows for failed
  solves); the readers skip and count them where asked to.
* **samples** (one row per robot stop) -- CSV with header
  ``tool_x,tool_y,tool_z,tool_qw,tool_qx,tool_qy,tool_qz,tracker_x,...,tracker_qz``: the tool (flange)
  pose ``T_base_tool`` and the averaged tracker pose ``T_world_tracker``; or JSON, a list of
  ``{"tool": {pose}, "tracker": {pose}}`` objects (flat objects with the CSV names work too).
* **calibration** -- JSON ``{"X": {pose}, "Y": {pose}, ...}`` with ``X = T_tool_tracker`` and
  ``Y = T_base_world``, as printed by ``survive-py calibrate handeye --json``.

A file named ``-`` is standard input (CSV) or output.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import json
import math
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from calibration.errors import InvalidPoseError, PoseFileError
from calibration.validation import UNIT_QUATERNION_TOLERANCE
from solver.se3 import Transform

POSE_COLUMNS: tuple[str, ...] = ("x", "y", "z", "qw", "qx", "qy", "qz")
TOOL_COLUMNS: tuple[str, ...] = tuple(f"tool_{c}" for c in POSE_COLUMNS)
TRACKER_COLUMNS: tuple[str, ...] = tuple(f"tracker_{c}" for c in POSE_COLUMNS)
SAMPLE_COLUMNS: tuple[str, ...] = TOOL_COLUMNS + TRACKER_COLUMNS

_DIGITS = 9  # decimals written: 1 nm, and 1e-9 in a quaternion


def pose_from_values(values: Sequence[float], where: str) -> Transform:
    """Transform from ``[x, y, z, qw, qx, qy, qz]``; ``InvalidPoseError`` (naming ``where``) if not finite
    or if the quaternion is not of unit norm (within 1e-3)."""
    v = [float(x) for x in values]
    if len(v) != 7:
        raise PoseFileError(f"{where}: expected 7 values x,y,z,qw,qx,qy,qz, got {len(v)}")
    if not all(math.isfinite(x) for x in v):
        raise InvalidPoseError(f"{where}: NaN or inf in pose {v}")
    n = math.sqrt(sum(x * x for x in v[3:]))
    if abs(n - 1.0) > UNIT_QUATERNION_TOLERANCE:
        raise InvalidPoseError(
            f"{where}: quaternion (qw,qx,qy,qz)={tuple(v[3:])} has norm {n:.6g}; a unit quaternion is expected"
        )
    return Transform.from_xyz_qwxyz(np.array(v))


def pose_to_dict(T: Transform) -> dict[str, float]:
    """``{"x","y","z","qw","qx","qy","qz"}`` (metres; unit quaternion with qw >= 0)."""
    return {k: round(float(v), _DIGITS) for k, v in zip(POSE_COLUMNS, T.as_xyz_qwxyz(), strict=True)}


def pose_from_dict(d: Mapping[str, Any], where: str, prefix: str = "") -> Transform:
    if not isinstance(d, Mapping):
        raise PoseFileError(f"{where}: expected an object with keys {', '.join(POSE_COLUMNS)}")
    missing = [prefix + c for c in POSE_COLUMNS if prefix + c not in d]
    if missing:
        raise PoseFileError(f"{where}: missing key(s) {', '.join(missing)}")
    try:
        vals = [float(d[prefix + c]) for c in POSE_COLUMNS]
    except (TypeError, ValueError) as exc:
        raise PoseFileError(f"{where}: non-numeric pose value ({exc})") from None
    return pose_from_values(vals, where)


# --- CSV -----------------------------------------------------------------------------------------


@contextlib.contextmanager
def _open_text(path: str | Path, mode: str) -> Iterator[IO[str]]:
    """Open a text file; ``-`` is stdin/stdout, left open on exit."""
    if str(path) == "-":
        yield sys.stdin if "r" in mode else sys.stdout
        return
    try:
        fh = open(path, mode, newline="", encoding="utf-8")
    except OSError as exc:
        raise PoseFileError(f"{path}: cannot open ({exc.strerror})") from None
    with fh:
        yield fh


def _check_header(header: Sequence[str] | None, required: Sequence[str], where: str) -> list[str]:
    if not header:
        raise PoseFileError(f"{where}: empty file (expected a header {','.join(required)})")
    names = [h.strip() for h in header]
    if len(names) == 1 and "," in names[0]:
        raise PoseFileError(f"{where}: the header is one quoted field {header[0]!r}; write the column names "
                            f"unquoted, separated by commas ({','.join(required)})")
    if len(set(names)) != len(names):
        raise PoseFileError(f"{where}: duplicated column in header {','.join(names)}")
    missing = [c for c in required if c not in names]
    if missing:
        got = ",".join(names)
        if got.lstrip().startswith("{"):
            raise PoseFileError(f"{where}: this looks like JSON lines, not CSV; name the file .jsonl "
                                "(or .json for one JSON document)")
        if len(got) > 160:
            got = got[:160] + "..."
        raise PoseFileError(
            f"{where}: header lacks {','.join(missing)}; expected columns {','.join(required)} (got {got})"
        )
    return names


def iter_csv_rows(path: str | Path, required: Sequence[str]) -> Iterator[tuple[int, dict[str, str]]]:
    """Stream ``(line number, row dict)`` of a CSV whose header must contain ``required`` columns."""
    with _open_text(path, "r") as fh:
        yield from _csv_rows(fh, str(path), required)


def _csv_rows(lines: Iterable[str], name: str, required: Sequence[str]) -> Iterator[tuple[int, dict[str, str]]]:
    reader = csv.reader(lines)
    names = _check_header(next(reader, None), required, name)
    for row in reader:
        line = reader.line_num
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(names):
            raise PoseFileError(f"{name} line {line}: {len(row)} fields, header has {len(names)}")
        yield line, {k: v.strip() for k, v in zip(names, row, strict=True)}


def _row_pose(row: Mapping[str, str], prefix: str, where: str) -> Transform:
    try:
        vals = [float(row[prefix + c]) for c in POSE_COLUMNS]
    except ValueError as exc:
        raise PoseFileError(f"{where}: non-numeric value ({exc})") from None
    return pose_from_values(vals, where)


def iter_pose_rows(path: str | Path) -> Iterator[tuple[dict[str, str], Transform]]:
    """Stream a pose-list CSV: ``(row, pose)`` with all the row's columns (extras kept)."""
    for line, row in iter_csv_rows(path, POSE_COLUMNS):
        yield row, _row_pose(row, "", f"{path} line {line}")


def _is_json(path: str | Path) -> bool:
    return str(path).lower().endswith(".json")


def _load_json(path: str | Path) -> Any:
    try:
        with _open_text(path, "r") as fh:
            return json.load(fh)
    except json.JSONDecodeError as exc:
        raise PoseFileError(f"{path}: not valid JSON ({exc})") from None


# --- one reader for CSV, JSON lines and JSON ----------------------------------------------------------


@dataclass(frozen=True)
class PoseRow:
    """One row of a pose file: ``where`` (file and line or item), every field as read (JSON values
    kept as they are, CSV cells as strings), the pose (None when the row carries none) and the
    file's format (``csv``, ``jsonl`` or ``json``)."""

    where: str
    fields: dict[str, Any]
    pose: Transform | None
    format: str = "csv"


def pose_file_format(path: str | Path) -> str:
    """``"json"``, ``"jsonl"`` or ``"csv"`` by the file name (see the module docstring)."""
    s = str(path).lower()
    if s.endswith(".json"):
        return "json"
    if s.endswith((".jsonl", ".ndjson")):
        return "jsonl"
    return "csv"


def _empty(v: Any) -> bool:
    return v is None or (isinstance(v, str) and v.strip() == "")


def _row_or_none(d: Mapping[str, Any], where: str) -> Transform | None:
    present = [c for c in POSE_COLUMNS if not _empty(d.get(c))]
    if not present:
        return None
    if len(present) != len(POSE_COLUMNS):
        missing = [c for c in POSE_COLUMNS if c not in present]
        raise PoseFileError(f"{where}: pose value(s) {','.join(missing)} missing while others are given")
    try:
        vals = [float(d[c]) for c in POSE_COLUMNS]
    except (TypeError, ValueError) as exc:
        raise PoseFileError(f"{where}: non-numeric pose value ({exc})") from None
    return pose_from_values(vals, where)


def _iter_jsonl(fh: IO[str], name: str, first: str = "") -> Iterator[tuple[str, dict[str, Any]]]:
    lines = [first] if first else []
    for line_no, text in enumerate(itertools.chain(lines, fh), start=1):
        if not text.strip():
            continue
        where = f"{name} line {line_no}"
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise PoseFileError(f"{where}: not valid JSON ({exc.msg} at column {exc.colno})") from None
        if not isinstance(d, dict):
            raise PoseFileError(f"{where}: expected a JSON object with keys {','.join(POSE_COLUMNS)}")
        yield where, d


def iter_pose_file(path: str | Path) -> Iterator[PoseRow]:
    """Every row of a pose file, CSV, JSON lines or JSON (see the module docstring), in order."""
    fmt = pose_file_format(path)
    if fmt == "json":
        data = _load_json(path)
        items = data.get("poses") if isinstance(data, dict) else data
        if not isinstance(items, list):
            raise PoseFileError(f"{path}: expected a JSON list of poses or {{\"poses\": [...]}}")
        for i, d in enumerate(items):
            where = f"{path} pose {i}"
            if not isinstance(d, Mapping):
                raise PoseFileError(f"{where}: expected an object with keys {','.join(POSE_COLUMNS)}")
            yield PoseRow(where, dict(d), _row_or_none(d, where), "json")
        return
    if fmt == "csv" and str(path) == "-":
        first = sys.stdin.readline()
        if first.lstrip().startswith("{"):
            for where, d in _iter_jsonl(sys.stdin, "<stdin>", first):
                yield PoseRow(where, d, _row_or_none(d, where), "jsonl")
            return
        for line, row in _csv_rows(itertools.chain([first], sys.stdin), "<stdin>", POSE_COLUMNS):
            where = f"<stdin> line {line}"
            yield PoseRow(where, row, _row_or_none(row, where))
        return
    if fmt == "jsonl":
        with _open_text(path, "r") as fh:
            for where, d in _iter_jsonl(fh, str(path)):
                yield PoseRow(where, d, _row_or_none(d, where), "jsonl")
        return
    for line, row in iter_csv_rows(path, POSE_COLUMNS):
        where = f"{path} line {line}"
        yield PoseRow(where, row, _row_or_none(row, where))


def read_poses(path: str | Path) -> tuple[list[Transform], int]:
    """``(poses, rows without a pose)`` of a pose file in any of its formats."""
    poses: list[Transform] = []
    skipped = 0
    for r in iter_pose_file(path):
        if r.pose is None:
            skipped += 1
        else:
            poses.append(r.pose)
    return poses, skipped


# --- pose lists ----------------------------------------------------------------------------------


def read_pose_list(path: str | Path) -> list[Transform]:
    """Poses from a pose list (CSV, JSON lines or JSON); a row without a pose is an error here."""
    out: list[Transform] = []
    for r in iter_pose_file(path):
        if r.pose is None:
            raise PoseFileError(f"{r.where}: no pose (empty x,y,z,qw,qx,qy,qz)")
        out.append(r.pose)
    return out


def write_pose_list(path: str | Path, poses: Iterable[Transform], frame: str | None = None) -> None:
    """Write poses as CSV (``x,y,z,qw,qx,qy,qz``) or, for a ``.json`` name, JSON ``{"frame", "poses"}``."""
    rows = [pose_to_dict(T) for T in poses]
    if _is_json(path):
        doc: dict[str, Any] = {"poses": rows}
        if frame is not None:
            doc = {"frame": frame, **doc}
        with _open_text(path, "w") as fh:
            json.dump(doc, fh, indent=1)
            fh.write("\n")
        return
    with _open_text(path, "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(POSE_COLUMNS)
        for r in rows:
            w.writerow([f"{r[c]:.{_DIGITS}f}" for c in POSE_COLUMNS])


# --- hand-eye samples ----------------------------------------------------------------------------


def read_samples(path: str | Path) -> tuple[list[Transform], list[Transform]]:
    """``(T_base_tool list, T_world_tracker list)``, one entry per robot stop, from CSV or JSON."""
    tools: list[Transform] = []
    trackers: list[Transform] = []
    if _is_json(path):
        data = _load_json(path)
        items = data.get("samples") if isinstance(data, dict) else data
        if not isinstance(items, list):
            raise PoseFileError(f"{path}: expected a JSON list of samples or {{\"samples\": [...]}}")
        for i, d in enumerate(items):
            where = f"{path} sample {i}"
            if not isinstance(d, Mapping):
                raise PoseFileError(f"{where}: expected an object")
            if "tool" in d or "tracker" in d:
                if "tool" not in d or "tracker" not in d:
                    raise PoseFileError(f"{where}: needs both \"tool\" and \"tracker\"")
                tools.append(pose_from_dict(d["tool"], where + " tool"))
                trackers.append(pose_from_dict(d["tracker"], where + " tracker"))
            else:
                tools.append(pose_from_dict(d, where + " tool", prefix="tool_"))
                trackers.append(pose_from_dict(d, where + " tracker", prefix="tracker_"))
        return tools, trackers
    for line, row in iter_csv_rows(path, SAMPLE_COLUMNS):
        where = f"{path} line {line}"
        tools.append(_row_pose(row, "tool_", where + " (tool)"))
        trackers.append(_row_pose(row, "tracker_", where + " (tracker)"))
    return tools, trackers


def write_samples(path: str | Path, T_base_tool: Sequence[Transform], T_world_tracker: Sequence[Transform]) -> None:
    """Write hand-eye samples as CSV (``SAMPLE_COLUMNS``) or, for a ``.json`` name, JSON."""
    if len(T_base_tool) != len(T_world_tracker):
        raise PoseFileError("tool and tracker lists must have one entry per stop")
    if _is_json(path):
        doc = [{"tool": pose_to_dict(a), "tracker": pose_to_dict(b)}
               for a, b in zip(T_base_tool, T_world_tracker, strict=True)]
        with _open_text(path, "w") as fh:
            json.dump(doc, fh, indent=1)
            fh.write("\n")
        return
    with _open_text(path, "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(SAMPLE_COLUMNS)
        for a, b in zip(T_base_tool, T_world_tracker, strict=True):
            ra, rb = pose_to_dict(a), pose_to_dict(b)
            w.writerow([f"{ra[c]:.{_DIGITS}f}" for c in POSE_COLUMNS] + [f"{rb[c]:.{_DIGITS}f}" for c in POSE_COLUMNS])


# --- calibration results ---------------------------------------------------------------------------


def read_calibration(path: str | Path) -> tuple[Transform, Transform]:
    """``(X = T_tool_tracker, Y = T_base_world)`` from a ``calibrate handeye --json`` file."""
    data = _load_json(path)
    if not isinstance(data, Mapping) or "X" not in data or "Y" not in data:
        raise PoseFileError(f"{path}: expected a JSON object with \"X\" and \"Y\" poses (calibrate handeye --json)")
    return pose_from_dict(data["X"], f"{path} X"), pose_from_dict(data["Y"], f"{path} Y")
