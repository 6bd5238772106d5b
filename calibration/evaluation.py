"""Cell evaluation: robot forward-kinematics poses against measured tracker poses over a lattice.

At each evaluation stop the robot's forward kinematics gives ``T_base_tool``; through the calibration
the tracker should then be at ``T_base_tool X`` (X = ``T_tool_tracker``), while the tracking system
measured ``Y T_world_tracker`` (Y = ``T_base_world``). The per-axis difference (measured minus
expected, metres, cell/base frame) is the cell's error. The robot-cell paper sampled a
1.0 x 3.0 x 1.0 m volume at 4 x 7 x 3 points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.errors import InsufficientDataError, InvalidPoseError
from calibration.pose_arrays import compose, stack
from calibration.validation import check_finite, check_same_length, check_transforms
from solver.se3 import ArrayF, Transform, so3_log_batch

PAPER_LATTICE_SIZE_M = (1.0, 3.0, 1.0)
PAPER_LATTICE_COUNTS = (4, 7, 3)


def lattice_points(
    size_m: Sequence[float] = PAPER_LATTICE_SIZE_M,
    counts: Sequence[int] = PAPER_LATTICE_COUNTS,
    center_m: Sequence[float] = (0.0, 0.0, 0.0),
) -> ArrayF:
    """``(nx*ny*nz, 3)`` points of a regular lattice spanning ``size_m`` about ``center_m`` (metres),
    x varying slowest. An axis with one point sits at the centre."""
    size = check_finite(size_m, "lattice size").reshape(3)
    c = check_finite(center_m, "lattice centre").reshape(3)
    n = [int(k) for k in counts]
    if len(n) != 3 or min(n) < 1 or np.any(size < 0):
        raise InvalidPoseError(f"lattice needs 3 positive counts and non-negative sizes, got {counts}, {size_m}")
    axes = [np.linspace(-s / 2, s / 2, k) if k > 1 else np.zeros(1) for s, k in zip(size, n, strict=True)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return g + c


def lattice_tool_poses(
    points_m: ArrayF, q_base_tracker_wxyz: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    T_tool_tracker: Transform | None = None,
) -> list[Transform]:
    """Robot targets for a lattice: the tracker at each point with a fixed orientation (base frame).

    With ``T_tool_tracker`` the targets are tool poses ``T_base_tool = T_base_tracker X^-1``; without,
    the tracker orientation is used for the tool directly.
    """
    Xi = T_tool_tracker.inverse() if T_tool_tracker is not None else Transform.identity()
    return [Transform.from_quat(q_base_tracker_wxyz, p) @ Xi for p in np.asarray(points_m, dtype=float)]


@dataclass(frozen=True)
class CellEvaluation:
    """Per-stop errors (measured - expected) of tracker position (metres, base frame) and rotation (rad)."""

    errors_m: ArrayF
    rotation_errors_rad: ArrayF

    @property
    def mean_m(self) -> ArrayF:
        return self.errors_m.mean(axis=0)

    @property
    def std_m(self) -> ArrayF:
        """Sample standard deviation per axis (ddof=1; 0 for a single stop)."""
        if len(self.errors_m) < 2:
            return np.zeros(3)
        return self.errors_m.std(axis=0, ddof=1)

    @property
    def max_abs_m(self) -> ArrayF:
        return np.abs(self.errors_m).max(axis=0)

    @property
    def max_distance_m(self) -> float:
        return float(np.linalg.norm(self.errors_m, axis=1).max())

    def as_dict(self) -> dict[str, object]:
        return {
            "n": int(len(self.errors_m)),
            "mean_m": [float(v) for v in self.mean_m],
            "std_m": [float(v) for v in self.std_m],
            "max_abs_m": [float(v) for v in self.max_abs_m],
            "max_distance_m": self.max_distance_m,
            "rotation_mean_rad": float(self.rotation_errors_rad.mean()),
            "rotation_max_rad": float(self.rotation_errors_rad.max()),
        }


def evaluate_cell(
    T_base_tool: Sequence[Transform],
    T_world_tracker: Sequence[Transform],
    T_tool_tracker: Transform,
    T_base_world: Transform,
) -> CellEvaluation:
    """Errors of the measured tracker poses, mapped into the cell, against forward kinematics."""
    A = check_transforms(T_base_tool, "T_base_tool")
    B = check_transforms(T_world_tracker, "T_world_tracker")
    check_same_length(A, B, "T_base_tool", "T_world_tracker")
    if not A:
        raise InsufficientDataError("evaluation needs at least one stop")
    RA, tA = stack(A)
    RB, tB = stack(B)
    Re, te = compose(RA, tA, T_tool_tracker.R, T_tool_tracker.t)  # expected T_base_tracker
    Rm, tm = compose(T_base_world.R, T_base_world.t, RB, tB)  # measured T_base_tracker
    rot = np.linalg.norm(so3_log_batch(np.swapaxes(Re, 1, 2) @ Rm), axis=1)
    return CellEvaluation(tm - te, rot)


def plot_error_histogram(evaluation: CellEvaluation, path: str | Path, bins: int = 15,
                         title: str = "Cell error: measured - forward kinematics") -> Path:
    """Write a PNG with one histogram per axis of the position errors (millimetres)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.4), dpi=100)
    FigureCanvasAgg(fig)
    e_mm = evaluation.errors_m * 1e3
    axes = fig.subplots(1, 3, sharey=True)
    for k, (ax, name) in enumerate(zip(axes, "xyz", strict=True)):
        ax.hist(e_mm[:, k], bins=bins, color=("C0", "C1", "C2")[k], edgecolor="black", linewidth=0.5)
        ax.axvline(float(e_mm[:, k].mean()), color="black", linestyle="--", linewidth=1)
        ax.set_xlabel(f"{name} error [mm]")
        ax.set_title(f"mean {e_mm[:, k].mean():.2f}, std {evaluation.std_m[k] * 1e3:.2f}, "
                     f"max |e| {evaluation.max_abs_m[k] * 1e3:.2f} mm", fontsize=8)
    axes[0].set_ylabel("stops")
    fig.suptitle(f"{title} ({len(e_mm)} stops)", fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, format="png")
    return out


