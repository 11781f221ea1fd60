"""One phase of our problem laid out stage by stage for a structure-exploiting solver (FATROP),
and the same stage-wise NLP solved with IPOPT for a per-iteration comparison (issue 6).

Layout (one stage per collocation interval ``k = 0..N-1`` plus a terminal stage ``N``), all
variables scaled by the engine's nominal magnitudes:

- stage state ``s_k = [x_k, T, u_prev]``: the state at the interval start, the phase duration (a
  constant state: ``T_{k+1} = T_k``) and the last control node of the previous interval (only the
  control-smoothness term couples consecutive intervals; carrying that node as a state keeps every
  cost and constraint inside one stage);
- stage control ``v_k = [X_k1..X_kd, U_k1..U_kd]``: the ``d`` Radau collocation states and the
  ``d`` LGR control nodes of the interval;
- explicit gap constraints ``s_{k+1} = [X_kd, T, U_kd]`` (identity on ``s_{k+1}``);
- stage constraints: the collocation defects, path constraints at the LGR points, node bounds,
  boundary values and boundary constraints (the last interval carries the end constraints on
  ``X_Nd = x_N``); bounds are constraint rows (FATROP takes inequalities as stage constraints).

The discrete equations and the objective are those of our transcription (same Radau IIA
coefficients, quadrature, smoothness term and scaling), so the optimum is the same NLP optimum;
only the variable order and the bound treatment differ. Single phase only.
"""
from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from tjff_ocp.ocp import OcpProblem, Radau

__all__ = ["StagewiseRadau"]


class StagewiseRadau:
    """Build the stage-wise NLP of a single-phase problem; solve it with ``"fatrop"`` or ``"ipopt"``.

    Parameters
    ----------
    problem
        A parsed single-phase problem (``problem.phases`` of length 1, no linkages or events).
    method
        ``Radau(N, degree)``; uniform mesh.
    guess
        ``(T, X, U)`` unscaled on the engine's node layout (``X``: ``(nx, N d + 1)``, ``U``:
        ``(nu, N d)``).
    x_scale, u_scale, T_scale
        The engine's nominal magnitudes.
    """

    def __init__(self, problem: OcpProblem, method: Radau, guess: tuple[float, np.ndarray, np.ndarray],
                 x_scale: np.ndarray, u_scale: np.ndarray, T_scale: float):
        if len(problem.phases) != 1 or problem.linkages or problem.events:
            raise ValueError("the stage-wise layout is implemented for single-phase problems only")
        t0 = time.perf_counter()
        ph = problem.phases[0]
        self.problem, self.method = problem, method
        N = ph.N or method.N
        d = method.degree
        nx, nu = ph.nx, ph.nu
        C, B = np.asarray(method.C), np.asarray(method.B)
        w0 = np.asarray(method.start_control_weights())
        dtau = np.diff(method.node_tau(np.full(N, 1.0 / N), "u"))
        sx, su = ca.DM(x_scale), ca.DM(u_scale)
        ns, nv = nx + 1 + nu, d * (nx + nu)
        self.N, self.d, self.nx, self.nu, self.ns, self.nv = N, d, nx, nu, ns, nv
        self.x_scale, self.u_scale, self.T_scale = np.asarray(x_scale), np.asarray(u_scale), float(T_scale)
        S = [ca.SX.sym(f"s{k}", ns) for k in range(N + 1)]
        V = [ca.SX.sym(f"v{k}", nv) for k in range(N)]
        w, g, lbg, ubg = [], [], [], []
        J = ca.SX(0)
        fmap = ph.f.map(d)
        Tlo, Thi = ph.duration.bounds

        def rows(expr: Any, lo: np.ndarray, hi: np.ndarray) -> None:
            lo, hi = np.asarray(lo, float).ravel(), np.asarray(hi, float).ravel()
            keep = np.isfinite(lo) | np.isfinite(hi)
            for i in np.nonzero(keep)[0]:
                g.append(expr[int(i)])
                lbg.append(lo[i])
                ubg.append(hi[i])

        for k in range(N + 1):
            s = S[k]
            x = s[:nx] * sx
            T = s[nx] * T_scale
            w.append(s)
            if k < N:
                v = V[k]
                w.append(v)
                Xc = ca.reshape(v[:d * nx], nx, d) * ca.repmat(sx, 1, d)
                Uc = ca.reshape(v[d * nx:], nu, d) * ca.repmat(su, 1, d)
                # gap: s_{k+1} = [X_kd, T, U_kd] (scaled)
                g.append(S[k + 1] - ca.vertcat(v[(d - 1) * nx:d * nx], s[nx], v[d * nx + (d - 1) * nu:]))
                lbg.extend([0.0] * ns)
                ubg.extend([0.0] * ns)
            # stage constraints
            lo_x, hi_x = ph.x_lb.copy(), ph.x_ub.copy()
            if k == 0:
                lo_x, hi_x = np.maximum(lo_x, ph.x0_lb), np.minimum(hi_x, ph.x0_ub)
                rows(s[nx:nx + 1], [Tlo / T_scale], [Thi / T_scale])
                rows(s[nx + 1:], np.zeros(nu), np.zeros(nu))  # no previous control node: fixed
            if k == N:
                lo_x, hi_x = np.maximum(lo_x, ph.xf_lb), np.minimum(hi_x, ph.xf_ub)
            rows(s[:nx], lo_x / x_scale, hi_x / x_scale)
            if k == N:
                continue
            h = T / N
            Xall = ca.horzcat(x, Xc)
            F = fmap(Xc, Uc)
            D = (ca.mtimes(Xall, ca.DM(C)) - h * F) / ca.repmat(sx, 1, d)
            rows(ca.vec(D), np.zeros(nx * d), np.zeros(nx * d))
            for j in range(d):
                if j < d - 1:  # X_kd is s_{k+1}: bounded (once) in the next stage
                    rows(v[j * nx:(j + 1) * nx], ph.x_lb / x_scale, ph.x_ub / x_scale)
                rows(v[d * nx + j * nu: d * nx + (j + 1) * nu], ph.u_lb / u_scale, ph.u_ub / u_scale)
                for c in ph.path:
                    rows(c.fun(Xc[:, j], Uc[:, j]) / ca.DM(c.scale), c.lb / c.scale, c.ub / c.scale)
            u_start = ca.mtimes(Uc, ca.DM(w0))
            if k == 0 and not np.allclose(w0, np.eye(d)[0]):
                rows(u_start / su, ph.u_lb / u_scale, ph.u_ub / u_scale)
            for c in ph.boundary:
                if c.where == "start" and k == 0:
                    rows(c.fun(x, u_start) / ca.DM(c.scale), c.lb / c.scale, c.ub / c.scale)
                if c.where == "end" and k == N - 1:
                    rows(c.fun(Xc[:, d - 1], Uc[:, d - 1]) / ca.DM(c.scale), c.lb / c.scale, c.ub / c.scale)
            # stage cost: Radau quadrature of the Lagrange terms, smoothness pairs
            for t in ph.lagrange:
                L = t.fun.map(d)(Xc, Uc)
                J = J + t.weight * h * ca.dot(ca.DM(B), L.T)
            for weight, idx in ph.smoothness:
                idx = list(idx)
                Us = v[d * nx:].reshape((nu, d))[idx, :]
                for j in range(d - 1):
                    J = J + weight * ca.sumsqr(Us[:, j + 1] - Us[:, j]) / (float(dtau[k * d + j]) * T)
                if k > 0:
                    J = J + weight * ca.sumsqr(Us[:, 0] - s[nx + 1:][idx]) / (float(dtau[k * d - 1]) * T)
        for mt in problem.mayer:
            if mt.fun is not None:
                raise ValueError("Mayer terms other than the duration are not laid out stage-wise yet")
            J = J + mt.weight * S[0][nx] * T_scale
        self.nlp = {"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g)}
        self.lbg, self.ubg = np.array(lbg), np.array(ubg)
        self.n_w = int(self.nlp["x"].numel())
        self.n_g = int(self.lbg.size)
        self.x0 = self._pack(*guess)
        self.graph_time = time.perf_counter() - t0
        self._solvers: dict[str, ca.Function] = {}

    def _pack(self, T: float, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        N, d, nx, nu = self.N, self.d, self.nx, self.nu
        Xs = X / self.x_scale[:, None]
        Us = U / self.u_scale[:, None]
        out = []
        for k in range(N + 1):
            up = Us[:, k * d - 1] if k > 0 else np.zeros(nu)
            out.append(np.concatenate([Xs[:, k * d], [T / self.T_scale], up]))
            if k < N:
                out.append(np.concatenate([Xs[:, k * d + 1:k * d + d + 1].ravel(order="F"),
                                           Us[:, k * d:k * d + d].ravel(order="F")]))
        return np.concatenate(out)

    def unpack(self, wv: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """Unscaled ``(T, X, U)`` on the engine's node layout."""
        N, d, nx, nu, ns, nv = self.N, self.d, self.nx, self.nu, self.ns, self.nv
        X = np.zeros((nx, N * d + 1))
        U = np.zeros((nu, N * d))
        T = float(wv[nx]) * self.T_scale
        for k in range(N):
            off = k * (ns + nv)
            X[:, k * d] = wv[off:off + nx]
            v = wv[off + ns: off + ns + nv]
            X[:, k * d + 1:k * d + d + 1] = v[:d * nx].reshape((nx, d), order="F")
            U[:, k * d:k * d + d] = v[d * nx:].reshape((nu, d), order="F")
        return T, X * self.x_scale[:, None], U * self.u_scale[:, None]

    def solver(self, name: str, options: dict[str, Any] | None = None) -> ca.Function:
        """``"fatrop"`` (structure detection on this layout) or ``"ipopt"`` on the same NLP."""
        if name in self._solvers:
            return self._solvers[name]
        opts = dict(options or {})
        if name == "fatrop":
            fat = {"print_level": 0, "tol": 1e-8, "mu_init": 1e-1}
            fat.update(opts)
            o = {"structure_detection": "auto", "equality": [bool(v) for v in (self.lbg == self.ubg)],
                 "fatrop": fat, "print_time": False}
        else:
            ip = {"print_level": 0, "sb": "yes", "tol": 1e-8, "acceptable_tol": 1e-6, "max_iter": 3000,
                  "mu_strategy": "adaptive", "linear_solver": "mumps"}
            ip.update(opts)
            o = {"ipopt": ip, "print_time": False}
        t0 = time.perf_counter()
        s = ca.nlpsol(f"stagewise_{name}", name, self.nlp, o)
        self.solver_build_time = time.perf_counter() - t0
        self._solvers[name] = s
        return s

    def solve(self, name: str, options: dict[str, Any] | None = None) -> dict[str, Any]:
        """Solve from the engine's guess; wall time, iterations, per-iteration time, objective."""
        s = self.solver(name, options)
        t0 = time.perf_counter()
        res = s(x0=self.x0, lbg=self.lbg, ubg=self.ubg)
        wall = time.perf_counter() - t0
        st = s.stats()
        it = int(st.get("iter_count", -1))
        return {"solver": name, "wall_s": wall, "iterations": it, "per_iter_ms": 1e3 * wall / max(it, 1),
                "objective": float(res["f"]), "status": str(st.get("return_status", st.get("success"))),
                "success": bool(st.get("success", False)), "w": np.array(res["x"]).ravel(),
                "t_wall": {k: float(v) for k, v in st.items() if k.startswith("t_wall_")}}
