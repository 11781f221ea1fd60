"""Tracing the missing effect: rank the candidate library against the residual, select, augment.

Ranking (for every candidate, around the current fitted model):

1. output sensitivities of the candidate's parameters at their null value along the fitted
   trajectory, with the directions of the already-free parameters and of the initial states
   projected out (so only what the current model cannot already absorb counts);
2. a Lagrange-multiplier (score) test whose variance is a Newey-West long-run covariance of the
   per-sample scores: it stays valid when the residual is coloured (as it always is with a model
   error), unlike a white-noise chi-square;
3. the effect size on *held-out* data: the relative drop of the held-out output error predicted by
   the one-step Gauss-Newton estimate from the training data;
4. a physical-sign check (lags and losses cannot be negative).

A candidate with a shape parameter (``Candidate.shape``: the reach of the near-surface loss,
undefined at zero loss) is scored at every value of its grid with the shape held there; the best
linearization (largest training gain) is kept and reported with the shape value, its p-value
multiplied by the effective number of independent tests among the grid values (the maximum over a
grid of score statistics is not chi-square; neighbouring reaches give nearly parallel tests, so the
Li-Ji effective number, not the grid size, :func:`effective_number_of_tests`), its BIC charged for
the shape as one more parameter.

Forward selection refits the top candidates by nonlinear output error (all free parameters),
judges them by their held-out free-run error, accepts the best if it lowers that error clearly
and its parameter is significant (robust CI excluding the null value), then re-ranks the rest.
Candidates whose projected sensitivities are nearly parallel (canonical correlation > 0.95) and
explain the residual about equally well are reported as a collinear pair instead of guessed.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import special

from tjff_ocp.ident.candidates import LIBRARY, Candidate, augment_params
from tjff_ocp.ident.data import Dataset
from tjff_ocp.ident.lag import first_order_lag
from tjff_ocp.ident.fit import DiscreteModel, FitResult, _affects_outputs, _bounds, discrete_model, hac_covariance
from tjff_ocp.ident.fit import _DEADLINE


def _fit_deadline() -> float | None:
    """The deadline of the fits (:class:`tjff_ocp.ident.fit.fit_deadline`; None: no time budget)."""
    return _DEADLINE[0]
from tjff_ocp.model import VehicleModel

__all__ = ["CandidateScore", "score_candidates", "canonical_correlation", "identifiability", "IDENT_TOL",
           "effective_number_of_tests"]


@dataclass
class CandidateScore:
    """Statistics of one candidate against the current residual."""

    name: str
    params: tuple[str, ...]
    lm_robust: float            # HAC-robust score statistic (chi-square with k dof under no effect)
    p_value: float
    delta: np.ndarray           # one-step GN estimate (change of the parameters)
    train_gain: float           # relative drop of the whitened training SSE (linearized)
    heldout_gain: float         # relative drop of the held-out SSE (linearized, estimate from training)
    effect_size: float          # fraction of the excess (above-noise) training residual explained
    physical: bool
    dbic: float                 # BIC change on the effective (autocorrelation-corrected) sample size
    S_perp: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    identifiable: bool = True   # structurally identifiable on the measured channels (see identifiability)
    unidentifiable: tuple[str, ...] = ()   # parameters the measured channels cannot separate from the rest
    rel_sensitivity: tuple[float, ...] = ()  # per parameter ||S_perp|| / ||S|| (0: fully absorbed)
    crlb_se: tuple[float, ...] = ()        # Cramer-Rao standard error of each parameter (projected information)
    n_eff: float = 0.0                     # effective (autocorrelation-corrected) sample size
    shape: dict = field(default_factory=dict)   # profiled shape parameter {name: best grid value}
    shape_profile: dict = field(default_factory=dict)   # {grid value: train gain} of the profile

    def as_dict(self) -> dict:
        """JSON-ready statistics."""
        return {"name": self.name, "params": list(self.params), "lm_hac": self.lm_robust, "p_value": self.p_value,
                "one_step_delta": self.delta.tolist(), "train_gain": self.train_gain, "heldout_gain": self.heldout_gain,
                "effect_size": self.effect_size, "physical_sign": self.physical, "delta_bic_eff": self.dbic,
                "identifiable": self.identifiable, "unidentifiable_params": list(self.unidentifiable),
                "relative_sensitivity": list(self.rel_sensitivity), "crlb_se": list(self.crlb_se),
                "shape": dict(self.shape), "shape_profile_train_gain": {str(k): v for k, v in self.shape_profile.items()}}


#: A parameter whose output sensitivity keeps less than this fraction of its norm after the
#: directions of the initial states and the already-free parameters are projected out is
#: structurally unidentifiable on the measured channels (its Fisher information is rank-deficient
#: up to round-off): e.g. a horizontal current on IMU + depth data, which a shift of the unmeasured
#: initial body velocity absorbs exactly.
IDENT_TOL = 1e-3
#: Window length [s] of the identifiability analysis (each window has its own initial state).
IDENT_WINDOW = 2.0


def identifiability(C: np.ndarray, B: np.ndarray, names: Sequence[str],
                    Q: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Structural identifiability of candidate parameters from whitened output sensitivities.

    Parameters
    ----------
    C : (n_res, k) whitened output sensitivities of the candidate's parameters
    B : (n_res, m) whitened sensitivities of the initial states and already-free parameters
    names : the k parameter names
    Q : optional orthonormal basis of span(B) (saves the factorization when called repeatedly)

    Returns
    -------
    rel : (k,) ||C_perp,j|| / ||C_j|| with C_perp the part of C orthogonal to span(B)
    keep : (k,) bool, parameters that are identifiable (rel > IDENT_TOL), greedily so that the kept
        set has full rank jointly (a parameter collinear with kept ones is dropped)
    crlb : (k,) Cramer-Rao standard error 1 / ||C_perp,j|| (parameter units)
    """
    Cp = _project_out(C, B, Q)
    cn = np.linalg.norm(C, axis=0)
    pn = np.linalg.norm(Cp, axis=0)
    rel = np.where(cn > 0, pn / np.maximum(cn, 1e-300), 0.0)
    keep = rel > IDENT_TOL
    kept: list[int] = []
    for j in np.argsort(-rel):
        if not keep[j]:
            continue
        if kept:
            r = _project_out(Cp[:, [j]], Cp[:, kept])
            if np.linalg.norm(r) <= IDENT_TOL * max(cn[j], 1e-300):
                keep[j] = False
                continue
        kept.append(int(j))
    crlb = np.where(pn > 0, 1.0 / np.maximum(pn, 1e-300), np.inf)
    return rel, keep, crlb


#: Time constant [s] of the secant direction of the lag candidates (see :func:`_lag_shift`).
LAG_SECANT_TAU = 0.06


def _lag_shift(cmd: np.ndarray, dt: float, tau: float, ramp: bool) -> np.ndarray:
    """(lag_tau(cmd) - cmd) / tau for a first-order lag (exact discretization, ZOH or ramp input).

    The secant direction of a lag of time constant ``tau`` per unit of tau; its limit for tau -> 0
    is the small-lag derivative ``-d cmd/dt``, but at finite tau it keeps the lag's attenuation and
    phase, which matters once tau * bandwidth is not small (as for a real tilt servo).
    """
    y = first_order_lag(cmd, dt, tau, cmd[:, 0], ramp)
    return (y - cmd) / tau


def _rotor_servo_extras(dm: DiscreteModel, U: np.ndarray, which: Sequence[str]):
    """Null directions of the lags as extra sensitivity columns: the secant of a first-order lag of
    :data:`LAG_SECANT_TAU` applied to the commanded rotor speeds (an input increment) and tilts (a
    shift of the tilt state that does not accumulate)."""
    N = U.shape[1]
    d_omega = _lag_shift(U[:4], dm.dt, LAG_SECANT_TAU, ramp=False)
    beta_rel = np.zeros((4, N))
    beta_rel[:, 1:] = np.cumsum(U[4:8, :-1], axis=1) * dm.dt
    d_beta = _lag_shift(beta_rel, dm.dt, LAG_SECANT_TAU, ramp=True)

    def fn(Bub, Dub):
        ne = len(which)
        ex = np.zeros((dm.nx, N, ne))
        ey = np.zeros((dm.ny, N, ne))
        reset = {}
        for j, w in enumerate(which):
            if w == "rotor":
                ex[:, :, j] = np.einsum("nij,jn->in", Bub[:, :, :4], d_omega)
                ey[:, :, j] = np.einsum("nij,jn->in", Dub[:, :, :4], d_omega)
            else:
                ex[dm.i_beta, :, j] = d_beta
                reset[j] = np.array(dm.i_beta)
        return ex, ey, (reset or None)

    return fn


def _segment_sensitivities(model: VehicleModel, data: Dataset, p: np.ndarray, base_free: Sequence[str],
                           cands: Sequence[Candidate], seg: tuple[int, int], X: np.ndarray, lin: tuple | None = None,
                           lin_out: list | None = None, lin_shape: tuple | None = None):
    """Whitening-free sensitivities on one segment: (S_x0, S_base, {cand: S_c}).

    ``lin``: the per-sample Jacobians along ``X`` if already known (a window of a longer segment
    whose Jacobians were computed: the same numbers, not evaluated again); ``lin_out``: a list
    that receives the Jacobians evaluated here. ``lin_shape``: (Jacobians, p0) evaluated at another
    value of a shape parameter whose effect is switched off (its magnitude at null, a profile's grid):
    every Jacobian but the candidate parameters' columns is the same, so only those are evaluated
    (checked: the step must give the same states at both parameter vectors, else all are evaluated)."""
    names = list(base_free)
    for c in cands:
        if not c.structural:
            names += [n for n in c.params if n not in names]
    dm = discrete_model(model, data.dt, data.output_names, names, p, data.input_substeps)
    i0, i1 = seg
    U = dm.model_inputs(data)[:, i0:i1]
    Uh = dm.output_inputs(data)[:, i0:i1]
    if lin is None and lin_shape is not None and not any(c.structural for c in cands):
        lin0, p0 = lin_shape
        k = min(X.shape[1], 8)
        dm0 = discrete_model(model, data.dt, data.output_names, names, p0, data.input_substeps)
        same = np.array_equal(np.array(dm.F(X[:, :k], U[:, :k], np.tile(dm.theta(p)[:, None], (1, k)))),
                              np.array(dm0.F(X[:, :k], U[:, :k], np.tile(dm0.theta(p0)[:, None], (1, k)))))
        if same:
            cols = [names.index(n) for c in cands for n in c.params]
            Bc, Dc = dm.param_jacobians(X, U, dm.theta(p), Uh, cols)
            A, Bp, Bu, C, Dp, Du = lin0
            Bp, Dp = Bp.copy(), Dp.copy()
            Bp[:, :, cols], Dp[:, :, cols] = Bc, Dc
            lin = (A, Bp, Bu, C, Dp, Du)
    structural = [c.structural for c in cands if c.structural and not
                  ((c.structural == "rotor" and dm.lag_rotor) or (c.structural == "servo" and dm.lag_servo))]
    # the lag directions from the interval means of the native command substeps (rotor speed, tilt rate)
    U_mean = U.reshape(dm.q, dm.nu, -1).mean(axis=0) if dm.q > 1 else U
    extra_fn = _rotor_servo_extras(dm, U_mean, structural) if structural else None
    Sx, Sp, lin_used = dm.sensitivities(X, U, dm.theta(p), Uh=Uh, extra_fn=extra_fn, lin=lin)
    if lin_out is not None:
        lin_out.append(lin_used)
    if data.mask is not None:
        # only native samples are residuals (the fit's residual is zero elsewhere): their rows only
        m = data.mask[:, i0:i1, None]
        Sx, Sp = Sx * m, Sp * m
    fixed = dm.fixed_mask(data)
    Sx = Sx[:, :, ~fixed & _affects_outputs(dm, data)]
    base = Sp[:, :, [names.index(n) for n in base_free]]
    out = {}
    k = 0
    for c in cands:
        if c.structural:
            if c.structural in structural:
                out[c.name] = Sp[:, :, [len(names) + structural.index(c.structural)]]
        else:
            out[c.name] = Sp[:, :, [names.index(n) for n in c.params]]
    return Sx, base, out


def canonical_correlation(A: np.ndarray, B: np.ndarray) -> float:
    """Largest canonical correlation between the column spaces of A and B (n, k)."""
    qa, _ = np.linalg.qr(A)
    qb, _ = np.linalg.qr(B)
    s = np.linalg.svd(qa.T @ qb, compute_uv=False)
    return float(s[0]) if s.size else 0.0


def orthonormal_basis(B: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """Orthonormal basis (n, r) of the column space of B (columns scaled first; rank-revealing SVD)."""
    if B.shape[1] == 0:
        return B
    nb = np.linalg.norm(B, axis=0)
    Bs = B[:, nb > 0] / nb[nb > 0]
    if Bs.shape[1] == 0:
        return np.zeros((B.shape[0], 0))
    U, s, _ = np.linalg.svd(Bs, full_matrices=False)
    return U[:, s > rcond * s[0]]


def _project_out(S: np.ndarray, B: np.ndarray, Q: np.ndarray | None = None) -> np.ndarray:
    """S minus its projection on span(B) (``Q``: an orthonormal basis of it, if already known)."""
    if Q is None:
        if B.shape[1] == 0:
            return S
        Q = orthonormal_basis(B)
    return S - Q @ (Q.T @ S)


def score_candidates(model: VehicleModel, data: Dataset, fit: FitResult, base_free: Sequence[str],
                     cands: Sequence[Candidate], heldout: Sequence[tuple[int, int]], X_ho: Sequence[np.ndarray],
                     R_ho: Sequence[np.ndarray], verbose: bool = False,
                     skipped: list[dict] | None = None) -> list[CandidateScore]:
    """Score every candidate against the current fit (training residual) and held-out residual.

    Candidates with a shape parameter are profiled over its grid (module text); the others are
    scored once. Same parameters and return value as :func:`_score`; ``skipped`` receives
    ``{"name", "reason"}`` of every candidate that could not be scored (non-finite sensitivities
    along a diverging run, ...), so that none is dropped silently.
    """
    skipped = [] if skipped is None else skipped

    def out_of_time(names: Sequence[str]) -> bool:
        """The run's time budget (``fit.fit_deadline``) is spent: ``names`` are listed as not scored."""
        d = _fit_deadline()
        if d is None or time.time() <= d:
            return False
        skipped.extend({"name": n, "reason": "not scored: time budget reached"} for n in names)
        return True

    plain = [c for c in cands if not c.shape]
    shaped = [c for c in cands if c.shape]
    # a shape candidate's profile (its grid, then the full statistics at the chosen value) does not depend on the
    # plain candidates' scores: started now, in a forked process beside them (fit.ParallelCalls; serial, in
    # result(), with one worker), taken after them as before
    prof = None
    if plain and shaped and not out_of_time([]):
        from tjff_ocp.ident.fit import ParallelCalls

        prof = ParallelCalls([(_profile, (model, data, fit, base_free, c, heldout, X_ho, R_ho), {}) for c in shaped],
                             "trace[profile]", False, workers=len(shaped), background=True)
    scores = []
    if plain and not out_of_time([c.name for c in plain]):
        scores = _score(model, data, fit, base_free, plain, heldout, X_ho, R_ho, verbose, skipped=skipped)
    done = prof.result() if prof is not None else [None] * len(shaped)
    for c, got in zip(shaped, done):
        if out_of_time([c.name]):
            continue
        best, skip, msg = got if got is not None else _profile(model, data, fit, base_free, c, heldout, X_ho, R_ho)
        skipped.extend(skip)
        if best is not None:
            scores.append(best)
            if verbose and msg:
                print(msg, file=sys.stderr)
    scores.sort(key=lambda s: (s.identifiable, s.physical and s.p_value < 1e-3, s.heldout_gain), reverse=True)
    return scores


def _profile(model: VehicleModel, data: Dataset, fit: FitResult, base_free: Sequence[str], c: Candidate,
             heldout: Sequence[tuple[int, int]], X_ho: Sequence[np.ndarray],
             R_ho: Sequence[np.ndarray]) -> tuple[CandidateScore | None, list[dict], str]:
    """A shape candidate of :func:`score_candidates` profiled over its grid (module text): (its score or None, the
    ``skipped`` entries, the progress line)."""
    skipped: list[dict] = []
    name, grid = c.shape
    reduced = dataclasses.replace(c, params=tuple(n for n in c.params if n != name), shape=())
    i = model.param_names.index(name)
    others = [model.param_names.index(n) for n in reduced.params]
    if np.any(fit.p[others] != 0):
        # not at the null value: the shape is defined, score at the current one
        grid = (float(fit.p[i]),)
    profile = []
    cache: dict = {}            # the grid shares every Jacobian but the candidate's columns
    for g in grid:
        p = fit.p.copy()
        p[i] = g
        sc = _score(model, data, dataclasses.replace(fit, p=p), base_free, [reduced], heldout, X_ho, R_ho,
                    train_only=len(grid) > 1, skipped=[], shape_cache=cache)
        if sc:
            profile.append((g, sc[0]))
    if not profile:
        skipped.append({"name": c.name, "reason": f"not scored: no value of its shape parameter {name} gave "
                                                  "finite sensitivities"})
        return None, skipped, ""
    ok = [t for t in profile if t[1].identifiable] or profile
    g, best = max(ok, key=lambda t: t[1].train_gain)
    m_eff = effective_number_of_tests([sc.S_perp for _, sc in ok])
    if len(grid) > 1:
        # the full statistics (held-out gain, windowed identifiability) at the chosen grid value
        p = fit.p.copy()
        p[i] = g
        full = _score(model, data, dataclasses.replace(fit, p=p), base_free, [reduced], heldout, X_ho, R_ho,
                      skipped=skipped, shape_cache=cache)
        if not full:
            return None, skipped, ""
        best = full[0]
    best.p_value = min(1.0, best.p_value * m_eff)
    if best.n_eff > 0:
        best.dbic += np.log(best.n_eff)
    best.shape = {name: float(g)}
    best.shape_profile = {float(gg): float(sc.train_gain) for gg, sc in profile}
    msg = (f"trace:   {c.name:16s} LM_hac {best.lm_robust:10.1f} (p {best.p_value:.1e}, x {m_eff:.2f} effective "
           f"tests of {len(grid)} grid values)  held-out gain {100 * best.heldout_gain:6.2f} %  effect size {best.effect_size:.2f}  "
           f"{'ok' if best.physical else 'unphysical sign'}; {name} profiled: best {g:g} (train gain "
           + ", ".join(f"{gg:g}: {sc.train_gain:.3f}" for gg, sc in profile) + ")")
    return best, skipped, msg


def effective_number_of_tests(columns: Sequence[np.ndarray]) -> float:
    """Effective number of independent tests among correlated score tests (Li and Ji 2005).

    ``columns``: the projected sensitivity matrices (n, k) of the tests (a shape profile's grid
    values). With the eigenvalues l_i of the correlation matrix of their (first) columns,
    M_eff = sum_i [l_i >= 1] + (l_i - floor(l_i)): 1 for identical tests, their number for
    orthogonal ones. Multiplying the smallest p-value by M_eff bounds the family-wise error like
    Bonferroni without counting nearly parallel tests (neighbouring reaches) as independent.
    """
    cols = [c[:, 0] for c in columns if c.size]
    if len(cols) <= 1:
        return 1.0
    A = np.stack(cols, axis=1)
    nrm = np.linalg.norm(A, axis=0)
    A = A[:, nrm > 0] / nrm[nrm > 0]
    lam = np.clip(np.linalg.eigvalsh(A.T @ A), 0.0, None)
    return float(max(1.0, np.sum((lam >= 1.0) + (lam - np.floor(lam)))))


def _score(model: VehicleModel, data: Dataset, fit: FitResult, base_free: Sequence[str],
           cands: Sequence[Candidate], heldout: Sequence[tuple[int, int]], X_ho: Sequence[np.ndarray],
           R_ho: Sequence[np.ndarray], verbose: bool = False, train_only: bool = False,
           skipped: list[dict] | None = None, shape_cache: dict | None = None) -> list[CandidateScore]:
    """Score every candidate (no shape parameter) against the current fit and held-out residual.

    With ``train_only`` the held-out gain (left at 0) and the identifiability check (every parameter
    kept) are skipped: the training statistics of a shape profile's grid, whose chosen value is then
    scored in full.

    Parameters
    ----------
    model, data : the current model structure and the record
    fit : the current output-error fit (training segments, fitted trajectories, whitened residuals)
    base_free : the parameters free in ``fit``
    cands : candidates to score (not yet in the model)
    heldout, X_ho, R_ho : held-out segments, the current model's free-run states and whitened residuals there
    """
    sig = fit.sigma
    # training
    seg_lin: list = []      # per training segment, its per-sample Jacobians (reused by the windows below)
    # shape_cache (a shape profile's grid): the training Jacobians of the first grid value, for the others
    prev = None if shape_cache is None else shape_cache.get("lin")
    parts = [_segment_sensitivities(model, data, fit.p, base_free, cands, seg, X, lin_out=seg_lin,
                                    lin_shape=None if prev is None else (prev[j], shape_cache["p"]))
             for j, (seg, X) in enumerate(zip(fit.segments, fit.X))]
    if shape_cache is not None and prev is None:
        shape_cache.update(lin=seg_lin, p=fit.p.copy())
    ho_parts = [] if train_only else [_segment_sensitivities(model, data, fit.p, base_free, cands, seg, X)
                                      for seg, X in zip(heldout, X_ho)]

    # structural identifiability on short windows (each with its own initial state), so that an
    # unstable or drifting free run does not let one growing mode dominate every sensitivity
    wparts = []
    for (i0, i1), X, lin in zip(fit.segments, fit.X, [] if train_only else seg_lin):
        L = max(10, int(round(IDENT_WINDOW / data.dt)))
        for a in range(0, i1 - i0 - L // 2, L):
            b = min(a + L, i1 - i0)
            if b - a < L // 2:
                continue
            wparts.append(_segment_sensitivities(model, data, fit.p, base_free, cands, (i0 + a, i0 + b), X[:, a:b],
                                                 lin=tuple(blk[a:b] for blk in lin)))
    QW: dict[int, np.ndarray] = {}

    def windowed(cname: str, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Identifiability over the windows: a parameter is identifiable if it is in some window
        (a structural invariance such as current vs initial velocity holds in every window)."""
        rels, keeps, crlbs = [], [], []
        for j, (Sx, base, cs) in enumerate(wparts):
            ny, N, k0 = Sx.shape
            w = 1.0 / sig[:, None, None]
            if j not in QW:
                QW[j] = orthonormal_basis(np.hstack([(Sx * w).reshape(ny * N, k0),
                                                     (base * w).reshape(ny * N, base.shape[2])]))
            r_, k_, c_ = identifiability((cs[cname] * w).reshape(ny * N, -1), None, names, QW[j])
            rels.append(r_), keeps.append(k_), crlbs.append(c_)
        crlb_all = 1.0 / np.sqrt(np.sum(1.0 / np.asarray(crlbs) ** 2, axis=0))
        return np.max(rels, axis=0), np.any(keeps, axis=0), crlb_all

    n_res = fit.n_res if fit.n_res else sum(r.size for r in fit.residual)     # the native samples only
    sse = sum(float(np.sum(r * r)) for r in fit.residual)
    sse_ho = sum(float(np.sum(r * r)) for r in R_ho)
    scores = []
    QB: np.ndarray | None = None        # the same projection basis serves every candidate
    QH: dict[int, np.ndarray] = {}
    skipped = [] if skipped is None else skipped
    for c in cands:
        if any(c.name not in cs for _, _, cs in parts):
            skipped.append({"name": c.name, "reason": "not scored: no sensitivity direction on the training segments"})
            continue
        # training: block-diagonal x0 columns, shared base and candidate columns
        rows_B, rows_C, rows_r, per_seg = [], [], [], []
        nx0 = [Sx.shape[2] for Sx, _, _ in parts]
        off = 0
        tot = sum(nx0)
        for (Sx, base, cs), r, k0 in zip(parts, fit.residual, nx0):
            ny, N, _ = Sx.shape
            w = 1.0 / sig[:, None, None]
            Bx = np.zeros((ny * N, tot))
            Bx[:, off:off + k0] = (Sx * w).reshape(ny * N, k0)
            rows_B.append(np.hstack([Bx, (base * w).reshape(ny * N, base.shape[2])]))
            rows_C.append((cs[c.name] * w).reshape(ny * N, -1))
            rows_r.append(r.reshape(-1))
            per_seg.append((ny, N))
            off += k0
        if QB is None:
            QB = orthonormal_basis(np.vstack(rows_B))
        C = np.vstack(rows_C)
        rv = np.concatenate(rows_r)
        if not np.all(np.isfinite(C)):
            # along a diverging free run the sensitivities overflow: say so instead of dropping it
            skipped.append({"name": c.name, "reason": "not scored: its output sensitivities along the current "
                                                      "model's run are not finite (the run diverges)"})
            if verbose:
                print(f"trace:   {c.name:16s} not scored: non-finite sensitivities", file=sys.stderr)
            continue
        if train_only:
            # the grid of a shape profile: identifiability is judged at the chosen value (on windows;
            # on the whole record a growing free-run mode would make every direction look absorbed)
            rel, keep, crlb = np.ones(C.shape[1]), np.ones(C.shape[1], bool), np.full(C.shape[1], np.nan)
        elif wparts and all(c.name in cs for _, _, cs in wparts):
            rel, keep, crlb = windowed(c.name, c.params)
        else:
            rel, keep, crlb = identifiability(C, None, c.params, QB)
        bad = tuple(n for n, kk in zip(c.params, keep) if not kk)
        if not np.any(keep):
            s = CandidateScore(c.name, c.params, 0.0, 1.0, np.zeros(len(c.params)), 0.0, 0.0, 0.0, False, 0.0,
                               np.zeros((C.shape[0], 0)), False, bad, tuple(map(float, rel)), tuple(map(float, crlb)))
            scores.append(s)
            if verbose:
                print(f"trace:   {c.name:16s} structurally unidentifiable on {', '.join(data.output_names)} "
                      f"(relative sensitivity after projection {np.round(rel, 6).tolist()}); refused", file=sys.stderr)
            continue
        params_kept = tuple(n for n, kk in zip(c.params, keep) if kk)
        C = C[:, keep]
        Cp = _project_out(C, None, QB)
        k = C.shape[1]
        delta = -np.linalg.lstsq(Cp, rv, rcond=1e-10)[0]
        gain = float(np.sum((Cp @ delta) ** 2))
        # robust score test: per-sample scores g_n = sum_ch C_perp^T r
        g_list = []
        o = 0
        for ny, N in per_seg:
            blk = Cp[o:o + ny * N].reshape(ny, N, k)
            rb = rv[o:o + ny * N].reshape(ny, N)
            g_list.append(np.einsum("ink,in->nk", blk, rb))
            o += ny * N
        Om = hac_covariance(g_list, L=max(3, int(round(0.5 / data.dt))))
        gs = sum(g.sum(axis=0) for g in g_list)
        lm = float(gs @ np.linalg.pinv(Om, rcond=1e-12) @ gs)
        # chi2.sf(lm, k) of scipy.stats, whose import alone costs about 1 s of CPU at the start of every run
        pval = 1.0 if lm < 0 else float(special.chdtrc(k, lm))
        white = sum(g.T @ g for g in g_list)
        infl = max(float(np.trace(Om) / max(np.trace(white), 1e-300)), 1.0)
        n_eff = n_res / infl
        dbic = n_eff * np.log(max(1 - gain / sse, 1e-12)) + k * np.log(n_eff)
        # held-out: apply delta, re-adjust the held-out initial states
        ho_gain = 0.0
        if ho_parts and all(c.name in cs for _, _, cs in ho_parts):
            tot_drop = 0.0
            for hi, ((Sx, base, cs), r) in enumerate(zip(ho_parts, R_ho)):
                ny, N, k0 = Sx.shape
                w = 1.0 / sig[:, None, None]
                Bx = (Sx * w).reshape(ny * N, k0)
                Cc = (cs[c.name] * w).reshape(ny * N, -1)[:, keep]
                rr = r.reshape(-1)
                if hi not in QH:
                    QH[hi] = orthonormal_basis(Bx)
                r0 = _project_out(rr[:, None], None, QH[hi])[:, 0]
                r1 = _project_out((rr + Cc @ delta)[:, None], None, QH[hi])[:, 0]
                tot_drop += float(r0 @ r0 - r1 @ r1)
            ho_gain = tot_drop / max(sse_ho, 1e-300)
        # physical sign
        physical = True
        for n, d in zip(params_kept, delta):
            lo, hi = _bounds(n)
            base_val = 0.0 if c.structural else float(fit.p[model.param_names.index(n)])
            if c.structural:
                physical &= d > 0
            else:
                physical &= (lo - 1e-12) <= base_val + d <= (hi + 1e-12)
        excess = max(sse - n_res, 1e-9 * n_res)
        s = CandidateScore(c.name, params_kept, lm, pval, delta, gain / sse, ho_gain, min(gain / excess, 1.0),
                           bool(physical), float(dbic), Cp, True, bad, tuple(map(float, rel)), tuple(map(float, crlb)),
                           float(n_eff))
        scores.append(s)
        if verbose:
            print(f"trace:   {c.name:16s} LM_hac {lm:10.1f} (p {pval:.1e})  held-out gain {100 * ho_gain:6.2f} %  "
                  f"effect size {s.effect_size:.2f}  {'ok' if physical else 'unphysical sign'}"
                  + (f"; {', '.join(bad)} unidentifiable on these channels (held at null)" if bad else ""), file=sys.stderr)
    scores.sort(key=lambda s: (s.identifiable, s.physical and s.p_value < 1e-3, s.heldout_gain), reverse=True)
    return scores
