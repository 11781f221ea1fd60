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
guess, then its iterate mapped onto the fine transcription as a warm start.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from tjff_ocp.ocp.guess import solution_guess
from tjff_ocp.ocp.solution import Solution
from tjff_ocp.ocp.transcription import Transcription

__all__ = ["mapped_start", "refined_start", "coarse_to_fine", "PRESOLVE_WARM_OPTIONS"]

#: IPOPT options of the fine solve started from a mapped coarse iterate (primal and dual).
PRESOLVE_WARM_OPTIONS: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-6,
    "warm_start_bound_frac": 1e-6,
    "warm_start_slack_bound_push": 1e-6,
    "warm_start_slack_bound_frac": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "mu_init": 1e-5,
    "mu_strategy": "adaptive",
}

_DENSITY_KINDS = ("path",)  # row kinds whose multipliers scale with the interval length


def _interval_length(edges: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Length (fraction of the phase) of the interval a node at ``tau`` belongs to; a node on a mesh
    point belongs to the interval it ends (Radau nodes sit in (0, 1] of their interval)."""
    i = np.clip(np.searchsorted(edges, tau - 1e-12, side="left") - 1, 0, edges.size - 2)
    return np.diff(edges)[i]


def _interp(t_new: np.ndarray, t_old: np.ndarray, v_old: np.ndarray) -> np.ndarray:
    order = np.argsort(t_old, kind="stable")
    return np.interp(t_new, t_old[order], v_old[order])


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
        if kind == "defect":
            lam_g[rn] = _interp(tau_new[rn], tau_old[ro], lam_g_old[ro])
        elif kind in _DENSITY_KINDS:
            dens = lam_g_old[ro] / _interval_length(edges_old[k], tau_old[ro])
            lam_g[rn] = _interp(tau_new[rn], tau_old[ro], dens) * _interval_length(edges_new[k], tau_new[rn])
        elif ro.size == rn.size:  # point rows: copy
            lam_g[rn] = lam_g_old[ro]

    # ---- bound multipliers of the nodes
    lam_x = np.zeros(tr.n_w)
    m_old, m_new = old.method, tr.method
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


def coarse_to_fine(problem, method, meshes, guess, ipopt_options: dict[str, Any] | None, n_coarse: int,
                   transcribe_fn, start_fn, solve_fn) -> tuple[dict[str, Any] | None, dict[str, Any]]:
    """Solve ``problem`` on a uniform mesh of ``n_coarse`` intervals per phase and map the result
    onto the fine transcription.

    Parameters
    ----------
    problem, method, meshes, guess, ipopt_options
        As for :func:`~tjff_ocp.ocp.solve.solve` (the fine mesh).
    n_coarse
        Intervals per phase of the coarse mesh.
    transcribe_fn, start_fn, solve_fn
        The engine's transcription, start point and single-solve functions (passed in to keep this
        module free of an import cycle with :mod:`tjff_ocp.ocp.solve`).

    Returns
    -------
    (start, info)
        ``start`` for the fine solve (``None`` if the coarse solve did not converge: the caller
        starts from its usual guess), and ``info`` (coarse mesh, iterations, status, CPU time) for
        the solve history.
    """
    c0 = time.process_time()
    coarse_meshes = [np.full(n_coarse, 1.0 / n_coarse) for _ in problem.phases]
    tr_c = transcribe_fn(problem, method, coarse_meshes)
    res = solve_fn(tr_c, start_fn(tr_c, guess, None), ipopt_options)
    info = {"intervals": [n_coarse] * len(problem.phases), "iterations": res["iterations"],
            "ipopt_status": res["status"], "objective": res["f"], "converged": res["converged"]}
    if not res["converged"]:
        info["cpu_s"] = time.process_time() - c0
        return None, info
    tr_f = transcribe_fn(problem, method, meshes)
    start = mapped_start(tr_f, tr_c, res["solution"])
    info["cpu_s"] = time.process_time() - c0
    return start, info


def refined_start(tr: Transcription, old: Transcription, sol: Solution, fatrop: bool = False) -> dict[str, Any]:
    """Start of the re-solve on a refined mesh: the previous iterate's primal and dual values mapped
    onto ``tr`` (:func:`mapped_start`; IPOPT then warm-starts with
    :data:`~tjff_ocp.ocp.solve.WARM_START_OPTIONS`), or the primal values alone for FATROP or when the
    previous iterate is not available on its own layout."""
    if fatrop or tr is old or "lam_g" not in sol.nlp or np.size(sol.nlp["lam_g"]) != old.n_g:
        return {"w": tr.pack(solution_guess(tr, sol)), "refined": True}
    return mapped_start(tr, old, sol)
