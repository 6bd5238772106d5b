"""The light factor of the fusion graph: all hits of one base-station sweep in one GTSAM factor.

One :func:`sweep_factor` ties the hits of one ``(station, axis)`` sweep to the device state at a
keyframe: its pose ``X`` (``gtsam.Pose3``, ``T_world_device`` of the ``modelPoints`` frame) and its
world-frame velocity ``V`` (m/s).  Each hit ``i`` happened ``dt_i`` seconds after the keyframe
(negative: before it); the IMU tells how the body moved in that time (``solver.imu_integrals``),
so the sensor was at::

    p_world_i = R (b_i) + t + v dt_i + g dt_i^2 / 2,    b_i = dp_i + dR_i s_i     (metres)

with ``s_i`` the sensor's ``modelPoints`` position, ``dR_i, dp_i`` the body's IMU-measured motion
relative to its keyframe frame, ``g = (0, 0, -9.80665)`` m/s^2 (world z up).  The station sees
``p_station = R_ws^T (p_world - t_ws)`` and the model (``solver.model_lh1`` / ``model_lh2``, compiled
in ``solver.model_kernels``) predicts its angle.  The error of hit ``i`` is
``(predicted - measured) / sigma`` (radians over radians), with **Huber** down-weighting of hits
beyond ``huber_k`` sigmas done per hit inside the kernel (iteratively reweighted: each row is
scaled by ``sqrt(w_i)``, the factor's own noise model is the unit one).  A sweep with a reflected
hit therefore keeps its good hits at full weight.

Jacobians are analytic, for GTSAM's conventions: the Pose3 tangent is ``[omega, v]`` (rotation
first) with ``R <- R Exp(omega)``, ``t <- t + R v``; so ``d p_world / d omega = -R [b]x`` and
``d p_world / d v = R``; ``d p_world / d V = dt I``.  Arrays handed to GTSAM are Fortran-ordered.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import numpy.typing as npt
from numba import njit

from solver.model_kernels import angle_grad
from solver.units import GRAVITY_M_S2

ArrayF = npt.NDArray[np.float64]


@njit(cache=True, nogil=True)
def sweep_residuals(T_wd, vel, body, dt, Rws, tws, cal, generation, axis, meas, inv_sigma, huber_k,
                    r, Jx, Jv, raw):  # pragma: no cover - compiled
    """Whitened, Huber-weighted residuals ``r`` (N,) and Jacobians ``Jx`` (N, 6), ``Jv`` (N, 3)
    (see the module docstring), and the raw residuals ``raw`` (N,), predicted - measured, rad;
    returns the number of hits beyond ``huber_k``."""
    R = T_wd[:3, :3]
    g = -GRAVITY_M_S2
    n_out = 0
    for i in range(body.shape[0]):
        bx, by, bz = body[i, 0], body[i, 1], body[i, 2]
        d = dt[i]
        pw0 = R[0, 0] * bx + R[0, 1] * by + R[0, 2] * bz + T_wd[0, 3] + vel[0] * d
        pw1 = R[1, 0] * bx + R[1, 1] * by + R[1, 2] * bz + T_wd[1, 3] + vel[1] * d
        pw2 = R[2, 0] * bx + R[2, 1] * by + R[2, 2] * bz + T_wd[2, 3] + vel[2] * d + 0.5 * g * d * d
        q0, q1, q2 = pw0 - tws[0], pw1 - tws[1], pw2 - tws[2]
        X = Rws[0, 0] * q0 + Rws[1, 0] * q1 + Rws[2, 0] * q2
        Y = Rws[0, 1] * q0 + Rws[1, 1] * q1 + Rws[2, 1] * q2
        Z = Rws[0, 2] * q0 + Rws[1, 2] * q1 + Rws[2, 2] * q2
        ang, gX, gY, gZ = angle_grad(X, Y, Z, axis[i], cal, generation)
        # gradient in the world, then in the body frame
        gw0 = Rws[0, 0] * gX + Rws[0, 1] * gY + Rws[0, 2] * gZ
        gw1 = Rws[1, 0] * gX + Rws[1, 1] * gY + Rws[1, 2] * gZ
        gw2 = Rws[2, 0] * gX + Rws[2, 1] * gY + Rws[2, 2] * gZ
        gb0 = R[0, 0] * gw0 + R[1, 0] * gw1 + R[2, 0] * gw2
        gb1 = R[0, 1] * gw0 + R[1, 1] * gw1 + R[2, 1] * gw2
        gb2 = R[0, 2] * gw0 + R[1, 2] * gw1 + R[2, 2] * gw2
        raw[i] = ang - meas[i]
        e = raw[i] * inv_sigma
        s = inv_sigma
        ae = abs(e)
        if ae > huber_k:
            w = np.sqrt(huber_k / ae)
            e *= w
            s *= w
            n_out += 1
        r[i] = e
        # d angle / d omega = b x g_body ; d angle / d v = g_body
        Jx[i, 0] = s * (by * gb2 - bz * gb1)
        Jx[i, 1] = s * (bz * gb0 - bx * gb2)
        Jx[i, 2] = s * (bx * gb1 - by * gb0)
        Jx[i, 3] = s * gb0
        Jx[i, 4] = s * gb1
        Jx[i, 5] = s * gb2
        Jv[i, 0] = s * gw0 * d
        Jv[i, 1] = s * gw1 * d
        Jv[i, 2] = s * gw2 * d
    return n_out


@dataclass(frozen=True)
class SweepData:
    """The fixed inputs of one sweep factor (see the module docstring).

    :param body: (N, 3) ``b_i`` in the keyframe's body frame, m.  :param dt: (N,) s.
    :param axis: (N,) int64 0/1.  :param angle: (N,) measured angles, rad.
    :param T_world_station: 4x4.  :param cal: (7, 2) ``LighthouseCalibration.stacked()``.
    """

    body: ArrayF
    dt: ArrayF
    axis: npt.NDArray[np.int64]
    angle: ArrayF
    T_world_station: ArrayF
    cal: ArrayF
    generation: int
    sigma_rad: float
    huber_k: float

    def evaluate(self, T_world_device: ArrayF, velocity: ArrayF, raw: bool = False
                 ) -> tuple[ArrayF, ArrayF, ArrayF, int]:
        """(whitened residuals (N,), J pose (N, 6), J velocity (N, 3), hits beyond Huber's k); with
        ``raw`` unwhitened and unweighted (rad)."""
        r, Jx, Jv, _, k = self._run(T_world_device, velocity, raw)
        return r, Jx, Jv, k

    def _run(self, T_world_device: ArrayF, velocity: ArrayF, raw: bool = False):
        n = len(self.angle)
        r = np.empty(n)
        res = np.empty(n)
        Jx = np.empty((n, 6), order="F")
        Jv = np.empty((n, 3), order="F")
        Ts = self.T_world_station
        k = sweep_residuals(np.ascontiguousarray(T_world_device), np.asarray(velocity, float), self.body, self.dt,
                            np.ascontiguousarray(Ts[:3, :3]), np.ascontiguousarray(Ts[:3, 3]), self.cal,
                            np.int64(self.generation), self.axis, self.angle,
                            1.0 if raw else 1.0 / self.sigma_rad, 1e300 if raw else self.huber_k, r, Jx, Jv, res)
        return r, Jx, Jv, res, k

    def linearize(self, T_world_device: ArrayF, velocity: ArrayF) -> tuple[ArrayF, ArrayF, ArrayF, ArrayF]:
        """(raw residuals (N,) rad, whitened and Huber-weighted residuals (N,), J pose (N, 6),
        J velocity (N, 3)) in one pass; rows are per hit (a subset of hits is a subset of rows)."""
        r, Jx, Jv, res, _ = self._run(T_world_device, velocity)
        return res, r, Jx, Jv

    def residuals_rad(self, T_world_device: ArrayF, velocity: ArrayF) -> ArrayF:
        """Raw (unwhitened, unweighted) residuals predicted - measured, rad."""
        return self._run(T_world_device, velocity, raw=True)[3]


_UNIT: dict[int, gtsam.noiseModel.Base] = {}


def _unit_noise(n: int) -> gtsam.noiseModel.Base:
    m = _UNIT.get(n)
    if m is None:
        m = _UNIT[n] = gtsam.noiseModel.Unit.Create(n)
    return m


def sweep_factor(key_pose: int, key_velocity: int, data: SweepData) -> gtsam.CustomFactor:
    """A ``gtsam.CustomFactor`` on (pose, velocity) for one sweep (see the module docstring)."""
    n = len(data.angle)
    body, dt, axis, angle = data.body, data.dt, data.axis, data.angle
    Ts = data.T_world_station
    Rws, tws = np.ascontiguousarray(Ts[:3, :3]), np.ascontiguousarray(Ts[:3, 3])
    cal, gen = data.cal, np.int64(data.generation)
    inv_sigma, k = 1.0 / data.sigma_rad, data.huber_k

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        T = values.atPose3(key_pose).matrix()
        v = values.atVector(key_velocity)
        r = np.empty(n)
        Jx = np.empty((n, 6), order="F")
        Jv = np.empty((n, 3), order="F")
        sweep_residuals(T, v, body, dt, Rws, tws, cal, gen, axis, angle, inv_sigma, k, r, Jx, Jv, np.empty(n))
        if H is not None:
            H[0] = Jx
            H[1] = Jv
        return r

    return gtsam.CustomFactor(_unit_noise(n), gtsam.KeyVector([key_pose, key_velocity]), error)


def linear_sweep_factor(key_pose: int, key_velocity: int, data: SweepData, pose: gtsam.Pose3,
                        velocity: ArrayF) -> gtsam.LinearContainerFactor:
    """The sweep factor linearised at ``(pose, velocity)``, as a ``gtsam.LinearContainerFactor``.

    Whitened and Huber-weighted as :func:`sweep_factor`, with the Huber weights of that point.  GTSAM
    evaluates it at any other point to first order, in C++ (``b - A delta``), without calling back
    into Python.  That matters in ISAM2: a ``CustomFactor`` callback there receives a *copy* of the
    smoother's whole ``Values`` (pybind11 copies a ``const Values&`` it does not own), so each
    linearisation costs in proportion to the window (0.12 ms at 2.5 s of keyframes, most of the
    update's time).  Re-linearise it, when the estimate has moved, by building it again at the new
    point (:class:`solver.fixed_lag_smoother.FixedLagSmoother` does, through ``rebuild``)."""
    _, r, Jx, Jv = data.linearize(pose.matrix(), np.asarray(velocity, float))
    return linearised_factor(key_pose, key_velocity, r, Jx, Jv, linearisation_point(key_pose, key_velocity, pose,
                                                                                   velocity))


def linearisation_point(key_pose: int, key_velocity: int, pose: gtsam.Pose3, velocity: ArrayF) -> gtsam.Values:
    """The ``gtsam.Values`` of a linearisation point (one may serve every factor linearised there)."""
    point = gtsam.Values()
    point.insert(j=key_pose, pose3=pose)  # (by keyword: pybind11 skips the other overloads)
    point.insert(key_velocity, np.asarray(velocity, float))
    return point


def linearised_factor(key_pose: int, key_velocity: int, r: ArrayF, Jx: ArrayF, Jv: ArrayF,
                      point: gtsam.Values) -> gtsam.LinearContainerFactor:
    """:func:`linear_sweep_factor` from the rows of :meth:`SweepData.linearize` already computed at
    ``point`` (whitened residuals ``r``, Jacobians ``Jx``, ``Jv``; any subset of its hits' rows)."""
    jf = gtsam.JacobianFactor(key_pose, np.asfortranarray(Jx), key_velocity, np.asfortranarray(Jv), -r,
                              _unit_noise(len(r)))
    return gtsam.LinearContainerFactor(jf, point)


def sweep_factor_rebuild(key_pose: int, key_velocity: int, data: SweepData):
    """``rebuild(estimate)``: :func:`linear_sweep_factor` at the pose and velocity of ``estimate``
    (a ``gtsam.Values``), for :meth:`solver.fixed_lag_smoother.FixedLagSmoother.update`."""

    def rebuild(estimate: gtsam.Values) -> gtsam.LinearContainerFactor:
        return linear_sweep_factor(key_pose, key_velocity, data, estimate.atPose3(key_pose),
                                   estimate.atVector(key_velocity))

    return rebuild
