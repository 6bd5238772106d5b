"""A small Gauss-Newton solver for pose problems on manifolds (right-perturbation retraction)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from solver.se3 import ArrayF

S = TypeVar("S")


@dataclass(frozen=True)
class GaussNewtonResult(Generic[S]):
    state: S
    residual: ArrayF  # whitened, flat
    jacobian: ArrayF  # whitened, (m, n)
    iterations: int
    converged: bool


def gauss_newton(
    linearize: Callable[[S], tuple[ArrayF, ArrayF]],
    retract: Callable[[S, ArrayF], S],
    state: S,
    max_iterations: int = 30,
    step_tolerance: float = 1e-10,
) -> GaussNewtonResult[S]:
    """Minimise ``|r(state)|^2`` where ``linearize(state) = (r, J)`` (whitened residuals and their
    Jacobian with respect to the tangent step) and ``retract(state, step)`` applies a step.

    Steps are halved while they increase the cost (a simple safeguard); stops when the step norm falls
    below ``step_tolerance`` (tangent units) or after ``max_iterations``.
    """
    r, J = linearize(state)
    cost = float(r @ r)
    for it in range(1, max_iterations + 1):
        step = _normal_step(J, r)
        scale = 1.0
        while scale >= 1e-3:
            cand = retract(state, scale * step)
            r_c, J_c = linearize(cand)
            cost_c = float(r_c @ r_c)
            if cost_c <= cost * (1.0 + 1e-12):
                break
            scale *= 0.5
        else:  # no step reduces the cost: at the minimum to working precision
            return GaussNewtonResult(state, r, J, it, True)
        state, r, J, cost = cand, r_c, J_c, cost_c
        if float(np.linalg.norm(scale * step)) < step_tolerance:
            return GaussNewtonResult(state, r, J, it, True)
    return GaussNewtonResult(state, r, J, max_iterations, False)


def _normal_step(J: ArrayF, r: ArrayF) -> ArrayF:
    """Gauss-Newton step from the normal equations (small parameter counts), least squares if singular."""
    H = J.T @ J
    g = J.T @ r
    try:
        return -np.linalg.solve(H, g)
    except np.linalg.LinAlgError:
        return -np.linalg.lstsq(J, r, rcond=None)[0]
