"""OpenCV's hand-eye solvers in this package's frame conventions (for comparison and cross-checks).

* ``cv2.calibrateHandEye`` (eye-in-hand) takes ``gripper2base = T_base_tool`` and
  ``target2cam = T_cam_target``. Here the "camera" is the tracker on the flange and the fixed "target"
  is the tracking world, so ``target2cam = T_tracker_world = T_world_tracker^-1``; the result
  ``cam2gripper`` is ``T_tool_tracker`` (X).
* ``cv2.calibrateRobotWorldHandEye`` takes ``world2cam = T_tracker_world`` and
  ``base2gripper = T_tool_base`` and returns ``base2world = T_world_base = Y^-1`` and
  ``gripper2cam = T_tracker_tool = X^-1``.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from solver.se3 import Transform

HAND_EYE_METHODS: dict[str, int] = {
    "TSAI": cv2.CALIB_HAND_EYE_TSAI,
    "PARK": cv2.CALIB_HAND_EYE_PARK,
    "HORAUD": cv2.CALIB_HAND_EYE_HORAUD,
    "ANDREFF": cv2.CALIB_HAND_EYE_ANDREFF,
    "DANIILIDIS": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS: dict[str, int] = {
    "SHAH": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
    "LI": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI,
}


def _split(ts: Sequence[Transform]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    return [np.ascontiguousarray(T.R) for T in ts], [np.ascontiguousarray(T.t).reshape(3, 1) for T in ts]


def opencv_hand_eye(T_base_tool: Sequence[Transform], T_world_tracker: Sequence[Transform],
                    method: str) -> Transform:
    """``X = T_tool_tracker`` by ``cv2.calibrateHandEye`` with one of ``HAND_EYE_METHODS``."""
    Rg, tg = _split(T_base_tool)
    Rc, tc = _split([B.inverse() for B in T_world_tracker])
    R, t = cv2.calibrateHandEye(Rg, tg, Rc, tc, method=HAND_EYE_METHODS[method])
    return Transform(np.asarray(R, dtype=float), np.asarray(t, dtype=float).reshape(3))


def opencv_robot_world(T_base_tool: Sequence[Transform], T_world_tracker: Sequence[Transform],
                       method: str) -> tuple[Transform, Transform]:
    """``(X = T_tool_tracker, Y = T_base_world)`` by ``cv2.calibrateRobotWorldHandEye``."""
    Rw, tw = _split([B.inverse() for B in T_world_tracker])
    Rb, tb = _split([A.inverse() for A in T_base_tool])
    R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(Rw, tw, Rb, tb, method=ROBOT_WORLD_METHODS[method])
    T_world_base = Transform(np.asarray(R_bw, dtype=float), np.asarray(t_bw, dtype=float).reshape(3))
    T_tracker_tool = Transform(np.asarray(R_gc, dtype=float), np.asarray(t_gc, dtype=float).reshape(3))
    return T_tracker_tool.inverse(), T_world_base.inverse()
