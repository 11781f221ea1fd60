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
from typing import Any, Callable

import casadi as ca
import numpy as np

from tjff_ocp.ocp.blocks import Assembler
from tjff_ocp.ocp.methods import HermiteSimpson, Method, Radau
from tjff_ocp.ocp.problem import OcpProblem, Phase

__all__ = ["Transcription", "transcribe", "clear_cache", "DEFAULT_IPOPT"]

#: IPOPT defaults (overridden by the user's options). Keys without a prefix are IPOPT options.
DEFAULT_IPOPT: dict[str, Any] = {
    "linear_solver": "mumps",
    # MUMPS reserves 1000 % extra workspace by default; 5 or 20 % cut IPOPT's CPU per iteration on
    # the water exit to 0.82-0.89 x with identical iterates. 20: at 5 MUMPS ran short 5 times in the
    # main job (IPOPT re-allocates: 5 -> 10 -> 20 at the start of each solve), at 20 once. The fill-reducing
    # ordering stays MUMPS's automatic choice (AMD/QAMD measured 1.1-1.2 x slower).
    # benchmarks/bench_ipopt_options.py, BENCHMARKS.md
    "mumps_mem_percent": 20,
    # METIS ordering always: MUMPS's automatic choice is METIS on the larger KKT systems but QAMD on
    # the small ones (the pre-solves, the dives' 15-interval meshes), whose factors then hold 1.6 x the
    # entries and cost 3.7 x the flops (water exit on 12/12/12: 547k vs 340k entries, 85 vs 23 Mflop
    # per factorization); identical on 30/40/30, where automatic already is METIS. BENCHMARKS.md
    "mumps_pivot_order": 5,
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


#: Modules imported on a background thread when a pre-solve's IPOPT first iterates
#: (:attr:`_IterationRecorder.prefetch`): the pre-solve's saddle check
#: (:func:`tjff_ocp.ocp.presolve.negative_curvature`) needs ``scipy.sparse.linalg`` right after
#: the solve, and importing it costs 0.3-0.45 s of CPU (most of it ``scipy._lib.array_api_compat``
#: loading ``numpy.f2py``). IPOPT runs without the GIL (only the iteration callback takes it), so
#: the import runs on the second core meanwhile; the first use waits for it through Python's
#: import lock if it has not finished. A solve without a pre-solve does not import it (the second
#: core is the plot worker's then).
PREFETCH_MODULES: tuple[str, ...] = ("scipy.sparse.linalg",)
_PREFETCHED: list[bool] = []


def _prefetch_imports() -> None:
    """Start the background import of :data:`PREFETCH_MODULES` (once per process)."""
    import importlib
    import threading

    _PREFETCHED.append(True)

    def run() -> None:
        for name in PREFETCH_MODULES:
            try:
                importlib.import_module(name)
            except ImportError:  # the user of the module reports it when it needs it
                pass

    threading.Thread(target=run, name="tjff-prefetch", daemon=True).start()


class _IterationRecorder(ca.Callback):
    """IPOPT iteration callback: keeps the least-infeasible iterate (the 'best iterate')."""

    #: CPU time (``time.process_time()``) after which every solve stops at its next iteration
    #: (IPOPT ``User_Requested_Stop``; ``deadline_hit`` says so): a budget shared by all
    #: transcriptions, set by the elastic diagnosis around its checks (``None``: none)
    deadline: float | None = None
    #: the same on the wall clock (a ``time.perf_counter()`` value; ``None``: none)
    wall_deadline: float | None = None
    deadline_hit: bool = False
    #: wall-clock points (``time.perf_counter()`` values) of the early stop below, whatever the iteration
    #: count: past the first, stop if no iterate has come within ``stall_inf`` of feasibility, past the
    #: second if none within 1e-6 (``wall_stalled`` says so); after at least ``stall_wall_min_iter``
    #: iterations of this solve, or at once once a solve has been stopped so (``wall_stop_seen``) or past an
    #: optional third point; only
    #: where ``stall_after`` is set (the solve before a maneuver's diagnosis:
    #: :func:`tjff_ocp.ocp.diagnose.first_solve_wall` sets them; ``None``: none)
    stall_wall: tuple[float, ...] | None = None
    stall_wall_min_iter: int = 20
    wall_stop_seen: bool = False
    #: iterations of the solves under ``stall_wall`` so far (the library's start and the cold path's together)
    stall_wall_iterations: int = 0
    #: this solve is not stopped at the wall points (set per solve: its pre-solve converged, within
    #: :data:`tjff_ocp.ocp.solve.WALL_EXEMPT_INF` of feasibility)
    wall_exempt: bool = False
    #: start the background import of :data:`PREFETCH_MODULES` at the first iteration (set by the
    #: pre-solve, whose saddle check needs them)
    prefetch: bool = False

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
        #: stop the solve (IPOPT ``User_Requested_Stop``) if after this many iterations no iterate
        #: has come within ``stall_inf`` of feasibility, or after three times as many none within
        #: 1e-6, or after a third as many the infeasibility has not even halved from the start, is
        #: above 1e-2 and fell by less than 10 % over the last half of those iterations (no progress
        #: towards feasibility at all) (``None``: never); ``stalled`` says it did
        self.stall_after: int | None = getattr(self, "stall_after", None)
        self.stall_inf: float = getattr(self, "stall_inf", 1e-3)
        self.stalled = False
        self.wall_stalled = False
        self.infs: list[float] = []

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
        if self.prefetch and not _PREFETCHED:
            _prefetch_imports()
        if (_IterationRecorder.deadline is not None and time.process_time() > _IterationRecorder.deadline) or \
                (_IterationRecorder.wall_deadline is not None and time.perf_counter() > _IterationRecorder.wall_deadline):
            _IterationRecorder.deadline_hit = True
            return [1]
        x = np.asarray(arg[0]).ravel()
        g = np.asarray(arg[2]).ravel()
        inf = 0.0
        if g.size:
            inf = float(np.max(np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0), initial=0.0))
        inf = max(inf, float(np.max(np.maximum(np.maximum(self.lbx - x, x - self.ubx), 0.0), initial=0.0)))
        self.infs.append(inf)
        if inf <= self.best_inf:
            self.best_inf = inf
            self.best = {"x": x.copy(), "f": float(np.asarray(arg[1]).ravel()[0]), "g": g.copy(),
                         "lam_x": np.asarray(arg[3]).ravel().copy(), "lam_g": np.asarray(arg[4]).ravel().copy()}
        if self.stall_after is not None and ((self.n_calls > self.stall_after and self.best_inf > self.stall_inf) or
                                             (self.n_calls > 3 * self.stall_after and self.best_inf > 1e-6) or
                                             (self.n_calls > self.stall_after // 3 and
                                              self.best_inf > max(0.5 * self.infs[0], 1e-2) and
                                              inf > 0.9 * self.infs[self.n_calls // 2])):
            self.stalled = True
            return [1]  # non-zero: CasADi asks IPOPT to stop
        sw = _IterationRecorder.stall_wall
        if self.stall_after is not None and sw is not None and self.n_calls > 1:  # the first call is the start
            _IterationRecorder.stall_wall_iterations += 1
        if self.stall_after is not None and sw is not None and not self.wall_exempt:
            now = time.perf_counter()
            # no minimum of iterations once a solve was stopped so, or past the third point
            floor = 0 if _IterationRecorder.wall_stop_seen or (len(sw) > 2 and now > sw[2]) else self.stall_wall_min_iter
            if self.n_calls > floor and ((now > sw[0] and self.best_inf > self.stall_inf) or
                                         (now > sw[1] and self.best_inf > 1e-6)):
                self.stalled = self.wall_stalled = _IterationRecorder.wall_stop_seen = True
                return [1]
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

    def __init__(self, problem: OcpProblem, method: Method, meshes: list[np.ndarray] | None = None):
        t0 = time.perf_counter()
        self.problem = problem
        self.method = method
        self.meshes = _default_meshes(problem, method, meshes)
        self._build_layout()
        self._build_graph()
        self._solvers: dict[str, ca.Function] = {}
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
        asm = Assembler(self.n_w, self.n_p)
        p = asm.p
        rows = RowInfo()
        keys: list[np.ndarray] = []  # (phase, interval) sort key per row, in registration order
        self._bound_parts: list[Callable[[], tuple[np.ndarray, np.ndarray]]] = []
        scale_parts: list[np.ndarray] = []

        def register(fun: ca.Function, z_idx: np.ndarray, q, names: list[str], labels: list[str], phase: int,
                     taus: list[float], key: np.ndarray, row_scale: np.ndarray,
                     bounds: Callable[[], tuple[np.ndarray, np.ndarray]] | None) -> None:
            _, n = asm.add(fun, z_idx, q)
            assert len(names) == n == len(labels) == len(taus) == len(key) == len(row_scale), fun.name()
            rows.name.extend(names)
            rows.label.extend(labels)
            rows.phase.extend([phase] * n)
            rows.tau.extend(taus)
            rows.kind.extend([nm.split(".")[0] for nm in names])
            keys.append(np.asarray(key, dtype=int).reshape(-1, 2) if n else np.zeros((0, 2), dtype=int))
            scale_parts.append(np.asarray(row_scale, dtype=float))
            if bounds is not None and n:
                self._bound_parts.append(bounds)

        self._point_idx: list[dict[str, np.ndarray]] = []
        self._hull_states: list[np.ndarray] = []  # per phase: the states bounded by ``state_hull_bound`` rows
        for k, (ph, lay) in enumerate(zip(self.problem.phases, self.layouts)):
            N, nx, nu = lay.N, ph.nx, ph.nu
            xs, us, Ts = lay.x_scale, lay.u_scale, lay.T_scale
            fns = m.interval_functions(ph.f, xs)
            nd = fns.n_defects
            lx, lu = len(m.tau_x), len(m.tau_u)
            edges = np.concatenate([[0.0], np.cumsum(lay.fractions)])
            # ---- interval blocks: defects, path constraints at the interval's own control nodes, Lagrange
            own_u = list(range(m.stride_u))
            interval_funs: dict[tuple[int, ...], ca.Function] = {}
            for last in (False, True):
                inst = [N - 1] if last else list(range(N - 1))
                if not inst:
                    continue
                nodes = own_u + (list(range(m.stride_u, lu)) if last else [])
                # the last interval's block is the others' when it has no extra control nodes
                # (Radau): one function, so its derivatives are derived once (blocks.py memoizes
                # them on the function's serialization, which includes its name)
                fun = interval_funs.get(tuple(nodes))
                if fun is None:
                    fun = interval_funs[tuple(nodes)] = self._interval_block(ph, fns, xs, us, Ts, nodes,
                                                                            f"interval_{ph.name}_{int(last)}")
                z_idx = np.array([np.concatenate([lay.idx_X[:, m.x_block(i)].ravel(order="F"),
                                                  lay.idx_U[:, m.u_block(i)].ravel(order="F"), [lay.idx_T]])
                                  for i in inst])
                q = ca.reshape(p[[lay.p_slice.start + i for i in inst]], 1, len(inst))
                # the rows of one interval (defects, then the path rows at each node), repeated for
                # every instance (the same lists the row-by-row loop built, in a tenth of the time)
                path_rows = [(nloc, c, r) for nloc in nodes for c in ph.path for r in range(c.fun.size1_out(0))]
                n_def = nd * nx
                names = ([f"defect.{fns.defect_labels[col]}" for col in range(nd) for _ in range(nx)] +
                         [f"path.{c.name}" for _, c, _ in path_rows]) * len(inst)
                labels = ([ph.state_names[s] for _ in range(nd) for s in range(nx)] +
                          [c.labels[r] for _, c, r in path_rows]) * len(inst)
                scl = ([1.0] * n_def + [c.scale[r] for _, c, r in path_rows]) * len(inst)
                key = [(k, i) for i in inst for _ in range(n_def + len(path_rows))]
                taus = []
                for i in inst:
                    taus += [edges[i]] * n_def
                    taus += [edges[i] + lay.fractions[i] * m.tau_u[nloc] for nloc, _, _ in path_rows]

                def bnd(k=k, inst=inst, nodes=nodes, nx=nx, nd=nd):  # bound now: phases may differ in nx
                    ph_ = self.problem.phases[k]
                    lo, hi = [], []
                    for _ in inst:
                        lo.append(np.zeros(nx * nd))
                        hi.append(np.zeros(nx * nd))
                        for _n in nodes:
                            for c in ph_.path:
                                lo.append(c.lb / c.scale)
                                hi.append(c.ub / c.scale)
                    return np.concatenate(lo), np.concatenate(hi)

                register(fun, z_idx, q, names, labels, k, taus, key, scl, bnd)
            # ---- boundary points
            w0 = m.start_control_weights()
            pt_start = np.concatenate([lay.idx_X[:, 0], lay.idx_U[:, m.u_block(0)].ravel(order="F")])
            pt_end = np.concatenate([lay.idx_X[:, -1], lay.idx_U[:, -1]])
            self._point_idx.append({"start": pt_start, "end": pt_end, "T": np.array([lay.idx_T])})
            unpack_start = _point_unpacker(nx, nu, xs, us, w0)
            unpack_end = _point_unpacker(nx, nu, xs, us, np.array([1.0]))
            self._unpackers = getattr(self, "_unpackers", [])
            self._unpackers.append({"start": unpack_start, "end": unpack_end})
            if not np.allclose(w0, np.eye(len(w0))[0]):
                # the start control extrapolates the first control polynomial: bound it as well
                z = ca.SX.sym("z", lu * nu)
                ustart = ca.mtimes(ca.reshape(z, nu, lu), ca.DM(w0))
                fun = ca.Function(f"ustart_{ph.name}", [z, ca.SX.sym("q", 0)], [ustart, ca.SX(0)])
                register(fun, lay.idx_U[:, m.u_block(0)].ravel(order="F")[None, :], None,
                         ["start_control_bound"] * nu, list(ph.input_names), k, [0.0] * nu, [(k, 0)] * nu,
                         us, lambda k=k, us=us: (self.problem.phases[k].u_lb / us, self.problem.phases[k].u_ub / us))
            # control polynomials inside their bounds between the nodes, not only at them: the
            # interval's polynomial lies in the hull of its Bernstein coefficients, so bounding
            # those (linear in the node values) bounds the control the re-simulation, the
            # trajectory and the vehicle see (a clipped overshoot was a re-simulation error floor
            # that h-refinement did not lower)
            hull = _bernstein_rows(m.tau_u)
            if hull.shape[0]:
                for first in (True, False):
                    inst = [0] if first else list(range(1, N))
                    H = interval_hull_rows(hull, w0, first)
                    if not inst or not H.shape[0]:
                        continue
                    z = ca.SX.sym("z", lu * nu)
                    vals = ca.vec(ca.mtimes(ca.reshape(z, nu, lu), ca.DM(H.T)))  # (nu * n_rows)
                    fun = ca.Function(f"uhull_{ph.name}_{int(first)}", [z, ca.SX.sym("q", 0)], [vals, ca.SX(0)])
                    z_idx = np.array([lay.idx_U[:, m.u_block(i)].ravel(order="F") for i in inst])
                    nr = H.shape[0]
                    register(fun, z_idx, None, ["control_hull_bound"] * (nu * nr * len(inst)),
                             list(ph.input_names) * (nr * len(inst)), k,
                             [float(edges[i]) for i in inst for _ in range(nu * nr)],
                             [(k, i) for i in inst for _ in range(nu * nr)], np.tile(us, nr * len(inst)),
                             lambda k=k, us=us, n=nr * len(inst): (np.tile(self.problem.phases[k].u_lb / us, n),
                                                                   np.tile(self.problem.phases[k].u_ub / us, n)))
            # state polynomials inside the state bounds between the nodes, by the same rule as the
            # controls: the interval's state polynomial (through its start and collocation nodes)
            # lies in the hull of its Bernstein coefficients, linear in the node values; rows only
            # for the states with a finite bound (``bounded_states``, part of the cache key)
            xhull = state_hull_rows(m)
            bsel = bounded_states(ph)
            if xhull.shape[0] and bsel.size:
                nb, nr = bsel.size, xhull.shape[0]
                z = ca.SX.sym("z", nb * lx)
                vals = ca.vec(ca.mtimes(ca.reshape(z, nb, lx), ca.DM(xhull.T)))  # (nb * nr)
                fun = ca.Function(f"xhull_{ph.name}", [z, ca.SX.sym("q", 0)], [vals, ca.SX(0)])
                z_idx = np.array([lay.idx_X[bsel][:, m.x_block(i)].ravel(order="F") for i in range(N)])
                register(fun, z_idx, None, ["state_hull_bound"] * (nb * nr * N),
                         [ph.state_names[s] for s in bsel] * (nr * N), k,
                         [float(edges[i]) for i in range(N) for _ in range(nb * nr)],
                         [(k, i) for i in range(N) for _ in range(nb * nr)], np.tile(xs[bsel], nr * N),
                         lambda k=k, xs=xs, bsel=bsel, n=nr * N: (
                             np.tile(self.problem.phases[k].x_lb[bsel] / xs[bsel], n),
                             np.tile(self.problem.phases[k].x_ub[bsel] / xs[bsel], n)))
            self._hull_states.append(bsel if xhull.shape[0] else np.zeros(0, dtype=int))
            # path constraints at the phase start (node 0 and the start control): the interval
            # blocks carry them at the collocation points only
            if ph.path:
                z = ca.SX.sym("z", pt_start.size)
                xb, ub = unpack_start(z)
                vals = ca.vertcat(*[c.fun(xb, ub) / ca.DM(c.scale) for c in ph.path])
                fun = ca.Function(f"path_start_{ph.name}", [z, ca.SX.sym("q", 0)], [vals, ca.SX(0)])
                names_s, labels_s, scl_s = [], [], []
                for c in ph.path:
                    names_s += [f"path.{c.name}"] * c.fun.size1_out(0)
                    labels_s += list(c.labels)
                    scl_s += list(c.scale)
                register(fun, pt_start[None, :], None, names_s, labels_s, k, [0.0] * len(names_s),
                         [(k, 0)] * len(names_s), np.asarray(scl_s),
                         lambda k=k: (np.concatenate([c.lb / c.scale for c in self.problem.phases[k].path]),
                                      np.concatenate([c.ub / c.scale for c in self.problem.phases[k].path])))
            for j, c in enumerate(ph.boundary):
                nc = c.fun.size1_out(0)
                unp = unpack_start if c.where == "start" else unpack_end
                idx = pt_start if c.where == "start" else pt_end
                z = ca.SX.sym("z", idx.size)
                xb, ub = unp(z)
                fun = ca.Function(f"bc_{ph.name}_{c.name}", [z, ca.SX.sym("q", 0)],
                                  [c.fun(xb, ub) / ca.DM(c.scale), ca.SX(0)])
                itv = 0 if c.where == "start" else N - 1
                register(fun, idx[None, :], None, [f"boundary.{c.where}.{c.name}"] * nc, list(c.labels), k,
                         [0.0 if c.where == "start" else 1.0] * nc, [(k, itv)] * nc, c.scale,
                         lambda k=k, j=j: (self.problem.phases[k].boundary[j].lb / self.problem.phases[k].boundary[j].scale,
                                           self.problem.phases[k].boundary[j].ub / self.problem.phases[k].boundary[j].scale))
            # ---- control smoothness (pairs of consecutive control nodes)
            nU = lay.idx_U.shape[1]
            if ph.smoothness and nU > 1:
                tau_u = m.node_tau(lay.fractions, "u")
                mid = 0.5 * (tau_u[1:] + tau_u[:-1])
                itv = np.clip(np.searchsorted(edges, mid, side="right") - 1, 0, N - 1)
                coef = np.diff(tau_u) / lay.fractions[itv]
                z = ca.SX.sym("z", 2 * nu + 1)
                q = ca.SX.sym("q", 2)
                J_s = ca.SX(0)
                for weight, idx in ph.smoothness:
                    d = (z[nu:2 * nu] - z[:nu])[list(idx)]
                    J_s = J_s + weight * ca.sumsqr(d) / (q[0] * q[1] * z[2 * nu] * Ts)
                fun = ca.Function(f"smooth_{ph.name}", [z, q], [ca.SX(0, 1), J_s])
                z_idx = np.column_stack([lay.idx_U[:, :-1].T, lay.idx_U[:, 1:].T, np.full(nU - 1, lay.idx_T)])
                qv = ca.vertcat(ca.reshape(p[[lay.p_slice.start + int(i) for i in itv]], 1, nU - 1),
                                ca.DM(coef).T)
                register(fun, z_idx, qv, [], [], k, [], np.zeros((0, 2)), np.zeros(0), None)

        # ---- linkages and events
        for jl, lk in enumerate(self.problem.linkages):
            pa, pb = self.problem.phases[lk.a], self.problem.phases[lk.b]
            la, lb_ = self.layouts[lk.a], self.layouts[lk.b]
            ia = [pa.state_index(s) for s in lk.states]
            ib = [pb.state_index(s) for s in lk.states]
            z = ca.SX.sym("z", pa.nx + pb.nx)
            xa = z[:pa.nx] * ca.DM(la.x_scale)
            xb = z[pa.nx:] * ca.DM(lb_.x_scale)
            sc = la.x_scale[ia]
            fun = ca.Function(f"link_{jl}", [z, ca.SX.sym("q", 0)], [(xb[ib] - xa[ia]) / ca.DM(sc), ca.SX(0)])
            nr = len(ia)
            register(fun, np.concatenate([la.idx_X[:, -1], lb_.idx_X[:, 0]])[None, :], None,
                     [f"linkage.{pa.name}->{pb.name}"] * nr, list(lk.states), lk.b, [0.0] * nr,
                     [(lk.a, la.N)] * nr, sc,
                     lambda jl=jl, sc=sc: (self.problem.linkages[jl].offset / sc, self.problem.linkages[jl].offset / sc))
        for je, e in enumerate(self.problem.events):
            idx = np.concatenate([self._point_idx[pi][wh] for pi, wh in e.refs])
            z = ca.SX.sym("z", idx.size)
            args, off = [], 0
            for pi, wh in e.refs:
                n = self._point_idx[pi][wh].size
                args.extend(self._unpackers[pi][wh](z[off:off + n]))
                off += n
            nc = e.fun.size1_out(0)
            fun = ca.Function(f"event_{je}", [z, ca.SX.sym("q", 0)], [e.fun(*args) / ca.DM(e.scale), ca.SX(0)])
            last = max(pi for pi, _ in e.refs)
            register(fun, idx[None, :], None, [f"event.{e.name}"] * nc, list(e.labels), e.refs[0][0],
                     [0.0 if e.refs[0][1] == "start" else 1.0] * nc, [(last, self.layouts[last].N)] * nc, e.scale,
                     lambda je=je: (self.problem.events[je].lb / self.problem.events[je].scale,
                                    self.problem.events[je].ub / self.problem.events[je].scale))
        for jm, mt in enumerate(self.problem.mayer):
            if mt.fun is None:
                pi = mt.refs[0][0]
                z = ca.SX.sym("z", 1)
                fun = ca.Function(f"mayer_{jm}", [z, ca.SX.sym("q", 0)],
                                  [ca.SX(0, 1), mt.weight * self.layouts[pi].T_scale * z])
                idx = np.array([self.layouts[pi].idx_T])
            else:
                idx = np.concatenate([self._point_idx[pi][wh] for pi, wh in mt.refs])
                z = ca.SX.sym("z", idx.size)
                args, off = [], 0
                for pi, wh in mt.refs:
                    n = self._point_idx[pi][wh].size
                    args.extend(self._unpackers[pi][wh](z[off:off + n]))
                    off += n
                fun = ca.Function(f"mayer_{jm}", [z, ca.SX.sym("q", 0)], [ca.SX(0, 1), mt.weight * mt.fun(*args)])
            register(fun, idx[None, :], None, [], [], 0, [], np.zeros((0, 2)), np.zeros(0), None)

        key_arr = np.concatenate(keys) if keys else np.zeros((0, 2), dtype=int)
        perm = np.lexsort((key_arr[:, 1], key_arr[:, 0])) if len(key_arr) else np.zeros(0, dtype=int)
        self._perm = perm
        self.g_scale = np.concatenate(scale_parts)[perm] if len(perm) else np.zeros(0)
        self.rows = RowInfo(name=[rows.name[i] for i in perm], label=[rows.label[i] for i in perm],
                            phase=[rows.phase[i] for i in perm], tau=[rows.tau[i] for i in perm],
                            kind=[rows.kind[i] for i in perm])
        built = asm.build(perm)
        self.n_g = asm.n_g
        self.nlp = {"x": asm.w, "p": p, "f": built["f"], "g": built["g"]}
        self._derivatives = {k: built[k] for k in ("grad_f", "jac_g", "hess_lag")}
        wu = asm.w * ca.DM(self.w_scale)
        outs = []
        for lay, ph in zip(self.layouts, self.problem.phases):
            outs += [wu[lay.idx_T], ca.reshape(wu[lay.idx_X.ravel(order="F").tolist()], ph.nx, lay.idx_X.shape[1]),
                     ca.reshape(wu[lay.idx_U.ravel(order="F").tolist()], ph.nu, lay.idx_U.shape[1])]
        self._unpack = ca.Function("unpack", [asm.w], outs)

    def _interval_block(self, ph: Phase, fns, xs: np.ndarray, us: np.ndarray, Ts: float, nodes: list[int],
                        name: str) -> ca.Function:
        """One interval: z = [vec(X block), vec(U block), T] (scaled), q = [fraction] ->
        (defects and path rows at ``nodes``, Lagrange quadrature)."""
        m = self.method
        nx, nu = ph.nx, ph.nu
        lx, lu = len(m.tau_x), len(m.tau_u)
        z = ca.SX.sym("z", nx * lx + nu * lu + 1)
        q = ca.SX.sym("q", 1)
        X = ca.reshape(z[:nx * lx], nx, lx) * ca.repmat(ca.DM(xs), 1, lx)
        U = ca.reshape(z[nx * lx:nx * lx + nu * lu], nu, lu) * ca.repmat(ca.DM(us), 1, lu)
        T = z[-1] * Ts
        h = T * q[0]
        if isinstance(m, Radau):
            D = fns.defect(X, U, h)
            Xu = X[:, 1:]
        elif not m.compressed:
            F = ca.horzcat(*[ph.f(X[:, j], U[:, j]) for j in range(3)])
            D = fns.defect(X, F, U, h)
            Xu = X
        else:
            F = ca.horzcat(ph.f(X[:, 0], U[:, 0]), ph.f(X[:, 1], U[:, 2]))
            D, xm = fns.defect(X, F, U, h)
            Xu = ca.horzcat(X[:, 0], xm, X[:, 1])
        rows = [ca.vec(D)]
        for n in nodes:
            for c in ph.path:
                rows.append(c.fun(Xu[:, n], U[:, n]) / ca.DM(c.scale))
        wq, _ = m.quadrature_weights()
        J = ca.SX(0)
        for t in ph.lagrange:
            J = J + t.weight * h * sum(float(wq[j]) * t.fun(Xu[:, j], U[:, j]) for j in range(lu))
        return ca.Function(name, [z, q], [ca.vertcat(*rows), J])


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
        for k, (ph, lay) in enumerate(zip(self.problem.phases, self.layouts)):
            lo, hi = ph.duration.bounds
            lbx[lay.idx_T], ubx[lay.idx_T] = lo, hi
            nX = lay.idx_X.shape[1]
            xl = np.repeat(ph.x_lb[:, None], nX, 1)
            xu = np.repeat(ph.x_ub[:, None], nX, 1)
            xl[:, 0] = np.maximum(xl[:, 0], ph.x0_lb)
            xu[:, 0] = np.minimum(xu[:, 0], ph.x0_ub)
            xl[:, -1] = np.maximum(xl[:, -1], ph.xf_lb)
            xu[:, -1] = np.minimum(xu[:, -1], ph.xf_ub)
            # interior state nodes of the hull-bounded states: convex combinations of the Bernstein
            # coefficients (rows ``state_hull_bound``), not bounded twice (as the controls)
            hs, cols = self._hull_states[k], _interior_x_columns(self.method, lay.N)
            xl[np.ix_(hs, cols)], xu[np.ix_(hs, cols)] = -np.inf, np.inf
            for arr_l, arr_u, i_start, i_end, what in ((xl[:, 0], xu[:, 0], ph.x0_lb, ph.x0_ub, "initial"),
                                                        (xl[:, -1], xu[:, -1], ph.xf_lb, ph.xf_ub, "final")):
                bad = np.nonzero(arr_l > arr_u)[0]
                if bad.size:
                    i = int(bad[0])
                    raise ValueError(f"phase {ph.name!r}: {what} value of {ph.state_names[i]} "
                                     f"[{i_start[i]}, {i_end[i]}] lies outside its bounds [{ph.x_lb[i]}, {ph.x_ub[i]}]")
            lbx[lay.idx_X], ubx[lay.idx_X] = xl, xu
            nU = lay.idx_U.shape[1]
            ul = np.repeat(ph.u_lb[:, None], nU, 1)
            uu = np.repeat(ph.u_ub[:, None], nU, 1)
            # control nodes inside an interval are convex combinations of its Bernstein
            # coefficients, which carry the bounds (rows ``control_hull_bound``): bounding them
            # again would make a bang arc's active constraints linearly dependent
            cols = _interior_u_columns(self.method, lay.N)
            ul[:, cols], uu[:, cols] = -np.inf, np.inf
            lbx[lay.idx_U], ubx[lay.idx_U] = ul, uu
        lbx /= self.w_scale
        ubx /= self.w_scale
        lg, ug = [], []
        for fn in self._bound_parts:
            lo, hi = fn()
            lg.append(np.asarray(lo, dtype=float))
            ug.append(np.asarray(hi, dtype=float))
        lbg = np.concatenate(lg)[self._perm] if lg else np.zeros(0)
        ubg = np.concatenate(ug)[self._perm] if ug else np.zeros(0)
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
        opts.update(self._derivatives)  # block-assembled derivatives: nlpsol does no AD of its own
        s = ca.nlpsol("solver", "ipopt", self.nlp, opts)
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
        h.update(bounded_states(ph).tobytes())  # which states carry hull rows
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


def _interior_u_columns(method: Method, N: int) -> np.ndarray:
    """Control-node columns strictly inside their interval, bounded through the Bernstein rows
    (empty when the method has none)."""
    tau = np.asarray(method.tau_u, dtype=float)
    if not _bernstein_rows(tau).shape[0]:
        return np.zeros(0, dtype=int)
    inner = np.nonzero((tau > 1e-12) & (tau < 1.0 - 1e-12))[0]
    return np.array([i * method.stride_u + j for i in range(N) for j in inner], dtype=int)


def bounded_states(ph: Phase) -> np.ndarray:
    """Indices of the states of ``ph`` with a finite lower or upper bound."""
    return np.nonzero(np.isfinite(ph.x_lb) | np.isfinite(ph.x_ub))[0]


def state_hull_rows(method: Method) -> np.ndarray:
    """Weights on an interval's state nodes (``method.tau_x``) giving the Bernstein coefficients of
    its state polynomial that are not node values, ``(n_rows, len(tau_x))``: Radau's state is the
    Lagrange polynomial through those nodes, so the rows are linear and bounding them (with the
    nodes at tau = 0 and 1) keeps the state inside its bounds between the nodes. Empty for
    Hermite-Simpson, whose cubic depends on the dynamics at the nodes (its state bounds hold at
    the nodes, ``bound_excess`` reports between them)."""
    if not isinstance(method, Radau):
        return np.zeros((0, len(method.tau_x)))
    return _bernstein_rows(method.tau_x)


def _interior_x_columns(method: Method, N: int) -> np.ndarray:
    """State-node columns strictly inside their interval, bounded through the ``state_hull_bound``
    rows for the bounded states (empty when the method has none)."""
    tau = np.asarray(method.tau_x, dtype=float)
    if not state_hull_rows(method).shape[0]:
        return np.zeros(0, dtype=int)
    inner = np.nonzero((tau > 1e-12) & (tau < 1.0 - 1e-12))[0]
    return np.array([i * method.stride_x + j for i in range(N) for j in inner], dtype=int)


def interval_hull_rows(hull: np.ndarray, w0: np.ndarray, first: bool) -> np.ndarray:
    """The Bernstein rows bounded on one interval: all of ``hull``, except on a phase's first interval
    when the start control extrapolates that polynomial (``w0`` not the unit vector) and the first row
    is that extrapolation, which the start-control bound already carries."""
    if first and hull.shape[0] and not np.allclose(w0, np.eye(len(w0))[0]) and np.allclose(hull[0], w0):
        return hull[1:]
    return hull


def _bernstein_rows(tau_u: np.ndarray) -> np.ndarray:
    """Weights on an interval's control nodes giving the Bernstein coefficients of its control
    polynomial on [0, 1] that are not node values themselves, ``(n_rows, len(tau_u))``.

    The polynomial through the nodes lies in the convex hull of its Bernstein coefficients, so
    bounding these rows (and the nodes at tau = 0 or 1, which are coefficients themselves) keeps
    the whole polynomial inside the bounds.
    """
    from math import comb

    tau = np.asarray(tau_u, dtype=float)
    n = tau.size - 1
    if n < 1:
        return np.zeros((0, tau.size))
    V = np.array([[comb(n, j) * t ** j * (1.0 - t) ** (n - j) for j in range(n + 1)] for t in tau])
    M = np.linalg.inv(V)
    M[np.abs(M) < 1e-13] = 0.0
    unit = [np.count_nonzero(np.abs(r) > 1e-12) == 1 and np.isclose(np.max(np.abs(r)), 1.0) for r in M]
    return M[[not u for u in unit]]


def _point_unpacker(nx: int, nu: int, xs: np.ndarray, us: np.ndarray, weights: np.ndarray):
    """(x, u) of a boundary point from its scaled variables z = [x, vec(U block)]; u = U @ weights."""
    n_u = len(weights)

    def unpack(z):
        x = z[:nx] * ca.DM(xs)
        U = ca.reshape(z[nx:nx + nu * n_u], nu, n_u) * ca.repmat(ca.DM(us), 1, n_u)
        return x, ca.mtimes(U, ca.DM(weights))

    return unpack
