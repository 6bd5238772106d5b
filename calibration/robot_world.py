"""Robot-world / hand-eye calibration AX = YB: ``T_base_tool(i) X = Y T_world_tracker(i)`` for every stop.

Unknowns: ``X = T_tool_tracker`` (the tracker's pose in the flange frame) and ``Y = T_base_world`` (the
tracking world's pose in the robot base / cell frame), solved together from absolute poses, so there
are no motion pairs and no correlated residuals.

* Closed form: rotations from the null space of the linear system ``R_A R_X - R_Y R_B = 0`` written
  with Kronecker products (``(I kron R_A) vec R_X - (R_B^T kron I) vec R_Y = 0``), scaled to unit
  determinant and projected onto SO(3); then translations from ``R_A t_X - t_Y = R_Y t_B - t_A`` by
  linear least squares.
* Refinement (maximum likelihood): ``X = X0 Exp(dx)``, ``Y = Y0 Exp(dy)`` minimising
  ``sum |W_i log(B_i^-1 Y^-1 A_i X)|^2`` by Gauss-Newton. The residual is stop i's tracker-frame error,
  so ``W_i`` whitens by its covariance. Without per-stop covariances that is one isotropic noise
  model whose rotation and translation parts are re-estimated from the residuals. With them
  (``stop_covariances``, e.g. from the tracking at each stop) the residual's covariance is
  ``C_i = s S_i + Ad(X^-1) Q Ad(X^-1)^T``: the tracker's own covariance ``S_i`` (right perturbation of
  ``B_i``, body frame) with one scale ``s`` re-estimated from the residuals (the tracker's figures are
  right in shape, rarely in level), plus the robot's stated repeatability ``Q`` (a right perturbation
  of ``A_i`` in the tool frame, which reaches the residual through ``X``) kept apart and fixed.
  Jacobians: ``d r / d dx = I`` and ``d r / d dy = -Ad(Z_i^-1)`` with ``Z_i = Y^-1 A_i X`` (to first
  order in the residual). The covariance of ``(X, Y)`` is the Gauss-Newton ``(J^T J)^-1``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from calibration.cell import stop_residuals_arrays
from calibration.errors import InvalidPoseError
from calibration.gauss_newton import gauss_newton
from calibration.motion import check_motion, relative_motions, require_stops
from calibration.pose_arrays import compose, invert, stack
from calibration.uncertainty import (
    PAPER_STOP_NOISE,
    NoiseModel,
    PoseCovariance,
    gauss_newton_covariance,
)
from calibration.validation import check_same_length, check_transforms
from solver.se3 import ArrayF, Transform, se3_adjoint_batch

_Stops = tuple[ArrayF, ArrayF, ArrayF, ArrayF]  # RA, tA (T_base_tool), RB, tB (T_world_tracker)
_State = tuple[Transform, Transform]  # X, Y


def _project_so3(M: ArrayF) -> ArrayF:
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def closed_form_ax_yb(T_base_tool: Sequence[Transform], T_world_tracker: Sequence[Transform]) -> _State:
    """Linear ``(X, Y)`` (no degeneracy check; see ``solve_ax_yb``)."""
    RA, tA = stack(T_base_tool)
    RB, tB = stack(T_world_tracker)
    n = RA.shape[0]
    I3 = np.eye(3)
    # Column-major vec: vec(R_A R_X) = (I kron R_A) vec R_X ; vec(R_Y R_B) = (R_B^T kron I) vec R_Y
    K = np.concatenate([np.einsum("ab,nij->naibj", I3, RA).reshape(n, 9, 9),
                        -np.einsum("nji,ab->niajb", RB, I3).reshape(n, 9, 9)], axis=2).reshape(9 * n, 18)
    _, vecs = np.linalg.eigh(K.T @ K)  # null vector: eigenvector of the smallest eigenvalue
    v = vecs[:, 0]
    MX = v[:9].reshape(3, 3, order="F")
    MY = v[9:].reshape(3, 3, order="F")
    det = np.linalg.det(MX)
    scale = np.sign(det) / abs(det) ** (1.0 / 3.0)
    RX, RY = _project_so3(scale * MX), _project_so3(scale * MY)
    C = np.concatenate([RA, -np.broadcast_to(I3, RA.shape)], axis=2).reshape(3 * n, 6)
    d = (tB @ RY.T - tA).reshape(-1)
    sol, *_ = np.linalg.lstsq(C, d, rcond=None)
    return Transform(RX, sol[:3]), Transform(RY, sol[3:])


def _linearize(s: _Stops, noise: NoiseModel | ArrayF) -> Callable[[_State], tuple[ArrayF, ArrayF]]:
    """Whitened residuals and Jacobian ``(6N, 12)`` over ``[dX, dY]`` at a state; ``noise`` is one
    isotropic model or per-stop whitening matrices ``(N, 6, 6)`` (``W_i`` with ``W_i C_i W_i^T = I``)."""
    RA, tA, RB, tB = s
    n = RA.shape[0]
    W = np.broadcast_to(np.diag(noise.whitening()), (n, 6, 6)) if isinstance(noise, NoiseModel) else noise

    def linearize(state: _State) -> tuple[ArrayF, ArrayF]:
        X, Y = state
        r = stop_residuals_arrays(RA, tA, RB, tB, X, Y)
        Yi = Y.inverse()
        RZ, tZ = compose(*compose(Yi.R, Yi.t, RA, tA), X.R, X.t)  # Z_i = Y^-1 A_i X
        J = np.zeros((n, 6, 12))
        J[:, :, :6] = np.eye(6)
        J[:, :, 6:] = -se3_adjoint_batch(*invert(RZ, tZ))
        return np.einsum("nij,nj->ni", W, r).reshape(-1), (W @ J).reshape(6 * n, 12)

    return linearize


def _robot_term(X: Transform, robot_noise: NoiseModel | None) -> ArrayF:
    """``Ad(X^-1) Q Ad(X^-1)^T``: the robot's repeatability as seen in a stop residual (6x6)."""
    if robot_noise is None:
        return np.zeros((6, 6))
    Q = np.diag(1.0 / robot_noise.whitening() ** 2)
    Xi = X.inverse()
    Ad = se3_adjoint_batch(Xi.R[None], Xi.t[None])[0]
    return Ad @ Q @ Ad.T


def _whiteners(C: ArrayF) -> ArrayF:
    """``W_i = L_i^-1`` of ``C_i = L_i L_i^T`` (N, 6, 6), with a tiny ridge for rank-deficient ones."""
    ridge = 1e-12 * np.trace(C, axis1=1, axis2=2)[:, None, None] * np.eye(6) + 1e-30 * np.eye(6)
    return np.linalg.inv(np.linalg.cholesky(C + ridge))


def stop_covariance_check(C: ArrayF, n: int) -> ArrayF:
    """``(n, 6, 6)`` finite symmetric positive semi-definite per-stop covariances, or ``InvalidPoseError``."""
    a = np.asarray(C, dtype=float)
    if a.shape != (n, 6, 6) or not np.all(np.isfinite(a)):
        raise InvalidPoseError(f"stop covariances must be {n} finite 6x6 matrices, got shape {a.shape}")
    a = 0.5 * (a + np.swapaxes(a, 1, 2))
    if np.any(np.linalg.eigvalsh(a)[:, 0] < -1e-12 * np.trace(a, axis1=1, axis2=2)):
        raise InvalidPoseError("stop covariances must be positive semi-definite")
    return a


def _scale_for_unit_chi2(r: ArrayF, S: ArrayF, R_term: ArrayF, dof: int) -> float:
    """The ``s`` with ``sum r_i^T (s S_i + R)^-1 r_i = dof`` (bisection on log s; chi^2 falls as s grows).
    When the robot term alone explains the residuals, the smallest scale tried."""

    def chi2(log_s: float) -> float:
        W = _whiteners(math.exp(log_s) * S + R_term)
        return float(np.sum(np.einsum("nij,nj->ni", W, r) ** 2))

    lo, hi = math.log(1e-8), math.log(1e8)
    if chi2(lo) <= dof:
        return math.exp(lo)
    if chi2(hi) >= dof:
        return math.exp(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if chi2(mid) > dof:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-6:
            break
    return math.exp(0.5 * (lo + hi))


def _weighted_refine(s: _Stops, state: _State, S: ArrayF, robot_noise: NoiseModel | None,
                     iterations: int) -> tuple[_State, ArrayF, float]:
    """Gauss-Newton with ``C_i = scale S_i + robot term``, ``scale`` re-estimated so that the whitened
    residuals have unit variance per degree of freedom. Returns (state, whiteners, scale)."""
    n = S.shape[0]
    dof = max(6 * n - 12, 1)
    scale = _scale_for_unit_chi2(stop_residuals_arrays(*s, *state), S, _robot_term(state[0], robot_noise), dof)
    W = _whiteners(scale * S + _robot_term(state[0], robot_noise))
    for _ in range(iterations):
        state = gauss_newton(_linearize(s, W), _retract, state).state
        r = stop_residuals_arrays(*s, *state)
        R_term = _robot_term(state[0], robot_noise)
        scale = _scale_for_unit_chi2(r, S, R_term, dof)
        W = _whiteners(scale * S + R_term)
    return state, W, scale


def _retract(state: _State, step: ArrayF) -> _State:
    X, Y = state
    return X @ Transform.exp(step[:6]), Y @ Transform.exp(step[6:])


@dataclass(frozen=True)
class RobotWorldResult:
    """``X = T_tool_tracker`` and ``Y = T_base_world`` with diagnostics.

    ``residuals`` are the per-stop ``[omega rad, v m]`` errors ``log(B_i^-1 Y^-1 A_i X)``;
    ``position_residual_rms_m`` is the RMS over stops of ``|t(A_i X) - t(Y B_i)|`` (metres, base frame);
    ``noise`` the per-stop tracker noise the residuals imply; ``covariance`` is 12x12 over
    ``[dX, dY]`` (each ``[omega, v]``, right perturbation), None for the closed form.
    """

    T_tool_tracker: Transform
    T_base_world: Transform
    closed_form: _State
    residuals: ArrayF
    position_residual_rms_m: float
    rotation_residual_rms_rad: float
    axis_spread_rad: float
    refined: bool
    noise: NoiseModel
    covariance: ArrayF | None = None
    stop_covariance_scale: float | None = None
    normalized_residuals: ArrayF | None = None

    @property
    def covariance_X(self) -> PoseCovariance | None:
        return None if self.covariance is None else PoseCovariance(self.covariance[:6, :6])

    @property
    def covariance_Y(self) -> PoseCovariance | None:
        return None if self.covariance is None else PoseCovariance(self.covariance[6:, 6:])


def solve_ax_yb(
    T_base_tool: Sequence[Transform],
    T_world_tracker: Sequence[Transform],
    refine: bool = True,
    noise: NoiseModel | None = None,
    estimate_noise: bool = True,
    stop_covariances: ArrayF | Sequence[ArrayF] | None = None,
    robot_noise: NoiseModel | None = None,
) -> RobotWorldResult:
    """``(X, Y)`` from one tool pose and one averaged tracker pose per stop (metres, radians).

    ``noise`` is the initial per-stop tracker noise (default: the paper's 0.3 mm / 0.02 deg); with
    ``estimate_noise`` its rotation and translation parts are re-estimated from the residuals, so only
    their ratio at the start matters. ``stop_covariances`` (N, 6, 6) weight each stop by its own
    tracker covariance (scaled as the residuals say) and ``robot_noise`` adds the robot's
    repeatability apart from it (module docstring); ``noise`` alone stands for both when they are
    not given. Raises ``InsufficientDataError`` for fewer than 3 stops and ``DegenerateMotionError``
    when the tool rotations between stops share one axis.
    """
    A = check_transforms(T_base_tool, "T_base_tool", minimum=1)
    B = check_transforms(T_world_tracker, "T_world_tracker", minimum=1)
    check_same_length(A, B, "T_base_tool", "T_world_tracker")
    require_stops(len(A), 3, "robot-world hand-eye AX=YB")
    spread = check_motion(relative_motions(A, B, "all").RA)
    X0, Y0 = closed_form_ax_yb(A, B)
    state: _State = (X0, Y0)
    RA, tA = stack(A)
    RB, tB = stack(B)
    s = (RA, tA, RB, tB)
    noise = noise or PAPER_STOP_NOISE
    cov = None
    scale = None
    nres = None
    if refine and (stop_covariances is not None or robot_noise is not None):
        if stop_covariances is None:  # one isotropic tracker model, its scale re-estimated
            S = np.broadcast_to(np.diag(1.0 / noise.whitening() ** 2), (len(A), 6, 6)).copy()
        else:
            S = stop_covariance_check(np.asarray(stop_covariances, dtype=float), len(A))
        # start from the isotropic maximum likelihood (robust to a poor closed form)
        state = gauss_newton(_linearize(s, noise), _retract, state).state
        state, W, scale = _weighted_refine(s, state, S, robot_noise, 3 if estimate_noise else 1)
        _, J = _linearize(s, W)(state)
        cov = gauss_newton_covariance(J)
        r = stop_residuals_arrays(*s, *state)
        nres = np.einsum("nij,nj->ni", W, r)
        noise = NoiseModel.from_residuals(r, 12)
    elif refine:
        for k in range(3 if estimate_noise else 1):
            res = gauss_newton(_linearize(s, noise), _retract, state)
            state = res.state
            if estimate_noise:
                noise = NoiseModel.from_residuals(stop_residuals_arrays(*s, *state), 12)
        _, J = _linearize(s, noise)(state)
        cov = gauss_newton_covariance(J)
    X, Y = state
    r = stop_residuals_arrays(*s, X, Y)
    if not refine:
        noise = NoiseModel.from_residuals(r, 12)
    d = (RA @ X.t + tA) - (tB @ Y.R.T + Y.t)  # t(A_i X) - t(Y B_i), base frame
    return RobotWorldResult(
        T_tool_tracker=X,
        T_base_world=Y,
        closed_form=(X0, Y0),
        residuals=r,
        position_residual_rms_m=float(np.sqrt(np.mean(np.sum(d**2, axis=1)))),
        rotation_residual_rms_rad=float(np.sqrt(np.mean(np.sum(r[:, :3] ** 2, axis=1)))),
        axis_spread_rad=spread,
        refined=refine,
        noise=noise,
        covariance=cov,
        stop_covariance_scale=scale,
        normalized_residuals=nres,
    )
