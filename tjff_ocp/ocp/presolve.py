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

:func:`coarse_to_fine` is the pre-solve: the problem on a coarse uniform mesh, from the usual
guess, then its optimum mapped onto the fine transcription as a primal-dual warm start (with the
engine's ``WARM_START_OPTIONS``; the
coarse iterations are cheap: an iteration costs about linearly in the number of intervals; the
fine mesh then needs only the last few).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from tjff_ocp.ocp.guess import solution_guess
from tjff_ocp.ocp.solution import Solution
from tjff_ocp.ocp.transcription import Transcription

__all__ = ["mapped_start", "refined_start", "coarse_to_fine"]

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


def coarse_to_fine(tr: Transcription, problem, method, intervals: int, start: dict[str, Any],
                   ipopt_options: dict[str, Any], cache: bool = True, progress=None,
                   stall_iterations: int = 80) -> tuple[dict[str, Any] | None, dict[str, Any]]:
    """The pre-solve: ``problem`` on a uniform mesh of ``intervals`` per phase from ``start`` (the
    usual guess, packed for the coarse layout by the caller through ``start["guess"]``), then its
    optimum mapped onto ``tr`` (:func:`mapped_start`) as a primal-dual warm start.

    The coarse solve is not verified (the fine one is) and is abandoned, like the engine's first
    solve with a diagnosis, when no iterate has come within 1e-3 of feasibility after
    ``stall_iterations`` iterations: then ``None`` is returned and the caller starts the fine mesh
    from its usual guess.

    Parameters
    ----------
    tr
        The fine transcription.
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
    (start, info)
        The fine start (``w, lam_x, lam_g``) or ``None``, and ``info``: coarse intervals,
        iterations, IPOPT status, objective, wall times [s], and ``stalled`` (abandoned for making
        no progress towards feasibility).
    """
    import contextlib

    from tjff_ocp.ocp.solve import CONVERGED, _phase_solutions  # here: solve imports this module
    from tjff_ocp.ocp.transcription import transcribe

    meshes = [np.full(intervals, 1.0 / intervals) for _ in problem.phases]
    tr_c = transcribe(problem, method, meshes, cache=cache)
    if progress is not None:
        progress.stage(f"pre-solve with IPOPT on a coarse mesh: {'/'.join(str(intervals) for _ in problem.phases)} "
                       f"intervals, {tr_c.n_w} variables")
    lbx, ubx, lbg, ubg = tr_c.bounds()
    solver = tr_c.solver(dict(ipopt_options))
    tr_c.recorder.stall_after = stall_iterations
    tr_c.recorder.reset(lbg, ubg, lbx, ubx)
    t0 = time.perf_counter()
    with progress.capture() if progress is not None else contextlib.nullcontext():
        res = solver(x0=np.clip(start["guess"](tr_c), lbx, ubx), p=tr_c.parameters(), lbx=lbx, ubx=ubx,
                     lbg=lbg, ubg=ubg)
    dt = time.perf_counter() - t0
    tr_c.recorder.stall_after = None
    st = solver.stats()
    status = str(st.get("return_status", "unknown"))
    info = {"intervals": [intervals] * len(problem.phases), "iterations": int(st.get("iter_count", 0)),
            "ipopt_status": status, "objective": float(res["f"]), "solve_time_s": dt,
            "build_time_s": tr_c.build_time, "stalled": bool(tr_c.recorder.stalled)}
    if progress is not None:
        progress.note(f"pre-solve IPOPT {status}: {info['iterations']} iterations in {dt:.1f} s, "
                      f"J = {info['objective']:.6g}" +
                      ("" if status in CONVERGED and not tr_c.recorder.stalled else "; the fine mesh starts from the guess"))
    if status not in CONVERGED or tr_c.recorder.stalled:
        return None, info
    w = np.array(res["x"]).ravel()
    sol = Solution(phases=_phase_solutions(tr_c, w), status="presolve", ipopt_status=status,
                   objective=float(res["f"]), iterations=info["iterations"], build_time=0.0, solve_time=dt,
                   resim_error=float("nan"), resim_tol=float("nan"), max_violation=0.0, violations=[],
                   refinements=0, history=[],
                   nlp={"w": w, "lam_x": np.array(res["lam_x"]).ravel(), "lam_g": np.array(res["lam_g"]).ravel()})
    return mapped_start(tr, tr_c, sol), info


def refined_start(tr: Transcription, old: Transcription, sol: Solution, fatrop: bool = False) -> dict[str, Any]:
    """Start of the re-solve on a refined mesh: the previous iterate's primal and dual values mapped
    onto ``tr`` (:func:`mapped_start`; IPOPT then warm-starts with
    :data:`~tjff_ocp.ocp.solve.WARM_START_OPTIONS`), or the primal values alone for FATROP or when the
    previous iterate is not available on its own layout."""
    if fatrop or tr is old or "lam_g" not in sol.nlp or np.size(sol.nlp["lam_g"]) != old.n_g:
        return {"w": tr.pack(solution_guess(tr, sol)), "refined": True}
    return mapped_start(tr, old, sol)
