"""``solver.rest_test.rest_excursion``: the IMU's at-rest test, against its stated conditions (``inf``:
not at rest; else the velocity excursion the accelerometer implies, m/s)."""

from __future__ import annotations

import numpy as np
import pytest

from solver.rest_test import rest_excursion
from solver.se3 import so3_exp_batch
from solver.units import GRAVITY_M_S2

GYRO_RAD_S = 0.02
ACCEL_M_S2 = 0.15


def _still(n=100, seed=0, R=np.eye(3)):
    """Samples of a device at rest with attitude R (world z up): f = R^T (0, 0, g) plus noise."""
    rng = np.random.default_rng(seed)
    f = np.tile(R.T @ np.array([0.0, 0.0, GRAVITY_M_S2]), (n, 1)) + rng.normal(0, 0.02, (n, 3))
    w = rng.normal(0, 0.002, (n, 3))
    return f, w


def _test(f, w, R=np.eye(3), bg=np.zeros(3), ba=np.zeros(3)):
    """At rest by the conditions other than the velocity's (dt 0: the excursion is 0 when they pass)."""
    e = rest_excursion(np.ascontiguousarray(f), np.ascontiguousarray(w), bg, ba, R, GYRO_RAD_S, ACCEL_M_S2, 0.0)
    return bool(np.isfinite(e))


def test_a_device_at_rest_is_at_rest_in_any_attitude():
    for seed in range(5):
        R = so3_exp_batch(np.random.default_rng(seed).normal(0, 1.0, (1, 3)))[0]
        f, w = _still(seed=seed, R=R)
        assert _test(f, w, R)


def test_turning_slowly_is_not_at_rest():
    f, w = _still()
    assert not _test(f, w + np.array([0.0, 0.0, 1.5 * GYRO_RAD_S]))  # the mean rate
    w2 = w.copy()
    w2[50] = [0.0, 3.5 * GYRO_RAD_S, 0.0]  # one sample beyond 3x
    assert not _test(f, w2)


def test_a_gyro_bias_is_taken_off():
    f, w = _still()
    bias = np.array([0.05, -0.03, 0.04])
    assert not _test(f, w + bias)
    assert _test(f, w + bias, bg=bias)


def test_vibration_and_acceleration_are_not_rest():
    f, w = _still()
    shaken = f + np.outer(np.sin(np.arange(len(f))), [0.0, 0.3, 0.0])  # std ~0.21 m/s^2 on y
    assert not _test(shaken, w)
    pushed = f + np.array([0.4, 0.0, 0.0])  # steady but not gravity alone
    assert not _test(pushed, w)


def test_a_wrong_attitude_is_not_rest():
    f, w = _still()
    R_wrong = so3_exp_batch(np.array([[0.1, 0.0, 0.0]]))[0]  # 5.7 deg off: ~1 m/s^2 of "acceleration"
    assert not _test(f, w, R_wrong)


@pytest.mark.parametrize("n", [1, 3])
def test_few_samples_are_judged_too(n):
    f, w = _still(n=n)
    assert _test(f, w)


RATE_HZ = 250.0
DENSITY = 1.5e-3  # m/s^2/sqrt(Hz): a consumer MEMS accelerometer's white noise


def _window(seed: int, n: int = 25):
    """``n`` samples (0.1 s at 250 Hz) of a device at rest with that white noise, level."""
    rng = np.random.default_rng(seed)
    f = np.tile([0.0, 0.0, GRAVITY_M_S2], (n, 1)) + rng.normal(0, DENSITY * np.sqrt(RATE_HZ), (n, 3))
    return f, rng.normal(0, 0.002, (n, 3))


def _excursion(f, w) -> float:
    return float(rest_excursion(np.ascontiguousarray(f), np.ascontiguousarray(w), np.zeros(3), np.zeros(3),
                                np.eye(3), GYRO_RAD_S, ACCEL_M_S2, 1.0 / RATE_HZ))


DV = 2.5 * DENSITY * np.sqrt(0.1)  # the fusion's bound: 2.5 sigma of the noise integrated over the window


def test_white_noise_alone_stays_within_the_velocity_bound():
    """At rest, the velocity the noise implies over 0.1 s stays within 2.5 sigma of its integral:
    at least 95 of 100 noise draws are judged at rest."""
    assert sum(_excursion(*_window(seed)) <= DV for seed in range(100)) >= 95


def test_a_slow_oscillation_is_not_rest():
    """A robot settling after a stop: 4 mm/s at 6 Hz is 0.15 m/s^2 of amplitude, under the standard
    deviation's bound; the velocity it implies is not."""
    f, w = _window(0)
    t = np.arange(len(f)) / RATE_HZ
    f[:, 1] += 2 * np.pi * 6.0 * 0.004 * np.cos(2 * np.pi * 6.0 * t)
    e = _excursion(f, w)
    assert np.isfinite(e)  # the other conditions pass it
    assert e > DV, (e, DV)


def test_the_start_of_a_smooth_move_is_not_rest():
    """A minimum-jerk start (acceleration rising at 36 m/s^3) 12 ms before the window's end: 2.6 mm/s
    already, 0.43 m/s^2 at the end; the velocity bound sees it, the mean and standard deviation do not."""
    f, w = _window(1)
    t = np.arange(len(f)) / RATE_HZ
    t_start = t[-1] - 0.012
    f[:, 0] += np.where(t > t_start, 36.0 * (t - t_start), 0.0)
    e = _excursion(f, w)
    assert np.isfinite(e)
    assert e > DV, (e, DV)
