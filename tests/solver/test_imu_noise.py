"""solver.imu_noise: the IMU noise model, GTSAM's preintegration parameters and the noise estimate.

* ``preintegration_params``: z-up gravity of 9.80665 m/s^2 (a still body reading +g up stays
  still), covariances from the densities, ``body_P_sensor`` = the IMU's pose in the body;
* preintegration of the simulator's noise-free IMU (``survive_py.simulate.imu_model.true_imu``)
  with those parameters predicts the trajectory's NavState;
* ``estimate_noise`` recovers white-noise densities; ``ImuNoise`` refuses non-positive values.

GTSAM integrates each reading as constant over its step and rotates it by the attitude at the
start of the step, a first-order scheme: its error grows like ``h/2 |w x f| T`` (``f`` is dominated
by gravity).  The readings here are taken at the step midpoints; the 1 kHz check uses moderate
motion, and a brisk motion is checked by the first-order convergence of the error to zero.
"""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest

from solver.imu_integrals import TICKS_PER_SECOND
from solver.imu_noise import ImuNoise, estimate_noise, preintegration_params
from solver.se3 import Transform, so3_exp, so3_log
from survive_py.simulate.imu_model import STANDARD_GRAVITY, true_imu
from survive_py.simulate.trajectory import RandomSmooth, Trajectory, Waypoints

ZERO_BIAS = gtsam.imuBias.ConstantBias()


def _T(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


# --------------------------------------------------------------------------------------------------
# ImuNoise


def test_defaults_are_valid_and_positive() -> None:
    n = ImuNoise()
    for f in dataclasses.fields(ImuNoise):
        assert getattr(n, f.name) > 0


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(ImuNoise)])
@pytest.mark.parametrize("bad", [0.0, -1e-3, float("nan"), float("inf"), -float("inf")])
def test_imu_noise_refuses_non_positive_or_non_finite(name: str, bad: float) -> None:
    with pytest.raises(ValueError, match=name):
        ImuNoise(**{name: bad})


# --------------------------------------------------------------------------------------------------
# preintegration_params wiring


def test_params_carry_gravity_covariances_and_body_p_sensor() -> None:
    noise = ImuNoise(accel_noise_density=1.1e-3, gyro_noise_density=2.2e-4, accel_bias_walk=3.3e-3,
                     gyro_bias_walk=4.4e-5, integration_sigma=5.5e-4)
    T_bi = _T(so3_exp([0.1, -0.7, 2.0]), [0.01, -0.02, 0.005])
    p = preintegration_params(noise, T_bi)
    np.testing.assert_allclose(p.n_gravity, [0.0, 0.0, -9.80665], rtol=0, atol=0)
    I3 = np.eye(3)
    np.testing.assert_allclose(p.getAccelerometerCovariance(), I3 * 1.1e-3 ** 2, rtol=1e-15)
    np.testing.assert_allclose(p.getGyroscopeCovariance(), I3 * 2.2e-4 ** 2, rtol=1e-15)
    np.testing.assert_allclose(p.getBiasAccCovariance(), I3 * 3.3e-3 ** 2, rtol=1e-15)
    np.testing.assert_allclose(p.getBiasOmegaCovariance(), I3 * 4.4e-5 ** 2, rtol=1e-15)
    np.testing.assert_allclose(p.getIntegrationCovariance(), I3 * 5.5e-4 ** 2, rtol=1e-15)
    np.testing.assert_allclose(p.getBodyPSensor().matrix(), T_bi, rtol=0, atol=1e-15)


def _integrate_still(p: gtsam.PreintegrationCombinedParams, acc: np.ndarray, seconds: float = 1.0,
                     rate: int = 1000) -> gtsam.PreintegratedCombinedMeasurements:
    pim = gtsam.PreintegratedCombinedMeasurements(p, ZERO_BIAS)
    for _ in range(int(seconds * rate)):
        pim.integrateMeasurement(acc, np.zeros(3), 1.0 / rate)
    return pim


def test_still_level_body_reading_plus_g_up_stays_still() -> None:
    p = preintegration_params(ImuNoise(), np.eye(4))
    pim = _integrate_still(p, np.array([0.0, 0.0, 9.80665]))
    nav = pim.predict(gtsam.NavState(gtsam.Rot3(), np.array([0.5, -1.0, 1.2]), np.zeros(3)), ZERO_BIAS)
    np.testing.assert_allclose(nav.velocity(), np.zeros(3), rtol=0, atol=1e-9)
    np.testing.assert_allclose(nav.position(), [0.5, -1.0, 1.2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(nav.attitude().matrix(), np.eye(3), rtol=0, atol=1e-12)
    # the wrong way up free-falls at 2 g: the test can tell
    wrong = _integrate_still(p, np.array([0.0, 0.0, -9.80665]))
    v = wrong.predict(gtsam.NavState(gtsam.Rot3(), np.zeros(3), np.zeros(3)), ZERO_BIAS).velocity()
    np.testing.assert_allclose(v, [0.0, 0.0, -2 * 9.80665], rtol=1e-9)
    # and 9.81 is not 9.80665
    off = _integrate_still(p, np.array([0.0, 0.0, 9.81]))
    v = off.predict(gtsam.NavState(gtsam.Rot3(), np.zeros(3), np.zeros(3)), ZERO_BIAS).velocity()
    np.testing.assert_allclose(v, [0.0, 0.0, 9.81 - 9.80665], rtol=1e-6)


def test_still_tilted_body_with_a_rotated_offset_imu_stays_still() -> None:
    """The IMU reads in its own frame; body_P_sensor = T_body_imu turns it into the body's."""
    R_wb = so3_exp([0.4, -0.9, 1.3])
    T_bi = _T(so3_exp([2.0, 0.3, -0.5]), [0.03, -0.01, 0.02])  # a lever arm: harmless at zero rate
    p = preintegration_params(ImuNoise(), T_bi)
    f_imu = T_bi[:3, :3].T @ R_wb.T @ np.array([0.0, 0.0, 9.80665])
    pim = _integrate_still(p, f_imu)
    start = gtsam.NavState(gtsam.Rot3(R_wb), np.array([1.0, 2.0, 0.8]), np.zeros(3))
    nav = pim.predict(start, ZERO_BIAS)
    np.testing.assert_allclose(nav.velocity(), np.zeros(3), rtol=0, atol=1e-9)
    np.testing.assert_allclose(nav.position(), [1.0, 2.0, 0.8], rtol=0, atol=1e-9)
    np.testing.assert_allclose(nav.attitude().matrix(), R_wb, rtol=0, atol=1e-12)
    # the same reading without the IMU's rotation in the params is not still
    bad = _integrate_still(preintegration_params(ImuNoise(), np.eye(4)), f_imu)
    assert np.linalg.norm(bad.predict(start, ZERO_BIAS).velocity()) > 1.0


# --------------------------------------------------------------------------------------------------
# preintegration against the simulator


def _moderate_waypoints() -> Waypoints:
    R0 = so3_exp([0.2, -0.4, 1.0])
    R1 = R0 @ so3_exp([0.4, 0.3, -0.3])
    R2 = R1 @ so3_exp([-0.3, 0.4, 0.2])
    return Waypoints([0.0, 0.7, 1.4], [[0.0, 0.0, 1.0], [0.3, -0.15, 1.2], [0.05, 0.1, 0.95]], [R0, R1, R2],
                     [0.05, 0.05, 0.0])


def _moderate_random() -> RandomSmooth:
    return RandomSmooth([0.2, -0.1, 1.2], so3_exp([0.5, 0.1, -0.3]), np.random.default_rng(42), 0.1, 0.2, 1.0, 4)


def _brisk_random() -> RandomSmooth:
    return RandomSmooth([0.2, -0.1, 1.2], so3_exp([0.5, 0.1, -0.3]), np.random.default_rng(7), 0.15, 0.5, 1.5, 4)


def _preintegrate_truth(traj: Trajectory, t0: float, span: float, rate: int
                        ) -> tuple[gtsam.NavState, gtsam.NavState]:
    """(GTSAM's prediction, the truth) at t0 + span from the truth at t0, from the noise-free
    readings at the midpoints of 1/rate steps, lever arm zero, body_P_sensor identity."""
    h = 1.0 / rate
    n = int(round(span * rate))
    st = traj.state(t0 + h * (np.arange(n) + 0.5))
    f_g, w = true_imu(st, Transform.identity())
    f = f_g * STANDARD_GRAVITY  # the simulator reads in g
    pim = gtsam.PreintegratedCombinedMeasurements(preintegration_params(ImuNoise(), np.eye(4)), ZERO_BIAS)
    for k in range(n):
        pim.integrateMeasurement(f[k], w[k], h)
    np.testing.assert_allclose(pim.deltaTij(), span, rtol=1e-12)
    s0, s1 = traj.state([t0]), traj.state([t0 + span])
    pred = pim.predict(gtsam.NavState(gtsam.Rot3(s0.R[0]), s0.p[0], s0.v[0]), ZERO_BIAS)
    return pred, gtsam.NavState(gtsam.Rot3(s1.R[0]), s1.p[0], s1.v[0])


def _errors(pred: gtsam.NavState, true: gtsam.NavState) -> tuple[float, float, float]:
    return (float(np.linalg.norm(pred.position() - true.position())),
            float(np.linalg.norm(so3_log(true.attitude().matrix().T @ pred.attitude().matrix()))),
            float(np.linalg.norm(pred.velocity() - true.velocity())))


@pytest.mark.parametrize("make", [_moderate_waypoints, _moderate_random], ids=["waypoints", "random_smooth"])
@pytest.mark.parametrize("t0", [0.05, 0.3, 0.55, 0.9, 1.15])
def test_preintegration_predicts_the_simulated_navstate(make, t0: float) -> None:
    traj = make()
    pred, true = _preintegrate_truth(traj, t0, 0.2, 1000)
    # the window moves: a prediction that ignored the IMU would be centimetres off
    moved = float(np.linalg.norm(true.position() - traj.state([t0]).p[0]))
    assert moved > 5e-3, moved
    dp, dr, dv = _errors(pred, true)
    assert dp < 0.2e-3, dp
    assert dr < 1e-4, dr
    assert dv < 2e-3, dv


@pytest.mark.parametrize("t0", [0.1, 0.45, 0.8])
def test_preintegration_error_is_first_order_discretisation(t0: float) -> None:
    """Brisk motion (~4.5 rad/s): GTSAM's scheme is first order, so the error falls 4x from 1 kHz to
    4 kHz and the Richardson extrapolation (4 x(h/4) - x(h)) / 3 matches the truth: nothing is left
    that a wiring error (gravity 9.81, a wrong sign, a frame) would leave."""
    traj = _brisk_random()
    st = traj.state(np.linspace(t0, t0 + 0.2, 50))
    assert np.max(np.linalg.norm(st.w_body, axis=1)) > 2.0
    p1, true = _preintegrate_truth(traj, t0, 0.2, 1000)
    p4, _ = _preintegrate_truth(traj, t0, 0.2, 4000)
    e1, e4 = _errors(p1, true), _errors(p4, true)
    assert e4[0] < 0.2e-3 and e4[1] < 1e-4 and e4[2] < 2e-3, e4
    assert 3.0 < e1[2] / e4[2] < 5.0, (e1, e4)
    x_pos = (4 * p4.position() - p1.position()) / 3
    x_vel = (4 * p4.velocity() - p1.velocity()) / 3
    np.testing.assert_allclose(x_pos, true.position(), rtol=0, atol=2e-6)
    np.testing.assert_allclose(x_vel, true.velocity(), rtol=0, atol=1e-5)


# --------------------------------------------------------------------------------------------------
# estimate_noise


@pytest.mark.parametrize("rate_hz", [1000, 500])
def test_estimate_noise_recovers_white_noise_densities(rate_hz: int) -> None:
    rng = np.random.default_rng(rate_hz)
    n = 4000
    acc_d, gyro_d = 1.5e-3, 1.5e-4  # m/s^2/sqrt(Hz), rad/s/sqrt(Hz)
    step = TICKS_PER_SECOND // rate_hz
    tc = 5_000_000 + step * np.arange(n, dtype=np.int64) + rng.integers(-200, 200, n)  # a little jitter
    t = (tc - tc[0]) / TICKS_PER_SECOND
    # constant gravity and biases plus a slow drift: differences remove them
    acc = (np.array([0.05, -0.1, 9.80665]) + np.outer(t, [1e-3, -2e-3, 5e-4])
           + rng.normal(0, acc_d * np.sqrt(rate_hz), (n, 3)))
    gyro = np.array([0.01, -0.003, 0.002]) + rng.normal(0, gyro_d * np.sqrt(rate_hz), (n, 3))
    a, g = estimate_noise(tc, acc, gyro)
    assert abs(a / acc_d - 1) < 0.10, a
    assert abs(g / gyro_d - 1) < 0.10, g


def test_estimate_noise_needs_ten_samples() -> None:
    tc = np.arange(9, dtype=np.int64) * 48_000
    with pytest.raises(ValueError):
        estimate_noise(tc, np.zeros((9, 3)), np.zeros((9, 3)))
