"""The same problem in rockit (KU Leuven, ``rockit-meco``): one rockit stage per phase,
``DirectCollocation(N, degree, scheme="radau")``, IPOPT with the expanded graph.

What is identical to ours: the dynamics (``phase.f``, the model's own CasADi function), the
collocation points and polynomials (Radau IIA, same degree, same uniform mesh of ``N`` intervals),
the bounds, boundary values, path constraints (at the LGR points), linkages, events, the objective
(the same Radau quadrature: rockit's ``integral(..., grid="inf")``), the nominal magnitudes and the
initial guess.

What rockit cannot express directly, and how it is matched: rockit holds a control constant over a
control interval, whereas our Radau transcription (and the textbook LGR method) has an
independent control value at each LGR point. The rockit control is therefore the stacked vector of
the ``d`` LGR-point values of the interval, and the dynamics receive the control polynomial
``u(tau) = sum_j l_j(tau) U_j`` evaluated at the local time of each collocation point
(``tau = N t / T - k``), which rockit passes to the ODE. At each LGR point this is exactly ``U_j``,
so the discrete equations are those of our transcription. Rockit's own layout keeps a separate
state variable at every mesh point (linked to the last collocation state by a continuity
equality), so its NLP has ``nx N`` more variables and as many more equalities per phase: the
same degrees of freedom and the same optimum.

Bounds and rows as the engine has them (issue 14): simple bounds through ``subject_to`` on the
variables, which ``detect_simple_bounds`` turns into IPOPT's ``lbx``/``ubx``, each imposed once
per node; the control polynomial of every interval bounded between its nodes through its Bernstein
coefficients (linear rows in the stacked LGR values, on rockit's control grid, ``include_last``
off), the interior LGR control nodes bounded through those only, the start control (the first
polynomial extrapolated to the phase start) bounded and the path constraints held at the phase
start. The bounded states' polynomials are bounded between the nodes the same way (the engine's
``state_hull_bound`` rows on the Bernstein coefficients of each interval's state polynomial, added in
rockit's collocation method, divided by the state scale), their interior collocation states bounded
through those rows only and their node at each interval end on rockit's mesh point there. Defect
rows carry the engine's scaling (``set_der(..., scale=N x_scale)``), hull and
start-control rows are divided by the control scale. :meth:`RockitRadau.evaluate` puts another
tool's point into this NLP, so "same NLP" is checked both ways (``compare_peers``).

Build as a rockit expert writes it (issue 14, 18 Dec; ``compare_peers --rockit-build`` measures each
choice): IPOPT on the expanded SX graph (``ocp.solver("ipopt", {"expand": True})``; without expand
nlpsol builds in about half the time but an IPOPT iteration on the MX graph costs 4-5 x more, 240-290
against 55-65 ms on the dive, so expand pays after 15-16 iterations); each stage's rows posted as
one ``subject_to`` per grid (measured: this does not shorten rockit's transcription, 1.47-1.54 against
1.29-1.43 s on the dive, since rockit's substitution at each grid point costs in proportion to the
expression's size; kept because it is the vectorised form and the NLP is the same); the guess handed to
the transcribed variables with CasADi's ``Opti.set_initial`` (rockit's ``stage.set_initial`` with a
time expression substitutes it at every collocation point, 1.1-1.5 s on the dive; its numeric form
takes control-grid values only and is not the same guess). What stays is rockit's own transcription
loop (one ``subject_to`` per collocation equation and continuity row) and nlpsol's AD of the whole
expanded NLP (the Hessian of the Lagrangian alone 2.1 s, the constraint Jacobian 1.1 s on the dive),
where the engine assembles its derivatives from one interval's block.
"""
from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from tjff_ocp.ocp import OcpProblem, Radau
from tjff_ocp.ocp.methods import lagrange_basis
from tjff_ocp.ocp.transcription import (_bernstein_rows, _interior_u_columns, bounded_states, interval_hull_rows,
                                        state_hull_rows)

from benchmarks.peers.common import IPOPT_COMMON, NlpSize, PeerResult, ipopt_timing, opti_point_check

__all__ = ["RockitRadau"]

#: Pass rockit's bound rows to IPOPT as variable bounds (``detect_simple_bounds``, a CasADi nlpsol
#: option rockit forwards), as the Opti formulation does and as a rockit user would for a
#: collocation problem with many bounds (issue 14: a peer with every bound as a constraint row is
#: not the comparison a rockit expert would accept). ``--rockit-bounds rows`` restores rockit's
#: default (bounds as rows).
RockitRadau_DETECT_SIMPLE_BOUNDS = True

#: Post each stage's rows as one ``subject_to`` per grid (``_Rows``; the same rows, measured not to
#: shorten rockit's transcription: its substitution at each grid point costs in proportion to the
#: expression's size). ``--rockit-rows per-set`` restores the previous peer (at most four calls per
#: bound set).
RockitRadau_MERGE_ROWS = True

#: How the initial guess reaches rockit's NLP. ``"opti"``: after rockit's transcription, the node
#: values are set on the transcribed variables (``stage._method.X/xr/U/V``, CasADi's
#: ``Opti.set_initial``), as :meth:`RockitRadau.evaluate` sets another tool's point. ``"public"``:
#: rockit's ``stage.set_initial`` with a time expression (a linear interpolant of the node values),
#: which rockit substitutes at every collocation point in Python (1.1-1.5 s CPU on the dive; its
#: numeric form takes control-grid values only and gives every collocation state its interval's start
#: value, which is not the same guess). Both hand over the same numbers.
RockitRadau_GUESS = "opti"


def _constrain(stage: Any, lb: np.ndarray, expr: Any, ub: np.ndarray, **kw: Any) -> None:
    """``lb <= expr <= ub`` as at most four vectorised constraints (equalities, two-sided, lower,
    upper), one ``subject_to`` each instead of one per component."""
    lb, ub = np.asarray(lb, float).ravel(), np.asarray(ub, float).ravel()
    fin_lo, fin_hi = np.isfinite(lb), np.isfinite(ub)
    eq = fin_lo & fin_hi & (lb == ub)
    both = fin_lo & fin_hi & ~eq
    lo_only = fin_lo & ~fin_hi
    hi_only = fin_hi & ~fin_lo
    for mask, kind in ((eq, "eq"), (both, "both"), (lo_only, "lo"), (hi_only, "hi")):
        idx = np.flatnonzero(mask).tolist()
        if not idx:
            continue
        e = expr[idx]
        lo, hi = ca.DM(lb[idx]), ca.DM(ub[idx])
        if kind == "eq":
            stage.subject_to(e == lo, **kw)
        elif kind == "both":
            stage.subject_to((lo <= e) <= hi, **kw)
        elif kind == "lo":
            stage.subject_to(e >= lo, **kw)
        else:
            stage.subject_to(e <= hi, **kw)


def _constrain_one(stage: Any, lb: np.ndarray, expr: Any, ub: np.ndarray, **kw: Any) -> None:
    """``lb <= expr <= ub`` as one ``subject_to`` (an equality when every row is one; else one
    double inequality, infinite ends allowed, rows with both ends infinite dropped): the number of
    ``subject_to`` calls changes, not the rows."""
    lb, ub = np.asarray(lb, float).ravel(), np.asarray(ub, float).ravel()
    keep = np.isfinite(lb) | np.isfinite(ub)
    if not keep.any():
        return
    if not keep.all():
        idx = np.flatnonzero(keep).tolist()
        expr, lb, ub = expr[idx], lb[idx], ub[idx]
    if np.array_equal(lb, ub):
        stage.subject_to(expr == ca.DM(lb), **kw)
    else:
        stage.subject_to((ca.DM(lb) <= expr) <= ca.DM(ub), **kw)


class _Rows:
    """Constraint rows collected per grid and posted as one ``subject_to`` each (:func:`_constrain_one`):
    the vectorised form a rockit expert writes (one call per grid instead of one per bound set)."""

    def __init__(self, merge: bool = True) -> None:
        self.merge = merge
        self.groups: dict[tuple[tuple[str, Any], ...], list[tuple[np.ndarray, Any, np.ndarray]]] = {}

    def add(self, lb: Any, expr: Any, ub: Any, **kw: Any) -> None:
        lb, ub = np.asarray(lb, float).ravel(), np.asarray(ub, float).ravel()
        self.groups.setdefault(tuple(sorted(kw.items())), []).append((lb, expr, ub))

    def post(self, stage: Any) -> None:
        for key, rows in self.groups.items():
            kw = dict(key)
            if not self.merge:  # the previous peer: at most four calls per bound set
                for lb, e, ub in rows:
                    _constrain(stage, lb, e, ub, **kw)
                continue
            _constrain_one(stage, np.concatenate([r[0] for r in rows]), ca.vertcat(*[r[1] for r in rows]),
                           np.concatenate([r[2] for r in rows]), **kw)
        self.groups = {}


def _hull_collocation(rockit: Any, rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                      merge: bool = True, **kw: Any) -> Any:
    """Rockit's ``DirectCollocation`` with the engine's ``state_hull_bound`` rows added to its
    transcription: on every interval ``k``, ``lb / s <= (Xc_k[hs] H^T) / s <= ub / s`` with ``Xc_k``
    rockit's own state nodes of the interval (the mesh point and the ``d`` collocation states) and
    ``H`` the Bernstein rows of ``state_hull_rows`` (the coefficients that are not node values).
    Rockit's public ``grid="inf"`` bounds the same polynomial through all ``d + 1`` coefficients,
    the two end ones repeating the node bounds (linearly dependent rows where a state rides its
    bound) and without the engine's scaling; the method's ``add_constraints`` is where rockit adds
    rows on its collocation variables, so the rows go there. ``rows``: per entry
    ``(hs, H, x_scale[hs], (lb, ub))``."""

    class HullCollocation(rockit.DirectCollocation):
        def add_constraints(self, stage: Any, opti: Any) -> None:
            super().add_constraints(stage, opti)
            acc = _Rows(merge)
            for hs, H, s, (lb, ub) in rows:
                nr = H.shape[0]
                for k in range(self.N):
                    Xc = self.Xc[k][0]  # (nx, d + 1): the interval's start node and collocation states
                    v = ca.vec(ca.mtimes(Xc[hs.tolist(), :], ca.DM(H.T)) / ca.repmat(ca.DM(s), 1, nr))
                    acc.add(np.tile(lb / s, nr), v, np.tile(ub / s, nr))
            acc.post(opti)

    return HullCollocation(**kw)


class RockitRadau:
    """Build (constructor, plus rockit's transcription inside the first solve) and solve with rockit.

    Parameters are those of :class:`benchmarks.peers.opti_radau.OptiRadau`.
    """

    tool = "rockit"

    def __init__(self, problem: OcpProblem, method: Radau, guess: list[tuple[float, np.ndarray, np.ndarray]],
                 x_scales: list[np.ndarray], u_scales: list[np.ndarray], T_scales: list[float],
                 expand: bool = True, ipopt_options: dict[str, Any] | None = None,
                 detect_simple_bounds: bool | None = None, merge_rows: bool | None = None,
                 guess_handover: str | None = None):
        import rockit  # benchmark-only dependency

        if detect_simple_bounds is None:
            detect_simple_bounds = RockitRadau_DETECT_SIMPLE_BOUNDS
        merge = RockitRadau_MERGE_ROWS if merge_rows is None else merge_rows
        self.guess_handover = RockitRadau_GUESS if guess_handover is None else guess_handover
        if self.guess_handover not in ("opti", "public"):
            raise ValueError(f"guess_handover: expected 'opti' or 'public', got {self.guess_handover!r}")
        self.guess = guess

        t0 = time.perf_counter()
        c0 = time.process_time()
        self.problem, self.method = problem, method
        d = method.degree
        basis_u = lagrange_basis(method.tau_u)  # (d, d) rows: l_j, np.polyval order
        w0 = method.start_control_weights()
        hull = _bernstein_rows(method.tau_u)  # Bernstein coefficients of an interval's control polynomial
        inner_u = set((_interior_u_columns(method, 1)).tolist())  # LGR nodes strictly inside (0, 1)
        ocp = rockit.Ocp()
        self.ocp = ocp
        self.stages, self.x, self.u, self.N, self.Tv = [], [], [], [], []
        points = []
        J = 0
        for k, ph in enumerate(problem.phases):
            N = ph.N or method.N
            lo, hi = ph.duration.bounds
            Tg = guess[k][0]
            # a stage on normalized time [0, 1] with the duration as a stage variable (rockit's ODE
            # cannot see a FreeTime T; the time-scaled ODE gives the same collocation equations)
            st = ocp.stage(t0=0, T=1.0)
            Tv = st.variable(scale=T_scales[k]) if ph.duration.is_free else float(lo)
            x = st.state(ph.nx, scale=ca.DM(x_scales[k]))
            U = st.control(ph.nu * d, scale=ca.DM(np.tile(u_scales[k], d)))
            # the control polynomial of the interval at local time tau (exact at the LGR points)
            tau_c = N * st.t
            kk = ca.fmax(ca.floor(tau_c - 1e-6), 0)
            tau = tau_c - kk
            u = 0
            for j in range(d):
                lj = 0
                for c in basis_u[j]:
                    lj = lj * tau + float(c)
                u = u + lj * U[j * ph.nu:(j + 1) * ph.nu]
            # defect rows scaled as the engine's ((X C - h f) / x_scale): rockit's row is
            # X C / dt - T f on the normalized time, i.e. N x_scale times ours
            st.set_der(x, Tv * ph.f(x, u), scale=ca.DM(N * np.asarray(x_scales[k], float)))
            # the bounded states' polynomials bounded between the nodes as in the engine (rows
            # ``state_hull_bound`` on the interval's Bernstein coefficients, in units of the state scale)
            xhull = state_hull_rows(method)
            hs = bounded_states(ph) if xhull.shape[0] else np.zeros(0, dtype=int)
            xs_k = np.asarray(x_scales[k], float)
            hull_rows = [(hs, xhull, xs_k[hs], (ph.x_lb[hs], ph.x_ub[hs]))] if hs.size else []
            st.method(_hull_collocation(rockit, hull_rows, merge=merge, N=N, degree=d, scheme="radau"))
            acc = _Rows(merge)  # this stage's rows, one ``subject_to`` per grid (posted below)
            if ph.duration.is_free:
                st.subject_to(Tv >= lo)
                st.subject_to(Tv <= hi)
            # state bounds imposed once per node: the phase start (the first mesh point) and the LGR
            # points; every later mesh point equals the last LGR point of its interval (rockit's
            # continuity equality), so bounding it too would impose each bound twice
            acc.add(ph.x_lb, st.at_t0(x), ph.x_ub)
            if hs.size:
                # with the hull rows, the bounded states' interior collocation nodes are convex
                # combinations of the Bernstein coefficients and bounded through them only (as in the
                # engine); their node at each interval end is bounded on rockit's mesh point there
                # (grid "control" after the start: X_k+1, equal to the interval's last collocation state)
                acc.add(ph.x_lb, x, ph.x_ub, grid="control", include_first=False)
            else:
                acc.add(ph.x_lb, x, ph.x_ub, grid="integrator_roots")
            # control bounds as in the engine: the node at the interval end (tau = 1) as a simple bound,
            # and the interval's control polynomial between the nodes through its Bernstein
            # coefficients (linear in the stacked LGR values U); the interior LGR nodes are convex
            # combinations of those and are bounded through them only (a node bound beside them is
            # linearly dependent where a control sits at its limit). Imposed on the N control
            # intervals (include_last=False: rockit's extra point at tf repeats the last interval's
            # U); a row equal to the start-control extrapolation is left out on the first interval,
            # where the start-control bound below carries it (the engine's interval_hull_rows).
            u_nodes = [j for j in range(d) if j not in inner_u]
            if u_nodes:
                U_end = ca.vertcat(*[U[j * ph.nu:(j + 1) * ph.nu] for j in u_nodes])
                acc.add(np.tile(ph.u_lb, len(u_nodes)), U_end, np.tile(ph.u_ub, len(u_nodes)),
                        include_first=True, include_last=False)
            rows_all = interval_hull_rows(hull, w0, False)
            rows_first = interval_hull_rows(hull, w0, True)
            skip_first = [r for r in range(rows_all.shape[0])
                          if not any(np.allclose(rows_all[r], q) for q in rows_first)]
            for rows, first in (([r for r in range(rows_all.shape[0]) if r not in skip_first], True), (skip_first, False)):
                if not rows:
                    continue
                Hr = ca.DM(np.kron(rows_all[rows], np.eye(ph.nu)))  # (nu * n_rows, nu * d) on the stacked U
                su_r = np.tile(u_scales[k], len(rows))  # rows in units of the control scale, as the engine's
                acc.add(np.tile(ph.u_lb, len(rows)) / su_r, ca.mtimes(Hr, U) / ca.DM(su_r),
                           np.tile(ph.u_ub, len(rows)) / su_r, include_first=first, include_last=False)
            acc.add(ph.x0_lb, st.at_t0(x), ph.x0_ub)
            acc.add(ph.xf_lb, st.at_tf(x), ph.xf_ub)
            for c in ph.path:
                acc.add(c.lb / c.scale, c.fun(x, u) / ca.DM(c.scale), c.ub / c.scale, grid="integrator_roots")
            pt = {"start": (st.at_t0(x), st.at_t0(u)), "end": (st.at_tf(x), st.at_tf(u)), "T": Tv}
            for c in ph.path:  # and at the phase start (node 0 with the start control), as the engine does
                acc.add(c.lb / c.scale, c.fun(*pt["start"]) / ca.DM(c.scale), c.ub / c.scale)
            points.append(pt)
            if not np.allclose(w0, np.eye(d)[0]):
                # the start control extrapolates the first control polynomial: bounded like the nodes
                acc.add(ph.u_lb / u_scales[k], st.at_t0(u) / ca.DM(u_scales[k]), ph.u_ub / u_scales[k])
            for c in ph.boundary:
                xb, ub = pt[c.where]
                acc.add(c.lb / c.scale, c.fun(xb, ub) / ca.DM(c.scale), c.ub / c.scale)
            acc.post(st)
            for t in ph.lagrange:
                st.add_objective(t.weight * st.integral(Tv * t.fun(x, u), grid="inf"))
            # control smoothness (the engine's term): pairs of consecutive LGR control nodes, inside an
            # interval (U_j, U_j+1) and across its end (U_d of interval k, U_1 of interval k + 1)
            dtau = np.diff(method.node_tau(np.full(N, 1.0 / N), "u"))
            su_k = ca.DM(u_scales[k])
            for weight, idx in ph.smoothness:
                idx = list(idx)

                def node(j, V=U, nu=ph.nu):
                    return V[j * nu:(j + 1) * nu][idx] / su_k[idx]

                inner = sum(ca.sumsqr(node(j + 1) - node(j)) / float(dtau[j]) for j in range(d - 1)) if d > 1 else 0
                if d > 1:
                    st.add_objective(weight * st.sum(inner / Tv))
                if N > 1:
                    Un = st.next(U)
                    cross = ca.sumsqr(node(0, Un) - node(d - 1)) / float(dtau[d - 1])
                    last = ca.if_else(N * st.t < N - 1 - 0.5, 1, 0)  # no pair after the last interval
                    st.add_objective(weight * st.sum(last * cross / Tv))
            self.stages.append(st)
            self.x.append(x)
            self.u.append(U)
            self.N.append(N)
            self.Tv.append(Tv)
            # initial guess: the engine's node values (linear interpolation in time between nodes)
            _, Xg, Ug = guess[k]
            tau_nodes = method.node_tau(np.full(N, 1.0 / N), "x")
            if self.guess_handover == "public":
                lin = ca.interpolant(f"guess_{k}", "linear", [tau_nodes.tolist()], Xg.ravel(order="F").tolist())
                st.set_initial(x, lin(st.t))
                st.set_initial(U, ca.DM(np.vstack([Ug[:, j::d] for j in range(d)])))
                if ph.duration.is_free:
                    st.set_initial(Tv, Tg)
        for lk in problem.linkages:
            pa, pb = problem.phases[lk.a], problem.phases[lk.b]
            ia = [pa.state_index(s) for s in lk.states]
            ib = [pb.state_index(s) for s in lk.states]
            sc = ca.DM(x_scales[lk.a][ia])
            ocp.subject_to((points[lk.b]["start"][0][ib] - points[lk.a]["end"][0][ia]) / sc == ca.DM(lk.offset) / sc)
        for e in problem.events:
            args = []
            for pi, where in e.refs:
                args.extend(points[pi][where])
            _constrain(ocp, e.lb / e.scale, e.fun(*args) / ca.DM(e.scale), e.ub / e.scale)
        for mt in problem.mayer:
            if mt.fun is None:
                st = self.stages[mt.refs[0][0]]
                if not isinstance(points[mt.refs[0][0]]["T"], float):
                    st.add_objective(mt.weight * points[mt.refs[0][0]]["T"])
                else:
                    J = J + mt.weight * points[mt.refs[0][0]]["T"]
            else:
                args = []
                for pi, where in mt.refs:
                    args.extend(points[pi][where])
                J = J + mt.weight * mt.fun(*args)
        ocp.add_objective(J)
        ipopt = dict(IPOPT_COMMON)
        ipopt.update(ipopt_options or {})
        # simple bounds as constraint rows (rockit's default) or as IPOPT variable bounds
        ocp.solver("ipopt", {"expand": expand, "detect_simple_bounds": detect_simple_bounds, "print_time": False,
                             "record_time": True, "ipopt": ipopt})
        self.graph_time = time.perf_counter() - t0
        self.graph_cpu = time.process_time() - c0

    def solve(self) -> PeerResult:
        """Solve; rockit transcribes inside ``solve``: the non-IPOPT part of it counts as build."""
        import rockit.direct_collocation as rdc

        ocp = self.ocp
        t0 = time.perf_counter()
        # CPU where rockit's build goes: its transcription (triggered here as ``solve`` would), the
        # part of it that sets the initial guess, and the nlpsol construction inside ``solve``
        guess_cpu = [0.0]
        orig = rdc.DirectCollocation.set_initial

        def timed_set_initial(*a: Any, **kw: Any) -> Any:
            g0 = time.process_time()
            try:
                return orig(*a, **kw)
            finally:
                guess_cpu[0] += time.process_time() - g0

        c0 = time.process_time()
        rdc.DirectCollocation.set_initial = timed_set_initial
        try:
            ocp._transcribed  # noqa: B018 (rockit transcribes on first access, as ocp.solve() does)
        finally:
            rdc.DirectCollocation.set_initial = orig
        if self.guess_handover == "opti":  # the node values onto the transcribed variables
            g0 = time.process_time()
            self._set_point(self.guess)
            guess_cpu[0] += time.process_time() - g0
        c1 = time.process_time()
        try:
            sol = ocp.solve()
        except Exception:  # rockit raises on a failed solve; keep the last iterate
            sol = ocp.non_converged_solution
        c2 = time.process_time()
        wall = time.perf_counter() - t0
        stats = sol.stats
        ipopt_cpu = float(stats.get("t_proc_total", np.nan))
        cpu = {"graph": self.graph_cpu, "transcription": c1 - c0 - guess_cpu[0], "guess": guess_cpu[0],
               "nlpsol": c2 - c1 - ipopt_cpu, "solve": ipopt_cpu}
        cpu["build"] = cpu["graph"] + cpu["transcription"] + cpu["guess"] + cpu["nlpsol"]
        t_ipopt = float(stats.get("t_wall_total", wall))
        d = self.method.degree
        traj = []
        for st, x, U, N, ph, Tv in zip(self.stages, self.x, self.u, self.N, self.problem.phases, self.Tv):
            _, Xm = sol(st).sample(x, grid="control")
            _, Xr = sol(st).sample(x, grid="integrator_roots")
            _, Us = sol(st).sample(U, grid="control")
            Xm, Xr, Us = np.atleast_2d(Xm), np.atleast_2d(Xr), np.atleast_2d(Us)
            if Xm.shape[0] != N + 1:
                Xm, Xr, Us = Xm.T, Xr.T, Us.T
            X = np.zeros((ph.nx, N * d + 1))
            X[:, 0] = Xm[0]
            X[:, 1:] = Xr.T
            Uu = np.zeros((ph.nu, N * d))
            for j in range(d):
                Uu[:, j::d] = Us[:N, j * ph.nu:(j + 1) * ph.nu].T
            T = float(sol(st).value(Tv)) if not isinstance(Tv, float) else Tv
            traj.append((T, X, Uu))
        opti = ocp._method.opti
        lbg = np.array(opti.value(opti.lbg)).ravel()
        ubg = np.array(opti.value(opti.ubg)).ravel()
        size = NlpSize(n_x=int(opti.nx), n_g=int(lbg.size), n_eq=int(np.sum(lbg == ubg)))
        return PeerResult(tool=self.tool, build_time=self.graph_time + max(wall - t_ipopt, 0.0), solve_time=t_ipopt,
                          iterations=int(stats.get("iter_count", -1)), objective=float(opti.value(opti.f)),
                          status=str(stats.get("return_status", "unknown")), size=size, trajectory=traj,
                          timing=ipopt_timing(stats), cpu=cpu, formulation=self)

    def evaluate(self, trajectory: list[tuple[float, np.ndarray, np.ndarray]]) -> dict[str, Any]:
        """Objective and constraint violation of rockit's NLP at a point given on our node layout
        (per phase ``(T, X, U)``, unscaled), after :meth:`solve` transcribed it: every row rockit
        hands to IPOPT (the simple bounds included; rockit's extra mesh-point states are set to the
        node they equal). The other half of the same-NLP check: our solution evaluated here."""
        self._set_point(trajectory)
        return opti_point_check(self.ocp._method.opti)

    def _set_point(self, trajectory: list[tuple[float, np.ndarray, np.ndarray]]) -> None:
        """Initial values of rockit's transcribed variables from node values on our layout (per phase
        ``(T, X, U)``, unscaled): each mesh point, the interval's collocation states and its stacked
        LGR controls, the duration; CasADi's ``Opti.set_initial`` directly (rockit's wrapper hashes
        every NLP variable on each call)."""
        opti = self.ocp._method.opti
        d = self.method.degree
        for st, N, ph, (T, X, U) in zip(self.stages, self.N, self.problem.phases, trajectory):
            m = st._method
            X, U = np.asarray(X, float), np.asarray(U, float)
            for k in range(N + 1):
                ca.Opti.set_initial(opti, m.X[k], X[:, k * d])
            for k in range(N):
                ca.Opti.set_initial(opti, m.xr[k][0], X[:, k * d + 1:(k + 1) * d + 1])
                ca.Opti.set_initial(opti, m.U[k], np.concatenate([U[:, k * d + j] for j in range(d)]))
            if ph.duration.is_free:
                ca.Opti.set_initial(opti, m.V, float(T))

