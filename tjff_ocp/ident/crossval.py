"""Cross-validation over the record and intervals calibrated for model-form error.

**Folds.** The record is cut into ``k`` folds. Each fold holds out one contiguous block of the
record, as long as the loop's held-out part (``--holdout``, the last 30 % by default), and trains on
the rest (one or two segments). The blocks are spread evenly from the start to the end of the
record: the last block *is* the loop's own held-out part, so that fold's fit is the loop's fit and
costs nothing; with ``k = 3`` and 30 % held out the blocks are 0-30 %, 35-65 % and 70-100 % of the
record. On every fold the model is refitted on the fold's training part (warm-started at the
whole fit, at most :data:`FOLD_MAX_ITER` Gauss-Newton iterations, no covariance) and scored on the
fold's held-out block by the loop's acceptance measure (free-run or k-step whitened MSE per
channel). An effect counts only if its model's fold cost is below the current model's on every
fold, each side refitted on the same training part (:func:`cross_validate`).

**Intervals.** The fold estimates theta_j of a parameter come from overlapping training parts. For
an estimate that is a mean over the record's samples (the linearization of any smooth estimator),
``Cov(theta_i, theta_j) = sigma_u^2 |S_i & S_j| / (|S_i| |S_j|)`` with ``S_j`` the training samples
of fold j and sigma_u^2 the long-run variance per sample, so the sample variance ``s^2`` of the k
fold estimates has expectation ``sigma_u^2 (tr A - sum A / k) / (k - 1)`` with ``A_ij = |S_i & S_j|
/ (|S_i| |S_j|)``, and the variance of the reported estimate (the loop's fit, trained on ``S_m``)
is ``sigma_u^2 A_mm``. :func:`fold_se` scales ``s^2`` by their ratio (7/3 for three folds of 30 %),
a delete-a-block jackknife. It needs no noise model: a model-form error that makes the estimate
depend on which part of the record it comes from, residual autocorrelation, a wrong noise level
all show in it, where the Gauss-Newton and HAC (sandwich) standard errors, which assume the model
right, do not. With ``k`` folds it has ``k - 1`` degrees of freedom, so its 95 % interval uses
Student's t quantile (4.30 for three folds).

The reported interval (:func:`calibrated_intervals`, :func:`combine_intervals`) pools the folds of all
``n`` free parameters into one variance inflation factor of the model-based standard errors
``se_m = max(se_GN, se_HAC)``: ``lambda^2 = max(1, mean_j (se_fold_j / se_m_j)^2)`` (each ratio is
``chi2_{k-1} / (k-1)`` under the model, once divided by the jackknife's measured excess :data:`FOLD_EXCESS`),
and reports estimate +- t_{(k-1) n} lambda se_m: a fold spread
estimated with ``(k-1) n`` degrees of freedom instead of ``k - 1``, so the interval is about half as wide as
the fold interval alone while it still sees a model-form error common to the fit. A parameter whose own
fold spread is not that of the others (F test at :data:`OWN_ALPHA`), or whose model-based error is zero
(an unstable mode), keeps its own fold interval estimate +- t_{k-1} se_fold when that is wider. Until
s12-calib8 the reported interval was the wider of estimate +- 1.96 se_m and the fold interval
(``method="wider"``): as often right, about 1.7 x wider (benchmarks/bench_coverage.py). A bias that every
fold shares (a model form wrong the same way over the whole record) is seen by neither: it needs the
right form (the payload's inertia, :data:`tjff_ocp.ident.candidates.JOINT_FREES`). Where it makes the estimate
depend on frequency (a rotor lag with a second pole fitted by one), the frequency-split test of
:mod:`tjff_ocp.ident.modelform` flags it: the flagged parameters' intervals are widened to cover both halves'
estimates, and the report says that the intervals do not cover the error of a truth of another form.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from tjff_ocp.ident.data import Dataset
from tjff_ocp.ident.fit import (FitResult, estimate_initial_state, fit_output_error, parallel_calls, simulate_outputs,
                                wrap_output_error)
from tjff_ocp.model import VehicleModel

__all__ = ["Fold", "FoldFit", "CrossValidation", "make_folds", "cross_validate", "heldout_mse", "fold_se",
           "calibrated_intervals", "combine_intervals", "FOLD_MAX_ITER", "MIN_SEGMENT", "OWN_ALPHA", "FOLD_EXCESS", "REJECT_ALPHA"]

#: Iteration cap of a fold's refit, warm-started at the whole fit. Rotor lag + CG shift on 30 s records
#: of the blind truth (benchmarks/blind/truth.py), 9 free parameters: after 3 iterations every fold
#: estimate was within 0.03 of its standard error of the converged one (full state: 0.001 after 3,
#: 0.012 after 2; IMU + depth: 0.03 after 3, 1.5 after 2), so 4 leaves a margin.
FOLD_MAX_ITER = 4
#: Shortest training segment of a fold [samples]; shorter pieces are left out.
MIN_SEGMENT = 20
#: The fold jackknife's variance over the actual one when the model form is right (:func:`combine_intervals`).
#: On the 780 intervals of s12-calib8's coverage records (benchmarks/results/coverage_s12-calib8, 30 s, full state)
#: whose parameter had no model-form error of its own, the model-based standard error was exact (mean
#: (error / se_model)^2 = 1.03, median 0.97 of chi2_1's) while (se_fold / se_model)^2 had a median 1.60 x that
#: of chi2_2 / 2 (mean 1.94): the jackknife of :func:`fold_se` overstates the variance (its overlap formula
#: assumes the information spread evenly over the record, and the middle fold's two segments estimate two
#: initial states), so the fold spread is compared with 1.6 x the model's. s12-calib9.
FOLD_EXCESS = 1.6
#: Level at which the pooled fold spread rejects the model-based errors outright (:func:`combine_intervals`): then
#: every parameter's interval is at least its own fold interval. s12-calib9 (a degenerate current fit on IMU + depth,
#: lambda 193, missed by the pooled interval).
REJECT_ALPHA = 1e-3
#: Level of the test that a parameter's fold spread is not that of the others (:func:`combine_intervals`): above
#: the 99 % quantile of F(k - 1, (k - 1)(n - 1)) its interval is its own fold interval.
OWN_ALPHA = 0.01


@dataclass(frozen=True)
class Fold:
    """One fold: the training segments and the held-out block (sample ranges); ``main``: the loop's
    own split (its fit is the loop's fit)."""

    train: tuple[tuple[int, int], ...]
    held: tuple[int, int]
    main: bool = False


def make_folds(n: int, train: Sequence[tuple[int, int]], hold: Sequence[tuple[int, int]], k: int) -> list[Fold]:
    """The ``k`` folds of a record of ``n`` samples split into ``train`` and ``hold`` (module text).

    Only the loop's split (training [0, n - n_ho), held out [n - n_ho, n)) is cut into folds; any
    other split, or ``k < 2``, gives its one fold."""
    main = Fold(tuple(map(tuple, train)), tuple(hold[0]), True)
    if k < 2 or len(hold) != 1 or len(train) != 1 or tuple(train[0]) != (0, hold[0][0]) or hold[0][1] != n:
        return [main]
    n_ho = hold[0][1] - hold[0][0]
    out = []
    for j in range(k):
        a = int(round(j * (n - n_ho) / (k - 1)))
        if j == k - 1:
            out.append(main)
            continue
        segs = tuple(s for s in ((0, a), (a + n_ho, n)) if s[1] - s[0] >= MIN_SEGMENT)
        if segs:
            out.append(Fold(segs, (a, a + n_ho)))
    return out


def heldout_mse(model: VehicleModel, data: Dataset, p: np.ndarray, seg: tuple[int, int], sigma: np.ndarray,
                measure: str = "free_run", horizon: float = 0.5) -> np.ndarray:
    """Whitened held-out MSE per channel on one segment by the loop's acceptance measure: the free
    run from the initial state estimated on the segment's first 2 s (``free_run``), or the k-step
    predictions of :func:`tjff_ocp.ident.residual.error_table` (``kstep``). Each channel is
    compared at its measured samples only (0 if it has none in the segment); yaw wrapped; a run that
    leaves the data gives a non-finite value."""
    if measure == "kstep":
        from tjff_ocp.ident.residual import error_table
        tab, _, _ = error_table(model, data, p, [seg], sigma, horizon)
        return (tab.rmse_k / tab.noise) ** 2
    i0, i1 = seg
    with np.errstate(all="ignore"):
        x0 = estimate_initial_state(model, data, p, seg, sigma)
        _, Y = simulate_outputs(model, data, p, x0, seg)
        E = wrap_output_error(Y - data.outputs[:, i0:i1], data.output_names) / sigma[:, None]
    M = data.weights[:, i0:i1] > 0
    # a channel without a measured sample in the block adds nothing (to either model's cost)
    return np.array([float(np.mean(e[m] ** 2)) if m.any() else 0.0 for e, m in zip(E, M)])


@dataclass
class FoldFit:
    """A fold's refit and its held-out score."""

    fold: Fold
    fit: FitResult
    mse: np.ndarray
    refitted: bool = True

    @property
    def cost(self) -> float:
        """Sum over channels of the whitened held-out MSE (inf if not finite)."""
        c = float(np.sum(self.mse))
        return c if np.isfinite(c) else np.inf


@dataclass
class CrossValidation:
    """The folds of one model structure (see :func:`cross_validate`)."""

    folds: list[FoldFit]
    free: tuple[str, ...]
    channels: tuple[str, ...] = ()
    t: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    @property
    def costs(self) -> np.ndarray:
        """(k,) held-out cost per fold."""
        return np.array([f.cost for f in self.folds])

    @property
    def estimates(self) -> np.ndarray:
        """(k, n_free) estimates of each fold's refit."""
        return np.array([f.fit.estimate for f in self.folds]).reshape(len(self.folds), len(self.free))

    @property
    def main(self) -> FoldFit:
        """The fold whose fit is the loop's fit."""
        return next(f for f in self.folds if f.fold.main)

    def as_dict(self, before: "CrossValidation | None" = None) -> dict:
        """JSON-ready folds: held-out block [s], training segments [s], cost (and the current model's
        cost and the gain if ``before`` is given), refit status, estimates; spread of the gain and
        of each estimate across the folds."""
        t = self.t
        ts = (lambda i: float(t[min(i, t.size - 1)])) if t.size else float
        out = []
        for j, f in enumerate(self.folds):
            d = {"held_out_s": [ts(f.fold.held[0]), ts(f.fold.held[1] - 1)],
                 "train_s": [[ts(a), ts(b - 1)] for a, b in f.fold.train], "is_loop_split": f.fold.main,
                 "cost": f.cost, "whitened_mse": dict(zip(self.channels, map(float, f.mse))),
                 "refit_status": f.fit.status, "refit_iterations": int(f.fit.iterations),
                 "estimates": dict(zip(self.free, map(float, f.fit.estimate)))}
            if before is not None:
                b = before.folds[j]
                d["cost_before"] = b.cost
                d["gain"] = float(1 - f.cost / b.cost) if b.cost > 0 and np.isfinite(b.cost) else float("nan")
            out.append(d)
        E = self.estimates
        res = {"k": len(self.folds), "folds": out,
               "estimate_spread": {n: {"min": float(np.min(E[:, i])), "max": float(np.max(E[:, i])),
                                       "std": float(np.std(E[:, i], ddof=1)) if len(E) > 1 else float("nan")}
                                   for i, n in enumerate(self.free)}}
        if before is not None:
            g = np.array([d["gain"] for d in out])
            res["gain_spread"] = {"min": float(np.min(g)), "max": float(np.max(g)),
                                  "std": float(np.std(g, ddof=1)) if g.size > 1 else float("nan")}
            mse_b = np.array([b.mse for b in before.folds])
            mse_a = np.array([f.mse for f in self.folds])
            res["error_spread"] = {c: {"before_min": float(np.min(mse_b[:, i])), "before_max": float(np.max(mse_b[:, i])),
                                       "after_min": float(np.min(mse_a[:, i])), "after_max": float(np.max(mse_a[:, i]))}
                                   for i, c in enumerate(self.channels)}
        return res


def _fold_fit(model: VehicleModel, data: Dataset, fit: FitResult, fo: Fold, sigma: np.ndarray, measure: str,
              horizon: float, max_iter: int, label: str) -> tuple[FitResult, np.ndarray, bool]:
    """One fold of :func:`cross_validate`: the refit on its training part and its held-out score."""
    f = fit_output_error(model, data, fit.free, fit.p, list(fo.train), sigma, max_iter=max_iter,
                         covariance=False, label=label)
    ok = bool(np.all(np.isfinite(f.estimate)) and f.status not in ("Free_Run_Diverged", "Linear_Solver_Failed"))
    mse = heldout_mse(model, data, f.p if ok else fit.p, fo.held, sigma, measure, horizon)
    return f, mse, ok


def cross_validate(model: VehicleModel, data: Dataset, fit: FitResult, folds: Sequence[Fold], sigma: np.ndarray,
                   main_mse: np.ndarray, measure: str = "free_run", horizon: float = 0.5,
                   max_iter: int = FOLD_MAX_ITER, label: str = "fit[fold]", verbose: bool = False) -> CrossValidation:
    """Refit ``model`` on every fold's training part and score it on the fold's held-out block.

    ``fit`` is the loop's fit of the model (on the main fold's training part) and ``main_mse`` its
    held-out score there; the other folds start from it. A fold whose refit fails (diverged, not
    finite) is scored with ``fit``'s parameters instead and marked ``refitted = False``: that fit saw
    the block, so its score there is optimistic (for the current model, the conservative side).
    """
    out = []
    # the folds' refits are independent: at once, in forked processes (:func:`parallel_calls`)
    jobs = [(_fold_fit, (model, data, fit, fo, sigma, measure, horizon, max_iter, f"{label}[{j + 1}/{len(folds)}]"), {})
            for j, fo in enumerate(folds) if not fo.main]
    done = iter(parallel_calls(jobs, f"{label} folds", verbose))
    for j, fo in enumerate(folds):
        if fo.main:
            out.append(FoldFit(fo, fit, np.asarray(main_mse, float)))
            continue
        f, mse, ok = next(done)
        out.append(FoldFit(fo, f, mse, bool(ok)))
        if verbose:
            print(f"{label}: fold {j + 1}/{len(folds)} (held out samples {fo.held[0]}-{fo.held[1]}): {f.status} after "
                  f"{f.iterations} iterations, held-out cost {out[-1].cost:.2f}", file=sys.stderr)
    return CrossValidation(out, tuple(fit.free), tuple(data.output_names), data.t)


def fold_se(cv: CrossValidation) -> tuple[np.ndarray, int]:
    """Standard error of the loop's estimate (the main fold's) from the spread of the fold estimates
    (a delete-a-block jackknife, module text), and its degrees of freedom (k - 1). NaN (and 0) with
    fewer than two usable folds."""
    ok = [f for f in cv.folds if f.refitted and np.all(np.isfinite(f.fit.estimate))]
    if len(ok) < 2 or not any(f.fold.main for f in ok):
        return np.full(len(cv.free), np.nan), 0
    k = len(ok)
    def overlap(s1, s2) -> int:
        return sum(max(0, min(b1, b2) - max(a1, a2)) for a1, b1 in s1 for a2, b2 in s2)

    size = np.array([overlap(f.fold.train, f.fold.train) for f in ok], float)
    A = np.array([[overlap(fi.fold.train, fj.fold.train) for fj in ok] for fi in ok], float) / np.outer(size, size)
    m = next(i for i, f in enumerate(ok) if f.fold.main)
    E = np.array([f.fit.estimate for f in ok])
    s2 = np.var(E, axis=0, ddof=1)
    denom = (np.trace(A) - A.sum() / k) / (k - 1)
    if not denom > 0:
        return np.full(len(cv.free), np.nan), 0
    return np.sqrt(s2 * A[m, m] / denom), k - 1


def combine_intervals(se_model: np.ndarray, se_fold: np.ndarray, dof: int, level: float = 0.95,
                      method: str = "calibrated", alpha: float = OWN_ALPHA, fold_excess: float = FOLD_EXCESS) -> dict:
    """Half-widths of the reported intervals from the model-based and the fold standard errors (module text).

    ``method="wider"``: per parameter the wider of ``z se_model`` and ``t_dof se_fold`` (before s12-calib8).
    ``method="calibrated"``: the fold spread estimates one variance inflation factor of the model-based standard
    errors for the whole fit, ``lambda^2 = max(1, mean_j F_j)`` with ``F_j = (se_fold_j / se_model_j)^2 /
    fold_excess`` (under the model each ``F_j`` is ``chi2_dof / dof``; ``fold_excess``, :data:`FOLD_EXCESS`, the
    jackknife's measured excess; 1: s12-calib8's rule), over the parameters whose ``F_j`` is consistent with the others;
    the interval is ``t_(dof n) lambda se_model`` (``n`` parameters pooled). A parameter whose ``F_j`` is not
    consistent (``F_j / lambda0^2`` above the ``1 - alpha`` quantile of ``F(dof, dof (n - 1))``, ``lambda0^2``
    the pool's robust median-based estimate), or whose model-based standard error is zero or not finite (an
    unstable mode: the depth probe's spring), has a model-form error of its own: its interval is its own fold
    interval ``t_dof se_fold`` when that is wider.

    Returns ``{"half_width", "source", "t", "z", "inflation", "pooled_dof", "t_pooled", "own"}`` (``source`` per
    parameter: ``model``, ``inflated`` or ``folds``; ``own``: the parameters judged on their own folds)."""
    from scipy import special
    # the quantiles of scipy.stats' norm, t, chi2 and f (the same functions; scipy.stats costs about 1 s of
    # CPU to import)
    if method not in ("calibrated", "wider"):
        raise ValueError(f"method must be 'calibrated' or 'wider' (got {method!r})")
    se_m = np.asarray(se_model, float)
    se_f = np.asarray(se_fold, float)
    n = se_m.size
    q = 0.5 + level / 2
    z = float(special.ndtri(q))
    tq = float(special.stdtrit(dof, q)) if dof > 0 else float("nan")
    h_m = z * se_m
    out = {"t": tq, "z": z, "inflation": 1.0, "pooled_dof": 0, "t_pooled": float("nan"), "own": np.zeros(n, bool)}
    if dof <= 0:
        return {**out, "half_width": h_m, "source": np.full(n, "model")}
    h_f = tq * se_f
    if method == "wider":
        use_f = np.nan_to_num(h_f, nan=-1.0) > np.nan_to_num(h_m, nan=-1.0)
        return {**out, "half_width": np.where(use_f, h_f, h_m), "source": np.where(use_f, "folds", "model")}
    with np.errstate(divide="ignore", invalid="ignore"):
        F = np.where((se_m > 0) & np.isfinite(se_m) & np.isfinite(se_f), (se_f / se_m) ** 2 / fold_excess, np.nan)
    usable = np.isfinite(F)
    own = ~usable & np.isfinite(se_f)
    if usable.sum() >= 2:
        lam0 = max(1.0, float(np.median(F[usable])) / (float(special.chdtri(dof, 0.5)) / dof))
        crit = float(special.fdtri(dof, dof * (int(usable.sum()) - 1), 1.0 - alpha))
        own |= usable & (F / lam0 > crit)
    pool = usable & ~own
    lam2 = max(1.0, float(np.mean(F[pool]))) if pool.any() else 1.0
    nu_p = dof * int(pool.sum()) if pool.any() else dof
    tp = float(special.stdtrit(nu_p, q))
    h_pool = tp * np.sqrt(lam2) * se_m
    # folds that reject the model-based errors outright (lambda^2 above the 1 - REJECT_ALPHA quantile of
    # chi2_nu / nu: a degenerate fit, the folds 10-1000 x apart): the common-ratio premise of the pool is not
    # trusted either, and every parameter gets the wider of the pooled and its own fold interval
    rejected = bool(pool.any() and lam2 > float(special.chdtri(nu_p, REJECT_ALPHA)) / nu_p)
    if rejected:
        own = own | (usable & np.isfinite(se_f))
    wider_f = own & (np.nan_to_num(h_f, nan=-1.0) > np.nan_to_num(h_pool, nan=-1.0))
    half = np.where(wider_f, h_f, h_pool)
    source = np.where(wider_f, "folds", "inflated" if lam2 > 1.0 else "model")
    return {**out, "half_width": half, "source": source, "inflation": float(np.sqrt(lam2)), "pooled_dof": nu_p,
            "t_pooled": tp, "own": own, "model_rejected": rejected}


def calibrated_intervals(fit: FitResult, cv: CrossValidation | None, level: float = 0.95,
                         method: str = "calibrated", model: VehicleModel | None = None,
                         data: Dataset | None = None) -> dict:
    """The reported intervals of ``fit``'s free parameters (module text, :func:`combine_intervals`).

    With ``model`` and ``data`` (the fit's), the frequency-split model-form test
    (:func:`tjff_ocp.ident.modelform.band_split`) runs too, and a parameter it flags gets its interval widened
    (:func:`tjff_ocp.ident.modelform.widen_for_model_form`; ``source`` ``model_form``).

    Returns ``{"se_model", "se_fold", "dof", "t", "z", "half_width", "low", "high", "source", "inflation",
    "pooled_dof", "t_pooled", "own", "model_form", "flagged", "widening", "half_unwidened"}``: arrays over
    ``fit.free`` where per parameter (``model_form`` the test's dict, NaN without ``model``). Without usable
    folds the model-based interval is returned (``dof`` 0)."""
    from tjff_ocp.ident import modelform
    se_m = np.fmax(fit.se_gn, fit.se_hac)
    se_f, dof = fold_se(cv) if cv is not None else (np.full(len(fit.free), np.nan), 0)
    c = combine_intervals(se_m, se_f, dof, level, method)
    half0 = np.asarray(c["half_width"], float)
    nan = np.full(len(fit.free), np.nan)
    test = {"z": nan, "delta_low": nan, "delta_high": nan, "se_diff": nan, "split_hz": nan, "ok": False}
    if model is not None and data is not None:
        try:
            test = modelform.band_split(model, data, fit)
            test["knee_shift"] = modelform.knee_shift(model, data, fit)["shift"]
        except (np.linalg.LinAlgError, ValueError, RuntimeError) as exc:
            # the intervals stand without the check; report.json says it did not run (intervals.model_form.ok)
            test = {**test, "ok": False, "error": f"{type(exc).__name__}: {str(exc).strip()[:160]}"}
    w = modelform.widen_for_model_form(half0, test)
    half = w["half_width"]
    source = np.where(w["flagged"], "model_form", c["source"])
    return {**c, "half_width": half, "source": source, "se_model": se_m, "se_fold": se_f, "dof": dof,
            "low": fit.estimate - half, "high": fit.estimate + half, "model_form": test, "flagged": w["flagged"],
            "widening": w["factor"], "half_unwidened": half0, "model_form_threshold": w["threshold"],
            "flagged_band": w["flagged_band"], "flagged_knee": w["flagged_knee"]}
