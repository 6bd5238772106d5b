"""Device trajectories with exact derivatives: the pose of the tracking-reference frame in the world
(``T_world_trackref``), its velocity and acceleration (world frame, m/s, m/s^2), and its angular
velocity and acceleration in the body (trackref) frame (rad/s, rad/s^2).

All functions take an array of times ``t`` in seconds (capture time, 0 = the first IMU sample)
and are vectorised.

* :class:`Static`         one pose.
* :class:`Waypoints`      minimum-jerk moves between waypoints (stop at each, optional dwell);
  rotation along the geodesic with the same time scaling.
* :class:`RobotMoves`     waypoints plus a damped ringing along each move's direction after the
  stop (``x = A e^{-s t} (1 - cos w t)^2``, continuous up to the acceleration): move and settle.
* :class:`RandomSmooth`   a sum of sinusoids in position and in the rotation vector (smooth
  random motion); angular acceleration by a central difference of the exact angular velocity
  (h = 1e-5 s, relative error ~1e-10).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from solver.se3 import so3_exp_batch, so3_log, so3_right_jacobian_batch
from survive_py.simulate.scene import TrajectorySpec


class TrajectoryState(NamedTuple):
    """Arrays over N times: ``p`` (N,3) m, ``R`` (N,3,3) = R_world_trackref, ``v``/``a`` (N,3) world
    frame, ``w_body``/``dw_body`` (N,3) trackref frame."""

    p: np.ndarray
    R: np.ndarray
    v: np.ndarray
    a: np.ndarray
    w_body: np.ndarray
    dw_body: np.ndarray


class Trajectory:
    def state(self, t: np.ndarray) -> TrajectoryState:  # pragma: no cover - interface
        raise NotImplementedError

    def pose(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p (N,3), R (N,3,3)) only."""
        s = self.state(t)
        return s.p, s.R


def _atleast(t) -> np.ndarray:
    return np.atleast_1d(np.asarray(t, dtype=float))


class Static(Trajectory):
    def __init__(self, p: np.ndarray, R: np.ndarray) -> None:
        self.p = np.asarray(p, float)
        self.R = np.asarray(R, float)

    def state(self, t) -> TrajectoryState:
        n = _atleast(t).size
        z = np.zeros((n, 3))
        return TrajectoryState(np.tile(self.p, (n, 1)), np.tile(self.R, (n, 1, 1)), z, z.copy(), z.copy(), z.copy())

    def pose(self, t):
        n = _atleast(t).size
        return np.tile(self.p, (n, 1)), np.tile(self.R, (n, 1, 1))


def _minjerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s, ds/dtau, d2s/dtau2 of the minimum-jerk profile on tau in [0, 1] (clipped)."""
    x = np.clip(tau, 0.0, 1.0)
    inside = (tau > 0.0) & (tau < 1.0)
    s = x**3 * (10 - 15 * x + 6 * x * x)
    ds = np.where(inside, 30 * x * x * (1 - x) ** 2, 0.0)
    dds = np.where(inside, 60 * x * (1 - x) * (1 - 2 * x), 0.0)
    return s, ds, dds


class Waypoints(Trajectory):
    """Stop-and-go minimum-jerk moves.  Waypoint ``i`` is reached at ``t_i``; after its dwell the move
    to waypoint ``i + 1`` starts and ends at ``t_{i+1}``."""

    def __init__(self, times, positions, rotations, dwells) -> None:
        self.t = np.asarray(times, float)
        self.P = np.asarray(positions, float)
        self.Rs = np.asarray(rotations, float)
        self.dwell = np.asarray(dwells, float)
        self.start = self.t[:-1] + self.dwell[:-1]
        if np.any(self.start >= self.t[1:]):
            raise ValueError("a waypoint's dwell reaches past the next waypoint's time")
        self.phi = np.array([so3_log(a.T @ b) for a, b in zip(self.Rs[:-1], self.Rs[1:])])

    def _base(self, t: np.ndarray) -> TrajectoryState:
        n = t.size
        k = np.clip(np.searchsorted(self.start, t, side="right") - 1, 0, len(self.start) - 1)
        T = self.t[k + 1] - self.start[k]
        tau = (t - self.start[k]) / T
        s, ds, dds = _minjerk(tau)
        dP = self.P[k + 1] - self.P[k]
        p = self.P[k] + s[:, None] * dP
        v = (ds / T)[:, None] * dP
        a = (dds / T**2)[:, None] * dP
        phi = self.phi[k]
        R = self.Rs[k] @ so3_exp_batch(s[:, None] * phi)
        w = (ds / T)[:, None] * phi
        dw = (dds / T**2)[:, None] * phi
        before = t < self.t[0]
        if np.any(before):
            p[before], R[before] = self.P[0], self.Rs[0]
            v[before] = a[before] = w[before] = dw[before] = 0.0
        del n
        return TrajectoryState(p, R, v, a, w, dw)

    def state(self, t) -> TrajectoryState:
        return self._base(_atleast(t))


class RobotMoves(Waypoints):
    """Waypoints whose stops ring: a damped oscillation of ``amplitude`` metres along the move's
    direction starts at each arrival, ``x(t') = A e^{-zeta w0 t'} (1 - cos(w_d t'))^2``."""

    def __init__(self, times, positions, rotations, dwells, settle_hz: float, damping: float,
                 amplitude: float) -> None:
        super().__init__(times, positions, rotations, dwells)
        self.w0 = 2 * np.pi * settle_hz
        self.sigma = damping * self.w0
        self.wd = self.w0 * np.sqrt(max(1.0 - damping**2, 1e-6))
        self.A = amplitude
        d = self.P[1:] - self.P[:-1]
        nrm = np.linalg.norm(d, axis=1, keepdims=True)
        self.dirs = np.where(nrm > 1e-12, d / np.where(nrm > 0, nrm, 1), 0.0)

    def state(self, t) -> TrajectoryState:
        t = _atleast(t)
        st = self._base(t)
        p, v, a = st.p.copy(), st.v.copy(), st.a.copy()
        s, w = self.sigma, self.wd
        for arrive, d in zip(self.t[1:], self.dirs):
            tp = t - arrive
            on = tp > 0
            if not np.any(on):
                continue
            x = np.where(on, tp, 0.0)
            g = np.exp(-s * x)
            sx, cx = np.sin(w * x), np.cos(w * x)
            u = 1 - cx
            h = u * u  # (1 - cos)^2: position, velocity and acceleration all start at zero
            dh = 2 * u * w * sx
            ddh = 2 * w * w * (sx * sx + u * cx)
            pos = self.A * g * h
            vel = self.A * g * (dh - s * h)
            acc = self.A * g * (ddh - 2 * s * dh + s * s * h)
            pos, vel, acc = (np.where(on, q, 0.0) for q in (pos, vel, acc))
            p += pos[:, None] * d
            v += vel[:, None] * d
            a += acc[:, None] * d
        return TrajectoryState(p, st.R, v, a, st.w_body, st.dw_body)


class RandomSmooth(Trajectory):
    """``p(t) = p0 + sum_k a_k sin(2 pi f_k t + phi_k)``, ``R(t) = R0 Exp(r(t))`` with
    ``r(t) = sum_k b_k sin(2 pi g_k t + psi_k)``; frequencies in [0.25, 1] x ``bandwidth_hz``."""

    H = 1e-5

    def __init__(self, p0, R0, rng: np.random.Generator, amplitude_m: float, amplitude_rad: float,
                 bandwidth_hz: float, components: int) -> None:
        self.p0 = np.asarray(p0, float)
        self.R0 = np.asarray(R0, float)
        k = max(1, int(components))
        self.fa = 2 * np.pi * rng.uniform(0.25, 1.0, k) * bandwidth_hz
        self.pa = rng.uniform(0, 2 * np.pi, (k, 3))
        self.aa = rng.normal(0, 1, (k, 3)) * amplitude_m / np.sqrt(k)
        self.fb = 2 * np.pi * rng.uniform(0.25, 1.0, k) * bandwidth_hz
        self.pb = rng.uniform(0, 2 * np.pi, (k, 3))
        self.bb = rng.normal(0, 1, (k, 3)) * amplitude_rad / np.sqrt(k)
        # start at rest-ish offsets: shift so that p(0) = p0, r(0) = 0
        self.p_off = -np.einsum("kj,kj->j", self.aa, np.sin(self.pa))
        self.r_off = -np.einsum("kj,kj->j", self.bb, np.sin(self.pb))

    def _r(self, t):
        arg = self.fb[None, :, None] * t[:, None, None] + self.pb[None]
        r = np.einsum("nkj,kj->nj", np.sin(arg), self.bb) + self.r_off
        dr = np.einsum("nkj,kj->nj", np.cos(arg) * self.fb[None, :, None], self.bb)
        return r, dr

    def _w(self, t):
        r, dr = self._r(t)
        return np.einsum("nij,nj->ni", so3_right_jacobian_batch(r), dr)

    def state(self, t) -> TrajectoryState:
        t = _atleast(t)
        arg = self.fa[None, :, None] * t[:, None, None] + self.pa[None]
        f = self.fa[None, :, None]
        p = self.p0 + self.p_off + np.einsum("nkj,kj->nj", np.sin(arg), self.aa)
        v = np.einsum("nkj,kj->nj", np.cos(arg) * f, self.aa)
        a = -np.einsum("nkj,kj->nj", np.sin(arg) * f * f, self.aa)
        r, _ = self._r(t)
        R = self.R0 @ so3_exp_batch(r)
        w = self._w(t)
        dw = (self._w(t + self.H) - self._w(t - self.H)) / (2 * self.H)
        return TrajectoryState(p, R, v, a, w, dw)

    def pose(self, t):
        t = _atleast(t)
        arg = self.fa[None, :, None] * t[:, None, None] + self.pa[None]
        p = self.p0 + self.p_off + np.einsum("nkj,kj->nj", np.sin(arg), self.aa)
        r, _ = self._r(t)
        return p, self.R0 @ so3_exp_batch(r)


def build_trajectory(spec: TrajectorySpec, rng: np.random.Generator) -> Trajectory:
    if spec.kind == "static":
        return Static(spec.position, spec.R)
    if spec.kind == "random":
        return RandomSmooth(spec.position, spec.R, rng, spec.amplitude_m, np.radians(spec.amplitude_deg),
                            spec.bandwidth_hz, spec.components)
    w = spec.waypoints
    args = ([x.t for x in w], [x.position for x in w], [x.R for x in w], [x.dwell_s for x in w])
    if spec.kind == "waypoints":
        return Waypoints(*args)
    return RobotMoves(*args, spec.settle_hz, spec.settle_damping, spec.settle_amplitude_m)
