"""The stage-wise layout of a transcribed problem, for FATROP (a structure-exploiting interior-point
solver shipped in the casadi wheel), and the same NLP for IPOPT.

FATROP solves optimal-control NLPs of the form (one *stage* per collocation interval)::

    min  sum_k  l_k(s_k, v_k)
    s.t. s_{k+1} = F_k(s_k, v_k)          (gap-closing rows, explicit in s_{k+1})
         lb <= h_k(s_k, v_k) <= ub       (stage constraints: only stage k's variables)

and factorizes its KKT system stage by stage (a Riccati recursion) instead of as one sparse matrix.
CasADi's structure detection (``structure_detection: auto``) finds the stages from the Jacobian if
the variables are ordered ``s_0, v_0, s_1, v_1, ...`` and every stage's gap rows come first.

Layout (Radau collocation of degree ``d``; every variable scaled by the engine's nominal magnitudes):

* stage state of interval ``i`` of a phase: ``s = [x_i, T, u_prev]``: the state at the interval
  start, the phase duration (a constant state) and the previous interval's last control node (only
  the control-smoothness term couples consecutive intervals; carrying that node keeps every cost
  term inside one stage; zero at a phase start);
* stage control: ``v = [X_i1..X_id, U_i1..U_id]``, the collocation states (the last one is the
  interval end) and the LGR control nodes; the last interval of a phase that is followed by another
  one also carries the next phase's duration and the next phase's start states that are not
  linked to this phase's end;
* gap rows: inside a phase ``s_{i+1} = [X_id, T, U_id]``; at a phase switch
  ``s' = [X_end + offset (linked states) | free start states, T', 0]``: the phase switch is the gap
  between the last stage of one phase and the first stage of the next, so events at the end of a
  phase (boundary constraints at the surface) are constraints of that phase's last stage;
* stage constraints: the collocation defects and path rows of the interval (the engine's equations,
  same Radau coefficients, same scaling), the path rows at the phase start (node 0 with the
  extrapolated start control, as the engine has them), the start-control bound and start boundary constraints
  (first interval), the end boundary constraints (last interval), the control and state hull rows
  (Bernstein coefficients, as the engine's); variable bounds stay ``lbx/ubx``.
  A terminal stage ``[x_N, T, u_prev]`` carries the end state of the last phase (a state-only
  terminal stage ``[x_N]`` needed 4x more FATROP iterations on the underwater transit: 301 vs 70).

The discrete equations and the objective are those of :class:`~tjff_ocp.ocp.transcription.Transcription`
(same node values, same quadrature and smoothness terms), so the optimum is the same NLP optimum;
only the variable order, the copies tied by gap rows, and the bound placement differ.

:class:`CondensedTranscription` (``layout: condensed``) is the same NLP with the collocation states
eliminated inside each stage (Newton on the defects inside every evaluation, exact derivatives by
the implicit-function theorem): a stage of ``nx + 1 + nu`` states and ``d nu`` controls.

Not laid out (a one-line :class:`StagewiseUnsupported`): Hermite-Simpson, event constraints or
Mayer terms that couple points of different stages, linkages between non-consecutive phases.
"""
from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np

from tjff_ocp.errors import TjffError
from tjff_ocp.ocp.methods import Method, Radau
from tjff_ocp.ocp.problem import OcpProblem, Phase
from tjff_ocp.ocp.transcription import (PhaseLayout, RowInfo, _bernstein_rows, _default_meshes, _interior_u_columns,
                                        bounded_states, interval_hull_rows, state_hull_rows)

__all__ = ["StagewiseTranscription", "CondensedTranscription", "StagewiseUnsupported", "transcribe_stagewise",
           "check_stagewise", "DEFAULT_FATROP", "LAYOUTS", "fatrop_status", "clear_stagewise_cache"]

#: stage layouts for FATROP: ``"stagewise"`` (collocation states as stage controls, the default) and
#: ``"condensed"`` (collocation states eliminated inside each stage; :class:`CondensedTranscription`).
#: Chosen with the FATROP option ``layout`` (``solve(..., fatrop_options={"layout": "condensed"})``).
LAYOUTS = ("stagewise", "condensed")

#: FATROP defaults (overridden by the user's ``fatrop`` options).
DEFAULT_FATROP: dict[str, Any] = {
    "tol": 1e-8,
    "mu_init": 1e-1,
    "max_iter": 3000,
    "print_level": 5,
}

#: the inactive bound [scaled] that gives an inequality-free NLP one inequality (see ``bounds``)
_WIDE = 1e8

_CACHE: "OrderedDict[str, StagewiseTranscription]" = OrderedDict()
_CACHE_SIZE = 8


class StagewiseUnsupported(TjffError):
    """The problem cannot be laid out stage by stage (the message says why, in one line)."""


def clear_stagewise_cache() -> None:
    """Forget all cached stage-wise transcriptions."""
    _CACHE.clear()


def check_stagewise(problem: OcpProblem, method: Method) -> None:
    """Raise :class:`StagewiseUnsupported` (one line, naming what and why) if ``problem`` cannot be
    laid out stage by stage with ``method``."""
    why = "use solver: ipopt for this problem"
    if not isinstance(method, Radau):
        raise StagewiseUnsupported(f"solver fatrop: the stage-wise layout needs Radau collocation "
                                   f"(transcription.method: radau), got {method.kind}; {why}")
    seen: set[int] = set()
    for lk in problem.linkages:
        if lk.b != lk.a + 1:
            raise StagewiseUnsupported(
                f"solver fatrop: linkage {problem.phases[lk.a].name!r} -> {problem.phases[lk.b].name!r} joins "
                f"non-consecutive phases, which are not neighbouring stages; {why}")
        if lk.b in seen:
            raise StagewiseUnsupported(f"solver fatrop: phase {problem.phases[lk.b].name!r} has more than one "
                                       f"incoming linkage; {why}")
        seen.add(lk.b)
    for e in problem.events:
        if len(set(e.refs)) != 1:
            raise StagewiseUnsupported(
                f"solver fatrop: event constraint {e.name!r} couples points {list(e.refs)} that lie in different "
                f"stages (a stage-wise NLP allows constraints on one stage only); {why}")
    for mt in problem.mayer:
        if mt.fun is not None and len(set(mt.refs)) != 1:
            raise StagewiseUnsupported(
                f"solver fatrop: Mayer term {mt.name!r} couples points {list(mt.refs)} of different stages; {why}")


def fatrop_status(stats: dict[str, Any], max_iter: int | None = None) -> tuple[str, bool]:
    """(status text, converged) from a FATROP ``solver.stats()`` (FATROP 1.1.8 reports return flag
    1 both for the iteration limit and for other failures: the iteration count tells them apart)."""
    ok = bool(stats.get("success", False))
    unified = str(stats.get("unified_return_status", ""))
    flag = stats.get("return_status", stats.get("fatrop", {}).get("return_flag", "?"))
    if ok:
        return "FATROP_Solve_Succeeded", True
    if unified.endswith("LIMITED") or (max_iter is not None and int(stats.get("iter_count", 0)) >= max_iter):
        return "FATROP_Maximum_Iterations_Exceeded", False
    return f"FATROP_Failed(return_flag={flag})", False


@dataclass
class _PhaseStages:
    """Variable indices of one phase's stages (unscaled meaning, scaled storage)."""

    sx: list[np.ndarray] = field(default_factory=list)   # stage state x (nx,) per stage (incl. terminal)
    sT: list[int] = field(default_factory=list)          # stage duration copy
    sup: list[np.ndarray] = field(default_factory=list)  # stage previous-control copy (nu,)
    vX: list[np.ndarray] = field(default_factory=list)   # (nx, d) collocation states per interval
    vU: list[np.ndarray] = field(default_factory=list)   # (nu, d) control nodes per interval
    sw_T: int = -1                                        # next phase's duration (last interval's control)
    sw_free: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # next phase's free start states
    free_states: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # which states of the next phase
    stage0: int = 0                                       # global stage index of the first interval


class StagewiseTranscription:
    """A problem transcribed by Radau collocation and laid out stage by stage (see the module doc).

    It offers the interface :func:`tjff_ocp.ocp.solve` uses of a
    :class:`~tjff_ocp.ocp.transcription.Transcription` (``layouts``, ``bounds``, ``parameters``,
    ``pack``, ``unpack``, ``rows``, ``g_scale``, ``w_scale``, ``layout_key``, ``solver``), so the
    solution, the re-simulation check, the failure report and the output files are the same.
    Use :func:`transcribe_stagewise` (cached) rather than the constructor.
    """

    kind = "stagewise"

    def __init__(self, problem: OcpProblem, method: Method, meshes: list[np.ndarray] | None = None):
        check_stagewise(problem, method)
        t0 = time.perf_counter()
        self.problem = problem
        self.method: Radau = method  # type: ignore[assignment]
        self.meshes = _default_meshes(problem, method, meshes)
        self._build_layout()
        self._build_graph()
        self._solvers: dict[str, ca.Function] = {}
        self.recorder = None  # FATROP has no iteration callback: the final iterate is reported
        self.graph_time = time.perf_counter() - t0
        self.solver_build_time = 0.0
        self.last_solver = ""

    # ------------------------------------------------------------------------------------------
    # layout
    # ------------------------------------------------------------------------------------------
    def _build_layout(self) -> None:
        d = self.method.degree
        phases = self.problem.phases
        n_ph = len(phases)
        counter = 0
        scale: list[np.ndarray] = []
        self.layouts: list[PhaseLayout] = []
        self.stages: list[_PhaseStages] = []
        self._incoming = {lk.b: lk for lk in self.problem.linkages}
        n_stage = 0
        p_counter = 0

        def take(n: int, s: np.ndarray | float) -> np.ndarray:
            nonlocal counter
            idx = np.arange(counter, counter + n)
            counter += n
            scale.append(np.broadcast_to(np.asarray(s, dtype=float), (n,)).copy())
            return idx

        for k, (ph, fr) in enumerate(zip(phases, self.meshes)):
            N = len(fr)
            nx, nu = ph.nx, ph.nu
            xs, us = ph.x_scale(), ph.u_scale()
            Ts = max(ph.duration.initial_guess, 1e-3)
            st = _PhaseStages(stage0=n_stage)
            last_phase = k == n_ph - 1
            for i in range(N):
                st.sx.append(take(nx, xs))
                st.sT.append(int(take(1, Ts)[0]))
                st.sup.append(take(nu, us))
                st.vX.append(take(nx * d, np.tile(xs, d)).reshape(d, nx).T)
                st.vU.append(take(nu * d, np.tile(us, d)).reshape(d, nu).T)
                if i == N - 1 and not last_phase:
                    nxt = phases[k + 1]
                    lk = self._incoming.get(k + 1)
                    linked = set(nxt.state_index(s) for s in lk.states) if lk is not None else set()
                    st.free_states = np.array([j for j in range(nxt.nx) if j not in linked], dtype=int)
                    Ts_next = max(nxt.duration.initial_guess, 1e-3)
                    st.sw_T = int(take(1, Ts_next)[0])
                    st.sw_free = take(st.free_states.size, nxt.x_scale()[st.free_states])
                n_stage += 1
            if last_phase:  # terminal stage: the end state of the last phase
                st.sx.append(take(nx, xs))
                st.sT.append(int(take(1, Ts)[0]))
                st.sup.append(take(nu, us))
                n_stage += 1
            # the engine's node layout, pointing at one copy of each node value
            nX, nU = N * d + 1, N * d
            idx_X = np.zeros((nx, nX), dtype=int)
            idx_U = np.zeros((nu, nU), dtype=int)
            for i in range(N):
                idx_X[:, i * d] = st.sx[i]
                idx_X[:, i * d + 1:i * d + d] = st.vX[i][:, :d - 1]
                idx_U[:, i * d:i * d + d] = st.vU[i]
            idx_X[:, N * d] = st.sx[N] if last_phase else st.vX[N - 1][:, d - 1]
            self.layouts.append(PhaseLayout(N=N, fractions=np.asarray(fr, float), idx_T=st.sT[0], idx_X=idx_X,
                                            idx_U=idx_U, x_scale=xs, u_scale=us, T_scale=Ts,
                                            p_slice=slice(p_counter, p_counter + N)))
            p_counter += N
            self.stages.append(st)
        self.n_w = counter
        self.n_p = p_counter
        self.n_stages = n_stage
        self.w_scale = np.concatenate(scale)

    # ------------------------------------------------------------------------------------------
    # symbolic NLP (expanded SX; nlpsol derives it)
    # ------------------------------------------------------------------------------------------
    def _build_graph(self) -> None:
        m = self.method
        d = m.degree
        w = ca.SX.sym("w", self.n_w)
        p = ca.SX.sym("p", self.n_p)
        g_parts: list[ca.SX] = []
        f_total = ca.SX(0)
        rows = RowInfo()
        keys: list[tuple[int, int]] = []
        scales: list[float] = []
        self._bound_parts: list[Callable[[], tuple[np.ndarray, np.ndarray]]] = []
        self._hull_states: list[np.ndarray] = []  # per phase: the states bounded by ``state_hull_bound`` rows
        phases = self.problem.phases

        def add(fun: ca.Function, z_idx: np.ndarray, q, names, labels, phase, taus, stage_sub, row_scale, bounds):
            nonlocal f_total
            z_idx = np.atleast_2d(np.asarray(z_idx, dtype=int))
            n_inst = z_idx.shape[0]
            Z = ca.reshape(w[z_idx.ravel().tolist()], z_idx.shape[1], n_inst)
            Q = ca.SX(0, n_inst) if q is None else q
            G, F = fun.map(n_inst)(Z, Q)
            ng = fun.size1_out(0)
            if ng:
                g_parts.append(ca.vec(G))
            f_total = f_total + ca.sum2(F)
            n = ng * n_inst
            assert len(names) == n == len(labels) == len(taus) == len(stage_sub) == len(row_scale), fun.name()
            rows.name.extend(names)
            rows.label.extend(labels)
            rows.phase.extend([phase] * n)
            rows.tau.extend(taus)
            rows.kind.extend([nm.split(".")[0] for nm in names])
            keys.extend(stage_sub)
            scales.extend(float(s) for s in row_scale)
            if bounds is not None and n:
                self._bound_parts.append(bounds)

        for k, (ph, lay, st) in enumerate(zip(phases, self.layouts, self.stages)):
            N, nx, nu = lay.N, ph.nx, ph.nu
            xs, us, Ts = lay.x_scale, lay.u_scale, lay.T_scale
            edges = np.concatenate([[0.0], np.cumsum(lay.fractions)])
            last_phase = k == len(phases) - 1
            fns = m.interval_functions(ph.f, xs)
            # ---- interval blocks: defects, path rows at the LGR nodes, Lagrange quadrature
            fun = _interval_block(ph, fns, m, xs, us, Ts, f"sw_interval_{ph.name}")
            z_idx = np.array([np.concatenate([st.sx[i], st.vX[i].ravel(order="F"), st.vU[i].ravel(order="F"),
                                              [st.sT[i]]]) for i in range(N)])
            q = ca.reshape(p[[lay.p_slice.start + i for i in range(N)]], 1, N)
            names, labels, taus, ss, scl = [], [], [], [], []
            for i in range(N):
                for col in range(fns.n_defects):
                    for s in range(nx):
                        names.append(f"defect.{fns.defect_labels[col]}")
                        labels.append(ph.state_names[s])
                        taus.append(edges[i])
                        ss.append((st.stage0 + i, 1))
                        scl.append(1.0)
                for j in range(d):
                    for c in ph.path:
                        for r in range(c.fun.size1_out(0)):
                            names.append(f"path.{c.name}")
                            labels.append(c.labels[r])
                            taus.append(edges[i] + lay.fractions[i] * m.tau_u[j])
                            ss.append((st.stage0 + i, 1))
                            scl.append(c.scale[r])

            def bnd(k=k, N=N, nx=nx):
                ph_ = self.problem.phases[k]
                lo, hi = [], []
                for _ in range(N):
                    lo.append(np.zeros(nx * fns.n_defects))
                    hi.append(np.zeros(nx * fns.n_defects))
                    for _j in range(d):
                        for c in ph_.path:
                            lo.append(c.lb / c.scale)
                            hi.append(c.ub / c.scale)
                return np.concatenate(lo), np.concatenate(hi)

            add(fun, z_idx, q, names, labels, k, taus, ss, scl, bnd)
            # ---- gap rows inside the phase: s_{i+1} = [X_id, T, U_id]
            n_in = N if last_phase else N - 1
            if n_in:
                ns = nx + 1 + nu
                z = ca.SX.sym("z", 2 * ns)
                gap = ca.Function(f"sw_gap_{ph.name}", [z, ca.SX.sym("q", 0)], [z[:ns] - z[ns:], ca.SX(0)])
                z_idx = np.array([np.concatenate([st.sx[i + 1], [st.sT[i + 1]], st.sup[i + 1],
                                                  st.vX[i][:, d - 1], [st.sT[i]], st.vU[i][:, d - 1]])
                                  for i in range(n_in)])
                names, labels, taus, ss = [], [], [], []
                for i in range(n_in):
                    names += ["gap.state"] * nx + ["gap.duration"] + ["gap.previous_control"] * nu
                    labels += list(ph.state_names) + ["T"] + list(ph.input_names)
                    taus += [edges[i + 1]] * ns
                    ss += [(st.stage0 + i, 0)] * ns
                add(gap, z_idx, None, names, labels, k, taus, ss, np.ones(ns * n_in),
                    lambda ns=ns, n_in=n_in: (np.zeros(ns * n_in), np.zeros(ns * n_in)))
            # ---- phase switch: the gap from this phase's last interval into the next phase's first stage
            if not last_phase:
                self._switch_gap(add, k)
            # ---- start control bound and boundary constraints
            w0 = m.start_control_weights()
            if not np.allclose(w0, np.eye(d)[0]):
                z = ca.SX.sym("z", d * nu)
                ustart = ca.mtimes(ca.reshape(z, nu, d), ca.DM(w0))
                fun = ca.Function(f"sw_ustart_{ph.name}", [z, ca.SX.sym("q", 0)], [ustart, ca.SX(0)])
                add(fun, st.vU[0].ravel(order="F")[None, :], None, ["start_control_bound"] * nu,
                    list(ph.input_names), k, [0.0] * nu, [(st.stage0, 1)] * nu, us,
                    lambda k=k, us=us: (self.problem.phases[k].u_lb / us, self.problem.phases[k].u_ub / us))
            if ph.path:  # path constraints at the phase start (node 0 with the start control)
                idx, unp, stage = self._point(k, "start")
                z = ca.SX.sym("z", idx.size)
                xb, ub = unp(z)
                fun = ca.Function(f"sw_path_start_{ph.name}", [z, ca.SX.sym("q", 0)],
                                  [ca.vertcat(*[c.fun(xb, ub) / ca.DM(c.scale) for c in ph.path]), ca.SX(0)])
                nm, lb_, sc = [], [], []
                for c in ph.path:
                    nm += [f"path.{c.name}"] * c.fun.size1_out(0)
                    lb_ += list(c.labels)
                    sc += list(c.scale)
                add(fun, idx[None, :], None, nm, lb_, k, [0.0] * len(nm), [(stage, 1)] * len(nm), sc,
                    lambda k=k: (np.concatenate([c.lb / c.scale for c in self.problem.phases[k].path]),
                                 np.concatenate([c.ub / c.scale for c in self.problem.phases[k].path])))
            # control polynomials bounded between the nodes (as in the engine's transcription)
            hull = _bernstein_rows(m.tau_u)
            for i in range(N if hull.shape[0] else 0):
                H = interval_hull_rows(hull, w0, i == 0)
                if not H.shape[0]:
                    continue
                z = ca.SX.sym("z", d * nu)
                vals = ca.vec(ca.mtimes(ca.reshape(z, nu, d), ca.DM(H.T)))
                fun = ca.Function(f"sw_uhull_{ph.name}_{i}", [z, ca.SX.sym("q", 0)], [vals, ca.SX(0)])
                nr = H.shape[0]
                add(fun, st.vU[i].ravel(order="F")[None, :], None, ["control_hull_bound"] * (nu * nr),
                    list(ph.input_names) * nr, k, [float(edges[i])] * (nu * nr), [(st.stage0 + i, 1)] * (nu * nr),
                    np.tile(us, nr), lambda k=k, us=us, nr=nr: (np.tile(self.problem.phases[k].u_lb / us, nr),
                                                              np.tile(self.problem.phases[k].u_ub / us, nr)))
            # state polynomials of the bounded states bounded between the nodes (as in the engine)
            xhull, bsel = state_hull_rows(m), bounded_states(ph)
            self._hull_states.append(bsel if xhull.shape[0] else np.zeros(0, dtype=int))
            if xhull.shape[0] and bsel.size:
                nb, nr = bsel.size, xhull.shape[0]
                z = ca.SX.sym("z", nb * (d + 1))
                fun = ca.Function(f"sw_xhull_{ph.name}", [z, ca.SX.sym("q", 0)],
                                  [ca.vec(ca.mtimes(ca.reshape(z, nb, d + 1), ca.DM(xhull.T))), ca.SX(0)])
                for i in range(N):
                    blk = np.column_stack([st.sx[i][bsel], st.vX[i][bsel]])  # (nb, d + 1): start, collocation
                    add(fun, blk.ravel(order="F")[None, :], None, ["state_hull_bound"] * (nb * nr),
                        [ph.state_names[s] for s in bsel] * nr, k, [float(edges[i])] * (nb * nr),
                        [(st.stage0 + i, 1)] * (nb * nr), np.tile(xs[bsel], nr),
                        lambda k=k, xs=xs, bsel=bsel, nr=nr: (np.tile(self.problem.phases[k].x_lb[bsel] / xs[bsel], nr),
                                                              np.tile(self.problem.phases[k].x_ub[bsel] / xs[bsel], nr)))
            for j, c in enumerate(ph.boundary):
                nc = c.fun.size1_out(0)
                idx, unp, stage = self._point(k, c.where)
                z = ca.SX.sym("z", idx.size)
                xb, ub = unp(z)
                fun = ca.Function(f"sw_bc_{ph.name}_{c.name}", [z, ca.SX.sym("q", 0)],
                                  [c.fun(xb, ub) / ca.DM(c.scale), ca.SX(0)])
                add(fun, idx[None, :], None, [f"boundary.{c.where}.{c.name}"] * nc, list(c.labels), k,
                    [0.0 if c.where == "start" else 1.0] * nc, [(stage, 1)] * nc, c.scale,
                    lambda k=k, j=j: (self.problem.phases[k].boundary[j].lb / self.problem.phases[k].boundary[j].scale,
                                      self.problem.phases[k].boundary[j].ub / self.problem.phases[k].boundary[j].scale))
            # ---- control smoothness: pairs inside an interval, and (u_prev, first node) across intervals
            if ph.smoothness:
                z = ca.SX.sym("z", 2 * nu + 1)
                qs = ca.SX.sym("q", 1)
                J_s = ca.SX(0)
                for weight, sel in ph.smoothness:
                    du = ((z[nu:2 * nu] - z[:nu]) * ca.DM(us))[list(sel)] / ca.DM(us[list(sel)])
                    J_s = J_s + weight * ca.sumsqr(du) / (qs[0] * z[2 * nu] * Ts)
                fun = ca.Function(f"sw_smooth_{ph.name}", [z, qs], [ca.SX(0, 1), J_s])
                zi, qv = [], []
                tc = m.tau_c
                for i in range(N):
                    frac = p[lay.p_slice.start + i]
                    for j in range(d - 1):
                        zi.append(np.concatenate([st.vU[i][:, j], st.vU[i][:, j + 1], [st.sT[i]]]))
                        qv.append(frac * float(tc[j + 1] - tc[j]))
                    if i > 0:
                        zi.append(np.concatenate([st.sup[i], st.vU[i][:, 0], [st.sT[i]]]))
                        qv.append(frac * float(tc[0]))
                if zi:
                    add(fun, np.array(zi), ca.horzcat(*qv), [], [], k, [], [], [], None)
        # ---- Mayer terms
        for jm, mt in enumerate(self.problem.mayer):
            if mt.fun is None:
                pi = mt.refs[0][0]
                z = ca.SX.sym("z", 1)
                fun = ca.Function(f"sw_mayer_{jm}", [z, ca.SX.sym("q", 0)],
                                  [ca.SX(0, 1), mt.weight * self.layouts[pi].T_scale * z])
                add(fun, np.array([[self.stages[pi].sT[0]]]), None, [], [], 0, [], [], [], None)
            else:
                pi, wh = mt.refs[0]
                idx, unp, _ = self._point(pi, wh)
                z = ca.SX.sym("z", idx.size)
                args = list(unp(z)) * len(mt.refs)
                fun = ca.Function(f"sw_mayer_{jm}", [z, ca.SX.sym("q", 0)], [ca.SX(0, 1), mt.weight * mt.fun(*args)])
                add(fun, idx[None, :], None, [], [], 0, [], [], [], None)
        # ---- events (all refs on one point, checked in check_stagewise)
        for je, e in enumerate(self.problem.events):
            pi, wh = e.refs[0]
            idx, unp, stage = self._point(pi, wh)
            z = ca.SX.sym("z", idx.size)
            args = list(unp(z)) * len(e.refs)
            nc = e.fun.size1_out(0)
            fun = ca.Function(f"sw_event_{je}", [z, ca.SX.sym("q", 0)], [e.fun(*args) / ca.DM(e.scale), ca.SX(0)])
            add(fun, idx[None, :], None, [f"event.{e.name}"] * nc, list(e.labels), pi,
                [0.0 if wh == "start" else 1.0] * nc, [(stage, 1)] * nc, e.scale,
                lambda je=je: (self.problem.events[je].lb / self.problem.events[je].scale,
                               self.problem.events[je].ub / self.problem.events[je].scale))

        key_arr = np.array(keys, dtype=int).reshape(-1, 2)
        order = np.arange(len(key_arr))
        perm = np.lexsort((order, key_arr[:, 1], key_arr[:, 0])) if len(key_arr) else np.zeros(0, dtype=int)
        self._perm = perm
        self.n_g = int(len(perm))
        g = ca.vertcat(*g_parts) if g_parts else ca.SX(0, 1)
        g = g[perm.tolist()] if self.n_g else g
        self.g_scale = np.asarray(scales, dtype=float)[perm] if self.n_g else np.zeros(0)
        self.rows = RowInfo(name=[rows.name[i] for i in perm], label=[rows.label[i] for i in perm],
                            phase=[rows.phase[i] for i in perm], tau=[rows.tau[i] for i in perm],
                            kind=[rows.kind[i] for i in perm])
        self.row_stage = key_arr[perm, 0] if self.n_g else np.zeros(0, dtype=int)
        self.nlp = {"x": w, "p": p, "f": f_total, "g": g}

    def _switch_gap(self, add, k: int) -> None:
        """Gap rows from phase ``k``'s last interval into phase ``k+1``'s first stage."""
        d = self.method.degree
        pa, pb = self.problem.phases[k], self.problem.phases[k + 1]
        la, lb_ = self.layouts[k], self.layouts[k + 1]
        sa, sb = self.stages[k], self.stages[k + 1]
        lk = self._incoming.get(k + 1)
        src_of = {}
        if lk is not None:
            for s in lk.states:
                src_of[pb.state_index(s)] = pa.state_index(s)
        nxb, nub = pb.nx, pb.nu
        # z = [x_b0 (nxb), T_b0, up_b0 (nub), X_end^a (nxa), T_next, free (n_free)]
        nxa = pa.nx
        n_free = sa.free_states.size
        z = ca.SX.sym("z", nxb + 1 + nub + nxa + 1 + n_free)
        xb0, Tb0, upb0 = z[:nxb], z[nxb], z[nxb + 1:nxb + 1 + nub]
        off = nxb + 1 + nub
        xa_end, T_next, free = z[off:off + nxa], z[off + nxa], z[off + nxa + 1:]
        rows_g, labels = [], []
        free_pos = {int(j): r for r, j in enumerate(sa.free_states)}
        names = []
        for ib in range(nxb):
            if ib in src_of:
                ia = src_of[ib]
                rows_g.append(xb0[ib] - xa_end[ia] * float(la.x_scale[ia] / lb_.x_scale[ib]))
                names.append(f"linkage.{pa.name}->{pb.name}")
            else:
                rows_g.append(xb0[ib] - free[free_pos[ib]])
                names.append("gap.free_start_state")
            labels.append(pb.state_names[ib])
        rows_g.append(Tb0 - T_next)
        names.append("gap.duration")
        labels.append("T")
        rows_g += [upb0[j] for j in range(nub)]
        names += ["gap.previous_control"] * nub
        labels += list(pb.input_names)
        fun = ca.Function(f"sw_switch_{k}", [z, ca.SX.sym("q", 0)], [ca.vertcat(*rows_g), ca.SX(0)])
        z_idx = np.concatenate([sb.sx[0], [sb.sT[0]], sb.sup[0], sa.vX[-1][:, d - 1], [sa.sw_T], sa.sw_free])
        n = len(rows_g)
        stage = sa.stage0 + la.N - 1

        def bnd(k=k, src_of=src_of, nxb=nxb, nub=nub):
            lkk = self._incoming.get(k + 1)
            lo = np.zeros(nxb + 1 + nub)
            if lkk is not None:
                pbb = self.problem.phases[k + 1]
                for s, o in zip(lkk.states, lkk.offset):
                    ib = pbb.state_index(s)
                    lo[ib] = o / self.layouts[k + 1].x_scale[ib]
            return lo, lo.copy()

        add(fun, z_idx[None, :], None, names, labels, k + 1, [0.0] * n, [(stage, 0)] * n,
            np.concatenate([lb_.x_scale, [1.0], np.ones(nub)]), bnd)

    def _point(self, k: int, where: str):
        """(variable indices, unpacker z -> (x, u), stage) of phase ``k``'s start or end point."""
        m = self.method
        d = m.degree
        ph, lay, st = self.problem.phases[k], self.layouts[k], self.stages[k]
        xs, us = lay.x_scale, lay.u_scale
        nx, nu = ph.nx, ph.nu
        if where == "start":
            idx = np.concatenate([st.sx[0], st.vU[0].ravel(order="F")])
            wts = m.start_control_weights()
            stage = st.stage0
        else:
            idx = np.concatenate([st.vX[-1][:, d - 1], st.vU[-1][:, d - 1]])
            wts = np.array([1.0])
            stage = st.stage0 + lay.N - 1
        n_u = len(wts)

        def unpack(z):
            x = z[:nx] * ca.DM(xs)
            U = ca.reshape(z[nx:nx + nu * n_u], nu, n_u) * ca.repmat(ca.DM(us), 1, n_u)
            return x, ca.mtimes(U, ca.DM(wts))

        return idx, unpack, stage

    # ------------------------------------------------------------------------------------------
    # numbers
    # ------------------------------------------------------------------------------------------
    def parameters(self) -> np.ndarray:
        """The NLP parameter vector (mesh fractions of all phases)."""
        return np.concatenate(self.meshes)

    def bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Scaled ``lbx, ubx, lbg, ubg`` from the problem's current numbers.

        Each node value is bounded once: stage states carry the state bounds (the first stage of
        the first phase its initial values); a phase's end values sit on its last collocation
        state, merged with the next phase's start values of the linked states
        (``x_b(start) = x_a(end) + offset``)."""
        d = self.method.degree
        lbx = np.full(self.n_w, -np.inf)
        ubx = np.full(self.n_w, np.inf)
        phases = self.problem.phases
        for k, (ph, lay, st) in enumerate(zip(phases, self.layouts, self.stages)):
            N = lay.N
            last_phase = k == len(phases) - 1
            lo, hi = ph.duration.bounds
            lbx[st.sT[0]], ubx[st.sT[0]] = lo, hi
            # start state of the phase: merged into the previous phase's end for linked states
            x0l, x0u = np.maximum(ph.x_lb, ph.x0_lb), np.minimum(ph.x_ub, ph.x0_ub)
            _check(ph, x0l, x0u, "initial")
            lk = self._incoming.get(k)
            if k > 0 and lk is not None:
                x0l, x0u = x0l.copy(), x0u.copy()
                for s in lk.states:
                    i = ph.state_index(s)
                    x0l[i], x0u[i] = -np.inf, np.inf
            lbx[st.sx[0]], ubx[st.sx[0]] = x0l, x0u
            if k == 0:
                lbx[st.sup[0]], ubx[st.sup[0]] = 0.0, 0.0
            for i in range(1, N):
                lbx[st.sx[i]], ubx[st.sx[i]] = ph.x_lb, ph.x_ub
            hs = self._hull_states[k]  # interior nodes bounded through the state hull rows
            for i in range(N):
                for j in range(d - 1):
                    lbx[st.vX[i][:, j]], ubx[st.vX[i][:, j]] = ph.x_lb, ph.x_ub
                    lbx[st.vX[i][hs, j]], ubx[st.vX[i][hs, j]] = -np.inf, np.inf
                lbx[st.vU[i]] = ph.u_lb[:, None]
                ubx[st.vU[i]] = ph.u_ub[:, None]
                inner = _interior_u_columns(self.method, 1)  # bounded through the hull rows
                lbx[st.vU[i][:, inner]], ubx[st.vU[i][:, inner]] = -np.inf, np.inf
            xfl, xfu = np.maximum(ph.x_lb, ph.xf_lb), np.minimum(ph.x_ub, ph.xf_ub)
            _check(ph, xfl, xfu, "final")
            if not last_phase:
                nxt = phases[k + 1]
                lkn = self._incoming.get(k + 1)
                if lkn is not None:
                    nl, nu_ = np.maximum(nxt.x_lb, nxt.x0_lb), np.minimum(nxt.x_ub, nxt.x0_ub)
                    for s, o in zip(lkn.states, lkn.offset):
                        ia, ib = ph.state_index(s), nxt.state_index(s)
                        xfl[ia] = max(xfl[ia], nl[ib] - o)
                        xfu[ia] = min(xfu[ia], nu_[ib] - o)
                    bad = np.nonzero(xfl > xfu)[0]
                    if bad.size:
                        i = int(bad[0])
                        raise ValueError(f"phase {ph.name!r}: end value of {ph.state_names[i]} and the start value "
                                         f"of phase {nxt.name!r} are incompatible ([{xfl[i]}, {xfu[i]}] is empty)")
            e = st.sx[N] if last_phase else st.vX[N - 1][:, d - 1]
            lbx[e], ubx[e] = xfl, xfu
        lbx /= self.w_scale
        ubx /= self.w_scale
        lg, ug = [], []
        if not np.any((lbx < ubx) & (np.isfinite(lbx) | np.isfinite(ubx))):
            # FATROP 1.1.8 stalls (zero step, constant dual infeasibility) on an NLP without any
            # inequality; one inactive bound on the terminal state avoids it (found on the scalar LQ)
            e = self.stages[-1].sx[-1][0]
            lbx[e], ubx[e] = -_WIDE, _WIDE
        for fn in self._bound_parts:
            lo, hi = fn()
            lg.append(np.asarray(lo, dtype=float))
            ug.append(np.asarray(hi, dtype=float))
        lbg = np.concatenate(lg)[self._perm] if lg else np.zeros(0)
        ubg = np.concatenate(ug)[self._perm] if ug else np.zeros(0)
        return lbx, ubx, lbg, ubg

    def unpack(self, w: np.ndarray) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """Unscaled ``(T, X, U)`` per phase (the engine's node layout) from a scaled vector."""
        wu = np.asarray(w, dtype=float).ravel() * self.w_scale
        return [(float(wu[lay.idx_T]), wu[lay.idx_X], wu[lay.idx_U]) for lay in self.layouts]

    def pack(self, phases: list[tuple[float, np.ndarray, np.ndarray]]) -> np.ndarray:
        """Scaled decision vector from unscaled ``(T, X, U)`` per phase (every copy filled)."""
        d = self.method.degree
        w = np.zeros(self.n_w)
        for k, ((T, X, U), lay, st) in enumerate(zip(phases, self.layouts, self.stages)):
            X, U = np.asarray(X, float), np.asarray(U, float)
            N = lay.N
            for i in range(len(st.sx)):
                w[st.sx[i]] = X[:, i * d]
                w[st.sT[i]] = T
                w[st.sup[i]] = U[:, i * d - 1] if i > 0 else 0.0
            for i in range(N):
                w[st.vX[i]] = X[:, i * d + 1:i * d + d + 1]
                w[st.vU[i]] = U[:, i * d:i * d + d]
            if st.sw_T >= 0:
                Tn, Xn, _ = phases[k + 1]
                w[st.sw_T] = Tn
                w[st.sw_free] = np.asarray(Xn, float)[st.free_states, 0]
        return w / self.w_scale

    def layout_key(self) -> str:
        """Identifies the decision-vector layout (a saved iterate is reusable verbatim iff equal)."""
        h = hashlib.sha1(b"stagewise")
        h.update(self.method.signature().encode())
        for ph, lay in zip(self.problem.phases, self.layouts):
            h.update(f"{ph.name}:{ph.nx}:{ph.nu}:{lay.N}:{self.n_g}".encode())
            h.update(lay.x_scale.tobytes() + lay.u_scale.tobytes())
        return h.hexdigest()[:16]

    def stage_dims(self) -> dict[str, list[int]]:
        """Per stage: state size, control size and constraint rows (what FATROP is expected to detect)."""
        d = self.method.degree
        nx, nu, ng = [], [], []
        counts = np.bincount(self.row_stage[self._gap_mask() == 0], minlength=self.n_stages) \
            if self.n_g else np.zeros(self.n_stages, int)
        for k, (ph, lay, st) in enumerate(zip(self.problem.phases, self.layouts, self.stages)):
            for i in range(lay.N):
                nx.append(ph.nx + 1 + ph.nu)
                extra = (1 + st.sw_free.size) if (i == lay.N - 1 and st.sw_T >= 0) else 0
                nu.append(d * (ph.nx + ph.nu) + extra)
            if len(st.sx) > lay.N:
                nx.append(ph.nx + 1 + ph.nu)
                nu.append(0)
        ng = [int(c) for c in counts]
        return {"nx": nx, "nu": nu, "ng": ng}

    def _gap_mask(self) -> np.ndarray:
        return np.array([nm.startswith("gap.") or nm.startswith("linkage.") for nm in self.rows.name], dtype=int)

    # ------------------------------------------------------------------------------------------
    # solvers
    # ------------------------------------------------------------------------------------------
    def solver(self, options: dict[str, Any] | None = None, name: str = "fatrop",
               equality: np.ndarray | None = None) -> ca.Function:
        """FATROP (structure detection on this layout) or IPOPT on the same NLP, built once per
        option set and equality pattern."""
        if equality is None:
            _, _, lbg, ubg = self.bounds()
            equality = lbg == ubg
        equality = np.asarray(equality, dtype=bool)
        if name == "fatrop":
            o = dict(DEFAULT_FATROP)
            o.update(options or {})
        else:
            from tjff_ocp.ocp.transcription import DEFAULT_IPOPT
            o = dict(DEFAULT_IPOPT)
            o.update(options or {})
        key = name + repr(sorted(o.items())) + hashlib.sha1(np.packbits(equality).tobytes()).hexdigest()
        if key in self._solvers:
            self.last_solver = key
            return self._solvers[key]
        t0 = time.perf_counter()
        if name == "fatrop":
            opts = {"structure_detection": "auto", "equality": [bool(v) for v in equality], "fatrop": o,
                    "print_time": False}
        else:
            opts = {"ipopt": o, "print_time": False}
        try:
            s = ca.nlpsol(f"stagewise_{name}", name, self.nlp, opts)
        except RuntimeError as exc:
            msg = str(exc).strip().splitlines()
            raise StagewiseUnsupported(f"solver fatrop: the solver rejected the stage-wise layout: "
                                       f"{msg[-1] if msg else exc}") from None
        self.solver_build_time += time.perf_counter() - t0
        self._solvers[key] = s
        self.last_solver = key
        return s

    @property
    def build_time(self) -> float:
        """Wall time spent building the graph and the solver(s) [s]."""
        return self.graph_time + self.solver_build_time


def _check(ph: Phase, lo: np.ndarray, hi: np.ndarray, what: str) -> None:
    bad = np.nonzero(lo > hi)[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"phase {ph.name!r}: {what} value of {ph.state_names[i]} lies outside its bounds "
                         f"[{ph.x_lb[i]}, {ph.x_ub[i]}]")


def _interval_block(ph: Phase, fns, m: Radau, xs: np.ndarray, us: np.ndarray, Ts: float, name: str) -> ca.Function:
    """One interval: z = [x_i, X_i1..X_id, U_i1..U_id, T] (scaled), q = [fraction] ->
    (Radau defects and path rows at the LGR nodes, Lagrange quadrature): the engine's equations."""
    nx, nu, d = ph.nx, ph.nu, m.degree
    z = ca.SX.sym("z", nx * (d + 1) + nu * d + 1)
    q = ca.SX.sym("q", 1)
    X = ca.reshape(z[:nx * (d + 1)], nx, d + 1) * ca.repmat(ca.DM(xs), 1, d + 1)
    U = ca.reshape(z[nx * (d + 1):nx * (d + 1) + nu * d], nu, d) * ca.repmat(ca.DM(us), 1, d)
    h = z[-1] * Ts * q[0]
    D = fns.defect(X, U, h)
    Xu = X[:, 1:]
    rows = [ca.vec(D)]
    for j in range(d):
        for c in ph.path:
            rows.append(c.fun(Xu[:, j], U[:, j]) / ca.DM(c.scale))
    wq, _ = m.quadrature_weights()
    J = ca.SX(0)
    for t in ph.lagrange:
        J = J + t.weight * h * sum(float(wq[j]) * t.fun(Xu[:, j], U[:, j]) for j in range(d))
    return ca.Function(name, [z, q], [ca.vertcat(*rows), J])


# ----------------------------------------------------------------------------------------------
# the condensed layout: collocation states eliminated inside every stage
# ----------------------------------------------------------------------------------------------
#: largest scaled defect a Newton root may leave (else the evaluation is NaN)
_NEWTON_RESIDUAL = 1e-8
#: Newton options of the per-interval collocation solve (scaled defects; see CondensedTranscription)
NEWTON_OPTIONS: dict[str, Any] = {"abstol": 1e-10, "abstolStep": 1e-14, "max_iter": 30, "error_on_fail": False}


class CondensedTranscription(StagewiseTranscription):
    """The stage-wise layout with the collocation states eliminated inside each stage (condensing).

    Every interval is one stage with state ``s = [x_i, T, u_prev]`` and control ``v = [U_i1..U_id]``
    (the LGR control nodes) only. The interval's collocation states ``X_i1..X_id`` are not
    decision variables: they are the root of the interval's Radau defects (the engine's equations),
    found by Newton's method inside every evaluation of the stage function (``casadi.rootfinder``),
    with exact first and second derivatives by the implicit-function theorem. So a stage carries
    ``nx + 1 + nu`` states and ``d nu`` controls (16 + 1 + 8 and 24 for the vehicle at degree 3),
    not ``d (nx + nu)`` controls and ``nx d`` equality rows.

    Every phase ends in an end stage ``[x_N, T, u_prev]`` (its state is the phase's end state, its
    ``u_prev`` the end control). Between phases the end stage's controls are the next phase's
    duration and free start states, and the phase switch is its gap into the next phase's first
    stage; the last phase's end stage has no controls. Stage rows: path constraints at the LGR
    nodes and at the phase start (node 0 with the extrapolated start control), the Bernstein
    coefficients of the state polynomial (only for states with a finite bound: they bound the
    interior collocation states and the polynomial between them), the start-control
    bound, boundary constraints and single-point events. The gap rows of interval ``i`` are
    ``s_{i+1} = [X_id(s_i, v_i), T, U_id]``.

    The NLP is the same as the engine's (same node values, quadrature and smoothness terms, every
    constraint at the same nodes); only the variables differ: the collocation states are functions
    of the stage variables. The optimum is therefore the engine's optimum on the same mesh.
    """

    kind = "condensed"

    def __init__(self, problem: OcpProblem, method: Method, meshes: list[np.ndarray] | None = None):
        self._bounded = _bounded_states(problem)
        super().__init__(problem, method, meshes)

    # ------------------------------------------------------------------------------------------
    def _build_layout(self) -> None:
        d = self.method.degree
        phases = self.problem.phases
        n_ph = len(phases)
        counter = 0
        scale: list[np.ndarray] = []
        self.layouts = []
        self.stages = []
        self._incoming = {lk.b: lk for lk in self.problem.linkages}
        n_stage = 0
        p_counter = 0

        def take(n: int, s: np.ndarray | float) -> np.ndarray:
            nonlocal counter
            idx = np.arange(counter, counter + n)
            counter += n
            scale.append(np.broadcast_to(np.asarray(s, dtype=float), (n,)).copy())
            return idx

        for k, (ph, fr) in enumerate(zip(phases, self.meshes)):
            N = len(fr)
            nx, nu = ph.nx, ph.nu
            xs, us = ph.x_scale(), ph.u_scale()
            Ts = max(ph.duration.initial_guess, 1e-3)
            st = _PhaseStages(stage0=n_stage)
            for i in range(N + 1):  # N interval stages and the end stage
                st.sx.append(take(nx, xs))
                st.sT.append(int(take(1, Ts)[0]))
                st.sup.append(take(nu, us))
                if i < N:
                    st.vU.append(take(nu * d, np.tile(us, d)).reshape(d, nu).T)
                elif k < n_ph - 1:
                    nxt = phases[k + 1]
                    lk = self._incoming.get(k + 1)
                    linked = set(nxt.state_index(s) for s in lk.states) if lk is not None else set()
                    st.free_states = np.array([j for j in range(nxt.nx) if j not in linked], dtype=int)
                    st.sw_T = int(take(1, max(nxt.duration.initial_guess, 1e-3))[0])
                    st.sw_free = take(st.free_states.size, nxt.x_scale()[st.free_states])
                n_stage += 1
            nX, nU = N * d + 1, N * d
            idx_X = np.full((nx, nX), -1, dtype=int)  # -1: an eliminated collocation state
            idx_U = np.zeros((nu, nU), dtype=int)
            for i in range(N + 1):
                idx_X[:, i * d] = st.sx[i]
            for i in range(N):
                idx_U[:, i * d:i * d + d] = st.vU[i]
            self.layouts.append(PhaseLayout(N=N, fractions=np.asarray(fr, float), idx_T=st.sT[0], idx_X=idx_X,
                                            idx_U=idx_U, x_scale=xs, u_scale=us, T_scale=Ts,
                                            p_slice=slice(p_counter, p_counter + N)))
            p_counter += N
            self.stages.append(st)
        self.n_w = counter
        self.n_p = p_counter
        self.n_stages = n_stage
        self.w_scale = np.concatenate(scale)

    # ------------------------------------------------------------------------------------------
    def _build_graph(self) -> None:
        m = self.method
        d = m.degree
        SYM = ca.MX
        w = SYM.sym("w", self.n_w)
        p = SYM.sym("p", self.n_p)
        entries: list[tuple[int, int, int, ca.MX, list, list, int, list, np.ndarray, Any]] = []
        f_total = SYM(0)
        self._bound_parts = []
        phases = self.problem.phases
        x_nodes: list[ca.MX] = []
        self._points: list[dict[str, Any]] = []
        self._callbacks: list[ca.Callback] = []  # kept alive with the NLP

        def add(stage: int, sub: int, expr: ca.MX, names, labels, phase, taus, scales, bounds) -> None:
            n = expr.size1()
            assert len(names) == n == len(labels) == len(taus) == len(scales), names[:1]
            if n:
                entries.append((stage, sub, len(entries), expr, list(names), list(labels), phase, list(taus),
                                np.asarray(scales, float), bounds))

        def W(idx) -> ca.MX:
            return w[[int(i) for i in np.atleast_1d(idx)]]

        for k, (ph, lay, st) in enumerate(zip(phases, self.layouts, self.stages)):
            N, nx, nu = lay.N, ph.nx, ph.nu
            xs, us, Ts = lay.x_scale, lay.u_scale, lay.T_scale
            edges = np.concatenate([[0.0], np.cumsum(lay.fractions)])
            fns = m.interval_functions(ph.f, xs)
            bsel = self._bounded[k]
            pieces = _condensed_interval(ph, fns, m, xs, us, Ts, bsel, f"cd_interval_{ph.name}")
            Z = ca.horzcat(*[ca.vertcat(W(st.sx[i]), W(st.vU[i].ravel(order="F")), W(st.sT[i]), W(st.sup[i]))
                             for i in range(N)])
            Q = ca.vertcat(ca.reshape(p[lay.p_slice.start:lay.p_slice.stop], 1, N),
                           ca.DM(np.r_[0.0, np.ones(N - 1)]).T)
            cb = _CondensedStages(f"cd_stages_{k}", N, nx * d, Z.size1(), *pieces)
            self._callbacks.append(cb)
            Phi = cb(Z, Q)  # (nx d + stage rows + 1, N): collocation states, stage rows, cost
            nc = nx * d
            Xc = Phi[:nc, :]
            G = Phi[nc:-1, :]
            f_total = f_total + ca.sum2(Phi[-1, :])
            ng_i = G.size1()
            path_names, path_labels, path_scl, path_tau = [], [], [], []
            for j in range(d):
                for c in ph.path:
                    for r in range(c.fun.size1_out(0)):
                        path_names.append(f"path.{c.name}")
                        path_labels.append(c.labels[r])
                        path_scl.append(c.scale[r])
                        path_tau.append(float(m.tau_u[j]))
            for _r in range(state_hull_rows(m).shape[0]):  # the state polynomial's Bernstein coefficients
                for s in bsel:
                    path_names.append("state_hull_bound")
                    path_labels.append(ph.state_names[s])
                    path_scl.append(xs[s])
                    path_tau.append(0.0)
            assert len(path_names) == ng_i

            def bnd_itv(k=k, bsel=bsel):
                ph_ = self.problem.phases[k]
                lo, hi = [], []
                for _j in range(d):
                    for c in ph_.path:
                        lo.append(c.lb / c.scale)
                        hi.append(c.ub / c.scale)
                xs_ = self.layouts[k].x_scale
                for _r in range(state_hull_rows(m).shape[0]):
                    lo.append(ph_.x_lb[bsel] / xs_[bsel])
                    hi.append(ph_.x_ub[bsel] / xs_[bsel])
                return (np.concatenate(lo) if lo else np.zeros(0)), (np.concatenate(hi) if hi else np.zeros(0))

            for i in range(N):
                stage = st.stage0 + i
                # gap: s_{i+1} = [X_id, T, U_id]
                nxt = ca.vertcat(Xc[(d - 1) * nx:d * nx, i], W(st.sT[i]), W(st.vU[i][:, d - 1]))
                gap = ca.vertcat(W(st.sx[i + 1]), W(st.sT[i + 1]), W(st.sup[i + 1])) - nxt
                add(stage, 0, gap, ["gap.state"] * nx + ["gap.duration"] + ["gap.previous_control"] * nu,
                    list(ph.state_names) + ["T"] + list(ph.input_names), k, [edges[i + 1]] * (nx + 1 + nu),
                    np.ones(nx + 1 + nu), lambda n=nx + 1 + nu: (np.zeros(n), np.zeros(n)))
                if ng_i:
                    add(stage, 1, G[:, i], path_names, path_labels, k,
                        [edges[i] + lay.fractions[i] * t for t in path_tau], path_scl, bnd_itv)
            # node values (unscaled) for unpack: mesh points are stage states, the rest the roots
            cols = []
            for i in range(N):
                cols.append(W(st.sx[i]))
                for j in range(d - 1):
                    cols.append(Xc[j * nx:(j + 1) * nx, i])
            cols.append(W(st.sx[N]))
            x_nodes.append(ca.horzcat(*cols) * ca.repmat(ca.DM(xs), 1, N * d + 1))
            # phase switch: the end stage's gap into the next phase's first stage
            if k < len(phases) - 1:
                self._condensed_switch(add, W, k)
            # start point: path rows at node 0, the start-control bound, boundary constraints
            w0 = m.start_control_weights()
            x0s = W(st.sx[0])
            U0 = ca.reshape(W(st.vU[0].ravel(order="F")), nu, d)
            u0 = ca.mtimes(U0 * ca.repmat(ca.DM(us), 1, d), ca.DM(w0))
            x0 = x0s * ca.DM(xs)
            if not np.allclose(w0, np.eye(d)[0]):
                add(st.stage0, 1, u0 / ca.DM(us), ["start_control_bound"] * nu, list(ph.input_names), k,
                    [0.0] * nu, us, lambda k=k, us=us: (self.problem.phases[k].u_lb / us,
                                                         self.problem.phases[k].u_ub / us))
            if ph.path:
                vals = ca.vertcat(*[c.fun(x0, u0) / ca.DM(c.scale) for c in ph.path])
                nm, lb_, sc = [], [], []
                for c in ph.path:
                    nm += [f"path.{c.name}"] * c.fun.size1_out(0)
                    lb_ += list(c.labels)
                    sc += list(c.scale)
                add(st.stage0, 1, vals, nm, lb_, k, [0.0] * len(nm), sc,
                    lambda k=k: (np.concatenate([c.lb / c.scale for c in self.problem.phases[k].path]),
                                 np.concatenate([c.ub / c.scale for c in self.problem.phases[k].path])))
            # control polynomials bounded between the nodes (as in the engine's transcription)
            hull = _bernstein_rows(m.tau_u)
            for i in range(N if hull.shape[0] else 0):
                H = interval_hull_rows(hull, w0, i == 0)
                if not H.shape[0]:
                    continue
                nr = H.shape[0]
                Ui = ca.reshape(W(st.vU[i].ravel(order="F")), nu, d)
                add(st.stage0 + i, 1, ca.vec(ca.mtimes(Ui, ca.DM(H.T))), ["control_hull_bound"] * (nu * nr),
                    list(ph.input_names) * nr, k, [float(edges[i])] * (nu * nr), np.tile(us, nr),
                    lambda k=k, us=us, nr=nr: (np.tile(self.problem.phases[k].u_lb / us, nr),
                                               np.tile(self.problem.phases[k].u_ub / us, nr)))
            xN, uN = W(st.sx[N]) * ca.DM(xs), W(st.sup[N]) * ca.DM(us)
            for j, c in enumerate(ph.boundary):
                nc = c.fun.size1_out(0)
                xb, ub = (x0, u0) if c.where == "start" else (xN, uN)
                stage = st.stage0 if c.where == "start" else st.stage0 + N
                add(stage, 1, c.fun(xb, ub) / ca.DM(c.scale), [f"boundary.{c.where}.{c.name}"] * nc,
                    list(c.labels), k, [0.0 if c.where == "start" else 1.0] * nc, c.scale,
                    lambda k=k, j=j: (self.problem.phases[k].boundary[j].lb / self.problem.phases[k].boundary[j].scale,
                                      self.problem.phases[k].boundary[j].ub / self.problem.phases[k].boundary[j].scale))
            self._points.append({"start": ((x0, u0), st.stage0), "end": ((xN, uN), st.stage0 + N)})
        # ---- Mayer terms (one point each) and events (all refs on one point)
        for mt in self.problem.mayer:
            if mt.fun is None:
                pi = mt.refs[0][0]
                f_total = f_total + mt.weight * self.layouts[pi].T_scale * W(self.stages[pi].sT[0])
            else:
                (xp, up), _ = self._points[mt.refs[0][0]][mt.refs[0][1]]
                f_total = f_total + mt.weight * mt.fun(*([xp, up] * len(mt.refs)))
        for je, e in enumerate(self.problem.events):
            pi, wh = e.refs[0]
            (xp, up), stage = self._points[pi][wh]
            nc = e.fun.size1_out(0)
            add(stage, 1, e.fun(*([xp, up] * len(e.refs))) / ca.DM(e.scale), [f"event.{e.name}"] * nc,
                list(e.labels), pi, [0.0 if wh == "start" else 1.0] * nc, e.scale,
                lambda je=je: (self.problem.events[je].lb / self.problem.events[je].scale,
                               self.problem.events[je].ub / self.problem.events[je].scale))
        entries.sort(key=lambda t: (t[0], t[1], t[2]))
        self._entries_bounds = [t[9] for t in entries]
        g = ca.vertcat(*[t[3] for t in entries]) if entries else SYM(0, 1)
        self.n_g = int(g.size1())
        self._perm = np.arange(self.n_g)
        self.g_scale = np.concatenate([t[8] for t in entries]) if entries else np.zeros(0)
        self.rows = RowInfo(name=[n for t in entries for n in t[4]], label=[n for t in entries for n in t[5]],
                            phase=[t[6] for t in entries for _ in t[4]], tau=[x for t in entries for x in t[7]],
                            kind=[n.split(".")[0] for t in entries for n in t[4]])
        self.row_stage = np.array([t[0] for t in entries for _ in t[4]], dtype=int)
        self._row_sub = np.array([t[1] for t in entries for _ in t[4]], dtype=int)
        self.nlp = {"x": w, "p": p, "f": f_total, "g": g}
        self._xfun = ca.Function("condensed_nodes", [w, p], x_nodes)

    def _condensed_switch(self, add, W, k: int) -> None:
        """Gap rows from phase ``k``'s end stage into phase ``k+1``'s first stage."""
        pa, pb = self.problem.phases[k], self.problem.phases[k + 1]
        la, lb_ = self.layouts[k], self.layouts[k + 1]
        sa, sb = self.stages[k], self.stages[k + 1]
        lk = self._incoming.get(k + 1)
        src_of = {pb.state_index(s): pa.state_index(s) for s in (lk.states if lk is not None else [])}
        free_pos = {int(j): r for r, j in enumerate(sa.free_states)}
        xa_end = W(sa.sx[la.N])
        free = W(sa.sw_free) if sa.sw_free.size else xa_end[:0]
        xb0, upb0 = W(sb.sx[0]), W(sb.sup[0])
        rows, names, labels = [], [], []
        for ib in range(pb.nx):
            if ib in src_of:
                ia = src_of[ib]
                rows.append(xb0[ib] - xa_end[ia] * float(la.x_scale[ia] / lb_.x_scale[ib]))
                names.append(f"linkage.{pa.name}->{pb.name}")
            else:
                rows.append(xb0[ib] - free[free_pos[ib]])
                names.append("gap.free_start_state")
            labels.append(pb.state_names[ib])
        rows.append(W(sb.sT[0]) - W(sa.sw_T))
        names.append("gap.duration")
        labels.append("T")
        rows += [upb0[j] for j in range(pb.nu)]
        names += ["gap.previous_control"] * pb.nu
        labels += list(pb.input_names)
        nxb, nub = pb.nx, pb.nu

        def bnd(k=k, nxb=nxb, nub=nub):
            lkk = self._incoming.get(k + 1)
            lo = np.zeros(nxb + 1 + nub)
            if lkk is not None:
                pbb = self.problem.phases[k + 1]
                for s, o in zip(lkk.states, lkk.offset):
                    ib = pbb.state_index(s)
                    lo[ib] = o / self.layouts[k + 1].x_scale[ib]
            return lo, lo.copy()

        add(sa.stage0 + la.N, 0, ca.vertcat(*rows), names, labels, k + 1, [0.0] * len(rows),
            np.concatenate([lb_.x_scale, [1.0], np.ones(nub)]), bnd)

    # ------------------------------------------------------------------------------------------
    def bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Scaled ``lbx, ubx, lbg, ubg``: state bounds on the stage states (initial values on a
        phase's first, final values merged with the next phase's linked start values on its end
        stage), control bounds on the control nodes, the state hull rows' bounds."""
        lbx = np.full(self.n_w, -np.inf)
        ubx = np.full(self.n_w, np.inf)
        phases = self.problem.phases
        for k, (ph, lay, st) in enumerate(zip(phases, self.layouts, self.stages)):
            N = lay.N
            if tuple(np.nonzero(np.isfinite(ph.x_lb) | np.isfinite(ph.x_ub))[0]) != tuple(self._bounded[k]):
                raise StagewiseUnsupported(f"solver fatrop: phase {ph.name!r}: the set of bounded states changed "
                                           f"since the condensed layout was built; rebuild it")
            lo, hi = ph.duration.bounds
            lbx[st.sT[0]], ubx[st.sT[0]] = lo, hi
            x0l, x0u = np.maximum(ph.x_lb, ph.x0_lb), np.minimum(ph.x_ub, ph.x0_ub)
            _check(ph, x0l, x0u, "initial")
            lk = self._incoming.get(k)
            if k > 0 and lk is not None:
                x0l, x0u = x0l.copy(), x0u.copy()
                for s in lk.states:
                    i = ph.state_index(s)
                    x0l[i], x0u[i] = -np.inf, np.inf
            lbx[st.sx[0]], ubx[st.sx[0]] = x0l, x0u
            if k == 0:
                lbx[st.sup[0]], ubx[st.sup[0]] = 0.0, 0.0
            for i in range(1, N):
                lbx[st.sx[i]], ubx[st.sx[i]] = ph.x_lb, ph.x_ub
            inner = _interior_u_columns(self.method, 1)  # bounded through the hull rows
            for i in range(N):
                lbx[st.vU[i]] = ph.u_lb[:, None]
                ubx[st.vU[i]] = ph.u_ub[:, None]
                lbx[st.vU[i][:, inner]], ubx[st.vU[i][:, inner]] = -np.inf, np.inf
            lbx[st.sup[N]], ubx[st.sup[N]] = ph.u_lb, ph.u_ub  # the end control (a copy of the last node)
            xfl, xfu = np.maximum(ph.x_lb, ph.xf_lb), np.minimum(ph.x_ub, ph.xf_ub)
            _check(ph, xfl, xfu, "final")
            if k < len(phases) - 1:
                nxt = phases[k + 1]
                lkn = self._incoming.get(k + 1)
                if lkn is not None:
                    nl, nu_ = np.maximum(nxt.x_lb, nxt.x0_lb), np.minimum(nxt.x_ub, nxt.x0_ub)
                    for s, o in zip(lkn.states, lkn.offset):
                        ia, ib = ph.state_index(s), nxt.state_index(s)
                        xfl[ia] = max(xfl[ia], nl[ib] - o)
                        xfu[ia] = min(xfu[ia], nu_[ib] - o)
                    bad = np.nonzero(xfl > xfu)[0]
                    if bad.size:
                        i = int(bad[0])
                        raise ValueError(f"phase {ph.name!r}: end value of {ph.state_names[i]} and the start value "
                                         f"of phase {nxt.name!r} are incompatible ([{xfl[i]}, {xfu[i]}] is empty)")
                free = st.free_states
                if free.size:
                    lbx[st.sw_free] = np.maximum(nxt.x_lb, nxt.x0_lb)[free]
                    ubx[st.sw_free] = np.minimum(nxt.x_ub, nxt.x0_ub)[free]
                lbx[st.sw_T], ubx[st.sw_T] = nxt.duration.bounds
            lbx[st.sx[N]], ubx[st.sx[N]] = xfl, xfu
        lbx /= self.w_scale
        ubx /= self.w_scale
        if not np.any((lbx < ubx) & (np.isfinite(lbx) | np.isfinite(ubx))):
            e = self.stages[-1].sx[-1][0]  # see StagewiseTranscription.bounds
            lbx[e], ubx[e] = -_WIDE, _WIDE
        lg, ug = [], []
        for fn in self._entries_bounds:
            lo, hi = fn()
            lg.append(np.asarray(lo, dtype=float))
            ug.append(np.asarray(hi, dtype=float))
        lbg = np.concatenate(lg) if lg else np.zeros(0)
        ubg = np.concatenate(ug) if ug else np.zeros(0)
        return lbx, ubx, lbg, ubg

    def unpack(self, w: np.ndarray) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """Unscaled ``(T, X, U)`` per phase on the engine's nodes; the collocation states are the
        roots of the defects at ``w`` (Newton, as inside the NLP)."""
        wv = np.asarray(w, dtype=float).ravel()
        wu = wv * self.w_scale
        Xs = self._xfun(wv, self.parameters())
        Xs = [Xs] if isinstance(Xs, ca.DM) else list(Xs)
        return [(float(wu[lay.idx_T]), np.array(X), wu[lay.idx_U]) for lay, X in zip(self.layouts, Xs)]

    def pack(self, phases: list[tuple[float, np.ndarray, np.ndarray]]) -> np.ndarray:
        """Scaled decision vector from unscaled ``(T, X, U)`` per phase (the collocation states are
        not variables: only the mesh-point states are taken from ``X``)."""
        d = self.method.degree
        w = np.zeros(self.n_w)
        for k, ((T, X, U), lay, st) in enumerate(zip(phases, self.layouts, self.stages)):
            X, U = np.asarray(X, float), np.asarray(U, float)
            for i in range(len(st.sx)):
                w[st.sx[i]] = X[:, i * d]
                w[st.sT[i]] = T
                w[st.sup[i]] = U[:, i * d - 1] if i > 0 else 0.0
            for i in range(lay.N):
                w[st.vU[i]] = U[:, i * d:i * d + d]
            if st.sw_T >= 0:
                Tn, Xn, _ = phases[k + 1]
                w[st.sw_T] = Tn
                w[st.sw_free] = np.asarray(Xn, float)[st.free_states, 0]
        return w / self.w_scale

    def layout_key(self) -> str:
        return "cd" + super().layout_key()[2:]

    def stage_dims(self) -> dict[str, list[int]]:
        """Per stage: state size, control size and stage (non-gap) rows."""
        d = self.method.degree
        nx, nu = [], []
        for ph, lay, st in zip(self.problem.phases, self.layouts, self.stages):
            nx += [ph.nx + 1 + ph.nu] * (lay.N + 1)
            nu += [d * ph.nu] * lay.N + [(1 + st.sw_free.size) if st.sw_T >= 0 else 0]
        counts = np.bincount(self.row_stage[self._row_sub == 1], minlength=self.n_stages) \
            if self.n_g else np.zeros(self.n_stages, int)
        return {"nx": nx, "nu": nu, "ng": [int(c) for c in counts]}


class _CondensedStages(ca.Callback):
    """All condensed intervals of one phase as one CasADi function with exact derivatives.

    ``(Z, Q) -> Phi``: ``Z`` (nz, N) the stage variables, ``Q`` (2, N) the mesh fractions and the
    previous-control flags, ``Phi`` (nc + np, N) per interval the collocation states ``X*`` (the
    Newton root of the defects) over the stage rows and the cost (``post``). Derivatives by the
    implicit-function theorem from the root: the Jacobian ``[S; P_X S + P_z]`` (``S = dX*/dz``),
    and, through the reverse function's own Jacobian, the exact Lagrangian Hessian
    ``W' hess(lam' post + mu' r) W`` with ``W = [S; I]`` and ``mu = -A^-T (lam_X + P_X' lam_P)``:
    the Newton iterations are never differentiated. The numbers of the last few points are cached
    (FATROP evaluates the constraints, Jacobian and Hessian at the same iterate). All arithmetic is
    in compiled CasADi functions (no conversion to numpy)."""

    def __init__(self, name: str, N: int, nc: int, nz: int, root: ca.Function, sens: ca.Function,
                 guess: ca.Function, post: ca.Function, post_jac: ca.Function, hess: ca.Function):
        ca.Callback.__init__(self)
        self.N, self.nc, self.nz = N, nc, nz
        self.np = npost = post.size1_out(0)
        self.nphi = nphi = nc + npost
        # per stage: root, S, A^-1, Phi, the Jacobian block
        # values at a point (Newton), and the derivative numbers only when a derivative is asked
        # for (the line search's trial points need values only)
        z, q, xg = ca.MX.sym("z", nz), ca.MX.sym("q", 2), ca.MX.sym("xg", nc)
        Xb, rn = root(z, q, xg)
        vals = ca.Function("vals", [z, q, xg], [ca.vertcat(Xb, post(Xb, z, q)), Xb, rn])
        S, Ai = sens(z, q, xg)  # here xg is the root
        PX, Pz = post_jac(xg, z, q)
        ders = ca.Function("ders", [z, q, xg], [S, Ai, PX, ca.vertcat(S, ca.mtimes(PX, S) + Pz)])
        Zs, Qs, Xg = ca.MX.sym("Z", nz, N), ca.MX.sym("Q", 2, N), ca.MX.sym("Xg", nc, N)
        outs = list(vals.map(N)(Zs, Qs, Xg))
        outs[-1] = ca.mmax(outs[-1])
        self._vals = ca.Function("vals", [Zs, Qs, Xg], outs)
        self._ders = ca.Function("ders", [Zs, Qs, Xg], list(ders.map(N)(Zs, Qs, Xg)))
        self._guess = guess.map(N)
        # the block-diagonal Jacobian and its transpose from the side-by-side blocks
        Jh = ca.MX.sym("J", nphi, nz * N)
        blocks = [Jh[:, k * nz:(k + 1) * nz] for k in range(N)]
        self._jac = ca.Function("blockjac", [Jh], [ca.diagcat(*blocks)])
        self._jacT = ca.Function("jacT", [Jh], [ca.diagcat(*[bk.T for bk in blocks])])
        # the Hessian block per stage: lam (nphi) -> W' hess W
        lam = ca.MX.sym("lam", nphi)
        Xb1, S1, Ai1, PX1 = ca.MX.sym("Xb", nc), ca.MX.sym("S", nc, nz), ca.MX.sym("Ai", nc, nc), ca.MX.sym("PX", npost, nc)
        lP = lam[nc:]
        LX = lam[:nc] + ca.mtimes(PX1.T, lP)
        mu = -ca.mtimes(Ai1.T, LX)
        Hf = hess(Xb1, z, q, lP, mu)
        Wm = ca.vertcat(S1, ca.MX.eye(nz))
        hst = ca.Function("hstage", [Xb1, S1, Ai1, PX1, z, q, lam], [ca.mtimes([Wm.T, Hf, Wm])])
        Xbs, Ss, Ais, PXs = (ca.MX.sym(n, r, c * N) for n, r, c in
                             (("Xb", nc, 1), ("S", nc, nz), ("Ai", nc, nc), ("PX", npost, nc)))
        Ls = ca.MX.sym("L", nphi, N)
        Hh = hst.map(N)(Xbs, Ss, Ais, PXs, Zs, Qs, Ls)
        self._hess = ca.Function("blockhess", [Xbs, Ss, Ais, PXs, Zs, Qs, Ls],
                                 [ca.diagcat(*[Hh[:, k * nz:(k + 1) * nz] for k in range(N)])])
        # reverse products for nadj directions (built on demand)
        self._rev: dict[int, ca.Function] = {}
        self._cache: list[tuple[ca.DM, ca.DM, list]] = []
        self._keep: list[ca.Callback] = []
        self._sp: dict[tuple[int, int], ca.Sparsity] = {}
        self.construct(name, {"enable_fd": False})

    # ---- numbers
    def data(self, Z: ca.DM, Q: ca.DM, derivatives: bool = True) -> list:
        """``[Phi, X*, S, A^-1, P_X, J]`` (blocks side by side) at ``(Z, Q)``, cached; without
        ``derivatives`` only ``[Phi, X*]`` are sure to be there."""
        hit = None
        for entry in self._cache:
            if float(ca.mmax(ca.fabs(entry[0] - Z))) == 0.0 and float(ca.mmax(ca.fabs(entry[1] - Q))) == 0.0:
                hit = entry
                break
        if hit is None:
            # Newton from the last root (a nearby iterate: 1-2 steps), else from the explicit
            # guess; a stage whose defects it does not solve to 1e-8 makes the whole evaluation NaN
            # (the solver then shortens its step) rather than a point off the collocation polynomial
            v = self._vals(Z, Q, self._cache[-1][2][1]) if self._cache else None
            if v is None or not float(v[2]) <= _NEWTON_RESIDUAL:
                v = self._vals(Z, Q, self._guess(Z, Q))
            ok = float(v[2]) <= _NEWTON_RESIDUAL
            hit = (Z, Q, [v[0] if ok else ca.DM.nan(v[0].sparsity()), v[1]], ok)
            self._cache.append(hit)
            if len(self._cache) > 4:
                self._cache.pop(0)
        d = hit[2]
        if derivatives and len(d) == 2:
            if hit[3]:
                d += list(self._ders(Z, Q, d[1]))
            else:
                d += [ca.DM.nan(self._ders.sparsity_out(i)) for i in range(self._ders.n_out())]
        return d

    def rev(self, nadj: int) -> ca.Function:
        """``(J side by side, lam (nphi, N nadj)) -> J_k' lam_k`` per stage and direction."""
        if nadj not in self._rev:
            nz, nphi, N = self.nz, self.nphi, self.N
            Jk, lk = ca.MX.sym("J", nphi, nz), ca.MX.sym("l", nphi)
            f = ca.Function("jtl", [Jk, lk], [ca.mtimes(Jk.T, lk)]).map(N * nadj)
            Jh, L = ca.MX.sym("J", nphi, nz * N), ca.MX.sym("L", nphi, N * nadj)
            self._rev[nadj] = ca.Function("rev", [Jh, L], [f(ca.repmat(Jh, 1, nadj), L)])
        return self._rev[nadj]

    def block_sparsity(self, nr: int, nc: int) -> ca.Sparsity:
        key = (nr, nc)
        if key not in self._sp:
            self._sp[key] = ca.diagcat(*[ca.Sparsity.dense(nr, nc)] * self.N)
        return self._sp[key]

    # ---- the Callback interface
    def get_n_in(self) -> int:
        return 2

    def get_n_out(self) -> int:
        return 1

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.nz if i == 0 else 2, self.N)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self.nphi, self.N)

    def eval(self, arg: list) -> list:
        return [self.data(arg[0], arg[1], derivatives=False)[0]]

    def has_jac_sparsity(self, oind: int, iind: int) -> bool:
        return True

    def get_jac_sparsity(self, oind: int, iind: int, symmetric: bool) -> ca.Sparsity:
        if iind == 0:
            return self.block_sparsity(self.nphi, self.nz)
        return ca.Sparsity(self.nphi * self.N, 2 * self.N)

    def has_jacobian(self) -> bool:
        return True

    def get_jacobian(self, name: str, inames: list, onames: list, opts: dict) -> ca.Function:
        cb = _CondensedJacobian(name, self)
        self._keep.append(cb)
        return cb

    def has_reverse(self, nadj: int) -> bool:
        return True

    def get_reverse(self, nadj: int, name: str, inames: list, onames: list, opts: dict) -> ca.Function:
        cb = _CondensedReverse(name, self, nadj)
        self._keep.append(cb)
        return cb


class _CondensedJacobian(ca.Callback):
    """``(Z, Q, Phi) -> (dPhi/dZ (block diagonal), dPhi/dQ (not needed: zero))``."""

    def __init__(self, name: str, st: _CondensedStages):
        ca.Callback.__init__(self)
        self.st = st
        self.construct(name, {"enable_fd": False})

    def get_n_in(self) -> int:
        return 3

    def get_n_out(self) -> int:
        return 2

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        st = self.st
        return ca.Sparsity.dense(st.nphi, st.N) if i == 2 else st.get_sparsity_in(i)

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        st = self.st
        return st.block_sparsity(st.nphi, st.nz) if i == 0 else ca.Sparsity(st.nphi * st.N, 2 * st.N)

    def eval(self, arg: list) -> list:
        st = self.st
        d = st.data(arg[0], arg[1])
        return [st._jac(d[5]), ca.DM(ca.Sparsity(st.nphi * st.N, 2 * st.N))]


class _CondensedReverse(ca.Callback):
    """``(Z, Q, Phi, Phi_bar) -> (Z_bar, Q_bar)`` for ``nadj`` adjoint directions; for one
    direction its Jacobian in ``Z`` is the exact Lagrangian Hessian of the condensed stages."""

    def __init__(self, name: str, st: _CondensedStages, nadj: int):
        ca.Callback.__init__(self)
        self.st, self.nadj = st, nadj
        self._keep: list[ca.Callback] = []
        self.construct(name, {"enable_fd": False})

    def get_n_in(self) -> int:
        return 4

    def get_n_out(self) -> int:
        return 2

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        st = self.st
        return [ca.Sparsity.dense(st.nz, st.N), ca.Sparsity.dense(2, st.N), ca.Sparsity.dense(st.nphi, st.N),
                ca.Sparsity.dense(st.nphi, st.N * self.nadj)][i]

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        st = self.st
        return ca.Sparsity.dense(st.nz if i == 0 else 2, st.N * self.nadj)

    def eval(self, arg: list) -> list:
        st = self.st
        d = st.data(arg[0], arg[1])
        return [st.rev(self.nadj)(d[5], arg[3]), ca.DM.zeros(2, st.N * self.nadj)]

    def has_jac_sparsity(self, oind: int, iind: int) -> bool:
        return True

    def get_jac_sparsity(self, oind: int, iind: int, symmetric: bool) -> ca.Sparsity:
        st = self.st
        rows = (st.nz if oind == 0 else 2) * st.N * self.nadj
        cols = self.get_sparsity_in(iind).numel()
        if oind == 0 and self.nadj == 1 and iind == 0:
            return st.block_sparsity(st.nz, st.nz)
        if oind == 0 and self.nadj == 1 and iind == 3:
            return st.block_sparsity(st.nz, st.nphi)
        if oind == 0 and iind in (0, 3):  # several directions: not block-structured here
            return ca.Sparsity.dense(rows, cols)
        return ca.Sparsity(rows, cols)

    def has_jacobian(self) -> bool:
        return self.nadj == 1

    def get_jacobian(self, name: str, inames: list, onames: list, opts: dict) -> ca.Function:
        cb = _CondensedHessian(name, self.st)
        self._keep.append(cb)
        return cb


class _CondensedHessian(ca.Callback):
    """The Jacobian of :class:`_CondensedReverse` (one direction): ``dZ_bar/dZ`` = the exact
    Hessian of ``lam' Phi(Z)`` per stage and ``dZ_bar/dPhi_bar`` = the transposed Jacobian."""

    def __init__(self, name: str, st: _CondensedStages):
        ca.Callback.__init__(self)
        self.st = st
        self.construct(name, {"enable_fd": False})

    def get_n_in(self) -> int:
        return 6

    def get_n_out(self) -> int:
        return 8

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        st = self.st
        return [ca.Sparsity.dense(st.nz, st.N), ca.Sparsity.dense(2, st.N), ca.Sparsity.dense(st.nphi, st.N),
                ca.Sparsity.dense(st.nphi, st.N), ca.Sparsity.dense(st.nz, st.N), ca.Sparsity.dense(2, st.N)][i]

    def _shape(self, i: int) -> tuple[int, int]:
        st = self.st
        return (st.nz if i < 4 else 2) * st.N, [st.nz, 2, st.nphi, st.nphi][i % 4] * st.N

    def get_sparsity_out(self, i: int) -> ca.Sparsity:
        st = self.st
        if i == 0:
            return st.block_sparsity(st.nz, st.nz)
        if i == 3:
            return st.block_sparsity(st.nz, st.nphi)
        return ca.Sparsity(*self._shape(i))

    def eval(self, arg: list) -> list:
        st = self.st
        d = st.data(arg[0], arg[1])
        out = [st._hess(d[1], d[2], d[3], d[4], arg[0], arg[1], arg[3])]
        out += [ca.DM(ca.Sparsity(*self._shape(i))) for i in (1, 2)]
        out.append(st._jacT(d[5]))
        out += [ca.DM(ca.Sparsity(*self._shape(i))) for i in range(4, 8)]
        return out


def _bounded_states(problem: OcpProblem) -> list[np.ndarray]:
    """Per phase, the states with a finite lower or upper bound (they get rows at the interior
    collocation points of the condensed layout)."""
    return [np.nonzero(np.isfinite(ph.x_lb) | np.isfinite(ph.x_ub))[0] for ph in problem.phases]


def _condensed_interval(ph: Phase, fns, m: Radau, xs: np.ndarray, us: np.ndarray, Ts: float,
                        bsel: np.ndarray, name: str) -> tuple[ca.Function, ...]:
    """The numbers of one condensed interval, ``z = [x_i, vec(U_i), T, u_prev]`` (scaled),
    ``q = [fraction, has_prev]``: ``newton(z, q)`` -> (the collocation states ``X* = X_i1..X_id``
    (scaled, stacked) solving the Radau defects ``r(X, z) = 0``, ``S = dX*/dz = -A^-1 dr/dz``,
    ``A^-1`` with ``A = dr/dX``); ``post(X, z, q)`` -> the stage rows (path rows at the LGR nodes,
    the bounded states' Bernstein coefficients, ``state_hull_bound``) and the cost (Lagrange quadrature and
    control smoothness) stacked; ``post_jac`` its Jacobians in X and z; ``hess(X, z, q, lam, mu)``
    -> the Hessian in (X, z) of ``lam' post + mu' r`` (for the implicit-function Hessian)."""
    nx, nu, d = ph.nx, ph.nu, m.degree
    nz = nx + nu * d + 1 + nu
    # residual in SX (expanded): unknowns the scaled collocation states
    Xc = ca.SX.sym("Xc", nx * d)
    zs = ca.SX.sym("z", nz)
    qs = ca.SX.sym("q", 2)
    xi = zs[:nx] * ca.DM(xs)
    U = ca.reshape(zs[nx:nx + nu * d], nu, d) * ca.repmat(ca.DM(us), 1, d)
    T = zs[nx + nu * d] * Ts
    up = zs[nx + nu * d + 1:] * ca.DM(us)
    h = T * qs[0]
    Xu = ca.reshape(Xc, nx, d) * ca.repmat(ca.DM(xs), 1, d)
    X = ca.horzcat(xi, Xu)
    res = ca.Function(f"{name}_res", [Xc, ca.vertcat(zs, qs)], [ca.vec(fns.defect(X, U, h))])
    # Newton start: one explicit step from x_i to every collocation point
    f0 = ph.f(xi, U[:, 0])
    guess = ca.vertcat(*[(xi + float(m.tau_c[j]) * h * f0) / ca.DM(xs) for j in range(d)])
    gfun = ca.Function(f"{name}_guess", [zs, qs], [guess])
    # stage rows and cost from the collocation states
    rows = []
    for j in range(d):
        for c in ph.path:
            rows.append(c.fun(Xu[:, j], U[:, j]) / ca.DM(c.scale))
    hull = state_hull_rows(m)  # the bounded states' Bernstein coefficients (as the engine's state_hull_bound)
    if len(bsel) and hull.shape[0]:
        Xb = ca.horzcat(zs[:nx], ca.reshape(Xc, nx, d))[[int(s) for s in bsel], :]
        rows.append(ca.vec(ca.mtimes(Xb, ca.DM(hull.T))))
    wq, _ = m.quadrature_weights()
    J = ca.SX(0)
    for t in ph.lagrange:
        J = J + t.weight * h * sum(float(wq[j]) * t.fun(Xu[:, j], U[:, j]) for j in range(d))
    tc = m.tau_c
    for weight, sel in ph.smoothness:
        sel = list(sel)
        for j in range(d - 1):
            du = (U[:, j + 1] - U[:, j])[sel] / ca.DM(us[sel])
            J = J + weight * ca.sumsqr(du) / (h * float(tc[j + 1] - tc[j]))
        du = (U[:, 0] - up)[sel] / ca.DM(us[sel])
        J = J + qs[1] * weight * ca.sumsqr(du) / (h * float(tc[0]))
    # Newton's root X* with, at (X*, z), A = dr/dX, its inverse and S = -A^-1 dr/dz (numbers only)
    rf = ca.rootfinder(f"{name}_newton", "newton", res, dict(NEWTON_OPTIONS))
    pr = ca.vertcat(zs, qs)
    rX = res(Xc, pr)
    jac = ca.Function(f"{name}_jac", [Xc, pr], [ca.jacobian(rX, Xc), ca.jacobian(rX, zs)])
    z = ca.MX.sym("z", nz)
    q = ca.MX.sym("q", 2)
    pm = ca.vertcat(z, q)
    xg = ca.MX.sym("xg", nx * d)  # the Newton start (the previous iterate's root, or gfun's)
    Xbar = rf(xg, pm)
    root = ca.Function(f"{name}_root", [z, q, xg], [Xbar, ca.mmax(ca.fabs(res(Xbar, pm)))])
    Xr = ca.MX.sym("Xr", nx * d)
    A, Rz = jac(Xr, pm)
    Ainv = ca.solve(A, ca.MX.eye(nx * d), "lapacklu")
    sens = ca.Function(f"{name}_sens", [z, q, Xr], [-ca.mtimes(Ainv, Rz), Ainv])
    P = ca.vertcat(*rows, J) if rows else ca.vertcat(J)
    post = ca.Function(f"{name}_post", [Xc, zs, qs], [P])
    post_jac = ca.Function(f"{name}_post_jac", [Xc, zs, qs], [ca.jacobian(P, Xc), ca.jacobian(P, zs)])
    lam = ca.SX.sym("lam", P.size1())
    mu = ca.SX.sym("mu", nx * d)
    Lr = ca.dot(lam, P) + ca.dot(mu, rX)
    hess = ca.Function(f"{name}_hess", [Xc, zs, qs, lam, mu],
                       [ca.hessian(Lr, ca.vertcat(Xc, zs))[0]])
    return root, sens, gfun, post, post_jac, hess


def transcribe_stagewise(problem: OcpProblem, method: Method, meshes: list[np.ndarray] | None = None,
                         cache: bool = True, condensed: bool = False) -> StagewiseTranscription:
    """The stage-wise transcription of ``problem`` (cached like :func:`~tjff_ocp.ocp.transcribe`:
    on the symbolic structure, the method and the mesh sizes; numbers are read at solve time).
    ``condensed``: the collocation states eliminated inside each stage
    (:class:`CondensedTranscription`); ``False``: they are stage controls."""
    check_stagewise(problem, method)
    meshes = _default_meshes(problem, method, meshes)
    cls = CondensedTranscription if condensed else StagewiseTranscription
    if not cache:
        return cls(problem, method, meshes)
    h = hashlib.sha1(b"condensed" if condensed else b"stagewise")
    h.update(repr([b.tolist() for b in _bounded_states(problem)]).encode())  # hull rows / condensed bound rows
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
    tr = cls(problem, method, meshes)
    _CACHE[key] = tr
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return tr
