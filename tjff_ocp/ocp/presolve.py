"""Start points carried from one mesh to another: primal *and* dual values (issue 14, item 4).

A solution on one mesh is a good start on another mesh of the same problem only if IPOPT gets its
multipliers too; with primal values alone it re-estimates them and spends tens of iterations
finding its way back. :func:`mapped_start` interpolates a converged iterate's primal values
(through :func:`~tjff_ocp.ocp.guess.solution_guess`) and its multipliers onto another
transcription, using what the multipliers approximate in the continuous problem:

* collocation defects (``lhs - h f`` per collocation point, divided by the state scale): the
  multiplier approximates a quadrature weight times the costate, independent of the interval
  length ``h``: interpolated in time, as it is;
* path constraints and the bounds of interior nodes (one row or variable per node): the
  multiplier approximates ``h w_j mu(t)``, a density times the interval length: interpolated as
  ``multiplier / h`` and multiplied by the new interval length;
* point rows (boundary conditions, linkages, events, the start control) and the bounds of a
  phase's first and last state node and of its duration: copied by name.

:func:`presolve_coarse` is the pre-solve: the problem on a coarse uniform mesh, from the usual
guess; the engine maps its optimum onto the fine transcription (:func:`mapped_start`) as a
primal-dual warm start (with the engine's ``WARM_START_OPTIONS``; the coarse iterations are cheap:
an iteration costs about linearly in the number of intervals; the fine mesh then needs only the
last few), and :func:`predicted_meshes` sizes the first mesh from the coarse optimum's re-simulation errors before
that mesh is built (the refinement rounds it foresees are saved).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from tjff_ocp.ocp.guess import solution_guess
from tjff_ocp.ocp.solution import Solution
from tjff_ocp.ocp.transcription import Transcription

__all__ = ["mapped_start", "refined_start", "presolve_coarse", "predicted_meshes", "PRESOLVE_IPOPT",
           "PRESOLVE_START_OPTIONS", "negative_curvature", "ipopt_inertia_correct"]

#: IPOPT options of the pre-solve on top of the user's (it is only a warm start: the fine mesh
#: converges to the user's tolerance). A looser tolerance stops the pre-solve as soon as it sits at
#: a saddle (the mirror-symmetric trajectories of the water exit and the dives), which
#: :func:`negative_curvature` then leaves; without the escape it would make the fine mesh leave it
#: (BENCHMARKS.md, planner speed).
PRESOLVE_IPOPT: dict[str, Any] = {"tol": 1e-5}

#: IPOPT options of the first mesh's solve from the mapped pre-solve optimum, on top of the engine's
#: ``WARM_START_OPTIONS``: the start is pushed 1e-3 (not 1e-9) into its bounds and its bound multipliers
#: kept above 1e-3. The mapped coarse optimum violates the fine mesh's defects by up to 0.05-0.12
#: (the coarse mesh's own local error); pushed only 1e-9 off its active bounds, IPOPT's fraction-to-
#: the-boundary rule cut the first 10-17 steps to alpha 1e-10 .. 1e-1 (dive 28 fine iterations,
#: surface dive 25, transit 23; with 1e-3: 15, 14, 12, the same optima; BENCHMARKS.md, planner speed).
PRESOLVE_START_OPTIONS: dict[str, Any] = {"warm_start_bound_push": 1e-3, "warm_start_bound_frac": 1e-3,
                                          "warm_start_slack_bound_push": 1e-3, "warm_start_slack_bound_frac": 1e-3,
                                          "warm_start_mult_bound_push": 1e-3}

#: Saddle escapes of the pre-solve: at most this many, each a step of ``SADDLE_STEP`` (largest
#: change of a scaled variable) along the direction of most negative curvature. 0.03 with the
#: saddle's multipliers: the water exit's descent after the escape 56 instead of 61 iterations on
#: 10/10/10 and 15 instead of 20 on the fine mesh, the same minimum (0.1 cold: the shipped value
#: before; 0.03 cold: 75 + 18; BENCHMARKS.md, planner speed, round 3).
MAX_SADDLE_ESCAPES = 2
SADDLE_STEP = 0.03
#: IPOPT options of the solve after an escape, on top of the pre-solve's: a primal-dual warm start
#: from the stepped point (the multipliers stay those of the saddle, ``ESCAPE_DUALS``).
ESCAPE_IPOPT: dict[str, Any] = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                                "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
                                "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9}
#: pass the saddle's multipliers to the solve after an escape (with the warm-start options above)
ESCAPE_DUALS = True

#: Exponent q of the fine mesh's predicted local error, ``e_coarse (h_fine / h_coarse) ** q``
#: (:func:`predicted_meshes`), ``None``: no prediction. The shipped maneuvers' coarse and first
#: fine meshes fell by exponents 1.8-4.3 (BENCHMARKS.md, planner speed): a low value refines more.
PREDICT_EXPONENT: float | None = 3.0
#: Exponent of the test whether a phase is refined before its first solve at all (the optimistic
#: end of the measured range: the file's mesh is kept unless even this predicts it fails)
PREDICT_DETECT_EXPONENT = 4.0
#: a phase predicted above this fraction of the tolerance is refined before its first solve
PREDICT_MARGIN = 0.8

_DENSITY_KINDS = ("path",)  # row kinds whose multipliers scale with the interval length


def _interval_length(edges: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Length (fraction of the phase) of the interval a node at ``tau`` belongs to; a node on a mesh
    point belongs to the interval it ends (Radau nodes sit in (0, 1] of their interval)."""
    i = np.clip(np.searchsorted(edges, tau - 1e-12, side="left") - 1, 0, edges.size - 2)
    return np.diff(edges)[i]


def _defect_node(name: str, tau_x: np.ndarray) -> float:
    """Local time in its interval of a defect row: Radau's ``collocation[k]`` at ``tau_x[k]``, else
    (Hermite-Simpson) the midpoint."""
    if name.endswith("]") and "[" in name:
        return float(tau_x[int(name.rsplit("[", 1)[1][:-1])])
    return 0.5


def _interp(t_new: np.ndarray, t_old: np.ndarray, v_old: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation, extrapolated linearly beyond the first and last old points."""
    order = np.argsort(t_old, kind="stable")
    t, v = t_old[order], v_old[order]
    out = np.interp(t_new, t, v)
    if t.size >= 2 and t[-1] > t[0]:
        for sel, (a, b) in ((t_new < t[0], (0, 1)), (t_new > t[-1], (-2, -1))):
            if np.any(sel) and t[b] > t[a]:
                out[sel] = v[a] + (v[b] - v[a]) * (t_new[sel] - t[a]) / (t[b] - t[a])
    return out


def mapped_start(tr: Transcription, old: Transcription, sol: Solution) -> dict[str, np.ndarray]:
    """Primal and dual start on ``tr`` from ``sol``, a solve of the same problem on ``old``.

    Parameters
    ----------
    tr
        The transcription to start (another mesh of the same problem and method).
    old
        The transcription ``sol`` was solved on (``sol.nlp`` holds its ``w, lam_x, lam_g``).
    sol
        The previous solution.

    Returns
    -------
    dict
        ``w``, ``lam_x``, ``lam_g`` (scaled, as IPOPT sees them) for :func:`~tjff_ocp.ocp.solve.solve`.
    """
    w = tr.pack(solution_guess(tr, sol))
    lam_g_old = np.asarray(sol.nlp["lam_g"], float)
    lam_x_old = np.asarray(sol.nlp["lam_x"], float)
    edges_old = [np.concatenate([[0.0], np.cumsum(lay.fractions)]) for lay in old.layouts]
    edges_new = [np.concatenate([[0.0], np.cumsum(lay.fractions)]) for lay in tr.layouts]

    # ---- constraint multipliers, grouped by (phase, name, label)
    def groups(t: Transcription) -> dict[tuple, list[int]]:
        out: dict[tuple, list[int]] = {}
        for r, key in enumerate(zip(t.rows.phase, t.rows.name, t.rows.label)):
            out.setdefault(key, []).append(r)
        return out

    m_old, m_new = old.method, tr.method
    g_old, g_new = groups(old), groups(tr)
    lam_g = np.zeros(tr.n_g)
    tau_old, tau_new = np.asarray(old.rows.tau, float), np.asarray(tr.rows.tau, float)
    for key, rows_new in g_new.items():
        rows_old = g_old.get(key)
        if not rows_old:
            continue
        k, name = key[0], key[1]
        ro, rn = np.asarray(rows_old), np.asarray(rows_new)
        kind = name.split(".")[0]
        if kind == "defect":  # rows at their collocation point: interval start + h x node
            node = _defect_node(name, m_new.tau_x)
            t_o = tau_old[ro] + node * _interval_length(edges_old[k], tau_old[ro] + 2e-12)
            t_n = tau_new[rn] + node * _interval_length(edges_new[k], tau_new[rn] + 2e-12)
            lam_g[rn] = _interp(t_n, t_o, lam_g_old[ro])
        elif kind in _DENSITY_KINDS:
            dens = lam_g_old[ro] / _interval_length(edges_old[k], tau_old[ro])
            lam_g[rn] = _interp(tau_new[rn], tau_old[ro], dens) * _interval_length(edges_new[k], tau_new[rn])
        elif ro.size == rn.size:  # point rows: copy
            lam_g[rn] = lam_g_old[ro]

    # ---- bound multipliers of the nodes
    lam_x = np.zeros(tr.n_w)
    for k, (lo, ln) in enumerate(zip(old.layouts, tr.layouts)):
        lam_x[ln.idx_T] = lam_x_old[lo.idx_T]
        for what, io, inew in (("x", lo.idx_X, ln.idx_X), ("u", lo.idx_U, ln.idx_U)):
            t_o = m_old.node_tau(lo.fractions, what)
            t_n = m_new.node_tau(ln.fractions, what)
            h_o = _interval_length(edges_old[k], t_o)
            h_n = _interval_length(edges_new[k], t_n)
            for i in range(io.shape[0]):
                dens = lam_x_old[io[i]] / h_o
                lam_x[inew[i]] = _interp(t_n, t_o, dens) * h_n
            if what == "x":  # the phase's end points carry point multipliers (boundary values)
                lam_x[inew[:, 0]] = lam_x_old[io[:, 0]]
                lam_x[inew[:, -1]] = lam_x_old[io[:, -1]]
    return {"w": w, "lam_x": lam_x, "lam_g": lam_g}


#: IPOPT iterations at the end of a solve whose factorizations must all have had the right inertia
#: without correction (IPOPT's ``regularization_size`` 0) for :func:`negative_curvature` to trust
#: them and skip its own eigenvalue solve (BENCHMARKS.md, "Main job, round 5")
INERTIA_ITERATIONS = 3


def ipopt_inertia_correct(regularization: Any, iterations: int = INERTIA_ITERATIONS) -> bool:
    """Whether IPOPT's last ``iterations`` KKT factorizations had the right inertia uncorrected.

    ``regularization`` is IPOPT's per-iteration ``regularization_size`` (``stats()["iterations"]``;
    entry ``k`` is the Hessian shift ``delta_w`` of the factorization that made step ``k``, entry 0
    belongs to the start point and is not counted). A KKT matrix ``[[H + Sigma, J'], [J, 0]]`` with
    the right inertia and no shift means the Hessian of the barrier Lagrangian is positive definite
    on the null space of the constraint Jacobian: the iterate is no saddle of the barrier problem.
    At a saddle IPOPT must shift the Hessian (the water exit's saddle: ``delta_w`` 1e-3 in each
    of its last 6 iterations; after the escape 0 in all of them).
    """
    reg = [] if regularization is None else [float(r) for r in regularization]
    if len(reg) < iterations + 1:  # too few iterations to tell (entry 0 is the start point)
        return False
    return all(r == 0.0 for r in reg[-iterations:])


def negative_curvature(tr: Transcription, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray, g: np.ndarray,
                       active_tol: float = 1e-6, sigma: float = -1e-2, threshold: float = -1e-5,
                       regularization: Any = None) -> tuple[np.ndarray | None, dict[str, Any]]:
    """Direction of most negative curvature of the Lagrangian on the active constraints at a KKT point.

    A point where IPOPT converged is a local minimum only if the Hessian of the Lagrangian is
    positive semi-definite on the tangent space of the active constraints (rows with ``lbg == ubg``,
    inequality rows and variable bounds that are active or carry a multiplier). Its smallest
    eigenvalues there are found by shift-and-invert Lanczos (``scipy.sparse.linalg.eigsh``) through
    one sparse LU of the KKT matrix ``[[H - sigma I, A'], [A, -1e-9 I]]`` on the free variables (``sigma``
    below the eigenvalues sought). A direction is returned only if the least eigenvalue is below
    ``threshold``: the point is then a saddle and a step along the direction (either sign) lowers
    the objective to second order while keeping the active constraints to first order.

    With ``regularization`` (IPOPT's ``regularization_size`` per iteration of the solve that
    reached ``w``) the eigenvalue solve is skipped when IPOPT's last :data:`INERTIA_ITERATIONS`
    factorizations had the right inertia without a Hessian shift
    (:func:`ipopt_inertia_correct`): IPOPT has then shown the curvature positive on the active
    constraints itself (``info["skipped"]``). At a saddle IPOPT shifts the Hessian, and the solve
    runs as without it.

    Returns
    -------
    (direction, info)
        The direction on the scaled variables (largest component +1, so the sign is reproducible)
        or ``None``, and ``info``: the smallest eigenvalues, sizes and CPU time.
    """
    c0 = time.process_time()
    if ipopt_inertia_correct(regularization):  # (before the imports: scipy may still be loading on its thread)
        return None, {"skipped": f"IPOPT's last {INERTIA_ITERATIONS} factorizations had the right inertia "
                                 "without a Hessian shift", "cpu_s": time.process_time() - c0}
    import casadi as ca
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla

    def to_sp(m) -> "sp.csc_matrix":
        m = ca.DM(m)
        r, c = m.sparsity().get_triplet()
        return sp.csc_matrix((np.array(m.nonzeros()).ravel(), (r, c)), shape=m.shape)

    p = tr.parameters()
    lbx, ubx, lbg, ubg = tr.bounds()
    H = to_sp(tr._derivatives["hess_lag"](w, p, 1.0, lam_g))
    if sp.tril(H, -1).nnz == 0 or sp.triu(H, 1).nnz == 0:  # one triangle stored
        H = H + H.T - sp.diags(H.diagonal())
    J = to_sp(tr._derivatives["jac_g"](w, p)[1]).tocsr()
    act_g = (lbg == ubg) | (np.minimum(g - lbg, ubg - g) < active_tol) | (np.abs(lam_g) > active_tol)
    act_x = (np.minimum(w - lbx, ubx - w) < active_tol) | (np.abs(lam_x) > active_tol)
    free = np.flatnonzero(~act_x)
    A = J[np.flatnonzero(act_g)][:, free].tocsc()
    n, m = free.size, A.shape[0]
    info: dict[str, Any] = {"free": int(n), "active_rows": int(m)}
    if n == 0 or n <= m:
        info["cpu_s"] = time.process_time() - c0
        return None, info
    # -1e-9 I on the rows' block: active rows that are linearly dependent (a degenerate vertex) would
    # make the KKT matrix singular; the direction is still one of the constraints to first order
    K = sp.bmat([[H[free][:, free] - sigma * sp.identity(n), A.T], [A, -1e-9 * sp.identity(m)]], format="csc")
    try:
        lu = sla.splu(K)
        op = sla.LinearOperator((n, n), dtype=float,
                                matvec=lambda v: lu.solve(np.concatenate([np.ravel(v), np.zeros(m)]))[:n])
        k = min(6, n - 1)
        nus, vecs = sla.eigsh(op, k=k, which="LM", tol=1e-6, maxiter=2000, v0=np.ones(n) / np.sqrt(n))
    except (RuntimeError, ValueError, sla.ArpackNoConvergence) as exc:  # singular KKT, no convergence
        info.update(error=str(exc).splitlines()[0][:200], cpu_s=time.process_time() - c0)
        return None, info
    vals = sigma + 1.0 / nus
    i = int(np.argmin(vals))
    info.update(eigenvalues=sorted(float(v) for v in vals), cpu_s=time.process_time() - c0)
    if not vals[i] < threshold:
        return None, info
    d = np.zeros(w.size)
    d[free] = vecs[:, i]
    d /= d[np.argmax(np.abs(d))]
    return d, info


def presolve_coarse(problem, method, intervals: int, start: dict[str, Any], ipopt_options: dict[str, Any],
                    cache: bool = True, progress=None,
                    stall_iterations: int = 80) -> tuple[Transcription, Solution | None, dict[str, Any]]:
    """The pre-solve: ``problem`` on a uniform mesh of ``intervals`` per phase from ``start`` (the
    usual guess, packed for the coarse layout by the caller through ``start["guess"]``). The engine
    maps its optimum onto the first mesh (:func:`mapped_start`) as a primal-dual warm start.

    The coarse solve is not verified (the fine one is) and is abandoned, like the engine's first
    solve with a diagnosis, when no iterate has come within 1e-3 of feasibility after
    ``stall_iterations`` iterations.

    Parameters
    ----------
    problem, method
        The problem and its method (the coarse mesh uses the same method).
    intervals
        Intervals per phase of the coarse mesh.
    start
        ``{"guess": callable(transcription) -> packed w}``: the initial guess on any layout.
    ipopt_options
        The user's IPOPT options (the engine's defaults apply underneath).
    cache, progress, stall_iterations
        As for :func:`~tjff_ocp.ocp.solve.solve`.

    Returns
    -------
    (coarse transcription, coarse solution or ``None``, info)
        The solution (status ``"presolve"``, its ``nlp`` holding the iterate) is ``None`` when the
        coarse solve did not converge or stalled (the caller then starts the fine mesh from its
        usual guess). ``info``: coarse intervals, iterations, IPOPT status, objective, wall times
        [s], ``stalled`` (abandoned for making no progress towards feasibility) and
        ``saddle_checks`` (per converged coarse solve, the least curvature on its active
        constraints, :func:`negative_curvature`; a negative one was stepped off and solved again;
        ``skipped`` where IPOPT's own factorizations showed no negative curvature).
    """
    import contextlib

    from tjff_ocp.ocp.solve import CONVERGED  # here: solve imports this module
    from tjff_ocp.ocp.transcription import transcribe

    meshes = [np.full(intervals, 1.0 / intervals) for _ in problem.phases]
    tr_c = transcribe(problem, method, meshes, cache=cache)
    if progress is not None:
        progress.stage(f"pre-solve with IPOPT on a coarse mesh: {'/'.join(str(intervals) for _ in problem.phases)} "
                       f"intervals, {tr_c.n_w} variables")
    lbx, ubx, lbg, ubg = tr_c.bounds()
    solver = tr_c.solver({**ipopt_options, **PRESOLVE_IPOPT})
    tr_c.recorder.stall_after = stall_iterations
    tr_c.recorder.prefetch = True  # the saddle check's scipy import, on a thread while IPOPT iterates
    tr_c.recorder.reset(lbg, ubg, lbx, ubx)
    t0 = time.perf_counter()
    with progress.capture() if progress is not None else contextlib.nullcontext():
        res = solver(x0=np.clip(start["guess"](tr_c), lbx, ubx), p=tr_c.parameters(), lbx=lbx, ubx=ubx,
                     lbg=lbg, ubg=ubg)
    tr_c.recorder.stall_after = None
    st = solver.stats()
    status = str(st.get("return_status", "unknown"))
    stalled = bool(tr_c.recorder.stalled)
    iterations = int(st.get("iter_count", 0))
    escapes: list[dict[str, Any]] = []
    # a converged pre-solve may sit at a saddle (a symmetric trajectory of a symmetric problem): step
    # along the direction of most negative curvature and solve again, before the fine mesh inherits it
    while status in CONVERGED and not stalled and len(escapes) < MAX_SADDLE_ESCAPES:
        w = np.array(res["x"]).ravel()
        d, nc = negative_curvature(tr_c, w, np.array(res["lam_x"]).ravel(), np.array(res["lam_g"]).ravel(),
                                   np.array(res["g"]).ravel(),
                                   regularization=st.get("iterations", {}).get("regularization_size"))
        nc["objective"] = float(res["f"])
        escapes.append(nc)
        if d is None:
            break
        if progress is not None:
            progress.note(f"pre-solve: J = {float(res['f']):.6g} is a saddle (curvature {min(nc['eigenvalues']):.2e} "
                          f"on the active constraints); stepping off it along the negative curvature")
        tr_c.recorder.reset(lbg, ubg, lbx, ubx)
        esc = tr_c.solver({**ipopt_options, **PRESOLVE_IPOPT, **ESCAPE_IPOPT}) if ESCAPE_IPOPT else solver
        duals = {"lam_x0": res["lam_x"], "lam_g0": res["lam_g"]} if ESCAPE_DUALS else {}
        with progress.capture() if progress is not None else contextlib.nullcontext():
            res = esc(x0=np.clip(w + SADDLE_STEP * d, lbx, ubx), p=tr_c.parameters(), lbx=lbx, ubx=ubx,
                      lbg=lbg, ubg=ubg, **duals)
        st = esc.stats()
        status = str(st.get("return_status", "unknown"))
        iterations += int(st.get("iter_count", 0))
    dt = time.perf_counter() - t0
    info = {"intervals": [intervals] * len(problem.phases), "iterations": iterations,
            "ipopt_status": status, "objective": float(res["f"]), "solve_time_s": dt,
            "build_time_s": tr_c.build_time, "stalled": stalled, "saddle_checks": escapes}
    if progress is not None:
        progress.note(f"pre-solve IPOPT {status}: {info['iterations']} iterations in {dt:.1f} s, "
                      f"J = {info['objective']:.6g}" +
                      ("" if status in CONVERGED and not tr_c.recorder.stalled else "; the fine mesh starts from the guess"))
    if status not in CONVERGED or stalled:
        return tr_c, None, info
    return tr_c, presolve_solution(tr_c, res, info), info


def presolve_solution(tr_c, res: dict, info: dict[str, Any]) -> Solution:
    """The converged pre-solve (or library start) of ``tr_c`` as a :class:`Solution` whose ``nlp`` holds
    IPOPT's primal and dual values, for the fine mesh to start from.

    Parameters
    ----------
    tr_c
        The coarse transcription the NLP was solved on.
    res
        The CasADi ``nlpsol`` result (``x``, ``f``, ``lam_x``, ``lam_g``).
    info
        The solve's record (``ipopt_status``, ``iterations``, ``solve_time_s``).

    Returns
    -------
    Solution
        Status ``"presolve"``, no re-simulation (NaN errors).
    """
    from tjff_ocp.ocp.solve import _phase_solutions  # here: solve imports this module
    w = np.array(res["x"]).ravel()
    return Solution(phases=_phase_solutions(tr_c, w), status="presolve", ipopt_status=info["ipopt_status"],
                    objective=float(res["f"]), iterations=info["iterations"], build_time=0.0,
                    solve_time=info["solve_time_s"], resim_error=float("nan"), resim_tol=float("nan"),
                    max_violation=0.0, violations=[], refinements=0, history=[],
                    nlp={"w": w, "lam_x": np.array(res["lam_x"]).ravel(), "lam_g": np.array(res["lam_g"]).ravel()})


def predicted_meshes(problem, meshes: list[np.ndarray], coarse: Solution, tol: float, max_intervals: int = 400,
                     exponent: float | None = None) -> tuple[list[np.ndarray], dict[str, Any]]:
    """The fine meshes, refined where the coarse solution predicts they would not re-simulate within ``tol``.

    Each coarse phase is re-simulated (:func:`~tjff_ocp.ocp.verify.resimulate_phase`); the local
    error of a fine interval is predicted from the coarse interval holding its midpoint as
    ``e_c (h_fine / h_coarse) ** q``, the phase's global error as that times the coarse
    amplification ``max(1, global / max local)``. A phase predicted above :data:`PREDICT_MARGIN` x
    ``tol`` with the optimistic exponent :data:`PREDICT_DETECT_EXPONENT` (the given mesh is trusted
    unless even that predicts a failure) is refined with :func:`~tjff_ocp.ocp.verify.refine_mesh`
    on the errors predicted with ``q`` = ``exponent`` (default :data:`PREDICT_EXPONENT`), as a
    refinement round would on the measured ones, until those are within the margin (at most three
    passes). The fine solve is still verified and refined as
    before: the prediction only saves the rounds it foresees.

    Returns
    -------
    (meshes, info)
        Per phase the fractions (the given ones where no refinement is predicted) and ``info``: the
        coarse global errors, the predicted ones before and after, the CPU time of the check.
    """
    from tjff_ocp.ocp.verify import refine_mesh, resimulate_phases

    q = PREDICT_EXPONENT if exponent is None else exponent
    if q is None:
        return [np.asarray(fr, float) for fr in meshes], {"exponent": None}
    c0 = time.process_time()
    out: list[np.ndarray] = []
    info: dict[str, Any] = {"exponent": q, "coarse_error": [], "predicted_error": [], "predicted_after": []}
    resims = resimulate_phases(coarse.phases, [ph.f for ph in problem.phases], local=True)  # two at a time
    for ps, ph, fr, r in zip(coarse.phases, problem.phases, meshes, resims):
        e_c = np.asarray(r["interval_errors"], float)
        g_c = float(r["error"])
        edges_c = np.concatenate([[0.0], np.cumsum(ps.fractions)])
        amp = max(1.0, g_c / float(np.max(e_c))) if np.all(np.isfinite(e_c)) and np.max(e_c) > 0 else 1.0

        def predict(f: np.ndarray, q: float = q) -> np.ndarray:
            mid = np.cumsum(f) - 0.5 * f
            i = np.clip(np.searchsorted(edges_c, mid, side="right") - 1, 0, e_c.size - 1)
            return e_c[i] * (f / np.diff(edges_c)[i]) ** q

        fr = np.asarray(fr, float)
        e_f = predict(fr)
        g_detect = float(amp * np.max(predict(fr, PREDICT_DETECT_EXPONENT)))
        info["coarse_error"].append(g_c)
        info["predicted_error"].append(g_detect)
        if not np.isfinite(g_c) or not np.all(np.isfinite(e_c)) or g_detect <= PREDICT_MARGIN * tol:
            out.append(fr)
            info["predicted_after"].append(g_detect)
            continue
        n0 = fr.size
        for _ in range(3):  # at most three passes and 3 x the given intervals: a prediction, not a round
            if amp * np.max(e_f) <= PREDICT_MARGIN * tol or fr.size > 3 * n0:
                break
            new = refine_mesh(fr, e_f, tol, q - 1.0, max_intervals, global_error=float(amp * np.max(e_f)))
            if new is None:
                break
            fr = new
            e_f = predict(fr)
        out.append(fr)
        info["predicted_after"].append(float(amp * np.max(e_f)))
    info["cpu_s"] = time.process_time() - c0
    return out, info


def refined_start(tr: Transcription, old: Transcription, sol: Solution, fatrop: bool = False) -> dict[str, Any]:
    """Start of the re-solve on a refined mesh: the previous iterate's primal and dual values mapped
    onto ``tr`` (:func:`mapped_start`; IPOPT then warm-starts with
    :data:`~tjff_ocp.ocp.solve.WARM_START_OPTIONS`), or the primal values alone for FATROP or when the
    previous iterate is not available on its own layout."""
    if fatrop or tr is old or "lam_g" not in sol.nlp or np.size(sol.nlp["lam_g"]) != old.n_g:
        return {"w": tr.pack(solution_guess(tr, sol)), "refined": True}
    return mapped_start(tr, old, sol)
