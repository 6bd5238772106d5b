"""solver.imu_integrals: interval means and the relative motion of the body between two times.

* analytic signals (constant, linear in time): ``mean`` exact; ``relative_motion`` equal to closed
  forms (constant rate: ``dR = Exp(w dt)``; constant force, zero rate: ``dp = f dt^2 / 2``), forwards
  and backwards (``t < t_ref``), inside and outside the sampled stretch;
* against the simulator's exact trajectories (``survive_py.simulate``): a body point predicted as
  ``R_ref (dp + dR s) + p_ref + v_ref dt + g dt^2 / 2`` is where the trajectory puts it.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.imu_integrals import TICKS_PER_SECOND, ImuIntegrals, half_step_forces
from solver.se3 import Transform, so3_exp, so3_exp_batch, so3_log_batch
from survive_py.simulate.imu_model import STANDARD_GRAVITY, true_imu
from survive_py.simulate.trajectory import RandomSmooth, Trajectory, Waypoints

G_WORLD = np.array([0.0, 0.0, -STANDARD_GRAVITY])
TC0 = 987_654_321  # an arbitrary first timecode (ticks)
RATE_HZ = 1000
STEP = TICKS_PER_SECOND // RATE_HZ


def _ticks(n: int, step: int = STEP) -> np.ndarray:
    return TC0 + step * np.arange(n, dtype=np.int64)


def _sec(tc) -> np.ndarray:
    return (np.asarray(tc, np.int64) - TC0) / TICKS_PER_SECOND


# --------------------------------------------------------------------------------------------------
# analytic signals


def test_needs_a_sample() -> None:
    with pytest.raises(ValueError):
        ImuIntegrals(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))


def test_mean_of_constant_signals_is_exact_everywhere() -> None:
    w, f = np.array([0.3, -1.2, 2.0]), np.array([0.1, 9.7, -0.4])
    n = 50
    I = ImuIntegrals(_ticks(n), np.tile(w, (n, 1)), np.tile(f, (n, 1)))
    rng = np.random.default_rng(1)
    # intervals inside, straddling the ends and entirely outside the sampled stretch
    a = TC0 + rng.integers(-20 * STEP, 60 * STEP, 40)
    b = a + rng.integers(1, 30 * STEP, 40)
    mw, mf = I.mean(a, b)
    assert mw.shape == (40, 3) and mf.shape == (40, 3)
    np.testing.assert_allclose(mw, np.tile(w, (40, 1)), rtol=1e-9)
    np.testing.assert_allclose(mf, np.tile(f, (40, 1)), rtol=1e-9)


def test_mean_of_linear_signals_is_exact_inside() -> None:
    """Trapezoid integration is exact for a linear signal: the mean is the value at the midpoint."""
    n = 40
    tc = _ticks(n, step=STEP * 3)  # 3 ms samples
    t = _sec(tc)
    w0, w1 = np.array([0.2, -0.5, 1.0]), np.array([3.0, 1.5, -2.0])
    f0, f1 = np.array([9.8, 0.3, -1.0]), np.array([-20.0, 4.0, 7.0])
    I = ImuIntegrals(tc, w0 + np.outer(t, w1), f0 + np.outer(t, f1))
    rng = np.random.default_rng(2)
    a = tc[0] + rng.integers(0, (tc[-1] - tc[0]) // 2, 30)
    b = a + rng.integers(1, (tc[-1] - tc[0]) // 2, 30)
    mid = 0.5 * (_sec(a) + _sec(b))
    mw, mf = I.mean(a, b)
    np.testing.assert_allclose(mw, w0 + np.outer(mid, w1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(mf, f0 + np.outer(mid, f1), rtol=0, atol=1e-11)


def test_mean_holds_the_last_sample_after_the_end() -> None:
    """Outside the samples the signal is taken as constant (the documented extrapolation)."""
    n = 11
    tc = _ticks(n)
    t = _sec(tc)
    w1 = np.array([1.0, 2.0, -3.0])
    I = ImuIntegrals(tc, np.outer(t, w1), np.zeros((n, 3)))
    a, b = tc[5], tc[-1] + 5 * STEP  # [5 ms, 15 ms], samples up to 10 ms
    ta, tl, tb = t[5], t[-1], _sec(b)
    expect = (0.5 * (tl ** 2 - ta ** 2) * w1 + tl * w1 * (tb - tl)) / (tb - ta)
    np.testing.assert_allclose(I.mean([a], [b])[0][0], expect, rtol=1e-12)


@pytest.mark.parametrize("direction", [+1, -1])
def test_constant_rate_gives_exp_of_w_dt(direction: int) -> None:
    w = np.array([0.7, -1.9, 2.6])  # rad/s, 3.3 rad/s total
    f = np.array([0.2, 0.1, 9.8])
    n = 101
    tc = _ticks(n)
    I = ImuIntegrals(tc, np.tile(w, (n, 1)), np.tile(f, (n, 1)))
    t_ref = tc[50] + 12_345  # between samples
    q = t_ref + direction * np.array([0, 1, 4_800, 48_000, 123_456, 480_000, 2_000_000], np.int64)
    q = np.concatenate([q, [tc[0] - 100_000, tc[-1] + 200_000]])  # outside the stretch too
    dt, dR, dp = I.relative_motion(int(t_ref), q)
    np.testing.assert_allclose(dt, _sec(q) - _sec(t_ref), rtol=0, atol=1e-15)
    assert direction * dt[1] > 0
    for k in range(len(q)):
        np.testing.assert_allclose(dR[k], so3_exp(w * dt[k]), rtol=0, atol=1e-12)
    # a constant body force with a constant rate is still integrated in the reference frame
    np.testing.assert_allclose(dp, 0.5 * np.outer(dt * dt, f), rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("direction", [+1, -1])
def test_constant_force_zero_rate_gives_half_f_dt2(direction: int) -> None:
    f = np.array([1.5, -0.3, 9.80665])
    n = 60
    tc = _ticks(n, step=STEP * 2)
    I = ImuIntegrals(tc, np.zeros((n, 3)), np.tile(f, (n, 1)))
    t_ref = int(tc[30] + 7_777)
    q = t_ref + direction * np.arange(0, 40 * 2 * STEP, 9_601, dtype=np.int64)  # past either end too
    dt, dR, dp = I.relative_motion(t_ref, q)
    np.testing.assert_allclose(dR, np.tile(np.eye(3), (len(q), 1, 1)), rtol=0, atol=0)
    np.testing.assert_allclose(dp, 0.5 * np.outer(dt * dt, f), rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("direction", [+1, -1])
def test_rate_linear_in_time_about_one_axis(direction: int) -> None:
    """w(t) = (a + b t) u about a fixed axis u: dR = Exp(u (a dt + b (t^2 - t_ref^2) / 2))."""
    u = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    a_, b_ = 0.4, 30.0
    n = 80
    tc = _ticks(n)
    t = _sec(tc)
    I = ImuIntegrals(tc, np.outer(a_ + b_ * t, u), np.zeros((n, 3)))
    t_ref = int(tc[40] + 1_000)
    q = t_ref + direction * np.arange(0, 35 * STEP, 5_003, dtype=np.int64)
    dt, dR, _ = I.relative_motion(t_ref, q)
    tr, tq = _sec(t_ref), _sec(q)
    angle = a_ * (tq - tr) + 0.5 * b_ * (tq ** 2 - tr ** 2)
    np.testing.assert_allclose(dR, so3_exp_batch(np.outer(angle, u)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("direction", [+1, -1])
def test_force_linear_in_time_gives_the_cubic(direction: int) -> None:
    """f(t) = f0 + f1 t, zero rate: dp = f(t_ref) dt^2/2 + f1 dt^3/6 (signals linear between samples
    are the module's model, so this should be exact)."""
    f0, f1 = np.array([0.3, 0.1, -0.2]), np.array([1.0, -2.0, 0.5])
    n = 11
    tc = _ticks(n, step=TICKS_PER_SECOND // 10)  # 0.1 s samples: the defect is ~1e-4 m per sample
    t = _sec(tc)
    I = ImuIntegrals(tc, np.zeros((n, 3)), f0 + np.outer(t, f1))
    t_ref = int(tc[5] + TICKS_PER_SECOND // 20)
    q = t_ref + direction * (np.arange(1, 9) * (TICKS_PER_SECOND // 20))  # inside the stretch
    dt, _, dp = I.relative_motion(t_ref, q)
    f_ref = f0 + f1 * _sec(t_ref)
    expect = 0.5 * np.outer(dt ** 2, f_ref) + np.outer(dt ** 3, f1) / 6.0
    np.testing.assert_allclose(dp, expect, rtol=0, atol=1e-12)


def test_bias_and_imu_rotation_arguments() -> None:
    """Biases (in the signals' frame) are taken off and R_body_imu rotates the result into the body."""
    rng = np.random.default_rng(8)
    n = 30
    tc = _ticks(n)
    w = rng.normal(0, 1.0, (n, 3))
    f = rng.normal(0, 3.0, (n, 3)) + np.array([0, 0, 9.8])
    bg, ba = np.array([0.01, -0.02, 0.005]), np.array([0.1, -0.05, 0.2])
    R_bi = so3_exp([0.3, -1.1, 2.0])
    plain = ImuIntegrals(tc, w, f).relative_motion(int(tc[10] + 999), tc[3:25] + 321)
    # the same motion, measured by a rotated IMU with biases
    biased = ImuIntegrals(tc, w @ R_bi + bg, f @ R_bi + ba)  # rows: R_bi^T x + b
    got = biased.relative_motion(int(tc[10] + 999), tc[3:25] + 321, R_body_imu=R_bi, gyro_bias=bg, accel_bias=ba)
    np.testing.assert_allclose(got[0], plain[0], rtol=0, atol=0)
    np.testing.assert_allclose(got[1], plain[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[2], plain[2], rtol=0, atol=1e-14)


# --------------------------------------------------------------------------------------------------
# against the simulator's truth


def _waypoints() -> Waypoints:
    R0 = so3_exp([0.2, -0.4, 1.0])
    R1 = R0 @ so3_exp([0.9, 0.5, -0.6])
    R2 = R1 @ so3_exp([-0.7, 0.8, 0.4])
    return Waypoints([0.0, 0.6, 1.2], [[0.0, 0.0, 1.0], [0.35, -0.2, 1.25], [0.1, 0.15, 0.9]], [R0, R1, R2],
                     [0.05, 0.05, 0.0])


def _random_smooth() -> RandomSmooth:
    return RandomSmooth([0.2, -0.1, 1.2], so3_exp([0.5, 0.1, -0.3]), np.random.default_rng(42), 0.15, 0.5, 1.5, 4)


@pytest.mark.parametrize("make", [_waypoints, _random_smooth], ids=["waypoints", "random_smooth"])
def test_body_points_follow_the_simulated_trajectory(make) -> None:
    traj: Trajectory = make()
    n = int(1.2 * RATE_HZ) + 1
    tc = _ticks(n)
    st = traj.state(_sec(tc))
    f_g, w_imu = true_imu(st, Transform.identity())  # lever arm zero, IMU frame = body frame
    I = ImuIntegrals(tc, w_imu, f_g * STANDARD_GRAVITY)
    assert np.max(np.linalg.norm(w_imu, axis=1)) > 1.5  # a brisk motion
    assert np.max(np.linalg.norm(st.a, axis=1)) > 1.0
    rng = np.random.default_rng(5)
    s = np.array([[0.0, 0.0, 0.0], [0.08, -0.05, 0.03], [-0.1, 0.02, 0.12]])
    worst_p, worst_r = 0.0, 0.0
    for t_ref in tc[0] + rng.integers(int(0.02 * TICKS_PER_SECOND), int(1.18 * TICKS_PER_SECOND), 25):
        q = t_ref + rng.integers(-TICKS_PER_SECOND // 100, TICKS_PER_SECOND // 100, 20)  # +-10 ms
        dt, dR, dp = I.relative_motion(int(t_ref), q)
        ref = traj.state(_sec([t_ref]))
        Rr, pr, vr = ref.R[0], ref.p[0], ref.v[0]
        now = traj.state(_sec(q))
        np.testing.assert_allclose(dt, _sec(q) - _sec(t_ref), rtol=0, atol=1e-15)
        for sk in s:
            body = dp + np.einsum("nij,j->ni", dR, sk)
            pred = body @ Rr.T + pr + np.outer(dt, vr) + 0.5 * np.outer(dt * dt, G_WORLD)
            true = now.p + np.einsum("nij,j->ni", now.R, sk)
            worst_p = max(worst_p, float(np.max(np.linalg.norm(pred - true, axis=1))))
        rerr = so3_log_batch(np.einsum("nji,njk->nik", now.R, Rr @ dR))  # R(t)^T R_ref dR
        worst_r = max(worst_r, float(np.max(np.linalg.norm(rerr, axis=1))))
    assert worst_p < 20e-6, worst_p
    assert worst_r < 1e-5, worst_r


def test_half_step_forces_turn_each_force_by_half_its_steps_rotation() -> None:
    """``half_step_forces``: Exp((w - b_g) dt / 2) f per row (against so3_exp_batch), and the largest
    force beyond gravity and bias-corrected rate."""
    rng = np.random.default_rng(4)
    n = 7
    w = rng.normal(0, 3.0, (n, 3))
    f = rng.normal(0, 9.0, (n, 3))
    dts = rng.uniform(0.001, 0.01, n)
    bg = np.array([0.01, -0.02, 0.03])
    g_body = np.array([0.0, 0.0, 9.80665])
    out = np.empty_like(f)
    a_dyn, w_mag = half_step_forces(w, f, dts, bg, g_body, out)
    want = np.einsum("nij,nj->ni", so3_exp_batch((w - bg) * (0.5 * dts)[:, None]), f)
    np.testing.assert_allclose(out, want, atol=1e-12)
    assert a_dyn == pytest.approx(np.linalg.norm(f - g_body, axis=1).max(), rel=1e-12)
    assert w_mag == pytest.approx(np.linalg.norm(w - bg, axis=1).max(), rel=1e-12)


def test_preintegration_steps_split_the_span_and_equal_the_separate_calls() -> None:
    """``preintegration_steps(t0, t1, n)``: n steps with edges at ``t0 + i span // n`` (ticks),
    whose rates are ``mean`` over each step, forces ``half_step_forces`` of those means, and lengths in
    seconds, the span running past the last sample too."""
    rng = np.random.default_rng(7)
    tc = 5_000 + np.arange(300, dtype=np.int64) * (TICKS_PER_SECOND // 1000)
    I = ImuIntegrals(tc, rng.normal(size=(300, 3)), rng.normal(0, 9.0, size=(300, 3)))
    bg, g_body = np.array([0.01, -0.02, 0.03]), np.array([0.1, -0.2, 9.79])
    for t0, t1, n in ((int(tc[10]) + 17, int(tc[25]) + 4_321, 3), (int(tc[290]), int(tc[-1]) + 480_000, 4),
                      (int(tc[40]), int(tc[40]) + 7, 1)):
        w, f_mid, dts, a_dyn, w_mag = I.preintegration_steps(t0, t1, n, bg, g_body)
        edges = t0 + (np.arange(n + 1) * (t1 - t0)) // n
        w_ref, f_ref = I.mean(edges[:-1], edges[1:])
        dts_ref = np.diff(edges) / TICKS_PER_SECOND
        out = np.empty_like(f_ref)
        a_ref, w_mag_ref = half_step_forces(w_ref, f_ref, dts_ref, bg, g_body, out)
        assert w.shape == f_mid.shape == (n, 3) and dts.shape == (n,)
        np.testing.assert_allclose(w, w_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(f_mid, out, rtol=0, atol=1e-9)
        np.testing.assert_allclose(dts, dts_ref, rtol=0, atol=1e-15)
        assert a_dyn == pytest.approx(a_ref, rel=1e-9) and w_mag == pytest.approx(w_mag_ref, rel=1e-9)
