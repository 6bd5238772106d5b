"""What ``calibrate cell`` prints and writes: the JSON document, the report folder and its plots.

* ``cell_document``: ``X``, ``Y``, ``residual`` ... as ``calibrate handeye --json`` (so that every
  command taking ``-c cal.json`` reads it), plus ``stops``: per robot-log row ``t_start_s``,
  ``t_end_s`` (the still interval, host seconds), ``tracker`` (the averaged pose in the tracking
  world, ``x, y, z, qw, qx, qy, qz``, or null), ``samples``, ``excluded_hits``, ``used`` (and
  ``reason`` when not), ``settle_s``, the stop's 1-sigma (tracker frame) and its residual.
* ``write_report(dir)``: ``calibration.json`` (that document), ``samples.csv`` (the used stops as
  hand-eye samples, for ``calibrate handeye``), ``stops.csv`` (one row per stop),
  ``residuals.png`` (per-stop position and rotation residuals, left-out stops marked) and
  ``histogram.png`` (the robot-cell paper's Fig. 6: per-axis histograms of the cell errors) and
  ``stations.json`` (the run's base stations, a survive-py stations file: give it to
  ``calibrate evaluate --load-stations`` / ``track --load-stations`` so that later captures are
  tracked in the same world, the one Y refers to).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from calibration.cell_run import CellResult, StopResult
from calibration.evaluation import plot_error_histogram
from calibration.pose_io import pose_to_dict, write_samples
from calibration.uncertainty import PoseCovariance

REPORT_FILES = ("calibration.json", "samples.csv", "stops.csv", "residuals.png", "histogram.png", "stations.json")


def _num(v: float | None, digits: int = 9) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), digits)


def stop_document(s: StopResult) -> dict[str, Any]:
    """One stop of the ``stops`` list (see the module docstring)."""
    d: dict[str, Any] = {
        "index": s.index, "line": s.line, "t_start_s": _num(s.t_start_s, 6), "t_end_s": _num(s.t_end_s, 6),
        "tracker": pose_to_dict(s.tracker) if s.tracker is not None else None,
        "samples": s.samples, "excluded_hits": s.excluded_hits, "used": s.used,
    }
    if not s.used:
        d["reason"] = s.reason
    if "times_from" in s.extra:
        d["times_from"] = s.extra["times_from"]
    d["settle_s"] = _num(s.settle_s, 4)
    if s.covariance is not None:
        d.update(PoseCovariance(s.covariance).as_dict())
    if s.residual is not None:
        d["residual_rotation_rad"] = _num(float(np.linalg.norm(s.residual[:3])), 12)
        d["residual_translation_m"] = _num(float(np.linalg.norm(s.residual[3:])), 12)
    return d


def cell_document(res: CellResult, device: str, robot: dict[str, float] | None = None) -> dict[str, Any]:
    """The ``calibrate cell --json`` document."""
    return {
        "X": pose_to_dict(res.X),
        "Y": pose_to_dict(res.Y),
        "residual": res.residual_m,
        "residual_rotation_rad": res.residual_rotation_rad,
        "frames": {"X": "T_tool_tracker", "Y": "T_base_world"},
        "method": res.method,
        "n_stops": len(res.used),
        "sigma_X": res.sigma_X,
        "sigma_Y": res.sigma_Y,
        "device": device,
        "robot_repeatability": robot,
        "stop_covariance_scale": res.stop_covariance_scale,
        "evaluation": res.evaluation.as_dict(),
        "stops": [stop_document(s) for s in res.stops],
        "messages": list(res.messages),
    }


def plot_stop_residuals(res: CellResult, path: str | Path) -> Path:
    """PNG: per stop, the position residual (mm, cell frame) and rotation residual (deg); stops left
    out are marked with their reason's first word."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 5.2), dpi=100)
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    used = res.used
    idx = np.array([s.index for s in used])
    e_mm = np.linalg.norm(res.evaluation.errors_m, axis=1) * 1e3
    r_deg = np.degrees(res.evaluation.rotation_errors_rad)
    ax1.bar(idx, e_mm, color="C0")
    ax2.bar(idx, r_deg, color="C1")
    for s in res.stops:
        if not s.used:
            for ax in (ax1, ax2):
                ax.axvline(s.index, color="0.6", linestyle=":", linewidth=1)
            ax1.text(s.index, 0.0, s.reason.split(":")[0], rotation=90, fontsize=7, va="bottom", ha="center")
    ax1.set_ylabel("|position error| [mm]")
    ax2.set_ylabel("rotation error [deg]")
    ax2.set_xlabel("stop (robot-log row order)")
    ax1.set_title(f"Per-stop residual, {res.method}: {len(used)} of {len(res.stops)} stops used; RMS "
                  f"{res.residual_m * 1e3:.3f} mm, {math.degrees(res.residual_rotation_rad):.4f} deg", fontsize=9)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, format="png")
    return out


def write_stops_csv(res: CellResult, path: str | Path) -> Path:
    cols = ["index", "line", "t_start_s", "t_end_s", "used", "reason", "samples", "excluded_hits", "settle_s",
            "x", "y", "z", "qw", "qx", "qy", "qz", "residual_mm", "residual_deg"]
    ev_by = {s.index: k for k, s in enumerate(res.used)}
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for s in res.stops:
            p = pose_to_dict(s.tracker) if s.tracker is not None else {}
            k = ev_by.get(s.index)
            e = "" if k is None else f"{np.linalg.norm(res.evaluation.errors_m[k]) * 1e3:.4f}"
            r = "" if k is None else f"{math.degrees(res.evaluation.rotation_errors_rad[k]):.5f}"
            w.writerow([s.index, s.line, "" if s.t_start_s is None else f"{s.t_start_s:.6f}",
                        "" if s.t_end_s is None else f"{s.t_end_s:.6f}", int(s.used), s.reason, s.samples,
                        s.excluded_hits, "" if s.settle_s is None else f"{s.settle_s:.3f}",
                        *[p.get(c, "") for c in ("x", "y", "z", "qw", "qx", "qy", "qz")], e, r])
    return Path(path)


def write_report(res: CellResult, doc: dict[str, Any], folder: str | Path, stations: object | None = None) -> list[Path]:
    """Write the report files (``REPORT_FILES``; ``stations.json`` when ``stations``, a
    ``solver.station_config.StationSet``, is given) into an existing folder; returns their paths."""
    import json

    d = Path(folder)
    out = [d / n for n in REPORT_FILES]
    out[0].write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    write_samples(out[1], [s.T_base_tool for s in res.used], [s.tracker for s in res.used])  # type: ignore[misc]
    write_stops_csv(res, out[2])
    plot_stop_residuals(res, out[3])
    plot_error_histogram(res.evaluation, out[4], title="Cell error at the calibration stops: measured - forward kinematics")
    if stations is None:
        return out[:5]
    from solver.station_config import save_stations

    save_stations(out[5], stations)  # type: ignore[arg-type]
    return out
