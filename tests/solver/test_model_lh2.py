"""LH2 model: libsurvive's test vectors (reproject.c Extents_gen2, check_generated reproject_gen2_vals)."""

import numpy as np
import pytest

from conftest import real_calibrations
from solver import model_kernels, model_lh2
from solver.calibration_model import LighthouseCalibration

ZERO = LighthouseCalibration.zero()


def test_zero_calibration_vectors():
    a = model_lh2.angles_xy([[0, 0, -1], [0, 1, -1]], ZERO)
    np.testing.assert_allclose(a[0], [0, 0], atol=1e-15)
    np.testing.assert_allclose(a[1], [-0.615480, 0.615480], atol=1e-6)
    # exact value: asin(tan(30 deg))
    np.testing.assert_allclose(a[1], [-np.arcsin(np.tan(np.pi / 6)), np.arcsin(np.tan(np.pi / 6))], atol=1e-15)


def test_zero_calibration_closed_form():
    rng = np.random.default_rng(2)
    P = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), -rng.uniform(1, 3, 50)])
    a = model_lh2.angles_xy(P, ZERO)
    az = -np.arctan2(P[:, 0], -P[:, 2])
    el = np.arcsin(np.tan(np.pi / 6) * P[:, 1] / np.hypot(P[:, 0], P[:, 2]))
    np.testing.assert_allclose(a[:, 0], az - el, atol=1e-13)
    np.testing.assert_allclose(a[:, 1], az + el, atol=1e-13)


def test_check_generated_vector_is_plane0_rotor_angle():
    # check_generated.c reproject_gen2_vals: fcal[0] set, survive_reproject_axis_x_gen2 (plane 0),
    # then + 2*pi/3: the rotor angle A = 2*pi*dt/period at which plane 0 crosses the point.
    cal = LighthouseCalibration(
        phase=[0, 0], tilt=[-0.047119140625, 0], curve=[0.15478515625, 0], gibphase=[2.369140625, 0],
        gibmag=[-0.00440216064453125, 0], ogeephase=[0.4765625, 0], ogeemag=[-0.1766357421875, 0])
    p = [0.37831748940152643, -0.29826620924843278, -3.0530035758130878]
    plane_angle = model_lh2.angles(p, cal, 0)[0]
    rotor = model_lh2.rotor_angle_from_plane_angle(plane_angle, 0)
    assert rotor == pytest.approx(2.024090911337, abs=1e-9)
    assert model_lh2.plane_angle_from_rotor_angle(rotor, 0) == pytest.approx(plane_angle, abs=1e-15)
    # the same calibration on axis 1 gives a different value: the vector is specific to plane 0
    cal_b = LighthouseCalibration(**{k: v[::-1] for k, v in cal.to_dict().items()})
    other = model_lh2.rotor_angle_from_plane_angle(model_lh2.angles(p, cal_b, 1)[0], 1)
    assert abs(other - 2.024090911337) > 0.5


def test_rotor_angle_of_straight_ahead_is_120_and_240_deg():
    a = model_lh2.angles_xy([0, 0, -1], ZERO)[0]
    np.testing.assert_allclose(model_lh2.rotor_angle_from_plane_angle(a, [0, 1]), np.radians([120, 240]))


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
    rng = np.random.default_rng(20 + cal_index)
    cals = real_calibrations(2) + [LighthouseCalibration(**{
        k: rng.uniform(-0.25, 0.25, 2) for k in ("phase", "tilt", "curve", "gibphase", "gibmag",
                                                   "ogeephase", "ogeemag")})]
    cal = cals[cal_index]
    P = np.column_stack([rng.uniform(-2, 2, 40), rng.uniform(-1.5, 1.5, 40), -rng.uniform(1.0, 4, 40)])
    ang, J = model_lh2.angles_and_jacobian(P, cal, axis)
    np.testing.assert_allclose(ang, model_lh2.angles(P, cal, axis), atol=0)
    J_fd = _fd_jacobian(lambda Q: model_lh2.angles(Q, cal, axis), P)
    np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-8)


def test_calibration_changes_angles_by_plausible_amounts():
    # real factory terms move angles by milliradians, not radians
    cal = real_calibrations(2)[0]
    rng = np.random.default_rng(4)
    P = np.column_stack([rng.uniform(-1, 1, 30), rng.uniform(-1, 1, 30), -rng.uniform(1, 3, 30)])
    d = model_lh2.angles_xy(P, cal) - model_lh2.angles_xy(P, ZERO)
    assert 1e-4 < np.max(np.abs(d)) < 0.1


def _random_calibration(rng, scale=0.05):
    return LighthouseCalibration(phase=rng.uniform(-scale, scale, 2), tilt=rng.uniform(-scale, scale, 2),
                                 curve=rng.uniform(-scale, scale, 2), gibphase=rng.uniform(-np.pi, np.pi, 2),
                                 gibmag=rng.uniform(-scale, scale, 2), ogeephase=rng.uniform(-np.pi, np.pi, 2),
                                 ogeemag=rng.uniform(-scale, scale, 2))


def test_scalar_kernel_equals_batch_api():
    # the compiled per-hit kernel (for numba callers) and the vectorised API are one implementation
    rng = np.random.default_rng(40)
    for cal in real_calibrations(2) + [_random_calibration(rng)]:
        P = np.column_stack([rng.uniform(-3, 3, 60), rng.uniform(-3, 3, 60), rng.uniform(-4, 0.5, 60)])
        P[:3] = [[0, 0, 0], [0, 1, 0], [1e-9, 2, -1e-9]]  # rho = 0 / r = 0 guards and clamped asin
        ax = rng.integers(0, 2, len(P))
        ang, J = model_lh2.angles_and_jacobian(P, cal, ax)
        C = cal.stacked()
        for i, (p, k) in enumerate(zip(P, ax)):
            out = model_kernels.lh2_angle_grad(p[0], p[1], p[2], int(k), C)
            assert out == model_kernels.angle_grad(p[0], p[1], p[2], int(k), C, 2)
            assert out[0] == ang[i] and out[1:] == tuple(J[i]), i
        assert np.all(np.isfinite(ang)) and np.all(np.isfinite(J))


def test_scalar_kernel_jacobian_matches_central_differences():
    rng = np.random.default_rng(41)
    h = 1e-6
    for cal in real_calibrations(2) + [_random_calibration(rng) for _ in range(3)]:
        C = cal.stacked()
        P = np.column_stack([rng.uniform(-2, 2, 30), rng.uniform(-1.5, 1.5, 30), -rng.uniform(1.0, 4, 30)])
        for p in P:
            for k in (0, 1):
                _, *grad = model_kernels.lh2_angle_grad(p[0], p[1], p[2], k, C)
                fd = []
                for j in range(3):
                    d = np.zeros(3)
                    d[j] = h
                    fd.append((model_kernels.lh2_angle_grad(*(p + d), k, C)[0]
                               - model_kernels.lh2_angle_grad(*(p - d), k, C)[0]) / (2 * h))
                np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8)
