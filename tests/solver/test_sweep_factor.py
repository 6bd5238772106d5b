"""solver.sweep_factor: the compiled sweep kernel, its Jacobians, its GTSAM factor and a small solve.

Conventions checked here (module docstring of solver.sweep_factor):
* sensor ``i`` is at ``p_world = R b_i + t + v dt_i + g dt_i^2 / 2`` with ``g = (0, 0, -9.80665)``;
* residual ``(predicted - measured) / sigma``, rows beyond ``huber_k`` scaled by ``sqrt(k / |e|)``;
* pose Jacobian in GTSAM's Pose3 tangent ``[omega, v]`` -- checked against ``Pose3.retract``
  (GTSAM's own retraction), velocity Jacobian additive.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from conftest import real_calibrations
from solver import model_lh1, model_lh2
from solver.calibration_model import LighthouseCalibration
from solver.se3 import so3_exp
from solver.sweep_factor import GRAVITY_M_S2, SweepData, sweep_factor

G_WORLD = np.array([0.0, 0.0, -GRAVITY_M_S2])
HUGE = 1e300
MODELS = {1: model_lh1, 2: model_lh2}


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return gtsam.Rot3.Quaternion(*(q / np.linalg.norm(q))).matrix()


def _station(rng: np.random.Generator) -> np.ndarray:
    """A station somewhere in a room, arbitrarily oriented (4x4 T_world_station)."""
    T = np.eye(4)
    T[:3, :3] = _random_rotation(rng)
    T[:3, 3] = rng.uniform(-2, 2, 3) + np.array([0.0, 0.0, 2.0])
    return T


def _pose_in_front(rng: np.random.Generator, T_ws: np.ndarray, lo: float = 1.0, hi: float = 4.0) -> gtsam.Pose3:
    """A device pose 1-4 m in front of the station (along the station's -Z), within ~25 deg of its axis."""
    d = np.array([rng.uniform(-0.45, 0.45), rng.uniform(-0.45, 0.45), -1.0])
    d *= rng.uniform(lo, hi) / np.linalg.norm(d)
    t = T_ws[:3, :3] @ d + T_ws[:3, 3]
    return gtsam.Pose3(gtsam.Rot3(_random_rotation(rng)), t)


def _calibration(generation: int, k: int = 0) -> LighthouseCalibration:
    cal = real_calibrations(generation)[k]
    assert not cal.is_zero()
    return cal


def _angles(points_world: np.ndarray, T_ws: np.ndarray, cal: LighthouseCalibration, axis: np.ndarray,
            generation: int) -> np.ndarray:
    """Reference angles through the public model API (station frame = R_ws^T (p - t_ws))."""
    P = (points_world - T_ws[:3, 3]) @ T_ws[:3, :3]
    return MODELS[generation].angles(P, cal, axis)


def _data(rng: np.random.Generator, generation: int, n: int = 12, sigma: float = 2e-4, huber_k: float = HUGE,
          noise_rad: float = 1e-3) -> tuple[SweepData, gtsam.Pose3, np.ndarray]:
    """A sweep with hits on both axes, body offsets of a few cm, dt within +-10 ms; measured angles
    are the truth plus ``noise_rad`` Gaussian noise (so residuals are nonzero)."""
    T_ws = _station(rng)
    pose = _pose_in_front(rng, T_ws)
    vel = rng.normal(0, 0.7, 3)
    body = rng.uniform(-0.08, 0.08, (n, 3)) + np.array([0.01, -0.02, 0.03])
    dt = rng.uniform(-0.010, 0.010, n)
    axis = (np.arange(n) % 2).astype(np.int64)
    cal = _calibration(generation)
    M = pose.matrix()
    pw = body @ M[:3, :3].T + M[:3, 3] + np.outer(dt, vel) + 0.5 * np.outer(dt * dt, G_WORLD)
    meas = _angles(pw, T_ws, cal, axis, generation) + rng.normal(0, noise_rad, n)
    d = SweepData(np.ascontiguousarray(body), dt, axis, meas, T_ws, np.ascontiguousarray(cal.stacked()),
                  generation, sigma, huber_k)
    return d, pose, vel


# --------------------------------------------------------------------------------------------------
# the model (residual values)


@pytest.mark.parametrize("generation", [1, 2])
def test_residuals_follow_the_documented_motion_model(generation: int) -> None:
    """r_i = (angle(R_ws^T(R b + t + v dt + g dt^2/2 - t_ws)) - meas) / sigma, checked through the
    public model API (independent of the kernel's inline point transform)."""
    rng = np.random.default_rng(10 + generation)
    d, pose, vel = _data(rng, generation)
    M = pose.matrix()
    pw = d.body @ M[:3, :3].T + M[:3, 3] + np.outer(d.dt, vel) + 0.5 * np.outer(d.dt ** 2, G_WORLD)
    cal = _calibration(generation)
    expected = (_angles(pw, d.T_world_station, cal, d.axis, generation) - d.angle)
    np.testing.assert_allclose(d.residuals_rad(M, vel), expected, rtol=0, atol=1e-13)
    r, _, _, n_out = d.evaluate(M, vel)
    np.testing.assert_allclose(r, expected / d.sigma_rad, rtol=0, atol=1e-9)
    assert n_out == 0
    # gravity really enters with the sign of a z-up world: dropping it changes the angles
    pw_nog = pw - 0.5 * np.outer(d.dt ** 2, G_WORLD)
    assert np.max(np.abs(_angles(pw_nog, d.T_world_station, cal, d.axis, generation) - d.angle - expected)) > 1e-6


# --------------------------------------------------------------------------------------------------
# Jacobians against central differences with GTSAM's own retraction


def _numerical_jacobians(d: SweepData, pose: gtsam.Pose3, vel: np.ndarray, h: float = 1e-6
                         ) -> tuple[np.ndarray, np.ndarray]:
    n = len(d.angle)
    Jx = np.empty((n, 6))
    Jv = np.empty((n, 3))
    for j in range(6):
        xi = np.zeros(6)
        xi[j] = h
        rp = d.evaluate(pose.retract(xi).matrix(), vel)[0]
        rm = d.evaluate(pose.retract(-xi).matrix(), vel)[0]
        Jx[:, j] = (rp - rm) / (2 * h)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        Jv[:, j] = (d.evaluate(pose.matrix(), vel + e)[0] - d.evaluate(pose.matrix(), vel - e)[0]) / (2 * h)
    return Jx, Jv


@pytest.mark.parametrize("generation", [1, 2])
@pytest.mark.parametrize("seed", range(4))
def test_jacobians_against_central_differences(generation: int, seed: int) -> None:
    rng = np.random.default_rng(100 * generation + seed)
    d, pose, vel = _data(rng, generation)
    _, Jx, Jv, n_out = d.evaluate(pose.matrix(), vel)
    assert n_out == 0
    assert Jx.shape == (len(d.angle), 6) and Jv.shape == (len(d.angle), 3)
    nJx, nJv = _numerical_jacobians(d, pose, vel)
    # whitened rows: |J| ~ 1/(sigma * range) ~ 1e3 per m; differences good to ~1e-6 relative
    scale_x = np.max(np.abs(nJx))
    np.testing.assert_allclose(Jx, nJx, rtol=0, atol=2e-6 * scale_x)
    scale_v = np.max(np.abs(nJv))
    assert scale_v > 1.0  # dt is not negligible: the velocity columns carry information
    np.testing.assert_allclose(Jv, nJv, rtol=0, atol=2e-6 * scale_v)


@pytest.mark.parametrize("generation", [1, 2])
def test_velocity_jacobian_is_dt_times_translation_jacobian(generation: int) -> None:
    """d p_world / d V = dt I and d p_world / d t = R, so Jv = dt * Jx[:, 3:] R^T row by row."""
    rng = np.random.default_rng(7 + generation)
    d, pose, vel = _data(rng, generation)
    _, Jx, Jv, _ = d.evaluate(pose.matrix(), vel)
    R = pose.rotation().matrix()
    np.testing.assert_allclose(Jv, d.dt[:, None] * (Jx[:, 3:] @ R.T), rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("generation", [1, 2])
def test_huber_reweights_only_the_outlier(generation: int) -> None:
    """With a hit beyond k sigmas its row (residual and both Jacobians) is sqrt(k/|e|) times the
    unweighted row; the other rows are untouched and the count of outliers is returned."""
    rng = np.random.default_rng(55 + generation)
    d0, pose, vel = _data(rng, generation, sigma=1e-3, noise_rad=1e-4)  # all hits well within k = 3
    k = 3.0
    angle = d0.angle.copy()
    out = [2, 7]
    angle[out[0]] += 0.02  # 20 sigma
    angle[out[1]] -= 0.0075  # 7.5 sigma
    off = SweepData(d0.body, d0.dt, d0.axis, angle, d0.T_world_station, d0.cal, generation, d0.sigma_rad, HUGE)
    on = SweepData(d0.body, d0.dt, d0.axis, angle, d0.T_world_station, d0.cal, generation, d0.sigma_rad, k)
    r0, Jx0, Jv0, n0 = off.evaluate(pose.matrix(), vel)
    r1, Jx1, Jv1, n1 = on.evaluate(pose.matrix(), vel)
    assert n0 == 0 and n1 == len(out)
    inl = np.setdiff1d(np.arange(len(angle)), out)
    assert np.all(np.abs(r0[inl]) < k)
    np.testing.assert_array_equal(r1[inl], r0[inl])
    np.testing.assert_array_equal(Jx1[inl], Jx0[inl])
    np.testing.assert_array_equal(Jv1[inl], Jv0[inl])
    for i in out:
        assert abs(r0[i]) > k
        w = np.sqrt(k / abs(r0[i]))
        np.testing.assert_allclose(r1[i], w * r0[i], rtol=1e-12)
        np.testing.assert_allclose(Jx1[i], w * Jx0[i], rtol=1e-12)
        np.testing.assert_allclose(Jv1[i], w * Jv0[i], rtol=1e-12)
        # the weighted squared residual is w^2 e^2 = k |e| (IRLS with Huber's weight k / |e|)
        np.testing.assert_allclose(r1[i] ** 2, k * abs(r0[i]), rtol=1e-12)
    # the unweighted rows' Jacobians are the derivatives (checked numerically), so the weighted
    # ones are the same derivative times the weight
    nJx, nJv = _numerical_jacobians(off, pose, vel)
    np.testing.assert_allclose(Jx0, nJx, rtol=0, atol=2e-6 * np.max(np.abs(nJx)))
    np.testing.assert_allclose(Jv0, nJv, rtol=0, atol=2e-6 * np.max(np.abs(nJv)))


def test_residuals_rad_ignores_sigma_and_huber() -> None:
    rng = np.random.default_rng(3)
    d, pose, vel = _data(rng, 2, sigma=1e-3, noise_rad=1e-2, huber_k=1.0)
    raw = d.residuals_rad(pose.matrix(), vel)
    r, _, _, n_out = d.evaluate(pose.matrix(), vel)
    assert n_out > 0
    big = np.abs(raw) / d.sigma_rad > 1.0
    np.testing.assert_allclose(r[~big], raw[~big] / d.sigma_rad, rtol=1e-12)
    np.testing.assert_allclose(r[big], np.sign(raw[big]) * np.sqrt(np.abs(raw[big]) / d.sigma_rad), rtol=1e-12)


# --------------------------------------------------------------------------------------------------
# through GTSAM


def _values(kx: int, kv: int, pose: gtsam.Pose3, vel: np.ndarray) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(kx, pose)
    v.insert(kv, np.asarray(vel, float))
    return v


@pytest.mark.parametrize("generation", [1, 2])
@pytest.mark.parametrize("huber_k", [HUGE, 2.0])
def test_gtsam_linearize_and_error_match_the_kernel(generation: int, huber_k: float) -> None:
    rng = np.random.default_rng(31 + generation)
    d, pose, vel = _data(rng, generation, sigma=1e-3, noise_rad=2e-3, huber_k=huber_k)
    kx, kv = gtsam.symbol("x", 4), gtsam.symbol("v", 4)
    f = sweep_factor(kx, kv, d)
    assert list(f.keys()) == [kx, kv]
    assert f.dim() == len(d.angle)
    values = _values(kx, kv, pose, vel)
    r, Jx, Jv, n_out = d.evaluate(pose.matrix(), vel)
    if huber_k < HUGE:
        assert n_out > 0
    np.testing.assert_allclose(f.unwhitenedError(values), r, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(f.error(values), 0.5 * float(r @ r), rtol=1e-12)
    A, b = f.linearize(values).jacobian()
    np.testing.assert_allclose(A, np.hstack([Jx, Jv]), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(b, -r, rtol=1e-12, atol=1e-12)  # GTSAM's b = -error


# --------------------------------------------------------------------------------------------------
# a small end-to-end solve


def _simulated_sweeps(rng: np.random.Generator, generation: int, huber_k: float
                      ) -> tuple[list[SweepData], gtsam.Pose3, np.ndarray]:
    """~10 sensors seen by two stations (both axes each: 4 sweeps), noise-free angles, per-hit dt
    and per-hit IMU motion (dR, dp) folded into the body offsets."""
    truth = gtsam.Pose3(gtsam.Rot3(_random_rotation(rng)), np.array([0.3, -0.2, 1.1]))
    vel = np.array([0.4, -0.25, 0.15])
    sensors = rng.uniform(-0.06, 0.06, (10, 3))
    M = truth.matrix()
    sweeps = []
    for s_idx, cal in enumerate(real_calibrations(generation)):
        # stations looking at the device from two sides, 2-3 m away
        T_ws = np.eye(4)
        yaw = (0.6 if s_idx == 0 else -2.3)
        look = np.array([np.cos(yaw), np.sin(yaw), -0.35])  # world direction station -> device
        look /= np.linalg.norm(look)
        z = -look  # the station looks along its -Z
        x = np.cross([0.0, 0.0, 1.0], z)
        x /= np.linalg.norm(x)
        T_ws[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T_ws[:3, 3] = M[:3, 3] - rng.uniform(2.0, 3.0) * look
        for ax in (0, 1):
            n = len(sensors)
            dt = rng.uniform(-0.010, 0.010, n)
            dR = np.array([so3_exp(rng.normal(0, 0.01, 3)) for _ in range(n)])
            dp = rng.normal(0, 0.002, (n, 3))
            body = dp + np.einsum("nij,nj->ni", dR, sensors)
            pw = body @ M[:3, :3].T + M[:3, 3] + np.outer(dt, vel) + 0.5 * np.outer(dt * dt, G_WORLD)
            axis = np.full(n, ax, np.int64)
            P = (pw - T_ws[:3, 3]) @ T_ws[:3, :3]
            assert np.all(P[:, 2] < -1.0)  # in front of the station
            ang = MODELS[generation].angles(P, cal, axis)
            sweeps.append(SweepData(np.ascontiguousarray(body), dt, axis, ang, T_ws,
                                    np.ascontiguousarray(cal.stacked()), generation, 1e-4, huber_k))
    return sweeps, truth, vel


@pytest.mark.parametrize("generation", [1, 2])
@pytest.mark.parametrize("huber_k", [HUGE, 4.0])
def test_end_to_end_levenberg_marquardt_recovers_the_pose(generation: int, huber_k: float) -> None:
    rng = np.random.default_rng(2024 + generation)
    sweeps, truth, vel = _simulated_sweeps(rng, generation, huber_k)
    for d in sweeps:  # noise-free: zero residual at the truth
        assert np.max(np.abs(d.residuals_rad(truth.matrix(), vel))) < 1e-12
    kx, kv = gtsam.symbol("x", 0), gtsam.symbol("v", 0)
    # perturbed start: 2 cm, 2 deg; velocity off by 0.1 m/s
    u = rng.normal(size=3)
    w = rng.normal(size=3)
    xi = np.concatenate([np.radians(2.0) * u / np.linalg.norm(u), 0.02 * w / np.linalg.norm(w)])
    start = truth.retract(xi)
    v_start = vel + np.array([0.1, -0.05, 0.08])
    graph = gtsam.NonlinearFactorGraph()
    for d in sweeps:
        graph.add(sweep_factor(kx, kv, d))
    # weak priors (10 rad / 10 m, 10 m/s) centred on the perturbed start
    graph.add(gtsam.PriorFactorPose3(kx, start, gtsam.noiseModel.Isotropic.Sigma(6, 10.0)))
    graph.add(gtsam.PriorFactorVector(kv, v_start, gtsam.noiseModel.Isotropic.Sigma(3, 10.0)))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    params.setRelativeErrorTol(1e-16)
    params.setAbsoluteErrorTol(1e-20)
    params.setErrorTol(1e-20)
    initial = _values(kx, kv, start, v_start)
    assert graph.error(initial) > 1e3
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    est = result.atPose3(kx)
    err = truth.localCoordinates(est)
    assert np.linalg.norm(err[:3]) < 1e-6, err  # rad
    assert np.linalg.norm(est.translation() - truth.translation()) < 1e-6, err  # m
    # the velocity is observed only through the +-10 ms offsets (the weak prior pulls it by ~1e-6)
    assert np.linalg.norm(result.atVector(kv) - vel) < 1e-5
