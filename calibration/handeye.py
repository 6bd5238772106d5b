"""Hand-eye calibration AX = XB: Park-Martin closed form, then refinement on SE(3), with uncertainty.

``A_ij = T_base_tool(i)^-1 T_base_tool(j)`` are tool motions, ``B_ij = T_world_tracker(i)^-1
T_world_tracker(j)`` the tracker's; the unknown ``X = T_tool_tracker`` is the tracker's pose in the
tool (flange) frame, with ``A_ij X = X B_ij``.

* Closed form (Park & Martin 1994): ``M = sum beta alpha^T`` of the rotation logarithms
  ``alpha = log R_A``, ``beta = log R_B``; ``R_X`` is the orthogonal polar factor of ``M^T``
  (``(M^T M)^-1/2 M^T``, computed by SVD with a determinant guard); ``t_X`` solves
  ``(I - R_A) t_X = t_A - R_X t_B`` by least squares.
* Refinement: ``X = X0 Exp(delta)`` minimising ``sum |W log((A_ij X)^-1 X B_ij)|^2`` on SE(3) by
  Gauss-Newton with analytic first-order Jacobians. ``W`` whitens the pair residuals by their
  covariance, propagated to first order from a per-stop tracker noise: a pair's translation residual
  carries the rotation noise of its stops times the lever arm, which an equal weighting of rotation
  and translation ignores. With consecutive pairs the whole (block-tridiagonal) covariance is used, so
  that neighbouring pairs' shared stops are accounted for; with all pairs each pair's own 6x6 block.
  The per-stop noise (rotation and translation parts) is re-estimated from the absolute residuals
  ``log(B_i^-1 Y^-1 A_i X)``, with ``Y`` from ``calibration.cell``.
* Uncertainty: the covariance of X is propagated from that per-stop noise through the first-order
  sensitivity of the estimate to every stop, which stays valid although the pair residuals are
  correlated.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from calibration.cell import estimate_cell_transform, stop_residuals
from calibration.gauss_newton import gauss_newton
from calibration.motion import Motions, PairMode, check_motion, relative_motions, require_stops
from calibration.pose_arrays import compose, invert
from calibration.uncertainty import PAPER_STOP_NOISE, NoiseModel, PoseCovariance, sandwich_covariance
from calibration.validation import check_same_length, check_transforms
from solver.se3 import ArrayF, Transform, se3_adjoint_batch, se3_log_batch, so3_log_batch


def park_martin(m: Motions) -> Transform:
    """Closed-form ``X = T_tool_tracker`` from motions (no degeneracy check; see ``solve_ax_xb``)."""
    alpha = so3_log_batch(m.RA)
    beta = so3_log_batch(m.RB)
    Mt = alpha.T @ beta  # = M^T with M = sum beta alpha^T; R_X maximises tr(R_X^T Mt)
    U, _, Vt = np.linalg.svd(Mt)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    RX = U @ D @ Vt
    C = (np.eye(3) - m.RA).reshape(-1, 3)
    d = (m.tA - np.einsum("ij,nj->ni", RX, m.tB)).reshape(-1)
    tX, *_ = np.linalg.lstsq(C, d, rcond=None)
    return Transform(RX, tX)


def motion_residuals(RX: ArrayF, tX: ArrayF, RA: ArrayF, tA: ArrayF, RB: ArrayF, tB: ArrayF) -> ArrayF:
    """``log((A X)^-1 X B)`` per motion, ``(N, 6)`` ``[omega rad, v m]``."""
    RAX = RA @ RX
    tAX = RA @ tX + tA
    RXB = RX @ RB
    tXB = tB @ RX.T + tX
    R = np.swapaxes(RAX, 1, 2) @ RXB
    t = np.einsum("nji,nj->ni", RAX, tXB - tAX)
    return se3_log_batch(R, t)


@dataclass(frozen=True)
class HandEyeResult:
    """``T_tool_tracker`` (X) from AX = XB, with diagnostics.

    ``residual_*_rms`` are per-axis RMS values of the motion residuals ``log((A X)^-1 X B)`` (radians,
    metres); ``noise`` is the per-stop tracker noise implied by the absolute residuals; ``covariance``
    the uncertainty of X (None for the closed form or when not asked for).
    """

    T_tool_tracker: Transform
    closed_form: Transform
    n_pairs: int
    residual_rotation_rms_rad: float
    residual_translation_rms_m: float
    axis_spread_rad: float
    refined: bool
    noise: NoiseModel | None = None
    covariance: PoseCovariance | None = None


def _jacobians(m: Motions, X: Transform) -> tuple[ArrayF, ArrayF, ArrayF]:
    """``(J, D_i, D_j)``, each ``(P, 6, 6)``, to first order in the residual ``r = log E``,
    ``E = (A X)^-1 X B``: ``J = Ad(B^-1) - Ad(E^-1)`` for ``X -> X Exp(d)``; ``D_i = -Ad(B_ij^-1)`` and
    ``D_j = I`` for right perturbations of the first and second stop's tracker pose."""
    RBi, tBi = invert(m.RB, m.tB)
    AdBi = se3_adjoint_batch(RBi, tBi)
    RAX, tAX = compose(m.RA, m.tA, X.R, X.t)
    RXB, tXB = compose(X.R, X.t, m.RB, m.tB)
    RE, tE = compose(*invert(RAX, tAX), RXB, tXB)
    J = AdBi - se3_adjoint_batch(*invert(RE, tE))
    return J, -AdBi, np.broadcast_to(np.eye(6), AdBi.shape)


class _PairWhitener:
    """Whitening of stacked pair residuals ``(P, 6)`` by their covariance under per-stop noise ``S``.

    ``full``: the whole covariance ``Jb S Jb^T`` (needs ``6P <= 6N``, i.e. consecutive pairs); otherwise
    the per-pair 6x6 blocks ``D_i S D_i^T + D_j S D_j^T``.
    """

    def __init__(self, m: Motions, Di: ArrayF, Dj: ArrayF, n_stops: int, stop_noise: NoiseModel, full: bool):
        s_diag = 1.0 / stop_noise.whitening() ** 2
        P = len(m)
        self.full = full
        if full:
            Jb = _assemble(m, Di, Dj, n_stops)
            C = (Jb * np.tile(s_diag, n_stops)) @ Jb.T
            C += np.eye(6 * P) * 1e-12 * np.trace(C) / (6 * P)
            L = np.linalg.cholesky(C)
            self.W = np.linalg.solve(L, np.eye(6 * P))
        else:
            C = np.einsum("pik,k,pjk->pij", Di, s_diag, Di) + np.einsum("pik,k,pjk->pij", Dj, s_diag, Dj)
            self.W = np.linalg.inv(np.linalg.cholesky(C))  # (P, 6, 6)

    def __call__(self, r: ArrayF) -> ArrayF:
        """Whitened flat residuals of ``(P, 6)`` pair residuals."""
        if self.full:
            return self.W @ r.reshape(-1)
        return np.einsum("pij,pj->pi", self.W, r).reshape(-1)

    def jacobian(self, J: ArrayF) -> ArrayF:
        """Whitened flat ``(6P, n)`` Jacobian of per-pair Jacobians ``(P, 6, n)``."""
        if self.full:
            return self.W @ J.reshape(-1, J.shape[-1])
        return (self.W @ J).reshape(-1, J.shape[-1])

    def normal_products(self, m: Motions, J: ArrayF, Di: ArrayF, Dj: ArrayF, n_stops: int) -> tuple[ArrayF, ArrayF]:
        """``(J^T J, J^T J_b)`` of the whitened parameter Jacobian ``J`` (from ``(P, 6, 6)``) and the
        whitened measurement Jacobian ``J_b`` (columns: the 6 tangent directions of each stop)."""
        if self.full:
            Jw = self.jacobian(J)
            return Jw.T @ Jw, Jw.T @ (self.W @ _assemble(m, Di, Dj, n_stops))
        Jw = self.W @ J
        JtJ = np.einsum("pki,pkj->ij", Jw, Jw)
        JtJb = np.zeros((n_stops, 6, 6))
        np.add.at(JtJb, m.i, np.einsum("pki,pkj->pij", Jw, self.W @ Di))
        np.add.at(JtJb, m.j, np.einsum("pki,pkj->pij", Jw, self.W @ Dj))
        return JtJ, JtJb.transpose(1, 0, 2).reshape(6, 6 * n_stops)


def _assemble(m: Motions, Di: ArrayF, Dj: ArrayF, n_stops: int) -> ArrayF:
    P = len(m)
    J = np.zeros((P, 6, n_stops, 6))
    p = np.arange(P)
    J[p, :, m.i, :] = Di
    J[p, :, m.j, :] = Dj
    return J.reshape(6 * P, 6 * n_stops)


def _linearize(m: Motions, whiten: _PairWhitener) -> Callable[[Transform], tuple[ArrayF, ArrayF]]:
    def linearize(X: Transform) -> tuple[ArrayF, ArrayF]:
        r = motion_residuals(X.R, X.t, m.RA, m.tA, m.RB, m.tB)
        J, _, _ = _jacobians(m, X)
        return whiten(r), whiten.jacobian(J)

    return linearize


def _retract(X: Transform, step: ArrayF) -> Transform:
    return X @ Transform.exp(step)


def _stop_noise(A: Sequence[Transform], B: Sequence[Transform], X: Transform) -> NoiseModel:
    Y = estimate_cell_transform(A, B, X, robust=False).T_base_world
    return NoiseModel.from_residuals(stop_residuals(A, B, X, Y), 12)


def solve_ax_xb(
    T_base_tool: Sequence[Transform],
    T_world_tracker: Sequence[Transform],
    pairs: PairMode = "all",
    refine: bool = True,
    noise: NoiseModel | None = None,
    estimate_noise: bool = True,
    uncertainty: bool = True,
) -> HandEyeResult:
    """``X = T_tool_tracker`` from one tool pose and one (averaged) tracker pose per robot stop.

    ``pairs`` picks the motions: ``"all"`` (every pair of stops) or ``"consecutive"``. ``noise`` is the
    initial per-stop tracker noise (default: the paper's level); with ``estimate_noise`` it is
    re-estimated from the residuals. ``refine=False`` returns the Park-Martin closed form (and no
    covariance). Raises ``InsufficientDataError`` for fewer than 3 stops and
    ``DegenerateMotionError`` if the tool rotations share one axis.
    """
    A = check_transforms(T_base_tool, "T_base_tool", minimum=1)
    B = check_transforms(T_world_tracker, "T_world_tracker", minimum=1)
    check_same_length(A, B, "T_base_tool", "T_world_tracker")
    require_stops(len(A), 3, "hand-eye AX=XB")
    m = relative_motions(A, B, pairs)
    spread = check_motion(m.RA if pairs == "all" else relative_motions(A, B, "all").RA)
    X0 = park_martin(m)
    X = X0
    stop_noise = noise or PAPER_STOP_NOISE
    full = pairs == "consecutive"
    if refine:
        for _ in range(3 if estimate_noise else 1):
            _, Di, Dj = _jacobians(m, X)
            X = gauss_newton(_linearize(m, _PairWhitener(m, Di, Dj, len(A), stop_noise, full)), _retract, X).state
            if estimate_noise:
                stop_noise = _stop_noise(A, B, X)
    else:
        stop_noise = _stop_noise(A, B, X)
    r = motion_residuals(X.R, X.t, m.RA, m.tA, m.RB, m.tB)
    cov = None
    if uncertainty and refine:
        J, Di, Dj = _jacobians(m, X)
        whiten = _PairWhitener(m, Di, Dj, len(A), stop_noise, full)
        var_b = np.tile(1.0 / stop_noise.whitening() ** 2, len(A))
        cov = PoseCovariance(sandwich_covariance(*whiten.normal_products(m, J, Di, Dj, len(A)), var_b))
    rms = np.sqrt(np.mean(r**2, axis=0))
    return HandEyeResult(
        T_tool_tracker=X,
        closed_form=X0,
        n_pairs=len(m),
        residual_rotation_rms_rad=float(np.sqrt(np.mean(rms[:3] ** 2))),
        residual_translation_rms_m=float(np.sqrt(np.mean(rms[3:] ** 2))),
        axis_spread_rad=spread,
        refined=refine,
        noise=stop_noise,
        covariance=cov,
    )
