"""The bundle adjustment of station geometry (:func:`solver.geometry_solve.solve_station_geometry`,
step 2): a Levenberg-Marquardt problem over station and device poses with whitened, Huber-weighted
angle residuals, gravity residuals and the gauge priors.  With gravity and the gauge, the world's
tilt about sample 0 is a parameter of its own (``Phi``, 2): the light does not see it, the
accelerometer directions do, and every gauge prior is linear.  (Before, the tilt went through
every pose's chart and a stiff heading prior on sample 0 held the yaw: a nonlinear constraint of
1e-7 that made each Gauss-Newton step along the tilt overshoot; with the accelerometer bias
modelled, whose estimate trades against the tilt, the solve crawled for 60+ iterations.)  Its
normal equations are assembled block by block (each angle row touches one device pose and at most
one station pose), dense: there are a few dozen parameters, and no sparse-matrix library is needed."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from solver.geometry_types import _heading_axis
from solver.pose_refine import wrap_angle
from solver.reprojection import model_for
from solver.se3 import Transform, skew, so3_exp, so3_exp_batch, so3_right_jacobian, so3_right_jacobian_batch

ArrayF = npt.NDArray[np.float64]

_PRIOR_SIGMA = 1e-7  # stiffness of the gauge priors (m / rad)


def _to_body_tangent(C_param: ArrayF, R: ArrayF) -> ArrayF:
    """Covariance of [omega, tau_world] -> covariance of the right-perturbation tangent [omega, v_body]."""
    A = np.zeros((6, 6))
    A[:3, :3] = np.eye(3)
    A[3:, 3:] = R.T
    return A @ C_param @ A.T


class _BA:
    """Bundle-adjustment problem in local charts around the initial estimates.

    Parameters: 6 per free station then 6 per active sample, each ``[omega, tau]`` with
    ``R = R0 Exp(omega)`` and ``t = t0 + tau`` (the chart's frame); then, with the gauge and gravity,
    the world's tilt ``Phi`` (2: ``W = Exp([Phi_x, Phi_y, 0])`` about sample 0's initial position ``p``,
    a pose ``T`` of the chart is ``(W, p - W p) T`` in the world); then, when modelled, the
    accelerometer bias (3).  The light sees only the chart, the accelerometer directions only
    ``W``'s tilt.  The gauge priors hold sample 0's chart position and rotation; the world's heading
    (sample 0's heading axis along +x) is then set exactly by a turn about z (:meth:`world_rotation`),
    which no residual sees.  Evaluation is vectorised per station.
    """

    def __init__(self, P, stations, free, active, meas_rows, ups, T_dev, sigma, g_sigma, huber_k, gauge,
                 gravity_used, accel_bias_sigma: float | None = None):
        self.P, self.stations, self.free, self.active = P, stations, free, active
        self.sigma, self.g_sigma, self.k = sigma, g_sigma, huber_k
        self.gauge, self.gravity_used = gauge, gravity_used
        self.T_st0 = {k: stations[k].T_world_station for k in free}
        self.T_dev0 = {i: T_dev[i] for i in active}
        self.station_offset = {k: 6 * j for j, k in enumerate(free)}
        self.device_offset = {i: 6 * (len(free) + j) for j, i in enumerate(active)}
        self.n_params = 6 * (len(free) + len(active))
        # the world's tilt about sample 0 (see the class docstring): with the gauge and gravity only
        self.world_offset = self.n_params if (gauge and gravity_used) else None
        if self.world_offset is not None:
            self.n_params += 2
            self.pivot = T_dev[active[0]].t.copy()
        # the accelerometer's bias (device frame, in units of its reading at rest: g), 3 more
        # parameters after the poses, with a zero-mean prior of accel_bias_sigma; None: not modelled
        self.bias_sigma = accel_bias_sigma if gravity_used else None
        self.bias_offset = self.n_params
        if self.bias_sigma is not None:
            self.n_params += 3
        self.slot = {i: j for j, i in enumerate(active)}
        self.R0 = np.stack([T_dev[i].R for i in active])
        self.t0 = np.stack([T_dev[i].t for i in active])
        # measurements grouped by station, with the slot of their sample
        groups: dict[int, list] = {}
        for i, m in meas_rows:
            for k in m.stations():
                sel = m.station == k
                groups.setdefault(k, []).append((np.full(int(sel.sum()), self.slot[i]), m.sensor[sel], m.axis[sel],
                                                 m.angle[sel]))
        self.groups = {k: tuple(np.concatenate([g[c] for g in v]) for c in range(4)) for k, v in groups.items()}
        self.n_angle_rows = sum(g[0].size for g in self.groups.values())
        # each sample's rows of a station are one run (meas_rows holds each sample once): where the
        # runs start, and their slots
        self.runs = {}
        for k, g in self.groups.items():
            starts = np.flatnonzero(np.concatenate([[True], g[0][1:] != g[0][:-1]]))
            self.runs[k] = (starts, g[0][starts])
        self.ups = [ups.get(i) for i in active]
        self.x = np.zeros(self.n_params)
        if gauge:
            up0 = self.ups[0]
            self.heading_axis = _heading_axis(up0) if up0 is not None else np.array([1.0, 0.0, 0.0])

    # ---- charts ----
    def _station_chart(self, k: int, x: ArrayF) -> Transform:
        if k not in self.station_offset:
            return self.stations[k].T_world_station
        o = self.station_offset[k]
        T0 = self.T_st0[k]
        return Transform(T0.R @ so3_exp(x[o:o + 3]), T0.t + x[o + 3:o + 6])

    def _tilt(self, x: ArrayF) -> tuple[ArrayF, ArrayF]:
        """``W = Exp([Phi_x, Phi_y, 0])`` at ``x`` and its left Jacobian on ``Phi`` (3x2)."""
        ow = self.world_offset
        assert ow is not None  # (only with the tilt a parameter)
        phi = np.array([x[ow], x[ow + 1], 0.0])
        return so3_exp(phi), so3_right_jacobian(-phi)[:, :2]

    def _heading_turn(self, x: ArrayF, W: ArrayF, Jl: ArrayF) -> tuple[ArrayF, ArrayF]:
        """The turn about z that brings sample 0's heading axis (in the world of the tilt ``W``, whose
        left Jacobian is ``Jl``) onto +x, and the derivative of its angle ``psi`` on ``Phi`` (1x2;
        ``Rz(-psi)`` is the turn)."""
        o = self.device_offset[self.active[0]]
        h = W @ self.T_dev0[self.active[0]].R @ so3_exp(x[o:o + 3]) @ self.heading_axis
        psi = float(np.arctan2(h[1], h[0]))
        dh = -skew(h) @ Jl  # dh / dPhi
        dpsi = (h[0] * dh[1] - h[1] * dh[0]) / (h[0] ** 2 + h[1] ** 2)
        return so3_exp([0.0, 0.0, -psi]), dpsi[None, :]

    def world_rotation(self, x: ArrayF | None = None) -> Transform:
        """The chart-to-world transform at ``x``: the tilt, then the heading turn, both about sample
        0's initial position (identity when the tilt is not a parameter)."""
        x = self.x if x is None else x
        if self.world_offset is None:
            return Transform.identity()
        W, Jl = self._tilt(x)
        G = self._heading_turn(x, W, Jl)[0] @ W
        return Transform(G, self.pivot - G @ self.pivot)

    def station_pose(self, k: int, x: ArrayF | None = None) -> Transform:
        """Station ``k``'s pose in the world at ``x``."""
        x = self.x if x is None else x
        if k not in self.station_offset:
            return self.stations[k].T_world_station
        return self.world_rotation(x) @ self._station_chart(k, x)

    def device_pose(self, i: int, x: ArrayF | None = None) -> Transform:
        """Sample ``i``'s device pose in the world at ``x``."""
        x = self.x if x is None else x
        o = self.device_offset[i]
        T0 = self.T_dev0[i]
        return self.world_rotation(x) @ Transform(T0.R @ so3_exp(x[o:o + 3]), T0.t + x[o + 3:o + 6])

    def station_covariance(self, k: int, C: ArrayF, x: ArrayF | None = None) -> ArrayF:
        """Free station ``k``'s 6x6 covariance of ``[omega, tau_world]`` (``R = R Exp(omega)``,
        ``t = t + tau``, world) from ``C``, the parameters' covariance at ``x``: its chart block,
        carried through the world rotation when that is a parameter."""
        x = self.x if x is None else x
        o = self.station_offset[k]
        if self.world_offset is None:
            return C[o:o + 6, o:o + 6]
        ow = self.world_offset
        W, Jl = self._tilt(x)
        Rz, dpsi = self._heading_turn(x, W, Jl)
        G = Rz @ W
        L = Rz @ Jl - np.outer([0.0, 0.0, 1.0], dpsi)  # left tangent of G on Phi (3x2)
        Tc = self._station_chart(k, x)
        A = np.zeros((6, 8))  # [omega, tau_world] on [omega_chart, tau_chart, Phi]
        A[:3, :3] = np.eye(3)
        A[:3, 6:] = (G @ Tc.R).T @ L
        A[3:, 3:6] = G
        A[3:, 6:] = -skew(G @ (Tc.t - self.pivot)) @ L
        idx = np.r_[o:o + 6, ow:ow + 2]
        return A @ C[np.ix_(idx, idx)] @ A.T

    def accel_bias(self, x: ArrayF | None = None) -> ArrayF | None:
        """The accelerometer bias (device frame, g) at ``x``, or None when it is not modelled."""
        if self.bias_sigma is None:
            return None
        x = self.x if x is None else x
        return x[self.bias_offset:self.bias_offset + 3].copy()

    def apply(self, x: ArrayF) -> None:
        self.x = x.copy()

    def _robust(self, e: ArrayF) -> tuple[ArrayF, ArrayF]:
        """sqrt-Huber: returns r' with r'^2/2 = huber(e) and dr'/de."""
        a = np.abs(e)
        k = self.k
        big = a > k
        root = np.sqrt(np.maximum(2 * k * a - k * k, 1e-300))
        out = np.where(big, np.sign(e) * root, e)
        d = np.where(big, k / root, 1.0)
        return out, d

    def _evaluate(self, x: ArrayF, want_jac: bool):
        """Residuals ``r`` (whitened, Huber-weighted angles, then gravity, then the gauge priors) and,
        if ``want_jac``, the normal equations ``H = J^T J``, ``g = J^T r`` (dense: the parameters are a
        few dozen), accumulated block by block without forming ``J``; else ``(r, None, None)``."""
        n_act = len(self.active)
        n_par = self.n_params
        dev0 = 6 * len(self.free)
        dev_x = x[dev0:dev0 + 6 * n_act].reshape(n_act, 6)
        Rd = self.R0 @ so3_exp_batch(dev_x[:, :3])
        td = self.t0 + dev_x[:, 3:]
        # (the Jacobians are read only when want_jac)
        Jr_d: ArrayF = so3_right_jacobian_batch(dev_x[:, :3]) if want_jac else np.empty((0, 3, 3))
        H = np.zeros((n_par, n_par))  # (18 KB at 48 parameters: kept zero when not wanted)
        g = np.zeros(n_par)
        rows_r: list[ArrayF] = []
        for k, (slot, sensor, axis, angle) in self.groups.items():
            st = self.stations[k]
            Ts = self._station_chart(k, x)
            Pd = self.P[sensor]
            Pw = np.einsum("nij,nj->ni", Rd[slot], Pd) + td[slot]
            Ps = (Pw - Ts.t) @ Ts.R
            model = model_for(st.generation)
            if want_jac:
                ang, Jp = model.angles_and_jacobian(Ps, st.calibration, axis)
            else:
                ang, Jp = model.angles(Ps, st.calibration, axis), None
            e = wrap_angle(ang - angle) / self.sigma
            rr, dr = self._robust(e)
            rows_r.append(rr)
            if not want_jac:
                continue
            scale = (dr / self.sigma)[:, None]
            g_world = Jp @ Ts.R.T
            g_dev = np.einsum("ni,nij->nj", g_world, Rd[slot])
            J_om = np.einsum("ni,nij->nj", np.cross(Pd, g_dev), Jr_d[slot])
            D = np.hstack([J_om, g_world]) * scale  # on the row's device pose
            starts, run_slot = self.runs[k]  # each sample's rows are one run
            DD = np.add.reduceat(D[:, :, None] * D[:, None, :], starts, axis=0)
            gd = np.add.reduceat(D * rr[:, None], starts, axis=0)
            S = None
            if k in self.station_offset:
                os_ = self.station_offset[k]
                Jr_s = so3_right_jacobian(x[os_:os_ + 3])
                S = np.hstack([np.cross(Jp, Ps) @ Jr_s, -g_world]) * scale  # on the station's pose
                H[os_:os_ + 6, os_:os_ + 6] += S.T @ S
                g[os_:os_ + 6] += S.T @ rr
                DS = np.add.reduceat(D[:, :, None] * S[:, None, :], starts, axis=0)
            for j, sl in enumerate(run_slot.tolist()):
                od = dev0 + 6 * sl
                H[od:od + 6, od:od + 6] += DD[j]
                g[od:od + 6] += gd[j]
                if S is not None:
                    H[od:od + 6, os_:os_ + 6] += DS[j]
                    H[os_:os_ + 6, od:od + 6] += DS[j].T
        # gravity: the accelerometer's direction predicted in the device frame vs. measured; with
        # the bias modelled, the reading at rest is up (1 g) plus the bias, and its direction is compared
        ow = self.world_offset
        if ow is not None:
            W, Jl = self._tilt(x)
        else:
            W, Jl = np.eye(3), np.zeros((3, 2))
        if self.gravity_used:
            ob = self.bias_offset
            b = x[ob:ob + 3] if self.bias_sigma is not None else None
            z_chart = W.T @ np.array([0.0, 0.0, 1.0])  # the world's up in the chart's frame
            dz_dphi = W.T @ skew(np.array([0.0, 0.0, 1.0])) @ Jl
            for j, u in enumerate(self.ups):
                if u is None:
                    continue
                gs = self.g_sigma[self.active[j]]
                up_pred = Rd[j].T @ z_chart
                blocks_u = []  # d(up_pred) on the sample's pose and the world rotation
                if want_jac:
                    blocks_u.append((dev0 + 6 * j, skew(up_pred) @ Jr_d[j]))
                    if ow is not None:
                        blocks_u.append((ow, Rd[j].T @ dz_dphi))
                if b is None:
                    res = (up_pred - u) / gs
                    rows_r.append(res)
                    if want_jac:
                        self._add_rows(H, g, [(c, B / gs) for c, B in blocks_u], res)
                    continue
                v = up_pred + b
                nv = float(np.linalg.norm(v))
                n = v / nv
                res = (n - u) / gs
                rows_r.append(res)
                if want_jac:
                    Pn = (np.eye(3) - np.outer(n, n)) / (nv * gs)  # d(direction)/dv, whitened
                    self._add_rows(H, g, [(c, Pn @ B) for c, B in blocks_u] + [(ob, Pn)], res)
            if b is not None and self.bias_sigma is not None:
                res = b / self.bias_sigma
                rows_r.append(res)
                if want_jac:
                    self._add_rows(H, g, [(ob, np.eye(3) / self.bias_sigma)], res)
        # gauge priors on sample 0: its position, and its rotation (with gravity, that of the chart:
        # the world's tilt is a parameter and its heading is set after, see world_rotation)
        if self.gauge:
            od = dev0
            res = x[od:od + 6] / _PRIOR_SIGMA
            rows_r.append(res)
            if want_jac:
                self._add_rows(H, g, [(od, np.eye(6) / _PRIOR_SIGMA)], res)
        return np.concatenate(rows_r), (H if want_jac else None), (g if want_jac else None)

    @staticmethod
    def _add_rows(H: ArrayF, g: ArrayF, blocks: list[tuple[int, ArrayF]], res: ArrayF) -> None:
        """Rows ``res`` whose Jacobian is ``B`` on the parameters from ``c`` on, for each ``(c, B)``
        of ``blocks`` (the blocks' columns do not overlap)."""
        for c0, A in blocks:
            a = A.shape[1]
            g[c0:c0 + a] += A.T @ res
            for c1, B in blocks:
                H[c0:c0 + a, c1:c1 + B.shape[1]] += A.T @ B

    def residuals(self, x: ArrayF) -> ArrayF:
        return self._evaluate(x, False)[0]

    def normal_matrix(self, x: ArrayF) -> ArrayF:
        """``J^T J`` at ``x`` (the inverse is the parameters' covariance)."""
        H = self._evaluate(x, True)[1]
        assert H is not None
        return H

    SCHUR_SAMPLES = 25
    """From this many samples on, the normal equations are solved by eliminating the samples' 6x6
    blocks first (a sample's pose meets only the stations, the world's tilt and the bias): the
    dense factorisation grows with the cube of the samples (300 one-window samples of a device
    that never stops: 1800 parameters, 50 ms an iteration), this with their number."""

    def _blocks(self, A: ArrayF) -> tuple[int, int, npt.NDArray[np.intp], ArrayF, ArrayF]:
        """The parts of a normal matrix the Schur complement needs: the samples' columns ``[d0, d1)``,
        the indices of the other parameters (stations, tilt, bias), the samples' 6x6 diagonal blocks
        (n, 6, 6) and their coupling to the others (n, 6, m)."""
        n = len(self.active)
        d0 = 6 * len(self.free)
        d1 = d0 + 6 * n
        glob = np.r_[0:d0, d1:len(A)]
        idx = np.arange(n)
        D = A[d0:d1, d0:d1].reshape(n, 6, n, 6)[idx, :, idx, :]
        C = A[d0:d1][:, glob].reshape(n, 6, glob.size)
        return d0, d1, glob, D, C

    def _solve_pd(self, A: ArrayF, b: ArrayF) -> ArrayF:
        """``A^-1 b`` for the damped normal matrix ``A``; raises ``LinAlgError`` unless ``A`` is positive
        definite (as Levenberg-Marquardt needs).  Dense below ``SCHUR_SAMPLES`` samples, else by the
        Schur complement on the parameters that are not the samples' poses."""
        n = len(self.active)
        if n < self.SCHUR_SAMPLES:
            np.linalg.cholesky(A)  # (raises unless positive definite)
            return np.asarray(np.linalg.solve(A, b), np.float64)
        d0, d1, glob, D, C = self._blocks(A)
        m = glob.size
        np.linalg.cholesky(D)  # (each block positive definite ...)
        Y = np.linalg.solve(D, np.concatenate([C, b[d0:d1].reshape(n, 6, 1)], axis=2))  # D^-1 [C, b_d]
        S = A[np.ix_(glob, glob)] - np.einsum("nim,nik->mk", C, Y[:, :, :m])
        rhs = b[glob] - np.einsum("nim,ni->m", C, Y[:, :, m])
        out = np.empty_like(b)
        if m:
            np.linalg.cholesky(S)  # (... and the complement: A is)
            out[glob] = np.linalg.solve(S, rhs)
        out[d0:d1] = (Y[:, :, m] - np.einsum("nim,m->ni", Y[:, :, :m], out[glob])).ravel()
        return out

    def covariance(self, x: ArrayF) -> ArrayF:
        """The parameters' covariance at ``x``: the inverse of :meth:`normal_matrix` (raises
        ``LinAlgError`` when it is singular).  From ``SCHUR_SAMPLES`` samples on only its blocks among
        the stations, the world's tilt and the bias are filled, by the Schur complement (what
        :meth:`station_covariance` and the bias need); the samples' rows and columns are NaN."""
        H = self.normal_matrix(x)
        if len(self.active) < self.SCHUR_SAMPLES:
            return np.asarray(np.linalg.inv(H), np.float64)
        _, _, glob, D, C = self._blocks(H)
        S = H[np.ix_(glob, glob)] - np.einsum("nim,nik->mk", C, np.linalg.solve(D, C))
        out = np.full_like(H, np.nan)
        out[np.ix_(glob, glob)] = np.linalg.inv(S)
        return out

    def solve(self, max_iterations: int = 50) -> tuple[ArrayF, bool, int, float]:
        """Levenberg-Marquardt on the normal equations (:meth:`_solve_pd`).

        :return: (x, converged, iterations, final cost)."""
        x = np.zeros(self.n_params)
        r, H, g = self._evaluate(x, True)
        cost = 0.5 * float(r @ r)
        lam = 1e-4
        converged = False
        it = 0
        for it in range(1, max_iterations + 1):
            d = np.maximum(np.diag(H), 1e-12)
            # Jacobi equilibration: the gauge priors make H's diagonal span ~1e14
            s_ = 1.0 / np.sqrt(d)
            Hs = H * s_[:, None] * s_[None, :]
            Hs[np.abs(Hs) < 1e-200] = 0.0  # no subnormals (they make the factorisation crawl)
            accepted = False
            for _ in range(12):
                try:
                    A = Hs + lam * np.eye(len(d))
                    dx = -s_ * self._solve_pd(A, s_ * g)
                except np.linalg.LinAlgError:
                    lam *= 10
                    continue
                r_new = self._evaluate(x + dx, False)[0]
                cost_new = 0.5 * float(r_new @ r_new)
                if np.isfinite(cost_new) and cost_new <= cost:
                    accepted = True
                    break
                lam *= 10
            if not accepted:
                converged = True
                break
            x = x + dx
            decrease = cost - cost_new
            cost = cost_new
            lam = max(lam / 10, 1e-12)
            H_used = H
            r, H, g = self._evaluate(x, True)
            if decrease < 1e-9 * max(cost, 1.0) or float(dx @ (H_used @ dx)) < 1e-8:
                converged = True
                break
        self.x = x
        return x, converged, it, cost
