import numpy as np
import pytest

from conftest import real_calibrations
from solver import rays
from solver.calibration_model import LighthouseCalibration
from solver.reprojection import station_angles


def _points(rng, n=40):
    return np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-1.2, 1.2, n), -rng.uniform(1.0, 4.0, n)])


def _pairs(P, cal, gen):
    n = len(P)
    a = station_angles(np.concatenate([P, P]), cal, gen, np.repeat([0, 1], n))
    return np.column_stack([a[:n], a[n:]])


@pytest.mark.parametrize("generation", [1, 2])
@pytest.mark.parametrize("cal_index", [None, 0, 1])
def test_calibrated_rays_invert_the_model(generation, cal_index):
    rng = np.random.default_rng(7)
    cal = LighthouseCalibration.zero() if cal_index is None else real_calibrations(generation)[cal_index]
    P = _points(rng)
    d, ok = rays.rays_from_angle_pairs(_pairs(P, cal, generation), cal, generation)
    assert ok.all()
    u = P / np.linalg.norm(P, axis=1, keepdims=True)
    ang = np.linalg.norm(np.cross(d, u), axis=1)  # sin of the angle between ray and point
    assert ang.max() < 1e-9


@pytest.mark.parametrize("generation", [1, 2])
def test_ideal_rays_are_exact_for_zero_calibration(generation):
    rng = np.random.default_rng(8)
    P = _points(rng)
    d = rays.ideal_rays(_pairs(P, LighthouseCalibration.zero(), generation), generation)
    u = P / np.linalg.norm(P, axis=1, keepdims=True)
    np.testing.assert_allclose(d, u, atol=1e-12)


@pytest.mark.parametrize("generation", [1, 2])
def test_sweep_plane_contains_point_for_phase_and_tilt(generation):
    rng = np.random.default_rng(9)
    cal = LighthouseCalibration(phase=[0.03, -0.02], tilt=[-0.04, 0.05])  # plane-preserving terms only
    P = _points(rng)
    for axis in (0, 1):
        a = station_angles(P, cal, generation, axis)
        n = rays.sweep_plane_normals(a, axis, generation, cal)
        dist = np.einsum("ij,ij->i", n, P)
        assert np.max(np.abs(dist)) < 1e-12
        # and the plane of a wrong angle misses the point
        n_bad = rays.sweep_plane_normals(a + 1e-3, axis, generation, cal)
        assert np.min(np.abs(np.einsum("ij,ij->i", n_bad, P))) > 1e-4


def test_non_finite_pairs_are_flagged_not_raised():
    cal = real_calibrations(2)[0]
    d, ok = rays.rays_from_angle_pairs([[np.nan, 0.1], [0.1, -0.1]], cal, 2)
    assert list(ok) == [False, True]
    assert np.all(np.isnan(d[0])) and np.all(np.isfinite(d[1]))


def test_image_points_opencv_convention():
    # station looks along -Z; camera x right = station +X, camera y down = station -Y
    pts = rays.image_points_from_rays([[0, 0, -1], [1, 1, -1], [-0.5, 0.25, -2]])
    np.testing.assert_allclose(pts, [[0, 0], [1, -1], [-0.25, -0.125]], atol=1e-15)
