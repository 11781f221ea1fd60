"""A warm start moved onto changed boundary values.

A warm start is the previous optimum's primal and dual values on its own mesh. When the new problem
differs in a boundary value (a start depth, an end altitude), the previous start or end node lies
outside the new initial or final bounds; IPOPT's clipping moves that single node onto the bound
and leaves the jump in the first (last) interval's collocation defects: on the water exit with the
start depth 0.1 m deeper, a scaled infeasibility of 0.41 at iteration 0 that IPOPT removed in short
steps (16 iterations). :func:`shift_onto_boundaries` spreads the change over the phase instead
(:func:`_stretch`: the changed state's trajectory stretched between its start and end values), so
no single interval carries the jump; a linked next phase starts where the shifted end is.
"""
from __future__ import annotations

import numpy as np

__all__ = ["shift_onto_boundaries"]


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
