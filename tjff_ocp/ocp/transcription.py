"""Transcribe an :class:`~tjff_ocp.ocp.problem.OcpProblem` with a :class:`~tjff_ocp.ocp.methods.Method`
into one expanded SX nonlinear program and solve it with IPOPT (MUMPS).

Design choices (measured in ``benchmarks/bench_ocp.py``):

* The collocation equations of one interval are one SX ``ca.Function``, mapped over all intervals;
  the dynamics are mapped over all nodes once (Hermite-Simpson reuses f at shared mesh points).
  The whole NLP is SX, so IPOPT callbacks are evaluated by CasADi's SX virtual machine.
* Every number a user may change (bounds, boundary values, fixed durations, mesh fractions) enters
  through ``lbx/ubx/lbg/ubg/p``, not through the graph: a changed bound reuses the built NLP (and the
  cache in :func:`transcribe`), which is what makes warm re-solves cheap.
* Decision variables are divided by nominal magnitudes (``Phase.x_scale()``/``u_scale()``) and
  defects by the state scales; variables are ordered stage by stage (interval after interval).
* Every constraint row keeps a name (phase, constraint, component, node, time) for failure reports.
"""
from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from tjff_ocp.ocp.methods import HermiteSimpson, Method, Radau
from tjff_ocp.ocp.problem import OcpProblem, Phase

__all__ = ["Transcription", "transcribe", "clear_cache", "DEFAULT_IPOPT"]

#: IPOPT defaults (overridden by the user's options). Keys without a prefix are IPOPT options.
DEFAULT_IPOPT: dict[str, Any] = {
    "linear_solver": "mumps",
    "print_level": 5,
    "tol": 1e-8,
    "acceptable_tol": 1e-6,
    "max_iter": 3000,
    "mu_strategy": "adaptive",
    "sb": "yes",
}

_CACHE: "OrderedDict[str, Transcription]" = OrderedDict()
_CACHE_SIZE = 8


def clear_cache() -> None:
    """Forget all cached transcriptions (symbolic graphs and solvers)."""
    _CACHE.clear()


@dataclass
class PhaseLayout:
    """Where one phase's variables live in the decision vector, and its mesh."""

    N: int
    fractions: np.ndarray
    idx_T: int
    idx_X: np.ndarray  # (nx, n_x_nodes) int
    idx_U: np.ndarray  # (nu, n_u_nodes) int
    x_scale: np.ndarray
    u_scale: np.ndarray
    T_scale: float
    p_slice: slice


@dataclass
class RowInfo:
    """Names of the constraint rows (parallel arrays)."""

    name: list[str] = field(default_factory=list)
    label: list[str] = field(default_factory=list)
    phase: list[int] = field(default_factory=list)
    tau: list[float] = field(default_factory=list)
    kind: list[str] = field(default_factory=list)


class _IterationRecorder(ca.Callback):
    """IPOPT iteration callback: keeps the least-infeasible iterate (the 'best iterate')."""

    def __init__(self, nx: int, ng: int):
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.reset(np.zeros(ng), np.zeros(ng), np.zeros(nx), np.zeros(nx))
        self.construct("tjff_iteration_recorder", {})

    def reset(self, lbg: np.ndarray, ubg: np.ndarray, lbx: np.ndarray, ubx: np.ndarray) -> None:
        self.lbg, self.ubg, self.lbx, self.ubx = lbg, ubg, lbx, ubx
        self.best_inf = np.inf
        self.best: dict[str, np.ndarray] | None = None
        self.n_calls = 0

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg: list) -> list:
        self.n_calls += 1
        x = np.asarray(arg[0]).ravel()
        g = np.asarray(arg[2]).ravel()
        inf = 0.0
        if g.size:
            inf = float(np.max(np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0), initial=0.0))
        inf = max(inf, float(np.max(np.maximum(np.maximum(self.lbx - x, x - self.ubx), 0.0), initial=0.0)))
        if inf <= self.best_inf:
            self.best_inf = inf
            self.best = {"x": x.copy(), "f": float(np.asarray(arg[1]).ravel()[0]), "g": g.copy(),
                         "lam_x": np.asarray(arg[3]).ravel().copy(), "lam_g": np.asarray(arg[4]).ravel().copy()}
        return [0]


class Transcription:
    """One problem transcribed by one method on one mesh: the NLP, its layout and its solvers.

    Use :func:`transcribe` (cached) rather than the constructor.

    Parameters
    ----------
    problem
        The declarative problem (its numbers are read at every :meth:`bounds` call).
    method
        The transcription strategy.
    meshes
        Per phase, the interval fractions (positive, summing to 1); default uniform with
        ``phase.N`` or ``method.N`` intervals.
    """

    def __init__(self, problem: OcpProblem, method: Method, meshes: list[np.ndarray] | None = None,
                 symbolic: str = "SX"):
        t0 = time.perf_counter()
        self.symbolic = symbolic
        self.problem = problem
        self.method = method
        self.meshes = _default_meshes(problem, method, meshes)
        self._build_layout()
        self._build_graph()
        self._solvers: dict[str, ca.Function] = {}
        self._derivatives: dict[str, ca.Function] = {}
        self.recorder = _IterationRecorder(self.n_w, self.n_g)
        self.graph_time = time.perf_counter() - t0
        self.solver_build_time = 0.0

    # ------------------------------------------------------------------------------------------
    # layout
    # ------------------------------------------------------------------------------------------
    def _build_layout(self) -> None:
        m = self.method
        counter = 0
        p_counter = 0
        self.layouts: list[PhaseLayout] = []
        scale_parts: list[np.ndarray] = []
        for ph, fr in zip(self.problem.phases, self.meshes):
            N = len(fr)
            nX, nU = m.n_x_nodes(N), m.n_u_nodes(N)
            idx_X = np.full((ph.nx, nX), -1, dtype=int)
            idx_U = np.full((ph.nu, nU), -1, dtype=int)
            xs, us = ph.x_scale(), ph.u_scale()
            lo, hi = ph.duration.bounds
            T_scale = max(ph.duration.initial_guess, 1e-3)
            idx_T = counter
            scale = [np.array([T_scale])]
            counter += 1
            # stage-wise ordering: interval i owns its first stride_x state and stride_u control nodes
            for i in range(N + 1):
                xc = range(i * m.stride_x, min((i + 1) * m.stride_x, nX)) if i < N else range(N * m.stride_x, nX)
                uc = range(i * m.stride_u, min((i + 1) * m.stride_u, nU)) if i < N else range(N * m.stride_u, nU)
                for c in xc:
                    idx_X[:, c] = np.arange(counter, counter + ph.nx)
                    counter += ph.nx
                    scale.append(xs)
                for c in uc:
                    idx_U[:, c] = np.arange(counter, counter + ph.nu)
                    counter += ph.nu
                    scale.append(us)
            assert (idx_X >= 0).all() and (idx_U >= 0).all()
            self.layouts.append(PhaseLayout(N, fr, idx_T, idx_X, idx_U, xs, us, T_scale,
                                            slice(p_counter, p_counter + N)))
            p_counter += N
            scale_parts.extend(scale)
        self.n_w = counter
        self.n_p = p_counter
        self.w_scale = np.concatenate(scale_parts)

    # ------------------------------------------------------------------------------------------
    # symbolic NLP
    # ------------------------------------------------------------------------------------------
    def _build_graph(self) -> None:
        m = self.method
        S = ca.MX if self.symbolic == "MX" else ca.SX
        w = S.sym("w", self.n_w)
        p = S.sym("p", self.n_p)
        wu = w * ca.DM(self.w_scale)
        rows = RowInfo()
        g_blocks: list[ca.SX] = []
        g_keys: list[np.ndarray] = []  # (phase, interval) sort key per row
        self._g_scale_parts: list[np.ndarray] = []
        self._bound_parts: list[tuple[str, Any]] = []  # how to compute lbg/ubg for each block
        J = S(1, 1)
        self._points: list[dict[str, ca.SX]] = []

        def add_rows(expr: ca.SX, scale: np.ndarray, names: list[str], labels: list[str], phase: int,
                     taus: np.ndarray, kind: str, key: np.ndarray, bounds: tuple[str, Any]) -> None:
            g_blocks.append(expr / ca.DM(scale) if np.any(scale != 1.0) else expr)
            self._g_scale_parts.append(scale)
            rows.name.extend(names)
            rows.label.extend(labels)
            rows.phase.extend([phase] * len(names))
            rows.tau.extend(list(taus))
            rows.kind.extend([kind] * len(names))
            g_keys.append(key)
            self._bound_parts.append(bounds)

        for k, (ph, lay) in enumerate(zip(self.problem.phases, self.layouts)):
            N, nx, nu = lay.N, ph.nx, ph.nu
            nX, nU = lay.idx_X.shape[1], lay.idx_U.shape[1]
            T = wu[lay.idx_T]
            X = ca.reshape(wu[lay.idx_X.ravel(order="F").tolist()], nx, nX)
            U = ca.reshape(wu[lay.idx_U.ravel(order="F").tolist()], nu, nU)
            H = (T * p[lay.p_slice]).T  # (1, N) interval lengths [s]
            fns = m.interval_functions(ph.f, lay.x_scale)
            cols_x = m.block_columns(N, "x").tolist()
            cols_u = m.block_columns(N, "u").tolist()
            tau_x = m.node_tau(lay.fractions, "x")
            tau_u = m.node_tau(lay.fractions, "u")
            if isinstance(m, Radau):
                D = fns.defect.map(N)(X[:, cols_x], U[:, cols_u], H)
                Xu = X[:, 1:]
            elif isinstance(m, HermiteSimpson) and not m.compressed:
                F = ph.f.map(nX)(X, U)
                D = fns.defect.map(N)(X[:, cols_x], F[:, cols_x], U[:, cols_u], H)
                Xu = X
            else:  # compressed Hermite-Simpson
                F = ph.f.map(nX)(X, U[:, ::2])
                D, Xm = fns.defect.map(N)(X[:, cols_x], F[:, cols_x], U[:, cols_u], H)
                Xu = S(nx, nU)
                Xu[:, ::2] = X
                Xu[:, 1::2] = Xm
            # defects: D is (nx, n_def * N); column c belongs to interval c // n_def
            nd = fns.n_defects
            n_rows = nx * nd * N
            interval_of_row = np.repeat(np.arange(N), nx * nd)
            names = [f"defect.{fns.defect_labels[(r // nx) % nd]}" for r in range(n_rows)]
            labels = [ph.state_names[r % nx] for r in range(n_rows)]
            edges = np.concatenate([[0.0], np.cumsum(lay.fractions)])
            add_rows(ca.vec(D), np.ones(n_rows), names, labels, k, edges[interval_of_row], "defect",
                     np.stack([np.full(n_rows, k), interval_of_row], 1), ("zero", n_rows))
            # path constraints at the control nodes (x interpolated where it is not a variable)
            interval_of_u = np.minimum(np.searchsorted(edges, tau_u, side="right") - 1, N - 1)
            for j, c in enumerate(ph.path):
                nc = c.fun.size1_out(0)
                vals = c.fun.map(nU)(Xu, U)
                nr = nc * nU
                add_rows(ca.vec(vals), np.tile(c.scale, nU), [f"path.{c.name}"] * nr,
                         [c.labels[r % nc] for r in range(nr)], k, np.repeat(tau_u, nc), "path",
                         np.stack([np.full(nr, k), np.repeat(interval_of_u, nc)], 1),
                         ("path", (k, j, nU)))
            # boundary points
            w0 = m.start_control_weights()
            u_start = ca.mtimes(U[:, m.u_block(0)], ca.DM(w0))
            point = {"start": (X[:, 0], u_start), "end": (X[:, -1], U[:, -1]), "T": T}
            self._points.append(point)
            for j, c in enumerate(ph.boundary):
                nc = c.fun.size1_out(0)
                xb, ub = point[c.where]
                vals = c.fun(xb, ub)
                itv = 0 if c.where == "start" else N - 1
                add_rows(vals, c.scale, [f"boundary.{c.where}.{c.name}"] * nc, list(c.labels), k,
                         np.full(nc, 0.0 if c.where == "start" else 1.0), "boundary",
                         np.stack([np.full(nc, k), np.full(nc, itv)], 1), ("boundary", (k, j)))
            # Lagrange terms
            wq, _ = m.quadrature_weights()
            for t in ph.lagrange:
                Lv = t.fun.map(nU)(Xu, U)  # (1, nU)
                Lb = ca.reshape(Lv[:, cols_u], len(wq), N)  # (n_quad, N)
                J = J + t.weight * ca.mtimes(ca.mtimes(ca.DM(wq).T, Lb), H.T)
            # remember symbolic pieces for later numeric evaluation
            point["X"], point["U"], point["Xu"] = X, U, Xu

        n_ph = len(self.problem.phases)
        for jl, lk in enumerate(self.problem.linkages):
            pa, pb = self.problem.phases[lk.a], self.problem.phases[lk.b]
            ia = [pa.state_index(s) for s in lk.states]
            ib = [pb.state_index(s) for s in lk.states]
            xa = self._points[lk.a]["end"][0]
            xb = self._points[lk.b]["start"][0]
            expr = xb[ib] - xa[ia]
            nr = len(ia)
            add_rows(expr, self.layouts[lk.a].x_scale[ia], [f"linkage.{pa.name}->{pb.name}"] * nr, list(lk.states),
                     lk.b, np.zeros(nr), "linkage",
                     np.stack([np.full(nr, lk.a), np.full(nr, self.layouts[lk.a].N)], 1), ("link", jl))
        for je, e in enumerate(self.problem.events):
            args = []
            for (pi, where) in e.refs:
                args.extend(self._points[pi][where])
            vals = e.fun(*args)
            nc = vals.size1()
            last = max(pi for pi, _ in e.refs)
            first_ref = e.refs[0]
            add_rows(vals, e.scale, [f"event.{e.name}"] * nc, list(e.labels), first_ref[0],
                     np.full(nc, 0.0 if first_ref[1] == "start" else 1.0), "event",
                     np.stack([np.full(nc, last), np.full(nc, self.layouts[last].N)], 1), ("event", je))
        for mt in self.problem.mayer:
            if mt.fun is None:
                J = J + mt.weight * self._points[mt.refs[0][0]]["T"]
            else:
                args = []
                for (pi, where) in mt.refs:
                    args.extend(self._points[pi][where])
                J = J + mt.weight * mt.fun(*args)

        g = ca.vertcat(*g_blocks) if g_blocks else S(0, 1)
        keys = np.concatenate(g_keys) if g_keys else np.zeros((0, 2), dtype=int)
        # stage-wise row order: by phase, then by interval (stable)
        perm = np.lexsort((keys[:, 1], keys[:, 0])) if len(keys) else np.zeros(0, dtype=int)
        self._perm = perm
        self.g_scale = np.concatenate(self._g_scale_parts)[perm] if g_blocks else np.zeros(0)
        self.rows = RowInfo(name=[rows.name[i] for i in perm], label=[rows.label[i] for i in perm],
                            phase=[rows.phase[i] for i in perm], tau=[rows.tau[i] for i in perm],
                            kind=[rows.kind[i] for i in perm])
        g = g[perm.tolist()] if len(perm) else g
        self.n_g = g.size1()
        self.objective_scale = 1.0
        self.nlp = {"x": w, "p": p, "f": J, "g": g}
        self._w_sym, self._p_sym = w, p
        # numeric helpers: unscaled trajectory pieces from (w, p)
        outs, self._unpack_names = [], []
        for k, pt in enumerate(self._points):
            outs += [pt["T"], pt["X"], pt["U"]]
        self._unpack = ca.Function("unpack", [w], outs)

    # ------------------------------------------------------------------------------------------
    # numbers
    # ------------------------------------------------------------------------------------------
    def parameters(self) -> np.ndarray:
        """The NLP parameter vector (mesh fractions of all phases)."""
        return np.concatenate(self.meshes)

    def bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Scaled ``lbx, ubx, lbg, ubg`` from the problem's current numbers."""
        lbx = np.full(self.n_w, -np.inf)
        ubx = np.full(self.n_w, np.inf)
        for ph, lay in zip(self.problem.phases, self.layouts):
            lo, hi = ph.duration.bounds
            lbx[lay.idx_T], ubx[lay.idx_T] = lo, hi
            nX = lay.idx_X.shape[1]
            xl = np.repeat(ph.x_lb[:, None], nX, 1)
            xu = np.repeat(ph.x_ub[:, None], nX, 1)
            xl[:, 0] = np.maximum(xl[:, 0], ph.x0_lb)
            xu[:, 0] = np.minimum(xu[:, 0], ph.x0_ub)
            xl[:, -1] = np.maximum(xl[:, -1], ph.xf_lb)
            xu[:, -1] = np.minimum(xu[:, -1], ph.xf_ub)
            for arr_l, arr_u, i_start, i_end, what in ((xl[:, 0], xu[:, 0], ph.x0_lb, ph.x0_ub, "initial"),
                                                        (xl[:, -1], xu[:, -1], ph.xf_lb, ph.xf_ub, "final")):
                bad = np.nonzero(arr_l > arr_u)[0]
                if bad.size:
                    i = int(bad[0])
                    raise ValueError(f"phase {ph.name!r}: {what} value of {ph.state_names[i]} "
                                     f"[{i_start[i]}, {i_end[i]}] lies outside its bounds [{ph.x_lb[i]}, {ph.x_ub[i]}]")
            lbx[lay.idx_X], ubx[lay.idx_X] = xl, xu
            nU = lay.idx_U.shape[1]
            lbx[lay.idx_U] = np.repeat(ph.u_lb[:, None], nU, 1)
            ubx[lay.idx_U] = np.repeat(ph.u_ub[:, None], nU, 1)
        lbx /= self.w_scale
        ubx /= self.w_scale
        lg, ug = [], []
        for kind, obj in self._bound_parts:
            if kind == "zero":
                lg.append(np.zeros(obj))
                ug.append(np.zeros(obj))
            elif kind == "path":
                k, j, n = obj
                c = self.problem.phases[k].path[j]
                lg.append(np.tile(c.lb, n))
                ug.append(np.tile(c.ub, n))
            elif kind == "boundary":
                k, j = obj
                c = self.problem.phases[k].boundary[j]
                lg.append(np.asarray(c.lb, dtype=float))
                ug.append(np.asarray(c.ub, dtype=float))
            elif kind == "event":
                e = self.problem.events[obj]
                lg.append(np.asarray(e.lb, dtype=float))
                ug.append(np.asarray(e.ub, dtype=float))
            elif kind == "link":
                lk = self.problem.linkages[obj]
                lg.append(np.asarray(lk.offset, dtype=float))
                ug.append(np.asarray(lk.offset, dtype=float))
        lbg = (np.concatenate(lg)[self._perm] if lg else np.zeros(0)) / np.where(self.g_scale == 0, 1, self.g_scale)
        ubg = (np.concatenate(ug)[self._perm] if ug else np.zeros(0)) / np.where(self.g_scale == 0, 1, self.g_scale)
        return lbx, ubx, lbg, ubg

    def unpack(self, w: np.ndarray) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """Unscaled ``(T, X, U)`` per phase from a scaled decision vector."""
        out = self._unpack(w)
        res = []
        for k in range(len(self.layouts)):
            T, X, U = out[3 * k: 3 * k + 3]
            res.append((float(T), np.array(X), np.array(U)))
        return res

    def pack(self, phases: list[tuple[float, np.ndarray, np.ndarray]]) -> np.ndarray:
        """Scaled decision vector from unscaled ``(T, X, U)`` per phase."""
        w = np.zeros(self.n_w)
        for (T, X, U), lay in zip(phases, self.layouts):
            w[lay.idx_T] = T
            w[lay.idx_X] = X
            w[lay.idx_U] = U
        return w / self.w_scale

    def layout_key(self) -> str:
        """Identifies the decision-vector layout (a saved iterate is reusable verbatim iff equal)."""
        h = hashlib.sha1()
        h.update(self.method.signature().encode())
        for ph, lay in zip(self.problem.phases, self.layouts):
            h.update(f"{ph.name}:{ph.nx}:{ph.nu}:{lay.N}:{self.n_g}".encode())
            h.update(lay.x_scale.tobytes() + lay.u_scale.tobytes())
        return h.hexdigest()[:16]

    # ------------------------------------------------------------------------------------------
    # solver
    # ------------------------------------------------------------------------------------------
    def solver(self, ipopt_options: dict[str, Any] | None = None) -> ca.Function:
        """The IPOPT solver for these options (built once; derivatives shared between option sets)."""
        ipopt = dict(DEFAULT_IPOPT)
        ipopt.update(ipopt_options or {})
        key = repr(sorted(ipopt.items()))
        if key in self._solvers:
            return self._solvers[key]
        t0 = time.perf_counter()
        opts: dict[str, Any] = {"ipopt": ipopt, "print_time": False, "iteration_callback": self.recorder,
                                "iteration_callback_ignore_errors": True}
        opts.update(self._derivatives)
        s = ca.nlpsol("solver", "ipopt", self.nlp, opts)
        if not self._derivatives:
            # reuse the generated derivative functions for later option sets (no second AD pass)
            try:
                self._derivatives = {"grad_f": s.get_function("nlp_grad_f"),
                                     "jac_g": s.get_function("nlp_jac_g"),
                                     "hess_lag": s.get_function("nlp_hess_l")}
            except RuntimeError:
                self._derivatives = {}
        self.solver_build_time += time.perf_counter() - t0
        self._solvers[key] = s
        return s

    @property
    def build_time(self) -> float:
        """Wall time spent building the graph and the solver(s) [s]."""
        return self.graph_time + self.solver_build_time


def _default_meshes(problem: OcpProblem, method: Method, meshes: list[np.ndarray] | None) -> list[np.ndarray]:
    if not problem.phases:
        raise ValueError("the problem has no phases")
    if meshes is None:
        meshes = [np.full(ph.N or method.N, 1.0 / (ph.N or method.N)) for ph in problem.phases]
    out = []
    for ph, fr in zip(problem.phases, meshes):
        fr = np.asarray(fr, dtype=float)
        if fr.ndim != 1 or fr.size < 1 or np.any(fr <= 0):
            raise ValueError(f"phase {ph.name!r}: mesh fractions must be positive")
        out.append(fr / fr.sum())
    if len(out) != len(problem.phases):
        raise ValueError("one mesh per phase expected")
    return out


def transcribe(problem: OcpProblem, method: Method, meshes: list[np.ndarray] | None = None,
               cache: bool = True) -> Transcription:
    """Transcribe ``problem`` (cached on its symbolic structure, the method and the mesh sizes).

    Bounds, boundary values and mesh fractions are not part of the key: they are read at solve
    time, so a cached transcription serves every numeric variant of the same problem.
    """
    meshes = _default_meshes(problem, method, meshes)
    if not cache:
        return Transcription(problem, method, meshes)
    h = hashlib.sha1()
    h.update(problem.structure_key().encode())
    h.update(method.signature().encode())
    for ph, fr in zip(problem.phases, meshes):
        h.update(f"{len(fr)}".encode())
        h.update(ph.x_scale().tobytes() + ph.u_scale().tobytes() + np.float64(ph.duration.initial_guess).tobytes())
    key = h.hexdigest()
    tr = _CACHE.get(key)
    if tr is not None:
        _CACHE.move_to_end(key)
        tr.problem = problem
        tr.meshes = meshes
        for lay, fr in zip(tr.layouts, meshes):
            lay.fractions = fr
        tr.graph_time = 0.0
        tr.solver_build_time = 0.0
        return tr
    tr = Transcription(problem, method, meshes)
    _CACHE[key] = tr
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return tr
