"""Synthetic robot-cell data with a known ground truth, for tests, benchmarks and planning a run.

The robot-cell paper's protocol: 51 stops from ``sample_poses`` in its ranges, the tracker pose at each
stop averaged so that what remains is per-stop noise of 0.3 mm (RMS length of the position error, world
frame) and 0.02 deg (RMS rotation angle, tracker frame): isotropic Gaussian with 0.3/sqrt(3) mm and
0.02/sqrt(3) deg per axis (``PAPER_STOP_NOISE``). The robot's forward kinematics is exact unless
``robot_noise`` is given (then applied the same way to the tool pose).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from calibration.sample_poses import SphereSampling, generate_sample_poses
from calibration.uncertainty import PAPER_STOP_NOISE, NoiseModel
from solver.se3 import Transform, so3_exp

#: A plausible flange-to-tracker mount: 0.22 m out along the flange axis, turned about all three axes.
DEFAULT_T_TOOL_TRACKER = Transform(so3_exp([0.4, -1.2, 0.3]), np.array([-0.0694, -0.0161, 0.2229]))
#: Tracking world origin in the robot base frame: 2.4 m away, yawed, with SteamVR's ~0.4 deg floor tilt.
DEFAULT_T_BASE_WORLD = Transform(so3_exp([0.007, -0.003, 2.1]), np.array([1.9, -1.3, -0.45]))


@dataclass(frozen=True)
class SyntheticCell:
    """Ground truth and measurements of one simulated hand-eye run (one entry per robot stop)."""

    T_tool_tracker: Transform
    T_base_world: Transform
    T_base_tool: list[Transform] = field(repr=False)
    T_world_tracker: list[Transform] = field(repr=False)
    T_world_tracker_true: list[Transform] = field(repr=False)
    stop_covariances: np.ndarray | None = field(default=None, repr=False)  # (N, 6, 6) when drawn per stop


def perturb(T: Transform, noise: NoiseModel, rng: np.random.Generator) -> Transform:
    """``T`` with Gaussian rotation noise about its own axes and position noise in its parent frame."""
    w = rng.normal(0.0, noise.sigma_rotation_rad, 3)
    v = rng.normal(0.0, noise.sigma_translation_m, 3)
    return Transform(T.R @ so3_exp(w), T.t + v)


def simulate_cell(
    n_stops: int = 51,
    seed: int = 0,
    tracker_noise: NoiseModel | None = PAPER_STOP_NOISE,
    robot_noise: NoiseModel | None = None,
    T_tool_tracker: Transform = DEFAULT_T_TOOL_TRACKER,
    T_base_world: Transform = DEFAULT_T_BASE_WORLD,
    sampling: SphereSampling | None = None,
) -> SyntheticCell:
    """Stops from ``generate_sample_poses(n_stops, seed)``; measured poses with the given noise (None: exact).

    Truth: ``T_base_tool(i) T_tool_tracker = T_base_world T_world_tracker(i)``.
    """
    rng = np.random.default_rng([seed, 0x5EED])
    A_true = generate_sample_poses(n_stops, seed, sampling)
    Yi = T_base_world.inverse()
    B_true = [Yi @ A @ T_tool_tracker for A in A_true]
    A = [perturb(T, robot_noise, rng) for T in A_true] if robot_noise else A_true
    B = [perturb(T, tracker_noise, rng) for T in B_true] if tracker_noise else B_true
    return SyntheticCell(T_tool_tracker, T_base_world, A, B, B_true)


def simulate_weighted_cell(
    n_stops: int = 51,
    seed: int = 0,
    robot_noise: NoiseModel | None = None,
    sigma_translation_m: float = 0.1e-3,
    sigma_rotation_rad: float = math.radians(0.007),
    depth_ratio: float = 3.0,
    level_range: tuple[float, float] = (0.5, 2.0),
    sampling: SphereSampling | None = None,
) -> SyntheticCell:
    """Stops as ``simulate_cell`` whose tracker noise differs from stop to stop, as a tracking system's
    does: per stop a covariance (tracker frame, right perturbation ``[omega, v]``) with one axis
    ``depth_ratio`` times worse than the other two (a random direction: the depth to the stations),
    its level scaled by a factor drawn in ``level_range``; the noise is drawn from it and the
    covariances are returned with the cell (``stop_covariances``)."""
    rng = np.random.default_rng([seed, 0xC0F])
    base = simulate_cell(n_stops, seed, None, robot_noise, sampling=sampling)
    B, C = [], []
    axes = np.array([1.0, 1.0, depth_ratio])
    for T in base.T_world_tracker_true:
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        lev = rng.uniform(*level_range)
        S = np.zeros((6, 6))
        S[:3, :3] = Q @ np.diag((axes * sigma_rotation_rad * lev) ** 2) @ Q.T
        S[3:, 3:] = Q @ np.diag((axes * sigma_translation_m * lev) ** 2) @ Q.T
        B.append(T @ Transform.exp(rng.multivariate_normal(np.zeros(6), S)))
        C.append(S)
    return SyntheticCell(base.T_tool_tracker, base.T_base_world, base.T_base_tool, B, base.T_world_tracker_true,
                         np.array(C))


def pose_error(estimate: Transform, truth: Transform) -> tuple[float, float]:
    """``(translation error m, rotation error rad)`` of an estimate against the truth."""
    return estimate.distance_to(truth), estimate.rotation_angle_to(truth)


__all__ = ["DEFAULT_T_BASE_WORLD", "DEFAULT_T_TOOL_TRACKER", "SyntheticCell", "perturb",
           "pose_error", "simulate_cell", "simulate_weighted_cell"]
