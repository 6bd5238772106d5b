"""Lists of ``Transform`` <-> stacked arrays, and vectorised compose / invert on those arrays.

A stack is ``(R, t)`` with ``R`` of shape ``(N, 3, 3)`` and ``t`` of shape ``(N, 3)`` (metres); element
``i`` is the transform ``T_a_b(i)``, with the same ``T_a_b`` meaning as ``solver.se3.Transform``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from solver.se3 import ArrayF, Transform


def stack(transforms: Sequence[Transform]) -> tuple[ArrayF, ArrayF]:
    """``(R (N,3,3), t (N,3))`` of a list of transforms."""
    R = np.array([T.R for T in transforms], dtype=float).reshape(-1, 3, 3)
    t = np.array([T.t for T in transforms], dtype=float).reshape(-1, 3)
    return R, t


def unstack(R: ArrayF, t: ArrayF) -> list[Transform]:
    """List of transforms from stacked arrays."""
    return [Transform(np.array(Ri), np.array(ti)) for Ri, ti in zip(R, t, strict=True)]


def compose(Ra: ArrayF, ta: ArrayF, Rb: ArrayF, tb: ArrayF) -> tuple[ArrayF, ArrayF]:
    """``T_a_b @ T_b_c`` element-wise (broadcasting a single pose against a stack works)."""
    return Ra @ Rb, (Ra @ tb[..., None])[..., 0] + ta


def invert(R: ArrayF, t: ArrayF) -> tuple[ArrayF, ArrayF]:
    """``T_a_b^-1 = T_b_a`` element-wise."""
    Rt = np.swapaxes(R, -1, -2)
    return Rt, -(Rt @ t[..., None])[..., 0]
