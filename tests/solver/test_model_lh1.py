"""LH1 model: libsurvive's test vectors (src/test_cases/reproject.c) and analytic Jacobians."""

import numpy as np
import pytest

from conftest import real_calibrations
from solver import model_kernels, model_lh1
from solver.calibration_model import LighthouseCalibration

ZERO = LighthouseCalibration.zero()


def test_zero_calibration_conventions():
    a = model_lh1.angles_xy([[1, 0, -1], [-1, 0, -1], [0, 1, -1], [0, -1, -1], [0, 0, -1]], ZERO)
    np.testing.assert_allclose(a, [[-np.pi / 4, 0], [np.pi / 4, 0], [0, np.pi / 4], [0, -np.pi / 4], [0, 0]],
                               atol=1e-15)


def test_zero_calibration_closed_form():
    rng = np.random.default_rng(1)
    P = rng.uniform(-1, 1, (50, 3))
    P[:, 2] = -rng.uniform(0.5, 3, 50)
    a = model_lh1.angles_xy(P, ZERO)
    np.testing.assert_allclose(a[:, 0], -np.arctan2(P[:, 0], -P[:, 2]), atol=1e-15)
    np.testing.assert_allclose(a[:, 1], np.arctan2(P[:, 1], -P[:, 2]), atol=1e-15)


def test_extents_from_libsurvive():
    big, eps = 1e11, -1e-13
    pts = [[big, 0, eps], [-big, 0, eps], [0, big, eps], [0, -big, eps]]
    expected = [[-np.pi / 2, 0], [np.pi / 2, 0], [0, np.pi / 2], [0, -np.pi / 2]]
    np.testing.assert_allclose(model_lh1.angles_xy(pts, ZERO), expected, atol=1e-12)


def test_reproject_test_case_vector():
    # ReprojectTestCase: OOTX half-float tilt values enter as tan(tilt)
    cal = LighthouseCalibration(
        phase=[0.0228424072265625, 0.0290985107421875],
        tilt=np.tan([-0.00945281982421875, -0.00785064697265625]),
        curve=[0.0023136138916015625, 0.0020542144775390625],
        gibphase=[1.810546875, -1.1767578125], gibmag=[0.0206146240234375, -0.01227569580078125])
    a = model_lh1.angles_xy([0.6626900065515442, -1.4600844631038516, -2.2421641136382124], cal)[0]
    assert a[0] == pytest.approx(1.2759991100686086 - np.pi / 2, abs=1e-14)
    assert a[1] == pytest.approx(0.97860273679241472 - np.pi / 2, abs=1e-14)
    assert a[0] == pytest.approx(-0.2947972, abs=1e-7)
    assert a[1] == pytest.approx(-0.5921936, abs=1e-7)


def _fd_jacobian(f, P, h=1e-6):
    J = np.empty(P.shape)
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        J[:, k] = (f(P + d) - f(P - d)) / (2 * h)
    return J


@pytest.mark.parametrize("cal_index", [0, 1, 2])
@pytest.mark.parametrize("axis", [0, 1])
def test_point_jacobian_matches_finite_differences(cal_index, axis):
    rng = np.random.default_rng(10 + cal_index)
    cals = real_calibrations(1) + [LighthouseCalibration(  # exaggerated terms, check_generated style
        phase=rng.uniform(-0.25, 0.25, 2), tilt=rng.uniform(-0.25, 0.25, 2), curve=rng.uniform(-0.25, 0.25, 2),
        gibphase=rng.uniform(-0.25, 0.25, 2), gibmag=rng.uniform(-0.25, 0.25, 2))]
    cal = cals[cal_index]
    P = np.column_stack([rng.uniform(-2, 2, 40), rng.uniform(-2, 2, 40), -rng.uniform(0.5, 4, 40)])
    ang, J = model_lh1.angles_and_jacobian(P, cal, axis)
    np.testing.assert_allclose(ang, model_lh1.angles(P, cal, axis), atol=0)
    J_fd = _fd_jacobian(lambda Q: model_lh1.angles(Q, cal, axis), P)
    np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-8)


def test_mixed_axes_vectorised_equals_per_axis():
    cal = real_calibrations(1)[0]
    rng = np.random.default_rng(3)
    P = np.column_stack([rng.uniform(-1, 1, 20), rng.uniform(-1, 1, 20), -rng.uniform(1, 3, 20)])
    ax = rng.integers(0, 2, 20)
    mixed = model_lh1.angles(P, cal, ax)
    sep = np.where(ax == 0, model_lh1.angles(P, cal, 0), model_lh1.angles(P, cal, 1))
    np.testing.assert_array_equal(mixed, sep)


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        model_lh1.angles(np.zeros((3, 2)), ZERO, 0)
    with pytest.raises(ValueError):
        model_lh1.angles(np.zeros((3, 3)), ZERO, 2)


def _random_calibration(rng, scale=0.05):
    return LighthouseCalibration(phase=rng.uniform(-scale, scale, 2), tilt=rng.uniform(-scale, scale, 2),
                                 curve=rng.uniform(-scale, scale, 2), gibphase=rng.uniform(-np.pi, np.pi, 2),
                                 gibmag=rng.uniform(-scale, scale, 2))


def test_scalar_kernel_equals_batch_api():
    # the compiled per-hit kernel (for numba callers) and the vectorised API are one implementation
    rng = np.random.default_rng(30)
    for cal in real_calibrations(1) + [_random_calibration(rng)]:
        P = np.column_stack([rng.uniform(-3, 3, 60), rng.uniform(-3, 3, 60), rng.uniform(-4, 0.5, 60)])
        P[:3] = [[0, 0, 0], [0, 1, 0], [1e-9, 2, -1e-9]]  # rho = 0 guards and a clamped asin
        ax = rng.integers(0, 2, len(P))
        ang, J = model_lh1.angles_and_jacobian(P, cal, ax)
        C = cal.stacked()
        for i, (p, k) in enumerate(zip(P, ax)):
            out = model_kernels.lh1_angle_grad(p[0], p[1], p[2], int(k), C)
            assert out == model_kernels.angle_grad(p[0], p[1], p[2], int(k), C, 1)
            assert out[0] == ang[i] and out[1:] == tuple(J[i]), i
        assert np.all(np.isfinite(ang)) and np.all(np.isfinite(J))


def test_scalar_kernel_jacobian_matches_central_differences():
    rng = np.random.default_rng(31)
    h = 1e-6
    for cal in real_calibrations(1) + [_random_calibration(rng) for _ in range(3)]:
        C = cal.stacked()
        P = np.column_stack([rng.uniform(-2, 2, 30), rng.uniform(-2, 2, 30), -rng.uniform(0.5, 4, 30)])
        for p in P:
            for k in (0, 1):
                _, *grad = model_kernels.lh1_angle_grad(p[0], p[1], p[2], k, C)
                fd = []
                for j in range(3):
                    d = np.zeros(3)
                    d[j] = h
                    fd.append((model_kernels.lh1_angle_grad(*(p + d), k, C)[0]
                               - model_kernels.lh1_angle_grad(*(p - d), k, C)[0]) / (2 * h))
                np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8)
