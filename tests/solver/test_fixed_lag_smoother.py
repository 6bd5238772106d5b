"""``solver.fixed_lag_smoother.FixedLagSmoother``: a time-ordered fixed-lag smoother over ISAM2.

On a linear-Gaussian chain (Vector3 states, a prior on the first, noisy between-factors and a
noisy absolute measurement of each) marginalisation is exact, so the newest state's estimate and
marginal covariance must equal those of one batch solve of every factor so far.  Updates must stay
local on a fusion-like chain (three variables per keyframe): each re-eliminates the new keyframe and
the one before, not the window; relinearising must not break the time order that marginalisation
needs.  Factors the caller linearised itself (``gtsam.LinearContainerFactor``) are rebuilt at
the estimate when their keys are relinearised, so the smoother converges as with the nonlinear
factor (ISAM2 alone would only extrapolate them).
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, V, X

from solver.fixed_lag_smoother import FixedLagSmoother

DT_S = 0.01
LAG_S = 0.1
PRIOR = gtsam.noiseModel.Isotropic.Sigma(3, 1.0)
STEP = gtsam.noiseModel.Isotropic.Sigma(3, 0.05)
MEAS = gtsam.noiseModel.Isotropic.Sigma(3, 0.2)


def _chain(n: int, seed: int = 3):
    """Per step: (factors, initial values, stamps) and the whole graph so far."""
    rng = np.random.default_rng(seed)
    truth = np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0)
    steps = []
    for k in range(n):
        g = gtsam.NonlinearFactorGraph()
        if k == 0:
            g.add(gtsam.PriorFactorVector(X(0), np.zeros(3), PRIOR))
        else:
            d = truth[k] - truth[k - 1] + rng.normal(0, 0.05, 3)
            g.add(gtsam.BetweenFactorVector(X(k - 1), X(k), d, STEP))
        g.add(gtsam.PriorFactorVector(X(k), truth[k] + rng.normal(0, 0.2, 3), MEAS))
        v = gtsam.Values()
        v.insert(X(k), truth[k] + 0.01)
        steps.append((g, v, [(X(k), k * DT_S)]))
    return steps


def test_newest_estimate_and_covariance_equal_the_batch_solution():
    sm = FixedLagSmoother(LAG_S)
    everything = gtsam.NonlinearFactorGraph()
    init = gtsam.Values()
    worst_x = worst_c = 0.0
    for k, (g, v, st) in enumerate(_chain(120)):
        sm.update(g, v, st)
        everything.push_back(g)
        init.insert(v)
        if k % 20 == 19:
            batch = gtsam.GaussNewtonOptimizer(everything, init).optimize()
            worst_x = max(worst_x, float(np.abs(sm.calculateEstimateVector(X(k)) - batch.atVector(X(k))).max()))
            C_batch = gtsam.Marginals(everything, batch).marginalCovariance(X(k))
            worst_c = max(worst_c, float(np.abs(sm.marginalCovariance(X(k)) - C_batch).max() / np.abs(C_batch).max()))
    assert worst_x < 1e-9, f"newest estimate differs from the batch solve by {worst_x:.2e}"
    assert worst_c < 1e-9, f"newest covariance differs from the batch one by {worst_c:.2e} (relative)"


def _motion(k0: int, k1: int) -> gtsam.CustomFactor:
    """x1 = x0 + (v0 + b0) dt: a four-key factor tying two keyframes, as the IMU factor does."""
    I3 = np.eye(3)
    sigma = 0.01

    def error(this, values, H):
        x0, v0, b0, x1 = (values.atVector(k) for k in this.keys())
        if H is not None:
            H[0], H[1], H[2], H[3] = -I3 / sigma, -I3 * DT_S / sigma, -I3 * DT_S / sigma, I3 / sigma
        return (x1 - x0 - (v0 + b0) * DT_S) / sigma

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(3), gtsam.KeyVector([X(k0), V(k0), B(k0), X(k1)]), error)


def _keyframes(n: int, start: np.ndarray, seed: int = 1):
    """A fusion-like chain: per keyframe X (position), V and B (Vector3 each), a prior at the start,
    the motion factor and random walks between keyframes, a position measurement at each."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        g = gtsam.NonlinearFactorGraph()
        v = gtsam.Values()
        if k == 0:
            for K in (X, V, B):
                g.add(gtsam.PriorFactorVector(K(0), np.zeros(3), PRIOR))
        else:
            g.add(_motion(k - 1, k))
            g.add(gtsam.BetweenFactorVector(V(k - 1), V(k), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
            g.add(gtsam.BetweenFactorVector(B(k - 1), B(k), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)))
        g.add(gtsam.PriorFactorVector(X(k), rng.normal(0, 1e-3, 3), gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)))
        for K in (X, V, B):
            v.insert(K(k), start)
        yield g, v, [(K(k), k * DT_S) for K in (X, V, B)]


def test_updates_stay_local_and_the_window_holds_the_lag():
    """With nothing to relinearise (a linear problem, a loose threshold) every update re-eliminates
    the same few variables (the new keyframe and the one before it), never the 60 of the window."""
    lag = 0.2
    sm = FixedLagSmoother(lag, relinearize_threshold=1.0)
    counts = []
    for g, v, st in _keyframes(400, np.zeros(3)):
        counts.append(sm.update(g, v, st).getVariablesReeliminated())
        assert len(sm) <= 3 * (round(lag / DT_S) + 1), len(sm)
    assert sm.relinearisations == 0
    assert sm.marginalised == 3 * 400 - len(sm)
    assert max(counts[30:]) <= 12, f"variables re-eliminated per update: max {max(counts[30:])}"


@pytest.mark.parametrize("skip", [1, 4])
def test_relinearising_keeps_time_order_and_marginalises_cleanly(skip):
    """Started 1 m off, the early keyframes are relinearised, re-eliminating much of the window
    (ISAM2's batch step included); marginalising the oldest keyframe afterwards must still work
    (with keys of two keyframes in one ordering group it did not: ISAM2 dropped the value and kept
    the key, and the next update failed), and the estimate must converge to the measurements, also
    when the relinearisation is checked only every 4th update."""
    sm = FixedLagSmoother(0.2, relinearize_skip=skip)
    for k, (g, v, st) in enumerate(_keyframes(300, np.ones(3))):
        sm.update(g, v, st)
        sm.isam.getDelta()  # raises if a marginalised key was left in the tree
    assert sm.relinearisations > 5, sm.relinearisations
    assert sm.marginalised == 3 * 300 - len(sm)
    assert np.abs(sm.calculateEstimateVector(X(k))).max() < 5e-3


def test_timestamps_of_one_keyframe_share_a_group_and_old_ones_leave():
    sm = FixedLagSmoother(0.05)
    g = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    for j in (0, 1):
        g.add(gtsam.PriorFactorVector(X(j), np.zeros(3), PRIOR))
        v.insert(X(j), np.zeros(3))
    sm.update(g, v, [(X(0), 0.0), (X(1), 0.0)])
    assert len(sm) == 2
    g = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    g.add(gtsam.BetweenFactorVector(X(1), X(2), np.ones(3), STEP))
    v.insert(X(2), np.ones(3))
    sm.update(g, v, [(X(2), 0.2)])  # 0.2 s later: both keys of t = 0 are older than the lag
    assert len(sm) == 1 and sm.marginalised == 2
    np.testing.assert_allclose(sm.calculateEstimateVector(X(2)), np.ones(3), atol=1e-9)


def _rotation_chain(n: int, seed: int = 5):
    """Pose3 keyframes turning about z, 0.6 rad off at the start: the between-factors are GTSAM's
    (nonlinear, relinearised by ISAM2), each keyframe's absolute measurement is a prior handed in
    linearised (its factor and its rebuild)."""
    rng = np.random.default_rng(seed)
    meas = gtsam.noiseModel.Isotropic.Sigma(6, 0.01)
    off = gtsam.Pose3(gtsam.Rot3.Rz(0.6), np.array([0.3, 0.0, 0.0]))
    for k in range(n):
        truth = gtsam.Pose3(gtsam.Rot3.Rz(0.05 * k), np.array([0.01 * k, 0.0, 0.0]))
        z = truth.compose(gtsam.Pose3.Expmap(rng.normal(0, 0.01, 6)))
        prior = gtsam.PriorFactorPose3(X(k), z, meas)

        def rebuild(estimate, prior=prior, key=X(k)):
            point = gtsam.Values()
            point.insert(key, estimate.atPose3(key))
            return gtsam.LinearContainerFactor(prior.linearize(point), point)

        g = gtsam.NonlinearFactorGraph()
        if k:
            step = gtsam.Pose3(gtsam.Rot3.Rz(0.05), np.array([0.01, 0.0, 0.0]))
            g.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), step, gtsam.noiseModel.Isotropic.Sigma(6, 0.01)))
        start = truth.compose(off) if k < 3 else None
        v = gtsam.Values()
        v.insert(X(k), start if start is not None else truth)
        yield g, v, [(X(k), k * DT_S)], prior, rebuild


@pytest.mark.parametrize("rebuilt,caller_knows", [(True, False), (True, True), (False, False)])
def test_caller_linearised_factors_are_rebuilt_when_relinearised(rebuilt, caller_knows):
    """Started 0.6 rad and 0.3 m off, the linearised priors must be rebuilt at the estimate as their
    keys are relinearised: the estimate then equals the nonlinear batch solution; extrapolated only
    (no rebuild), it stays visibly off.  ``caller_knows``: the stamps carry each key's dimension and
    the rebuild entries their factor's keys (the fusion estimator's form), with the same result."""
    sm = FixedLagSmoother(1.0, relinearize_threshold=1e-3)
    everything = gtsam.NonlinearFactorGraph()
    init = gtsam.Values()
    for g, v, st, prior, rebuild in _rotation_chain(40):
        everything.push_back(g)
        everything.add(prior)
        init.insert(v)
        pos = g.size()
        g.add(rebuild(v))
        entry = (pos, rebuild, (st[0][0],)) if caller_knows else (pos, rebuild)
        if caller_knows:
            st = [(key, t, 6) for key, t in st]
        sm.update(g, v, st, [entry] if rebuilt else ())
    for _ in range(5):  # let the relinearisation settle
        sm.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), [])
    batch = gtsam.LevenbergMarquardtOptimizer(everything, init).optimize()
    err = max(float(np.abs(gtsam.Pose3.Logmap(sm.calculateEstimatePose3(X(k)).between(batch.atPose3(X(k))))).max())
              for k in (0, 2, 20, 39))
    if rebuilt:
        assert sm.rebuilt >= 3, sm.rebuilt
        assert err < 1e-5, f"rebuilt: {err:.2e} from the nonlinear batch solution"
    else:
        assert sm.rebuilt == 0
        assert err > 1e-3, f"extrapolated only: {err:.2e} (expected visibly off)"


def test_lag_must_be_positive():
    with pytest.raises(ValueError, match="lag_s"):
        FixedLagSmoother(0.0)
    with pytest.raises(ValueError, match="relinearize_skip"):
        FixedLagSmoother(0.1, relinearize_skip=0)
