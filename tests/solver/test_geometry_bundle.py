"""solver.geometry_bundle: the bundle adjustment's normal equations, assembled block by block, equal
J^T J and J^T r of its residuals' numeric Jacobian."""

import numpy as np
import pytest

from scenes import SIGMA, two_station_scene
from solver.geometry_bundle import _BA
from solver.measurements import StationModel
from solver.se3 import Transform
from solver.synthetic import accelerometer_reading, simulate_measurements


def _problem(generation: int, gauge: bool, gravity: bool, free: list[int], bias_g=None, bias_sigma=None,
             samples: int = 4):
    """Four device samples before two stations; the free stations and every device pose start
    about 1 mrad / 1 mm off the truth, the others at it."""
    P, N, st, T0, rng = two_station_scene(generation, 31)
    meas_rows, ups, T_dev, g_sigma = [], {}, {}, {}
    for i in range(samples):
        T = Transform.exp([0, 0, 0, *rng.uniform(-0.2, 0.2, 3)]) @ T0 @ Transform.exp([*rng.normal(0, 0.25, 3), 0, 0, 0])
        meas_rows.append((i, simulate_measurements(P, N, T, st, SIGMA, rng)))
        ups[i] = accelerometer_reading(T, 5e-4, rng) + (0.0 if bias_g is None else np.asarray(bias_g))
        ups[i] = ups[i] / np.linalg.norm(ups[i])
        T_dev[i] = Transform.exp(rng.normal(0, 1e-3, 6)) @ T  # a little off, as an initial guess is
        g_sigma[i] = 1e-3
    stations = {k: StationModel(s.generation, s.calibration,
                                (Transform.exp(rng.normal(0, 1e-3, 6)) if k in free else Transform.identity())
                                @ s.T_world_station) for k, s in st.items()}
    # a large Huber k: no row sits at the kink, where a numeric derivative would be one-sided
    ba = _BA(P, stations, free, list(range(samples)), meas_rows, ups, T_dev, SIGMA, g_sigma, 1e9, gauge, gravity,
               bias_sigma)
    return ba


@pytest.mark.parametrize("generation", [1, 2])
@pytest.mark.parametrize("gauge,gravity,free,bias", [(True, True, [0, 1], None), (True, False, [1], None),
                                                     (False, True, [0], None), (True, True, [0, 1], 0.03)])
def test_normal_equations_equal_those_of_the_numeric_jacobian(generation, gauge, gravity, free, bias):
    """(With ``bias``: the accelerometer bias modelled, 3 more parameters, at a nonzero value.)"""
    ba = _problem(generation, gauge, gravity, free, [0.02, -0.01, 0.015] if bias else None, bias)
    x = np.random.default_rng(5).normal(0, 2e-4, ba.n_params)
    r, H, g = ba._evaluate(x, True)
    np.testing.assert_array_equal(r, ba.residuals(x))
    h = 1e-7
    J = np.empty((r.size, ba.n_params))
    for j in range(ba.n_params):
        d = np.zeros(ba.n_params)
        d[j] = h
        J[:, j] = (ba.residuals(x + d) - ba.residuals(x - d)) / (2 * h)
    H_num, g_num = J.T @ J, J.T @ r
    scale = np.sqrt(np.outer(np.diag(H_num), np.diag(H_num)))  # the gauge priors make H span ~1e14
    assert np.max(np.abs(H - H_num) / scale) < 1e-5
    np.testing.assert_allclose(H, H.T, rtol=0, atol=0)
    assert np.max(np.abs(g - g_num) / np.sqrt(np.diag(H_num) * (r @ r))) < 1e-5


def test_solve_fits_the_noise_and_its_covariance_covers_the_error():
    """Station 0 known, station 1 and the device poses started ~1 mrad / 1 mm off: the solve converges,
    fits the angles to their noise, and station 1's position error is within 4 sigma of the
    covariance that the normal equations give (4 samples of a tracker leave it a few mm free)."""
    ba = _problem(2, False, True, [1])
    truth = two_station_scene(2, 31)[2][1].T_world_station
    x, converged, _, cost = ba.solve()
    assert converged
    assert 2 * cost / ba.n_angle_rows < 1.5  # chi-square per angle row: at the noise
    o = ba.station_offset[1]
    C = np.linalg.inv(ba.normal_matrix(x))[o + 3:o + 6, o + 3:o + 6]  # tau: world position (m)
    err = ba.station_pose(1, x).t - truth.t
    assert np.linalg.norm(err) < 4 * np.sqrt(np.trace(C)), (err, np.sqrt(np.trace(C)))
    assert float(err @ np.linalg.solve(C, err)) < 16.0  # Mahalanobis, 3 dof


@pytest.mark.parametrize("modelled", [True, False])
def test_a_biased_accelerometer_is_found_from_stops_in_different_attitudes(modelled):
    """Six stops in different attitudes, station 0 known (it holds the world, and so the world's
    up), the accelerometer biased by ~0.03 g: modelled, the bias is found to a few mg and the
    accelerometer directions fit to their noise (1 mrad); unmodelled, the attitudes cannot take up
    the bias (the light holds them) and the directions miss by several mrad."""
    b = np.array([0.02, -0.015, 0.015])
    ba = _problem(2, False, True, [1], b, 0.03 if modelled else None, samples=6)
    x, converged, _, _ = ba.solve()
    assert converged
    ups = [ba.device_pose(i, x).R.T @ np.array([0.0, 0.0, 1.0]) for i in range(6)]
    if modelled:
        np.testing.assert_allclose(ba.accel_bias(x), b, atol=3e-3)
        pred = [(u + ba.accel_bias(x)) / np.linalg.norm(u + ba.accel_bias(x)) for u in ups]
        miss = max(np.linalg.norm(p - m) for p, m in zip(pred, ba.ups))
        assert miss < 2e-3, miss
    else:
        assert ba.accel_bias(x) is None
        miss = max(np.linalg.norm(u - m) for u, m in zip(ups, ba.ups))
        assert miss > 5e-3, miss


def test_with_the_gauge_a_biased_accelerometer_and_the_world_tilt_are_solved_in_a_few_steps():
    """No station known (the gauge: sample 0 holds the world, gravity its tilt), the accelerometer
    biased by ~0.03 g: the bias and the world's tilt trade against each other, and the solve must
    still converge in a few iterations to the bias (within its covariance's 99.9 % ellipsoid, and
    6 mg) with every accelerometer direction at its noise.  (With the tilt carried by every pose's chart and a stiff heading prior on sample 0,
    each step along the tilt overshot: the solve crawled.)"""
    b = np.array([0.02, -0.015, 0.015])
    ba = _problem(2, True, True, [0, 1], b, 0.05, samples=8)
    x, converged, iterations, _ = ba.solve()
    assert converged and iterations <= 12, iterations
    o = ba.bias_offset
    C = np.linalg.inv(ba.normal_matrix(x))[o:o + 3, o:o + 3]
    err = ba.accel_bias(x) - b
    assert np.linalg.norm(err) < 6e-3 and float(err @ np.linalg.solve(C, err)) < 16.0, (err, np.sqrt(np.diag(C)))
    ups = [ba.device_pose(i, x).R.T @ np.array([0.0, 0.0, 1.0]) for i in range(8)]
    pred = [(u + ba.accel_bias(x)) / np.linalg.norm(u + ba.accel_bias(x)) for u in ups]
    assert max(np.linalg.norm(p - m) for p, m in zip(pred, ba.ups)) < 2e-3
    # the heading convention holds exactly: sample 0's heading axis lies in the world's x-z plane
    h = ba.device_pose(0, x).R @ ba.heading_axis
    assert abs(h[1]) < 1e-9 and h[0] > 0


@pytest.mark.parametrize("gauge,gravity,free,bias", [(True, True, [0, 1], 0.03), (False, True, [1], None),
                                                     (True, False, [1], None)])
def test_many_samples_are_eliminated_first_and_solve_as_the_dense_equations_do(gauge, gravity, free, bias,
                                                                             monkeypatch):
    """From SCHUR_SAMPLES samples on (a device that never stops: one sample per window) the damped
    normal equations are solved through the Schur complement on the stations, tilt and bias: the
    same step as the dense solve, the same refusal when the matrix is not positive definite, and
    the same solution."""
    n = _BA.SCHUR_SAMPLES

    def problem():
        return _problem(2, gauge, gravity, free, [0.02, -0.01, 0.015] if bias else None, bias, samples=n)

    ba = problem()
    x = np.random.default_rng(2).normal(0, 2e-4, ba.n_params)
    _, H, g = ba._evaluate(x, True)
    s_ = 1.0 / np.sqrt(np.maximum(np.diag(H), 1e-12))
    A = H * s_[:, None] * s_[None, :] + 1e-4 * np.eye(ba.n_params)
    dense = np.linalg.solve(A, s_ * g)
    np.testing.assert_allclose(ba._solve_pd(A, s_ * g), dense, rtol=1e-8, atol=1e-10 * np.abs(dense).max())
    with pytest.raises(np.linalg.LinAlgError):
        ba._solve_pd(A - 2.0 * np.eye(ba.n_params), s_ * g)  # (indefinite)
    x, converged, _, cost = ba.solve()
    monkeypatch.setattr(_BA, "SCHUR_SAMPLES", 10**9)  # the dense solve throughout
    x_dense, converged_dense, _, cost_dense = problem().solve()
    assert converged and converged_dense
    np.testing.assert_allclose(x, x_dense, rtol=0, atol=1e-9)  # (rad, m)
    assert abs(cost - cost_dense) <= 1e-9 * cost_dense
    monkeypatch.setattr(_BA, "SCHUR_SAMPLES", n)
    C = ba.covariance(x)
    full = np.linalg.inv(ba.normal_matrix(x))
    glob = np.r_[0:6 * len(ba.free), 6 * (len(ba.free) + n):ba.n_params]
    np.testing.assert_allclose(C[np.ix_(glob, glob)], full[np.ix_(glob, glob)], rtol=1e-6,
                               atol=1e-9 * np.abs(full[np.ix_(glob, glob)]).max())
    assert np.all(np.isnan(C[6 * len(ba.free):6 * (len(ba.free) + n)]))  # the samples' rows are left out
