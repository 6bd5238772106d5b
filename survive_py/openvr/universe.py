"""The tracking world and the device frame as OpenVR sees them (``docs/openvr.md``).

* **Universe.**  survive-py's tracking world is right-handed with +z up (from gravity), metres.
  OpenVR's standing universe is right-handed with +y up and -z forward.  A world vector
  ``(x, y, z)`` is ``(x, z, -y)`` in the standing universe (:data:`R_STANDING_WORLD`, a rotation of
  -90 degrees about x): world +x stays +x, world up (+z) is +y, world +y is OpenVR's forward (-z).
  The origin is the same point (the world's origin, see ``docs/tracking.md``: by default the
  device at the first still stop, on the floor only if ``--height-offset`` put it there).
  ``TrackingUniverseSeated`` is given the standing universe (there is no seated zero pose);
  ``TrackingUniverseRawAndUncalibrated`` is the tracking world itself (z up).
* **Device frame.**  A pose record maps the device's ``modelPoints`` frame; OpenVR poses are of the
  frame the device's configuration calls ``head`` (``T_trackref_head``: for an HMD the head frame,
  for a tracker its mounting frame, the frame SteamVR reports).  ``device_frame="model"`` keeps the
  ``modelPoints`` frame.
* **Velocities** are those of the reported frame's origin, in universe axes (m/s, rad/s);
  ``predict_s`` carries the pose that far ahead at constant linear and angular velocity.
"""

from __future__ import annotations

import numpy as np

from solver.se3 import Transform, so3_exp
from survive_py.openvr import constants as C

R_STANDING_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Standing universe <- tracking world (z up to y up)."""

DEVICE_FRAMES = ("head", "model")


def universe_rotation(origin: int) -> np.ndarray:
    """Universe <- tracking world for an ``ETrackingUniverseOrigin``."""
    if origin == C.TrackingUniverseRawAndUncalibrated:
        return np.eye(3)
    if origin in (C.TrackingUniverseStanding, C.TrackingUniverseSeated):
        return R_STANDING_WORLD
    raise ValueError(f"unknown tracking universe origin {origin!r} (TrackingUniverseSeated, Standing or "
                     "RawAndUncalibrated)")


def device_state_in_universe(T_world_model: Transform, T_model_frame: Transform, velocity_world, omega_body,
                             R_universe_world: np.ndarray, predict_s: float = 0.0):
    """``(R (3x3), t (3,), v (3,), w (3,))`` of the frame ``T_model_frame`` (in the device's
    ``modelPoints`` frame) in the universe: rotation and translation frame -> universe (metres),
    velocity of the frame's origin (m/s) and angular velocity (rad/s), universe axes.  Missing
    velocities count as zero."""
    R_wm = T_world_model.R
    omega_world = R_wm @ (np.zeros(3) if omega_body is None else np.asarray(omega_body, float))
    v_model = np.zeros(3) if velocity_world is None else np.asarray(velocity_world, float)
    lever = R_wm @ T_model_frame.t
    R_wf = R_wm @ T_model_frame.R
    p_wf = T_world_model.t + lever
    v_wf = v_model + np.cross(omega_world, lever)
    if predict_s:
        p_wf = p_wf + v_wf * predict_s
        R_wf = so3_exp(omega_world * predict_s) @ R_wf
    M = R_universe_world
    return M @ R_wf, M @ p_wf, M @ v_wf, M @ omega_world
