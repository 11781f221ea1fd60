"""A warm start moved onto changed boundary values.

A warm start is the previous optimum's primal and dual values on its own mesh. When the new problem
differs in a boundary value (a start depth, an end altitude), the previous start or end node lies
outside the new initial or final bounds; IPOPT's clipping moves that single node onto the bound
and leaves the jump in the first (last) interval's collocation defects: on the water exit with the
start depth 0.1 m deeper, a scaled infeasibility of 0.41 at iteration 0 that IPOPT removed in short
steps (16 iterations). :func:`shift_onto_boundaries` spreads the change over the phase instead
(:func:`_stretch`: the changed state's trajectory stretched between its start and end values), so
no single interval carries the jump; a linked next phase starts where the shifted end is.

:func:`tangent_predictor` (``solve(..., warm_predictor=True)``) moves the previous primal-dual
optimum along the linearized KKT conditions instead, with the active set updated for the new
bounds (BENCHMARKS.md, warm re-solve: fewer IPOPT iterations, about as much CPU in its linear
solves as the iterations it saves).

:func:`qp_homotopy` solves the QP of that linearization exactly (every inequality free to change its
activity), following its solution from the old bounds to the new ones one active-set change at a
time (a parametric active-set method, as qpOASES's online strategy); its breakpoints are solved on
one factorization bordered by the active-set changes. :func:`homotopy_predictor` takes two such SQP
steps (the second re-linearized at the first QP's solution) and is the default start of a warm
re-solve (``solve(..., warm_predictor="homotopy")``; BENCHMARKS.md, warm re-solve round 8: 24 of 26
small changes within 10 IPOPT iterations, against 14 from the stretch, at less CPU in all).
"""
from __future__ import annotations

import numpy as np

__all__ = ["shift_onto_boundaries", "tangent_predictor", "qp_homotopy", "homotopy_predictor", "PREDICTOR_OPTIONS",
           "WARM_PREDICTORS"]

#: the starts of a warm re-solve (``solve(..., warm_predictor=...)``): the stretched previous optimum,
#: the tangential predictor, the QP homotopy (the default)
WARM_PREDICTORS = ("stretch", "tangent", "homotopy")

#: IPOPT options for a start at the predicted point (over the warm-start options): pushes 1e-5
#: (not 1e-9) so that the bounds the predictor just made active do not cut the first steps;
#: measured against 1e-9 / 1e-3 in benchmarks/bench_warm.py (BENCHMARKS.md, warm re-solve)
PREDICTOR_OPTIONS: dict = {"warm_start_bound_push": 1e-5, "warm_start_slack_bound_push": 1e-5,
                           "warm_start_bound_frac": 1e-5, "warm_start_slack_bound_frac": 1e-5, "mu_init": 1e-6}


def shift_onto_boundaries(tr, w: np.ndarray) -> np.ndarray:
    """The scaled decision vector ``w`` of ``tr`` with each phase's state nodes shifted so that its
    start and end states lie inside the current initial and final bounds (``w`` itself, unchanged,
    if they already do).

    Parameters
    ----------
    tr
        A transcription (:class:`~tjff_ocp.ocp.transcription.Transcription` or a stage-wise layout)
        whose layout ``w`` belongs to; its problem's bounds are the new ones.
    w
        Scaled decision vector (a previous optimum).

    Returns
    -------
    numpy.ndarray
        Scaled decision vector.
    """
    w = np.asarray(w, dtype=float)
    problem = tr.problem
    phases = tr.unpack(w)
    carry: dict[int, np.ndarray] = {}  # per phase: the shift its linked start states inherit
    out, moved = [], False
    for k, ((T, X, U), ph, lay) in enumerate(zip(phases, problem.phases, tr.layouts)):
        X = np.array(X, dtype=float)
        d0 = carry.get(k, np.zeros(ph.nx))
        x0 = X[:, 0] + d0
        d0 = d0 + np.clip(x0, np.maximum(ph.x_lb, ph.x0_lb), np.minimum(ph.x_ub, ph.x0_ub)) - x0
        xf = X[:, -1]
        df = np.clip(xf, np.maximum(ph.x_lb, ph.xf_lb), np.minimum(ph.x_ub, ph.xf_ub)) - xf
        for lk in problem.linkages:
            if lk.a == k:
                nxt = problem.phases[lk.b]
                c = carry.setdefault(lk.b, np.zeros(nxt.nx))
                for s in lk.states:
                    c[nxt.state_index(s)] = df[ph.state_index(s)]
        if np.any(d0 != 0.0) or np.any(df != 0.0):
            X = _stretch(X, d0, df, tr.method.node_tau(lay.fractions, "x"))
            moved = True
        out.append((T, X, np.asarray(U, dtype=float)))
    return tr.pack(out) if moved else w


def _stretch(X: np.ndarray, d0: np.ndarray, df: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """State nodes ``X`` (nx, n) whose first column moves by ``d0`` and last by ``df``.

    A state that travels (``|x_f - x_0|`` large against the change) is mapped affinely in its own
    values, ``x -> x_0 + d0 + (x - x_0) s`` with ``s = (x_f + df - x_0 - d0) / (x_f - x_0)``: the
    trajectory keeps its shape, a hover stays a hover and the slope changes in proportion to the
    motion (the water exit 0.1 m deeper: the optimum's depth change is within 0.007 m of this map
    at mid-phase, against 0.026 m for a blend linear in time). Other states are blended linearly
    in the phase time ``tau``."""
    X = X.copy()
    span = X[:, -1] - X[:, 0]
    for i in np.nonzero((d0 != 0.0) | (df != 0.0))[0]:
        s = (span[i] + df[i] - d0[i]) / span[i] if span[i] != 0.0 else np.inf
        if 0.5 <= s <= 2.0:
            X[i] = X[i, 0] + d0[i] + (X[i] - X[i, 0]) * s
        else:
            X[i] = X[i] + d0[i] * (1.0 - tau) + df[i] * tau
    return X


def _linearized(tr, w: np.ndarray, lam_g: np.ndarray):
    """The KKT conditions' linearization at ``(w, lam_g)`` (scaled): ``grad f``, ``g``, the
    constraint Jacobian ``J`` (CSC) and the Lagrangian's Hessian ``H`` (both triangles, CSC), from
    the transcription's derivative functions."""
    import scipy.sparse as sp

    p = tr.parameters()
    d = tr._derivatives
    _, gf = d["grad_f"](w, p)
    g, Jc = d["jac_g"](w, p)
    gf, g = np.asarray(gf, dtype=float).ravel(), np.asarray(g, dtype=float).ravel()
    Hu = _csc(d["hess_lag"](w, p, 1.0, lam_g))
    return gf, g, _csc(Jc), (Hu + sp.triu(Hu, 1).T).tocsc()


def _active_set(w: np.ndarray, g: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray,
                old_bounds: tuple[np.ndarray, ...], fixed: np.ndarray, eq: np.ndarray,
                tol_active: float) -> tuple[np.ndarray, np.ndarray]:
    """The active set of the previous optimum: per variable and row ``-1`` at the lower bound, ``+1``
    at the upper, ``0`` free (a bound within ``tol_active`` of the point, with a multiplier of its
    sign); fixed variables and equality rows are ``0`` (always held)."""
    lbx0, ubx0, lbg0, ubg0 = (np.asarray(b, dtype=float) for b in old_bounds)
    ax = np.zeros(w.size, dtype=int)
    ax[(lam_x < 0) & (w - lbx0 < tol_active)] = -1
    ax[(lam_x > 0) & (ubx0 - w < tol_active)] = 1
    ag = np.zeros(g.size, dtype=int)
    ag[(lam_g < 0) & (g - lbg0 < tol_active)] = -1
    ag[(lam_g > 0) & (ubg0 - g < tol_active)] = 1
    ax[fixed], ag[eq] = 0, 0
    return ax, ag


def tangent_predictor(tr, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray,
                      old_bounds: tuple[np.ndarray, ...], new_bounds: tuple[np.ndarray, ...],
                      sweeps: int = 8, tol_active: float = 1e-7, reg: float = 1e-9) -> dict | None:
    """The previous optimum moved to the changed bounds by the tangential (first-order) predictor.

    The KKT conditions of the NLP are linearized at the previous primal-dual optimum ``(w, lam_x,
    lam_g)`` (scaled, CasADi's sign convention: ``grad f + J' lam_g + lam_x = 0``) and solved with
    the new bounds: the QP ``min grad f' dw + dw' H dw / 2`` subject to the linearized constraints,
    with the bounds that were active at the previous optimum held at their new values (an equality
    row, a fixed start state, a bound with a multiplier). The active set then changes the way a
    primal-dual active-set method changes it, for at most ``sweeps`` linear solves: a bound whose
    multiplier changed sign is released, a bound the step crossed becomes active (sIPOPT's
    sensitivity step with its "bound that would be crossed" rule, repeated on the same
    linearization). Every sweep is one sparse KKT solve of the NLP's size (:func:`_kkt_solve`);
    the derivatives are evaluated once.

    Parameters
    ----------
    tr
        The engine's transcription (its ``_derivatives``), with the new problem's bounds.
    w, lam_x, lam_g
        The previous optimum (scaled), converged.
    old_bounds, new_bounds
        ``(lbx, ubx, lbg, ubg)`` (scaled) of the previous and of the changed problem.
    sweeps
        Maximum number of linear solves.
    reg
        Regularization of the KKT matrix (primal ``+reg``, active rows ``-reg``).
    tol_active
        A bound within this (scaled) distance of the previous optimum, with a multiplier of the
        bound's sign, is active there.

    Returns
    -------
    dict or None
        ``w``, ``lam_x``, ``lam_g`` of the predicted point (``w`` may lie outside the new bounds by
        the linearization error; clip it), ``sweeps`` (linear solves done), ``changes`` (active-set
        changes per sweep) and ``cpu_s``; ``None`` when no bound changed or the linear solve failed.
    """
    import time

    import scipy.sparse as sp

    t0 = time.process_time()
    lbx0, ubx0, lbg0, ubg0 = (np.asarray(b, dtype=float) for b in old_bounds)
    lbx, ubx, lbg, ubg = (np.asarray(b, dtype=float) for b in new_bounds)
    same = [np.array_equal(a, b) for a, b in zip((lbx0, ubx0, lbg0, ubg0), (lbx, ubx, lbg, ubg))]
    if all(same):
        return None
    w, lam_x, lam_g = (np.asarray(v, dtype=float) for v in (w, lam_x, lam_g))
    n, m = w.size, lam_g.size
    gf, g, J, H = _linearized(tr, w, lam_g)
    # the KKT pattern once, every diagonal entry present: [[H, J'], [J, 0]]
    Hc, Jo = H.tocoo(), J.tocoo()
    idx = np.arange(n + m)
    tr_r = np.concatenate([Hc.row, Jo.row + n, Jo.col, idx])
    tr_c = np.concatenate([Hc.col, Jo.col, Jo.row + n, idx])
    tr_v = np.concatenate([Hc.data, Jo.data, Jo.data, np.zeros(n + m)])
    Kc = sp.csc_matrix((np.ones(tr_v.size), (tr_r, tr_c)), shape=(n + m, n + m))
    Kc.sort_indices()
    Kv = sp.csc_matrix((tr_v, (tr_r, tr_c)), shape=(n + m, n + m))
    Kv.sort_indices()
    if Kv.nnz != Kc.nnz or not np.array_equal(Kv.indices, Kc.indices):
        return None
    rows, vals0 = Kc.indices, Kv.data
    cols = np.repeat(np.arange(n + m), np.diff(Kc.indptr))
    fixed = lbx == ubx
    eq = lbg == ubg
    ax, ag = _active_set(w, g, lam_x, lam_g, old_bounds, fixed, eq, tol_active)
    changes: list[int] = []
    out = None
    with np.errstate(invalid="ignore"):
        for _ in range(sweeps):
            held = fixed | (ax != 0)  # variables held at a bound: eliminated (unit row and column)
            on = eq | (ag != 0)  # rows held at a bound; the others have lam = 0 (row -lam = 0)
            dw = np.where(held, np.where(fixed | (ax < 0), lbx, ubx) - w, 0.0)
            out_row = np.concatenate([held, ~on])
            vals = np.where(out_row[rows] | out_row[cols], 0.0, vals0)
            diag = rows == cols
            primal, dual = diag & (rows < n), diag & (rows >= n)
            held_r, on_r = held[np.minimum(rows, n - 1)], on[np.maximum(rows - n, 0)]
            # a small regularization (as IPOPT's delta_w, delta_c) for degenerate active sets
            # (dependent active rows, a bang arc whose Hessian block is zero)
            vals[primal & ~held_r] += reg
            vals[dual & on_r] = -reg
            vals[primal & held_r] = 1.0
            vals[dual & ~on_r] = -1.0
            tgt = np.where(eq | (ag < 0), lbg, ubg)
            r1 = -gf - H @ dw
            r2 = np.where(on, tgt - g - J @ dw, 0.0)
            r1[held] = dw[held]
            Ks = sp.csc_matrix((vals, Kc.indices, Kc.indptr), shape=Kc.shape)
            sol = _kkt_solve(Ks, np.concatenate([r1, r2]), n)
            if sol is None:
                return None
            if not np.all(np.isfinite(sol)):
                return None
            dw = np.where(held, dw, sol[:n])
            lg_new = np.where(on, sol[n:], 0.0)
            lx_new = np.where(held, -(gf + H @ dw + J.T @ lg_new), 0.0)
            out = (w + dw, lx_new, lg_new)
            wl, gl = w + dw, g + J @ dw
            release_x = ~fixed & (((ax < 0) & (lx_new > 0)) | ((ax > 0) & (lx_new < 0)))
            release_g = ~eq & (((ag < 0) & (lg_new > 0)) | ((ag > 0) & (lg_new < 0)))
            tol = 1e-9
            add_lx, add_ux = (ax == 0) & ~fixed & (wl < lbx - tol), (ax == 0) & ~fixed & (wl > ubx + tol)
            add_lg, add_ug = (ag == 0) & ~eq & (gl < lbg - tol), (ag == 0) & ~eq & (gl > ubg + tol)
            ax[release_x], ag[release_g] = 0, 0
            ax[add_lx], ax[add_ux], ag[add_lg], ag[add_ug] = -1, 1, -1, 1
            changes.append(int(release_x.sum() + release_g.sum() + add_lx.sum() + add_ux.sum()
                               + add_lg.sum() + add_ug.sum()))
            if changes[-1] == 0:
                break
    assert out is not None
    return {"w": out[0], "lam_x": out[1], "lam_g": out[2], "sweeps": len(changes), "changes": changes,
            "cpu_s": time.process_time() - t0}


def qp_homotopy(tr, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray,
                old_bounds: tuple[np.ndarray, ...] | None, new_bounds: tuple[np.ndarray, ...],
                max_breakpoints: int = 300, tol_active: float = 1e-7, reg: float = 1e-9,
                tol: float = 1e-10, max_border: int = 150, tie: float = 1e-12) -> dict | None:
    """The QP of the KKT conditions linearized at the previous optimum, with the new bounds, solved
    exactly by a parametric active-set method.

    The QP is that of :func:`tangent_predictor` (``min grad f' dw + dw' H dw / 2``, the linearized
    constraints) with every simple bound and inequality row free to change its activity. Its
    bounds move from ``old_bounds`` (``t = 0``, where the previous optimum solves it with the active
    set of :func:`tangent_predictor`) to ``new_bounds`` (``t = 1``). For a fixed active set the
    solution is affine in ``t``; it is followed to the first breakpoint, where an inactive bound
    becomes binding (it joins the active set) or an active one's multiplier reaches zero (it leaves),
    and so on to ``t = 1``; ties change together. The KKT matrix of the first active set (every bound
    a row, an inactive one's row ``-lam = 0``) is factorized once (QDLDL); the changes since border it
    (an added constraint's row, or a unit column that frees a removed one's row and sets its
    multiplier to zero), solved through their Schur complement (one solve per change, a small dense
    system updated by a row and a column per change); after ``max_border`` changes the current active
    set is factorized afresh. The path is followed on the operator the factor solves (the KKT matrix
    regularized by ``+-1e-7``: no refinement per breakpoint, 3-4 ms each on the dive's 17k rows); the
    end point is refined on the bordered KKT matrix itself. A bound that joins the active set a
    second time stays in it, its multiplier free in sign: where the reduced Hessian is singular the
    path folds and a bound would leave and join again at the same ``t`` without end (the dive's end
    depth -0.1 m). No convexity check: along a path where the reduced Hessian loses definiteness the
    point is a KKT point of the QP, not necessarily its minimum (IPOPT, started from it, still
    decides).

    Parameters
    ----------
    tr
        The engine's transcription (its ``_derivatives``), with the new problem's bounds.
    w, lam_x, lam_g
        The previous optimum (scaled, CasADi's sign convention), converged; or, with ``old_bounds``
        ``None``, any primal-dual point (the end of a previous homotopy).
    old_bounds, new_bounds
        ``(lbx, ubx, lbg, ubg)`` (scaled) of the previous and of the changed problem. ``old_bounds``
        ``None``: the problem at ``t = 0`` is built around the point (its bounds and rows with a
        multiplier of their sign active and held at the point's values, the others relaxed to
        contain it; with the gradient ``-J' lam_g - lam_x`` the point solves that QP), so the path
        leads from the point to the QP of its own linearization: a further SQP step.
    max_breakpoints
        At most this many active-set changes; then the solution for ``t = 1`` on the last active set
        is returned with status ``"max_breakpoints"``.
    tol_active, reg
        As in :func:`tangent_predictor`.
    tol
        A bound is crossed (a multiplier has the wrong sign) by more than this at ``t = 1`` before
        it blocks the step.
    max_border
        Changes bordered onto one factorization before the next.
    tie
        Candidates whose breakpoint lies within this (in the path's remaining fraction) of the first
        one change together.

    Returns
    -------
    dict or None
        ``w``, ``lam_x``, ``lam_g`` (the QP's solution and multipliers), ``status`` (``"solved"``:
        the exact QP solution at ``t = 1``), ``t`` (where the path stopped), ``breakpoints``,
        ``changes`` (bounds and rows joining, leaving), ``factorizations``, ``solves`` and ``cpu_s``;
        ``None`` when QDLDL is missing or a solve failed.
    """
    import time

    import scipy.sparse as sp

    try:
        import qdldl
    except ImportError:
        return None
    t0 = time.process_time()
    lbx1, ubx1, lbg1, ubg1 = (np.asarray(b, dtype=float) for b in new_bounds)
    w, lam_x, lam_g = (np.asarray(v, dtype=float) for v in (w, lam_x, lam_g))
    n, m = w.size, lam_g.size
    N = n + m + n  # primal, rows, bounds
    gf, g, J, H = _linearized(tr, w, lam_g)
    J = J.tocsr()
    fixed, eq = lbx1 == ubx1, lbg1 == ubg1
    if old_bounds is None:
        # a point that solves no QP (the end of a previous homotopy, re-linearized): the problem at
        # t = 0 is built around it; its bounds with a multiplier of their sign hold it (with the
        # gradient -J' lam_g - lam_x the point is the QP's solution), the others contain it
        ax = np.where(np.isfinite(lbx1) & (lam_x < 0), -1, np.where(np.isfinite(ubx1) & (lam_x > 0), 1, 0))
        ag = np.where(np.isfinite(lbg1) & (lam_g < 0), -1, np.where(np.isfinite(ubg1) & (lam_g > 0), 1, 0))
        ax[fixed], ag[eq] = 0, 0
        lam_x = np.where(fixed | (ax != 0), lam_x, 0.0)
        lam_g = np.where(eq | (ag != 0), lam_g, 0.0)
        old_bounds = (np.where(ax < 0, w, np.minimum(lbx1, w)), np.where(ax > 0, w, np.maximum(ubx1, w)),
                      np.where(eq | (ag < 0), g, np.minimum(lbg1, g)), np.where(eq | (ag > 0), g, np.maximum(ubg1, g)))
    else:
        ax, ag = _active_set(w, g, lam_x, lam_g, old_bounds, fixed, eq, tol_active)
    lbx0, ubx0, lbg0, ubg0 = (np.asarray(b, dtype=float) for b in old_bounds)

    class _LU:  # SciPy's LU of the unperturbed matrix (QDLDL's perturbed factor did not refine)
        def __init__(self, K):
            import scipy.sparse.linalg as spla

            self.lu = spla.splu(K.tocsc(), permc_spec="COLAMD")

        def solve(self, rhs):
            return self.lu.solve(rhs)

    def factor(exact: bool = False):
        onx, ong = fixed | (ax != 0), eq | (ag != 0)
        Ja = sp.diags(ong.astype(float)) @ J
        Ea = sp.diags(onx.astype(float), format="csr")
        K = sp.bmat([[H + reg * sp.eye(n), Ja.T, Ea.T], [Ja, sp.diags(np.where(ong, -reg, -1.0)), None],
                     [Ea, None, sp.diags(np.where(onx, -reg, -1.0))]], format="csc")
        if exact:
            return K, _LU(K), onx.copy(), ong.copy()
        dd = np.concatenate([np.full(n, _PERTURB), np.full(m + n, -_PERTURB)])  # the path's operator
        return K, qdldl.Solver(sp.triu(K + sp.diags(dd), format="csc")), onx.copy(), ong.copy()

    def path_of(a0, a1):  # a bound's path: where it moves, its start, its change, its end
        ok = np.isfinite(a0) & np.isfinite(a1)
        a0z = np.where(ok, a0, 0.0)
        return ok, a0z, np.where(ok, a1, 0.0) - a0z, a1

    def at(path, t):  # the bounds at t
        ok, a0z, d, a1 = path
        return np.where(ok, a0z + t * d, a1)

    def blocking_bound(v_c, v_1, b_c, b_1, free, sign):  # first s where a free row reaches its bound
        sl_c, sl_1 = sign * (v_c - b_c), sign * (v_1 - b_1)
        hit = free & np.isfinite(b_1) & (sl_1 < -tol) & (sl_c > sl_1)
        s = np.full(v_c.size, np.inf)
        s[hit] = np.clip(sl_c[hit], 0.0, None) / (sl_c[hit] - sl_1[hit])
        return s

    def blocking_multiplier(l_c, l_1, act):  # first s where an active multiplier reaches zero
        v_c, v_1 = np.where(act < 0, l_c, -l_c), np.where(act < 0, l_1, -l_1)  # > 0: the wrong sign
        hit = (act != 0) & (v_1 > tol) & (v_1 > v_c)
        s = np.full(l_c.size, np.inf)
        s[hit] = np.clip(-v_c[hit], 0.0, None) / (v_1[hit] - v_c[hit])
        return s

    def border_column(kind, j, active):  # the column's nonzeros (indices, values)
        if active:  # a constraint inactive in the factorized set joins: its row
            if kind == "g":
                a, b = J.indptr[j], J.indptr[j + 1]
                return J.indices[a:b].copy(), J.data[a:b].copy()
            return np.array([j]), np.array([1.0])
        # one active there leaves: a slack frees its row, the bordering row sets its multiplier to 0
        return np.array([n + j if kind == "g" else n + m + j]), np.array([1.0])

    with np.errstate(invalid="ignore"):
        K0, f0, onx0, ong0 = factor()
    n_fact, n_solve = 1, 0
    # the border: its columns (sparse), Y = Kp^-1 B (dense) and S = -B'Y - (reg + pd) I, with Kp the
    # operator the factor solves (K0 + its perturbation pd: the path follows that slightly regularized
    # QP without refinement; the end point is refined on K0 itself)
    keys: list[tuple[str, int, bool]] = []
    cols: list[tuple[np.ndarray, np.ndarray]] = []
    max_border = int(min(max_border, max(20, 8_000_000 // N)))  # Y below about 64 MB on a large NLP
    cap = max_border + 8
    Y = np.zeros((N, cap), order="F")
    S = np.zeros((cap, cap))
    r_base = u_base = None  # a right-hand side and its solve with the factor
    dw_c = np.zeros(n)  # the path's point at t_c
    gv_c = g.copy()  # its rows, g + J dw_c
    p_lbx, p_ubx, p_lbg, p_ubg = path_of(lbx0, lbx1), path_of(ubx0, ubx1), path_of(lbg0, lbg1), path_of(ubg0, ubg1)
    lx_c = np.where(fixed | (ax != 0), lam_x, 0.0)
    lg_c = np.where(eq | (ag != 0), lam_g, 0.0)
    t_c, n_bp = 0.0, 0
    offs = np.cumsum([0, n, n, m, m, n])  # blocks of the candidates below
    # a bound that joins a second time stays (its multiplier free in sign): where the path folds (the
    # QP's reduced Hessian singular), a bound leaves and joins again at the same t without end
    joins_x, joins_g = np.zeros(n, dtype=int), np.zeros(m, dtype=int)
    n_kind = [0] * 6  # changes per block: bounds joining (lower, upper), rows joining, bounds / rows leaving
    retry = 0  # 1: refactorize at the current active set, 2: with SciPy's exact LU
    final = False  # the end point: refined on K0
    while True:
        pd = 0.0 if isinstance(f0, _LU) else _PERTURB
        onx, ong = fixed | (ax != 0), eq | (ag != 0)
        want = [("g", int(j), bool(ong[j])) for j in np.nonzero(ong != ong0)[0]] + \
               [("x", int(j), bool(onx[j])) for j in np.nonzero(onx != onx0)[0]]
        if len(want) > max_border or retry:
            with np.errstate(invalid="ignore"):
                K0, f0, onx0, ong0 = factor(exact=retry == 2)
            pd = 0.0 if isinstance(f0, _LU) else _PERTURB
            n_fact += 1
            keys, cols, want, r_base = [], [], [], None
        wanted = set(want)
        keep = [i for i, k in enumerate(keys) if k in wanted]
        if len(keep) < len(keys):
            Y[:, :len(keep)] = Y[:, keep]
            S[:len(keep), :len(keep)] = S[np.ix_(keep, keep)]
            keys, cols = [keys[i] for i in keep], [cols[i] for i in keep]
        have = set(keys)
        for k in want:
            if k not in have:
                idx, val = border_column(*k)
                b = np.zeros(N)
                b[idx] = val
                K = len(keys)
                Y[:, K] = f0.solve(b)
                n_solve += 1
                row = -(val @ Y[idx, :K + 1])
                S[K, :K + 1], S[:K, K] = row, row[:K]
                S[K, K] -= reg + pd
                keys.append(k)
                cols.append((idx, val))
        K = len(keys)
        if K:
            Bm = sp.csc_matrix((np.concatenate([v for _, v in cols]), np.concatenate([i for i, _ in cols]),
                                np.cumsum([0] + [i.size for i, _ in cols])), shape=(N, K))
        else:
            Bm = sp.csc_matrix((N, 0))
        Ya, Sa = Y[:, :K], S[:K, :K]
        tx = np.where(fixed | (ax < 0), lbx1, ubx1) - w
        tg = np.where(eq | (ag < 0), lbg1, ubg1) - g
        r = np.concatenate([-gf, np.where(ong0 & ong, tg, 0.0), np.where(onx0 & onx, tx, 0.0)])
        c = np.array([(tg[j] if kd == "g" else tx[j]) if act else 0.0 for kd, j, act in keys])
        with np.errstate(invalid="ignore", over="ignore"):
            # Kp^-1 r: from the base's solve and the columns of the leaving constraints (unit vectors
            # where r lost its entries), else one solve
            if r_base is not None:
                pos = np.nonzero(r != r_base)[0]
                slot = {int(cols[i][0][0]): i for i, (kd, j, act) in enumerate(keys) if not act}
                if all(int(q) in slot for q in pos):
                    u = u_base + Ya[:, [slot[int(q)] for q in pos]] @ (r - r_base)[pos] if pos.size else u_base
                else:
                    r_base = None
            if r_base is None:
                r_base, u_base = r, f0.solve(r)
                u = u_base
                n_solve += 1
            y = np.linalg.solve(Sa, c - Bm.T @ u) if K else np.zeros(0)
            z = u - Ya @ y
        ok = bool(np.all(np.isfinite(z)) and np.all(np.isfinite(y)))
        if ok and final:
            # the end point: iterative refinement on the bordered matrix [[K0, B], [B', -reg I]]
            scale = max(1.0, float(np.max(np.abs(r))))
            ok = False
            z1, y1 = z.copy(), y.copy()
            for _ in range(20):
                rt, rb = r - K0 @ z1 - Bm @ y1, c - Bm.T @ z1 + reg * y1
                if not (np.all(np.isfinite(rt)) and np.all(np.isfinite(rb))):
                    break
                if max(float(np.max(np.abs(rt))), float(np.max(np.abs(rb), initial=0.0))) <= 1e-10 * scale:
                    ok = True
                    break
                dz0 = f0.solve(rt)
                n_solve += 1
                dy = np.linalg.solve(Sa, rb - Bm.T @ dz0) if K else np.zeros(0)
                z1, y1 = z1 + dz0 - Ya @ dy, y1 + dy
            if ok or (isinstance(f0, _LU) and np.all(np.isfinite(z1)) and np.all(np.isfinite(y1))):
                z, y = z1, y1  # (a degenerate set on SciPy's LU: as _kkt_solve, its answer)
            ok = True  # else the path's (regularized) end point
        if not ok:
            if retry == 2 or (retry == 1 and isinstance(f0, _LU)):
                return None
            retry = 2 if retry == 1 or not keys else 1
            continue
        retry = 0
        dw1 = np.where(onx, tx, z[:n])
        lg1 = np.where(ong & ong0, z[n:n + m], 0.0)
        lx1 = np.where(onx & onx0, z[n + m:], 0.0)
        for (kd, j, act), yy in zip(keys, y):
            if act:
                (lg1 if kd == "g" else lx1)[j] = yy
        x_c, x_1, gv_1 = w + dw_c, w + dw1, g + J @ dw1
        cand = np.concatenate([
            blocking_bound(x_c, x_1, at(p_lbx, t_c), lbx1, ~onx, 1.0),
            blocking_bound(x_c, x_1, at(p_ubx, t_c), ubx1, ~onx, -1.0),
            blocking_bound(gv_c, gv_1, at(p_lbg, t_c), lbg1, ~ong, 1.0),
            blocking_bound(gv_c, gv_1, at(p_ubg, t_c), ubg1, ~ong, -1.0),
            blocking_multiplier(lx_c, lx1, np.where(fixed | (joins_x > 1), 0, ax)),
            blocking_multiplier(lg_c, lg1, np.where(eq | (joins_g > 1), 0, ag))])
        s = float(np.min(cand))
        if final or not s < 1.0 or n_bp >= max_breakpoints:
            if not final:
                status = "solved" if not s < 1.0 else "max_breakpoints"
                final = True
                continue  # the same active set once more, refined
            dw_c, lx_c, lg_c = dw1, lx1, lg1
            break
        dw_c, lx_c, lg_c = dw_c + s * (dw1 - dw_c), lx_c + s * (lx1 - lx_c), lg_c + s * (lg1 - lg_c)
        gv_c = gv_c + s * (gv_1 - gv_c)  # g + J dw_c
        t_c += s * (1.0 - t_c)
        for k in np.nonzero(cand <= s + tie)[0]:
            b = int(np.searchsorted(offs, k, side="right") - 1)
            n_kind[b] += 1
            j = int(k - offs[b])
            if b < 2:
                ax[j] = -1 if b == 0 else 1
                lx_c[j] = 0.0
                joins_x[j] += 1
            elif b < 4:
                ag[j] = -1 if b == 2 else 1
                lg_c[j] = 0.0
                joins_g[j] += 1
            elif b == 4:
                ax[j], lx_c[j] = 0, 0.0
            else:
                ag[j], lg_c[j] = 0, 0.0
        n_bp += 1
    return {"w": w + dw_c, "lam_x": lx_c, "lam_g": lg_c, "status": status, "t": 1.0 if status == "solved" else t_c,
            "breakpoints": n_bp, "changes": {"x_joins": n_kind[0] + n_kind[1], "g_joins": n_kind[2] + n_kind[3],
                                             "x_leaves": n_kind[4], "g_leaves": n_kind[5]},
            "factorizations": n_fact, "solves": n_solve, "cpu_s": time.process_time() - t0}


def homotopy_predictor(tr, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray,
                       old_bounds: tuple[np.ndarray, ...], new_bounds: tuple[np.ndarray, ...],
                       steps: int = 2, tol_active: float = 1e-6, max_breakpoints: int = 300) -> dict | None:
    """The previous optimum moved to the changed bounds by ``steps`` SQP steps, each QP solved
    exactly by :func:`qp_homotopy` (the default start of a warm re-solve).

    The first step is the QP of the KKT conditions linearized at the previous optimum, followed from
    the old bounds to the new ones; each further step re-linearizes at the previous step's primal
    and dual solution and follows the QP from the problem that point solves (``old_bounds=None``) to
    the new bounds. On the 26 small changes of ``benchmarks/bench_warm.py`` the second step cuts
    IPOPT's iterations from its point from 234 to 117 in all, to 0-7 per change (BENCHMARKS.md,
    warm re-solve round 8).

    Parameters
    ----------
    tr
        The engine's transcription (its ``_derivatives``), with the new problem's bounds.
    w, lam_x, lam_g
        The previous optimum (scaled), converged.
    old_bounds, new_bounds
        ``(lbx, ubx, lbg, ubg)`` (scaled) of the previous and of the changed problem.
    steps
        SQP steps (1: the QP of the previous optimum's linearization only).
    tol_active, max_breakpoints
        As in :func:`qp_homotopy`: a bound within ``tol_active`` (scaled) of the previous optimum,
        with a multiplier of its sign, is active there (1e-6: IPOPT's optimum lies up to about 1e-6
        inside the bounds it rides; with 1e-7 the dive's changes took 90-120 breakpoints instead of
        2-34, each such bound joining at once).

    Returns
    -------
    dict or None
        ``w``, ``lam_x``, ``lam_g`` (the last QP's solution and multipliers), ``method``
        (``"homotopy"``), ``steps`` (done), ``breakpoints`` and ``status`` (per step), ``solves``,
        ``factorizations`` and ``cpu_s`` (all steps); ``None`` when no bound changed or the first
        step failed (QDLDL missing, a singular KKT matrix).
    """
    import time

    t0 = time.process_time()
    if all(np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
           for a, b in zip(old_bounds, new_bounds)):
        return None
    out = None
    info: dict = {"method": "homotopy", "steps": 0, "breakpoints": [], "status": [], "solves": 0, "factorizations": 0}
    for k in range(max(1, int(steps))):
        h = qp_homotopy(tr, w, lam_x, lam_g, old_bounds if k == 0 else None, new_bounds,
                        max_breakpoints=max_breakpoints, tol_active=tol_active)
        if h is None or not (np.all(np.isfinite(h["w"])) and np.all(np.isfinite(h["lam_g"]))):
            break
        w, lam_x, lam_g = h["w"], h["lam_x"], h["lam_g"]
        out = (w, lam_x, lam_g)
        info["steps"] += 1
        info["breakpoints"].append(h["breakpoints"])
        info["status"].append(h["status"])
        info["solves"] += h["solves"]
        info["factorizations"] += h["factorizations"]
    if out is None:
        return None
    info["cpu_s"] = time.process_time() - t0
    return {"w": out[0], "lam_x": out[1], "lam_g": out[2], **info}


#: the perturbation of the homotopy's QDLDL factor (+ on the primal, - on the dual diagonal)
_PERTURB = 1e-7


def _kkt_solve(K, rhs: np.ndarray, n: int, reg: float = 1e-7, max_refine: int = 20) -> np.ndarray | None:
    """``K x = rhs`` for the (symmetric, indefinite) KKT matrix ``K`` (``n`` primal rows first).

    QDLDL (an LDL' factorization without pivoting, AMD ordering) of ``K`` regularized by ``+reg``
    on the primal and ``-reg`` on the dual diagonal, with iterative refinement on ``K`` itself:
    on the water exit's KKT (12k rows) 0.05 s against SuperLU's 0.3 s. When QDLDL is not
    installed, meets a zero pivot, or the refinement does not reach a residual of 1e-10 relative,
    SuperLU (COLAMD, partial pivoting) solves it; ``None`` if that finds ``K`` singular."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    tol = 1e-10 * max(1.0, float(np.max(np.abs(rhs))))
    try:
        import qdldl

        d = np.concatenate([np.full(n, reg), np.full(K.shape[0] - n, -reg)])
        f = qdldl.Solver(sp.triu(K + sp.diags(d), format="csc"))
        x = f.solve(rhs)
        for _ in range(max_refine):
            r = rhs - K @ x
            if not np.all(np.isfinite(r)):
                break
            if np.max(np.abs(r)) <= tol:
                return x
            x = x + f.solve(r)
    except (ImportError, RuntimeError, ValueError):
        pass
    try:
        return spla.splu(K.tocsc(), permc_spec="COLAMD").solve(rhs)
    except RuntimeError:  # singular
        return None


def _csc(M):
    """A CasADi sparse matrix as a SciPy CSC matrix."""
    import scipy.sparse as sp

    spm = M.sparsity()
    return sp.csc_matrix((np.asarray(M.nonzeros(), dtype=float), np.asarray(spm.row()), np.asarray(spm.colind())),
                         shape=(spm.size1(), spm.size2()))
