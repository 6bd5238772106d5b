"""The bundle adjustment of station geometry (:func:`solver.geometry_solve.solve_station_geometry`,
step 2): a sparse Levenberg-Marquardt problem over station and device poses with whitened, Huber-
weighted angle residuals, gravity residuals and the gauge priors."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.linalg import cho_factor, cho_solve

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
    """Sparse bundle-adjustment problem in local charts around the initial estimates.

    Parameters: 6 per free station then 6 per active sample, each ``[omega, tau]`` with
    ``R = R0 Exp(omega)`` and ``t = t0 + tau`` (world).  Evaluation is vectorised per station.
    """

    def __init__(self, P, stations, free, active, meas_rows, ups, T_dev, sigma, g_sigma, huber_k, gauge,
                 gravity_used):
        self.P, self.stations, self.free, self.active = P, stations, free, active
        self.sigma, self.g_sigma, self.k = sigma, g_sigma, huber_k
        self.gauge, self.gravity_used = gauge, gravity_used
        self.T_st0 = {k: stations[k].T_world_station for k in free}
        self.T_dev0 = {i: T_dev[i] for i in active}
        self.station_offset = {k: 6 * j for j, k in enumerate(free)}
        self.device_offset = {i: 6 * (len(free) + j) for j, i in enumerate(active)}
        self.n_params = 6 * (len(free) + len(active))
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
        self.ups = [ups.get(i) for i in active]
        self.x = np.zeros(self.n_params)
        if gauge:
            up0 = self.ups[0]
            self.heading_axis = _heading_axis(up0) if up0 is not None else np.array([1.0, 0.0, 0.0])

    # ---- charts ----
    def station_pose(self, k: int, x: ArrayF | None = None) -> Transform:
        x = self.x if x is None else x
        if k not in self.station_offset:
            return self.stations[k].T_world_station
        o = self.station_offset[k]
        T0 = self.T_st0[k]
        return Transform(T0.R @ so3_exp(x[o:o + 3]), T0.t + x[o + 3:o + 6])

    def device_pose(self, i: int, x: ArrayF | None = None) -> Transform:
        x = self.x if x is None else x
        o = self.device_offset[i]
        T0 = self.T_dev0[i]
        return Transform(T0.R @ so3_exp(x[o:o + 3]), T0.t + x[o + 3:o + 6])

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
        n_act = len(self.active)
        dev_x = x[6 * len(self.free):].reshape(n_act, 6)
        Rd = self.R0 @ so3_exp_batch(dev_x[:, :3])
        td = self.t0 + dev_x[:, 3:]
        # (the Jacobians are read only when want_jac)
        Jr_d: ArrayF = so3_right_jacobian_batch(dev_x[:, :3]) if want_jac else np.empty((0, 3, 3))
        rows_r: list[ArrayF] = []
        J_rows: list[np.ndarray] = []
        J_cols: list[np.ndarray] = []
        J_vals: list[np.ndarray] = []
        row0 = 0
        for k, (slot, sensor, axis, angle) in self.groups.items():
            st = self.stations[k]
            Ts = self.station_pose(k, x)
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
            n = e.size
            if want_jac:
                scale = (dr / self.sigma)[:, None]
                g_world = Jp @ Ts.R.T
                g_dev = np.einsum("ni,nij->nj", g_world, Rd[slot])
                J_om = np.einsum("ni,nij->nj", np.cross(Pd, g_dev), Jr_d[slot])
                rows = row0 + np.arange(n)
                cols_d = 6 * len(self.free) + 6 * slot
                self._put_rows(J_rows, J_cols, J_vals, rows, cols_d, np.hstack([J_om, g_world]) * scale)
                if k in self.station_offset:
                    os_ = self.station_offset[k]
                    Jr_s = so3_right_jacobian(x[os_:os_ + 3])
                    Js = np.hstack([np.cross(Jp, Ps) @ Jr_s, -g_world]) * scale
                    self._put_rows(J_rows, J_cols, J_vals, rows, np.full(n, os_), Js)
            row0 += n
        # gravity: up predicted in the device frame vs. measured
        if self.gravity_used:
            for j, u in enumerate(self.ups):
                if u is None:
                    continue
                gs = self.g_sigma[self.active[j]]
                up_pred = Rd[j].T @ np.array([0.0, 0.0, 1.0])
                rows_r.append((up_pred - u) / gs)
                if want_jac:
                    Jg = skew(up_pred) @ Jr_d[j] / gs
                    od = 6 * len(self.free) + 6 * j
                    self._put(J_rows, J_cols, J_vals, row0 + np.arange(3), od, Jg)
                row0 += 3
        # gauge priors on sample 0 (position; heading if gravity, else the whole rotation)
        if self.gauge:
            od = 6 * len(self.free)
            rows_r.append(x[od + 3:od + 6] / _PRIOR_SIGMA)
            if want_jac:
                self._put(J_rows, J_cols, J_vals, row0 + np.arange(3), od + 3, np.eye(3) / _PRIOR_SIGMA)
            row0 += 3
            if self.gravity_used:
                h_w = Rd[0] @ self.heading_axis
                rows_r.append(np.array([h_w[1] / _PRIOR_SIGMA]))
                if want_jac:
                    dh = (-Rd[0] @ skew(self.heading_axis) @ Jr_d[0])[1:2]
                    self._put(J_rows, J_cols, J_vals, np.array([row0]), od, dh / _PRIOR_SIGMA)
                row0 += 1
            else:
                rows_r.append(x[od:od + 3] / _PRIOR_SIGMA)
                if want_jac:
                    self._put(J_rows, J_cols, J_vals, row0 + np.arange(3), od, np.eye(3) / _PRIOR_SIGMA)
                row0 += 3
        r = np.concatenate(rows_r)
        if not want_jac:
            return r, None
        J = sp.csr_matrix((np.concatenate(J_vals), (np.concatenate(J_rows), np.concatenate(J_cols))),
                          shape=(row0, self.n_params))
        return r, J

    @staticmethod
    def _put(R, C, V, rows, col0, block):
        nr, nc = block.shape
        R.append(np.repeat(rows, nc))
        C.append(np.tile(col0 + np.arange(nc), nr))
        V.append(block.reshape(-1))

    @staticmethod
    def _put_rows(R, C, V, rows, col0_per_row, block):
        nr, nc = block.shape
        R.append(np.repeat(rows, nc))
        C.append((col0_per_row[:, None] + np.arange(nc)[None, :]).reshape(-1))
        V.append(block.reshape(-1))

    def residuals(self, x: ArrayF) -> ArrayF:
        return self._evaluate(x, False)[0]

    def jacobian(self, x: ArrayF):
        return self._evaluate(x, True)[1]

    def solve(self, max_iterations: int = 50) -> tuple[ArrayF, bool, int, float]:
        """Levenberg-Marquardt on the sparse normal equations (dense Cholesky: H is small).

        :return: (x, converged, iterations, final cost)."""
        x = np.zeros(self.n_params)
        r, J = self._evaluate(x, True)
        cost = 0.5 * float(r @ r)
        lam = 1e-4
        converged = False
        it = 0
        for it in range(1, max_iterations + 1):
            H = (J.T @ J).toarray()
            g = J.T @ r
            d = np.maximum(np.diag(H), 1e-12)
            # Jacobi equilibration: the gauge priors make H's diagonal span ~1e14
            s_ = 1.0 / np.sqrt(d)
            Hs = H * s_[:, None] * s_[None, :]
            Hs[np.abs(Hs) < 1e-200] = 0.0  # no subnormals (they make the factorisation crawl)
            accepted = False
            for _ in range(12):
                try:
                    c, low = cho_factor(Hs + lam * np.eye(len(d)))
                    dx = -s_ * cho_solve((c, low), s_ * g)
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
            r, J = self._evaluate(x, True)
            if decrease < 1e-9 * max(cost, 1.0) or float(dx @ (H @ dx)) < 1e-8:
                converged = True
                break
        self.x = x
        return x, converged, it, cost
