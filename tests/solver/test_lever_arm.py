"""solver.lever_arm: the gyro's least-squares slope and the specific force moved to the body origin."""

import numpy as np

from solver.lever_arm import angular_acceleration, force_at_origin


def test_a_linear_rate_gives_its_slope_everywhere_ends_included():
    t = np.arange(0.0, 0.2, 1e-3)
    alpha = np.array([3.0, -1.5, 0.5])
    w = np.array([0.1, 0.2, -0.3]) + np.outer(t, alpha)
    np.testing.assert_allclose(angular_acceleration(t, w, 0.012), np.tile(alpha, (t.size, 1)), atol=1e-9)
    uneven = np.sort(np.random.default_rng(1).uniform(0.0, 0.2, 150))
    np.testing.assert_allclose(angular_acceleration(uneven, np.array([0.1, 0.2, -0.3]) + np.outer(uneven, alpha),
                                                    0.012), np.tile(alpha, (150, 1)), atol=1e-8)


def test_its_noise_is_far_below_a_central_difference():
    """1 kHz, 3e-4 rad/s/sqrt(Hz) of white noise: the central difference's noise is ~6.7 rad/s^2; the
    slope over +-12 ms has under a tenth of it (and is unbiased on the smooth part)."""
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 2.0, 1e-3)
    truth = np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), t], axis=1)  # slope (2 pi cos, -2 pi sin, 1)
    slope = np.stack([2 * np.pi * np.cos(2 * np.pi * t), -2 * np.pi * np.sin(2 * np.pi * t), np.ones_like(t)], axis=1)
    w = truth + rng.normal(0, 3e-4 * np.sqrt(1000.0), truth.shape)
    fit = angular_acceleration(t, w, 0.012)[50:-50]
    central = np.gradient(w, t, axis=0)[50:-50]
    err_fit, err_central = (fit - slope[50:-50]).std(), (central - slope[50:-50]).std()
    assert err_central > 5.0, err_central
    assert err_fit < 0.1 * err_central, (err_fit, err_central)
    assert abs((fit - slope[50:-50]).mean()) < 0.05


def test_the_force_at_the_origin_of_a_spinning_body():
    """A body turning about z with w = a t (body axes), its origin at rest: an IMU at r reads the
    tangential and centrifugal accelerations of its point (body axes), and nothing is left at the
    origin."""
    a = 4.0
    t = np.arange(0.0, 0.5, 1e-3)
    w = np.outer(a * t, [0.0, 0.0, 1.0])
    r = np.array([0.03, -0.02, 0.06])
    dw = np.tile([0.0, 0.0, a], (t.size, 1))
    f_imu = np.cross(dw, r) + np.cross(w, np.cross(w, r))
    np.testing.assert_allclose(force_at_origin(f_imu, w, angular_acceleration(t, w, 0.012), r), 0.0, atol=1e-9)
