"""The same problem written by hand with CasADi's ``Opti`` (what a user without tjff-ocp would do).

Same NLP as the engine, term by term: per phase a duration variable and, on a uniform mesh of
``N`` intervals, the states at the interval start plus the ``d`` LGR points of every interval
(``N d + 1`` nodes) and the controls at the LGR points (``N d`` nodes); Radau collocation defects
``sum_j C[j,k] X_j - h f(X_k, U_k)`` divided by the state scale; path constraints at the LGR
points; boundary values, boundary constraints, linkages and events; the objective with the same
Radau quadrature and the same control-smoothness term (squared scaled differences of consecutive
control nodes over their time step). Variables carry the engine's nominal magnitudes (``Opti.set_linear_scale``),
simple bounds are passed to IPOPT as variable bounds (``detect_simple_bounds``), the graph is
expanded to SX (``expand``): a careful Opti user, not a naive one.
"""
from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from tjff_ocp.ocp import OcpProblem, Radau
from tjff_ocp.ocp.transcription import (_bernstein_rows, _interior_u_columns, _interior_x_columns, bounded_states,
                                        interval_hull_rows, state_hull_rows)

from benchmarks.peers.common import IPOPT_COMMON, NlpSize, PeerResult, ipopt_timing, opti_point_check

__all__ = ["OptiRadau"]


def _bound(opti: ca.Opti, lb: np.ndarray, expr: ca.MX, ub: np.ndarray) -> int:
    """Bound each row of a vector expression; returns the number of rows actually constrained."""
    n = 0
    for i in range(lb.size):
        lo, hi = lb[i], ub[i]
        if np.isfinite(lo) and lo == hi:
            opti.subject_to(expr[i] == lo)
        elif np.isfinite(lo) and np.isfinite(hi):
            opti.subject_to(opti.bounded(lo, expr[i], hi))
        elif np.isfinite(lo):
            opti.subject_to(expr[i] >= lo)
        elif np.isfinite(hi):
            opti.subject_to(expr[i] <= hi)
        else:
            continue
        n += 1
    return n


class OptiRadau:
    """Build (the constructor is the build) and solve one problem with ``casadi.Opti``.

    Parameters
    ----------
    problem
        Our parsed problem (only its public declaration is read).
    method
        ``Radau(N, degree)``; uniform mesh.
    guess
        Per phase unscaled ``(T, X, U)`` on the node layout above (the engine's initial guess).
    x_scales, u_scales, T_scales
        Per phase nominal magnitudes (the engine's).
    expand
        Expand the MX graph to SX before handing it to IPOPT.
    """

    tool = "casadi.Opti"

    def __init__(self, problem: OcpProblem, method: Radau, guess: list[tuple[float, np.ndarray, np.ndarray]],
                 x_scales: list[np.ndarray], u_scales: list[np.ndarray], T_scales: list[float],
                 expand: bool = True, ipopt_options: dict[str, Any] | None = None):
        t0 = time.perf_counter()
        c0 = time.process_time()
        self.problem, self.method = problem, method
        d = method.degree
        C, B = method.C, method.B
        w0 = method.start_control_weights()
        opti = ca.Opti()
        self.opti = opti
        self.T, self.X, self.U = [], [], []
        J = 0
        n_simple = 0  # rows that are bounds on one variable (IPOPT gets them as lbx/ubx)
        n_fixed = 0   # of those, variables fixed (equal bounds)
        n_eq_g = 0    # equality rows that stay in g
        points = []
        for k, ph in enumerate(problem.phases):
            N = ph.N or method.N
            nX, nU = N * d + 1, N * d
            # variables declared stage by stage (T; then per interval its first d state nodes and its
            # d control nodes; then the last state node): the engine's ordering, so IPOPT and MUMPS
            # see the same matrix, not a permutation of it
            T = opti.variable()
            opti.set_linear_scale(T, T_scales[k])
            xcols, ucols = [], []
            sx, su = ca.DM(x_scales[k]), ca.DM(u_scales[k])
            for i in range(N):
                xi = opti.variable(ph.nx, d)
                ui = opti.variable(ph.nu, d)
                opti.set_linear_scale(xi, ca.repmat(sx, 1, d))
                opti.set_linear_scale(ui, ca.repmat(su, 1, d))
                xcols.append(xi)
                ucols.append(ui)
            xl_ = opti.variable(ph.nx)
            opti.set_linear_scale(xl_, sx)
            X = ca.horzcat(*xcols, xl_)
            U = ca.horzcat(*ucols)
            self.T.append(T)
            self.X.append(X)
            self.U.append(U)
            lo, hi = ph.duration.bounds
            n_simple += _bound(opti, np.array([lo]), ca.vertcat(T), np.array([hi]))
            # simple bounds on every node (the first/last node also carry the boundary values)
            xl = np.repeat(ph.x_lb[:, None], nX, 1)
            xu = np.repeat(ph.x_ub[:, None], nX, 1)
            xl[:, 0], xu[:, 0] = np.maximum(xl[:, 0], ph.x0_lb), np.minimum(xu[:, 0], ph.x0_ub)
            xl[:, -1], xu[:, -1] = np.maximum(xl[:, -1], ph.xf_lb), np.minimum(xu[:, -1], ph.xf_ub)
            # the bounded states' interior nodes are bounded through their Bernstein rows below (as in the engine)
            xhull = state_hull_rows(method)
            hs = bounded_states(ph) if xhull.shape[0] else np.zeros(0, dtype=int)
            xl[np.ix_(hs, _interior_x_columns(method, N))] = -np.inf
            xu[np.ix_(hs, _interior_x_columns(method, N))] = np.inf
            n_simple += _bound(opti, xl.ravel(order="F"), ca.vec(X), xu.ravel(order="F"))
            n_fixed += int(np.sum(np.isfinite(xl) & (xl == xu))) + int(lo == hi)
            n_fixed += int(np.sum(np.isfinite(ph.u_lb) & (ph.u_lb == ph.u_ub))) * nU
            # interior control nodes are bounded through the Bernstein rows below (as in the engine: a node
            # bound beside them is linearly dependent where a control sits at its limit)
            ul, uu = np.repeat(ph.u_lb[:, None], nU, 1), np.repeat(ph.u_ub[:, None], nU, 1)
            inner = _interior_u_columns(method, N)
            ul[:, inner], uu[:, inner] = -np.inf, np.inf
            n_simple += _bound(opti, ul.ravel(order="F"), ca.vec(U), uu.ravel(order="F"))
            hull = _bernstein_rows(method.tau_u)
            inv_s = ca.DM(1.0 / x_scales[k])
            h = T * (1.0 / N)
            F = ph.f.map(nU)(X[:, 1:], U)  # f at every LGR node
            # which interval a control node's rows are reported with (as the engine sorts them)
            edges = np.concatenate([[0.0], np.cumsum(np.full(N, 1.0 / N))])
            itv_u = np.minimum(np.searchsorted(edges, method.node_tau(np.full(N, 1.0 / N), "u"), side="right") - 1, N - 1)
            path_vals = [c.fun.map(nU)(X[:, 1:], U) for c in ph.path]
            pt = {"start": (X[:, 0], ca.mtimes(U[:, 0:d], ca.DM(w0))), "end": (X[:, -1], U[:, -1]), "T": T}
            points.append(pt)
            # constraints in stage order: per interval its defects, path rows, boundary rows
            for i in range(N):
                Xi = X[:, i * d: i * d + d + 1]
                D = (ca.mtimes(Xi, ca.DM(C)) - h * F[:, i * d: i * d + d]) * inv_s
                opti.subject_to(ca.vec(D) == 0)
                n_eq_g += ph.nx * d
                nodes = np.nonzero(itv_u == i)[0]
                for c, vals in zip(ph.path, path_vals):
                    for col in nodes:
                        n_eq_g += int(np.sum(c.lb == c.ub))
                        _bound(opti, c.lb / c.scale, vals[:, int(col)] / ca.DM(c.scale), c.ub / c.scale)
                if i == 0 and not np.allclose(w0, np.eye(d)[0]):
                    # the start control extrapolates the first control polynomial: bounded like the nodes
                    n_eq_g += int(np.sum(np.isfinite(ph.u_lb) & (ph.u_lb == ph.u_ub)))
                    _bound(opti, ph.u_lb / u_scales[k], pt["start"][1] / su, ph.u_ub / u_scales[k])
                # the control polynomial bounded between the nodes through its Bernstein coefficients
                H = interval_hull_rows(hull, w0, i == 0)
                if H.shape[0]:
                    hv = ca.mtimes(U[:, i * d: i * d + d], ca.DM(H.T)) / ca.repmat(su, 1, H.shape[0])
                    _bound(opti, np.tile(ph.u_lb / u_scales[k], H.shape[0]), ca.vec(hv),
                           np.tile(ph.u_ub / u_scales[k], H.shape[0]))
                if hs.size:  # the bounded states' polynomial bounded between the nodes (rows state_hull_bound)
                    xv = ca.mtimes(Xi[hs.tolist(), :], ca.DM(xhull.T)) / ca.repmat(ca.DM(x_scales[k][hs]), 1, xhull.shape[0])
                    _bound(opti, np.tile(ph.x_lb[hs] / x_scales[k][hs], xhull.shape[0]), ca.vec(xv),
                           np.tile(ph.x_ub[hs] / x_scales[k][hs], xhull.shape[0]))
                if i == 0:
                    # the path constraints also hold at the phase start (node 0 and the start control)
                    for c in ph.path:
                        n_eq_g += int(np.sum(c.lb == c.ub))
                        _bound(opti, c.lb / c.scale, c.fun(*pt["start"]) / ca.DM(c.scale), c.ub / c.scale)
                for c in ph.boundary:
                    if (c.where == "start" and i == 0) or (c.where == "end" and i == N - 1):
                        xb, ub = pt[c.where]
                        n_eq_g += int(np.sum(c.lb == c.ub))
                        _bound(opti, c.lb / c.scale, c.fun(xb, ub) / ca.DM(c.scale), c.ub / c.scale)
            for t in ph.lagrange:
                L = t.fun.map(nU)(X[:, 1:], U)  # (1, nU)
                J = J + t.weight * h * ca.dot(ca.DM(np.tile(B, N)), L.T)
            # control smoothness: weight * sum over consecutive control nodes of |du / u_scale|^2 / dt
            dtau = np.diff(method.node_tau(np.full(N, 1.0 / N), "u"))
            for weight, idx in ph.smoothness:
                idx = list(idx)
                dU = (U[idx, 1:] - U[idx, :-1]) / ca.repmat(ca.DM(u_scales[k][idx]), 1, nU - 1)
                J = J + weight * ca.dot(ca.sum1(dU ** 2), ca.DM(1.0 / dtau).T) / T
        for lk in problem.linkages:
            pa, pb = problem.phases[lk.a], problem.phases[lk.b]
            ia = [pa.state_index(s) for s in lk.states]
            ib = [pb.state_index(s) for s in lk.states]
            sc = ca.DM(x_scales[lk.a][ia])
            opti.subject_to((points[lk.b]["start"][0][ib] - points[lk.a]["end"][0][ia]) / sc
                            == ca.DM(lk.offset) / sc)
            n_eq_g += len(ia)
        for e in problem.events:
            args = []
            for pi, where in e.refs:
                args.extend(points[pi][where])
            n_eq_g += int(np.sum(e.lb == e.ub))
            _bound(opti, e.lb / e.scale, e.fun(*args) / ca.DM(e.scale), e.ub / e.scale)
        for mt in problem.mayer:
            if mt.fun is None:
                J = J + mt.weight * points[mt.refs[0][0]]["T"]
            else:
                args = []
                for pi, where in mt.refs:
                    args.extend(points[pi][where])
                J = J + mt.weight * mt.fun(*args)
        opti.minimize(J)
        for k, (Tg, Xg, Ug) in enumerate(guess):
            opti.set_initial(self.T[k], Tg)
            opti.set_initial(self.X[k], Xg)
            opti.set_initial(self.U[k], Ug)
        ipopt = dict(IPOPT_COMMON)
        ipopt.update(ipopt_options or {})
        opti.solver("ipopt", {"expand": expand, "detect_simple_bounds": True, "print_time": False, "record_time": True,
                              "ipopt": ipopt})
        n_x = opti.nx
        self.size = NlpSize(n_x=n_x, n_g=opti.ng - n_simple, n_eq=n_eq_g, n_fixed=n_fixed)
        self.graph_time = time.perf_counter() - t0
        self.graph_cpu = time.process_time() - c0

    def solve(self) -> PeerResult:
        """Solve (Opti builds the nlpsol inside its first ``solve``; that part counts as build)."""
        opti = self.opti
        t0 = time.perf_counter()
        c0 = time.process_time()
        try:
            sol = opti.solve()
            val = sol.value
            stats = sol.stats()
        except RuntimeError:
            val = opti.debug.value
            stats = opti.stats()
        c1 = time.process_time()
        wall = time.perf_counter() - t0
        ipopt_cpu = float(stats.get("t_proc_total", np.nan))
        cpu = {"graph": self.graph_cpu, "nlpsol": c1 - c0 - ipopt_cpu, "solve": ipopt_cpu}
        cpu["build"] = cpu["graph"] + cpu["nlpsol"]
        t_ipopt = float(stats.get("t_wall_total", wall))
        traj = [(float(val(T)), np.atleast_2d(np.array(val(X))), np.atleast_2d(np.array(val(U))))
                for T, X, U in zip(self.T, self.X, self.U)]
        # the part of opti.solve() that is not IPOPT is the nlpsol construction (build)
        return PeerResult(tool=self.tool, build_time=self.graph_time + max(wall - t_ipopt, 0.0), solve_time=t_ipopt,
                          iterations=int(stats.get("iter_count", -1)), objective=float(val(opti.f)),
                          status=str(stats.get("return_status", "unknown")), size=self.size, trajectory=traj,
                          timing=ipopt_timing(stats), cpu=cpu, formulation=self)

    def evaluate(self, trajectory: list[tuple[float, np.ndarray, np.ndarray]]) -> dict[str, Any]:
        """Objective and largest violation of this NLP's rows (simple bounds included) at a point
        given on our node layout (per phase ``(T, X, U)``, unscaled)."""
        opti = self.opti
        for T, X, U, (Tv, Xv, Uv) in zip(self.T, self.X, self.U, trajectory):
            opti.set_initial(T, Tv)
            opti.set_initial(X, Xv)
            opti.set_initial(U, Uv)
        return opti_point_check(opti)
