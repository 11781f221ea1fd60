"""The closed loop: fit, residual, trace, augment, refit, report before and after.

:func:`identify` runs the whole loop on one record and returns an :class:`IdentResult` with the
verdict (``no_effect_needed`` / ``effect_found`` / ``unexplained_residual``), the ranked candidates,
the accepted effects with estimates and 95% CIs, collinear pairs, and the held-out error tables
before and after.
"""
from __future__ import annotations

import pickle
import sys
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from tjff_ocp.errors import DataError, SolveError
from tjff_ocp.ident import acceptance, crossval
from tjff_ocp.ident.candidates import LIBRARY, RIVALS, augment_params, candidate, joint_frees, simpler_form
from tjff_ocp.ident.data import Dataset, noise_floor
from tjff_ocp.ident.discovery import discovery_step
from tjff_ocp.ident.fit import (FitResult, ParallelCalls, _bounds, fit_deadline, fit_equation_error, fit_output_error,
                                parallel_calls, single_blas_thread)
from tjff_ocp.ident.residual import ErrorTable, error_table, signature
from tjff_ocp.ident.trace import CandidateScore, canonical_correlation, score_candidates
from tjff_ocp.model import VehicleModel, build_model, params_from_vector
from tjff_ocp.params import VehicleParams

__all__ = ["IdentOptions", "IdentResult", "identify", "split_segments", "DEFAULT_FREE", "VERDICTS", "FAILED",
           "not_observable", "replaced_start", "SCREEN_JOINT", "INTERVAL_METHOD"]

#: The verdicts. ``fit_failed`` is the failure verdict: a fit diverged or a reported number is not
#: finite, so nothing can be concluded (the command exits 1).
VERDICTS = ("no_effect_needed", "effect_found", "unexplained_residual", "fit_failed")
FAILED = "fit_failed"

#: Nominal parameters refitted by default (thruster coefficients and linear damping).
DEFAULT_FREE = ("Kt_water", "Kq_water", "dL_surge", "dL_sway", "dL_heave", "dL_yaw")


@dataclass(frozen=True)
class IdentOptions:
    """Options of the loop.

    Attributes
    ----------
    free : nominal parameters to refit (always refitted, before and after augmenting)
    holdout : fraction of the record held out (taken from the end)
    candidates : names of the library candidates considered (default: all)
    max_effects : most effects accepted
    alpha : significance level of the robust score test
    min_gain : least relative drop of the held-out free-run error for accepting an effect
    collinear_threshold : canonical correlation above which two candidates are called collinear
    horizon : k-step prediction horizon [s]
    top_k : candidates refitted by nonlinear output error per round
    unexplained_mse : held-out whitened MSE (free run) above which a channel is not at the noise floor
    equal_margin : two collinear candidates whose refits' held-out whitened MSE differ by less than
        this per channel (or 10%) explain the data equally well: reported as a collinear pair
    discover : when no library candidate explains the residual, run the discovery of
        :mod:`tjff_ocp.ident.discovery` (a generic term, accepted only if it improves the held-out error)
    min_relevance : an accepted effect must move at least one parameter from its null value by this
        multiple of the candidate's physical relevance scale (``Candidate.relevance``); 0 switches
        the check off
    kstep_floor : a held-out channel is at the noise floor if its free-run whitened MSE is at most
        ``unexplained_mse`` or its k-step RMSE at most this many noise standard deviations
    folds : k-fold cross-validation over the record (:mod:`tjff_ocp.ident.crossval`): each fold holds
        out one block as long as the held-out part, the last fold is the loop's own split; every
        candidate that passes the other checks, and the current model, are refitted on each fold's
        training part and scored on its block; an effect counts only if it lowers the held-out error
        on every fold (the spread across folds is reported)
    time_budget : wall-clock seconds after which the loop stops cleanly with the best honest verdict
        so far (``IdentResult.final`` False if the loop had not finished; None: no budget)
    fold_intervals : the reported 95 % intervals are calibrated by the folds: the wider of the
        Gauss-Newton/HAC interval and the fold-spread (delete-a-block jackknife, Student t) interval
        (:func:`tjff_ocp.ident.crossval.calibrated_intervals`)
    screen : when the base fit runs away (:func:`_runaway`: parameters beyond their plausible range,
        degenerate thrusters, non-passive damping; not merely unconverged), also fit the candidates of
        :data:`SCREEN_JOINT` jointly with the base parameters from their nominal values in the first
        round (:func:`_screen_joint`); on by default
    stop_implausible_base : with ``screen``, when the equation-error start already has an implausible thrust
        or torque coefficient (a damaged propeller absorbed by the thrusters), stop the base fit after
        :data:`BASE_STAGE_ITER` iterations if its base parameters are then implausible (38 iterations, 390 s
        saved on a damaged-propeller record); a base fit without that signature is never staged (one that
        passes through implausible damping on its way, as on a buoyancy record, converges as without
        screening)
    white_test : the final held-out residual must also be white by
        :func:`tjff_ocp.ident.acceptance.whiteness` for ``no_effect_needed`` / ``effect_found``
    tentative : combined effects. A refit that passes every check of its own (held-out gain, significance,
        relevance, every cross-validation fold) but leaves the base parameters implausible (the effect still
        missing makes them run away), or a screened static set that leaves the held-out residual above the
        noise floor, is accepted *tentatively*: the next round ranks and refits every remaining candidate on
        top of it. It is confirmed when a later model passes the check it failed (plausible base parameters;
        the noise floor); tentative effects still unconfirmed when the loop ends are rolled back (listed as the
        best partial explanation) before the verdict and discovery (:func:`_identify`)
    backward : backward elimination when two or more rounds accepted effects: each round's effects are
        removed in turn and the model refitted without them; they are dropped unless the removal raises the
        held-out error by ``min_gain`` and on every cross-validation fold (:func:`_backward_eliminate`)
    pair_screen : when no single effect of round 1 can be accepted (not even tentatively) and the base fit is not a
        physical vehicle, fit pairs of the best-ranked candidates (and the best screened static set) jointly with the
        base parameters from nominal (:func:`_screen_pairs`); a pair is accepted only at the held-out noise floor
    triple_screen : when the pair screening's best pair is close but not accepted (it helps, its base parameters
        are within x3 of their range), add a third effect to it (:mod:`tjff_ocp.ident.triple`), by the pair's rules
    """

    free: tuple[str, ...] = DEFAULT_FREE
    holdout: float = 0.3
    candidates: tuple[str, ...] = tuple(c.name for c in LIBRARY)
    max_effects: int = 3
    alpha: float = 1e-2
    min_gain: float = 0.05
    collinear_threshold: float = 0.95
    horizon: float = 0.5
    top_k: int = 2
    unexplained_mse: float = 1.6
    equal_margin: float = 0.25
    min_relevance: float = 1.0
    discover: bool = True
    #: held-out measure that accepts effects: ``free_run`` (simulation from the estimated initial state)
    #: or ``kstep`` (predictions over ``horizon`` from smoothed states), for closed-loop data of an
    #: open-loop unstable vehicle, whose free run diverges whatever the model (issue 13)
    acceptance: str = "free_run"
    folds: int = 3
    kstep_floor: float = 2.0
    time_budget: float | None = None
    white_test: bool = True
    fold_intervals: bool = True
    screen: bool = True
    stop_implausible_base: bool = True
    tentative: bool = True
    backward: bool = True
    pair_screen: bool = True
    triple_screen: bool = True


def _heldout_mse(tab: ErrorTable, options: IdentOptions) -> np.ndarray:
    """Whitened held-out MSE per channel of the acceptance measure (free run or k-step)."""
    return tab.whitened_mse_free if options.acceptance == "free_run" else (tab.rmse_k / tab.noise) ** 2


def _free_run_diverged(tab: ErrorTable) -> bool:
    """The free run leaves the data: an error a hundred times a channel's own variation (fit below
    -9900 %; a mis-specified but stable model stays far above that). Non-finite errors are a failure
    of their own (``fit_failed``, see :func:`_finalize_verdict`)."""
    return bool(np.any(np.nan_to_num(tab.fit_free, nan=0.0) < -9900.0))


def _reported_errors(tab: ErrorTable, options: IdentOptions) -> np.ndarray:
    """The held-out errors a verdict rests on (the free run is not one under k-step acceptance)."""
    return tab.rmse_k if options.acceptance == "kstep" else np.r_[tab.rmse_free, tab.rmse_k]


@dataclass
class IdentResult:
    """Everything the loop found (see :meth:`as_dict` for the report.json layout)."""

    verdict: str
    accepted: list[dict]
    ranking: list[list[dict]]
    collinear: list[dict]
    before: ErrorTable
    after: ErrorTable
    fit_before: FitResult
    fit_after: FitResult
    params_after: VehicleParams
    model_after: VehicleModel
    unexplained: dict
    sigma: np.ndarray
    segments_train: list[tuple[int, int]]
    segments_holdout: list[tuple[int, int]]
    log: list[str] = field(default_factory=list)
    wall_time: float = 0.0
    refused: list[dict] = field(default_factory=list)
    final: bool = True
    reason: str = ""
    partial: list[dict] = field(default_factory=list)
    unscored: list[dict] = field(default_factory=list)
    checks: dict = field(default_factory=dict)
    not_observable: list[dict] = field(default_factory=list)
    intervals: dict = field(default_factory=dict)

    @property
    def failed(self) -> bool:
        """The verdict is the failure verdict (nothing can be concluded)."""
        return self.verdict == FAILED

    def as_dict(self) -> dict:
        """JSON-ready report."""
        return {"verdict": self.verdict, "final": self.final, "reason": self.reason,
                "best_partial_explanation_not_accepted": self.partial, "unscored_candidates": self.unscored,
                "checks": self.checks, "not_observable": self.not_observable, "intervals": self.intervals,
                "accepted_effects": self.accepted,
                "ranked_candidates": self.ranking, "collinear_pairs": self.collinear,
                "refused_candidates": self.refused,
                "unexplained": self.unexplained,
                "error_before": self.before.as_dict(), "error_after": self.after.as_dict(),
                "fit_before": self.fit_before.as_dict(), "fit_after": self.fit_after.as_dict(),
                "noise_sigma": dict(zip(self.before.channels, self.sigma.tolist())),
                "segments": {"train": self.segments_train, "holdout": self.segments_holdout},
                "log": self.log, "wall_time_s": self.wall_time}


def split_segments(n: int, holdout: float) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """Training and held-out sample ranges: the last ``holdout`` fraction is held out."""
    if not 0.05 <= holdout <= 0.6:
        raise DataError("--holdout", f"held-out fraction must be within [0.05, 0.6] (got {holdout})", key="holdout")
    n_ho = int(round(holdout * n))
    return [(0, n - n_ho)], [(n - n_ho, n)]


def _log(res_log: list[str], msg: str, verbose: bool) -> None:
    res_log.append(msg)
    if verbose:
        print(msg, file=sys.stderr)


def _check_excitation(model: VehicleModel, data: Dataset, free: Sequence[str], p: np.ndarray,
                      seg: tuple[int, int]) -> None:
    """Refuse parameters the data cannot inform (zero sensitivity)."""
    from tjff_ocp.ident.fit import DiscreteModel, initial_trajectory
    dm = DiscreteModel(model, data.dt, data.output_names, free, p, data.input_substeps)
    X = initial_trajectory(dm, data, dm.theta(p), seg)
    i0, i1 = seg
    _, Sp, _ = dm.sensitivities(X, dm.model_inputs(data)[:, i0:i1], dm.theta(p), Uh=dm.output_inputs(data)[:, i0:i1])
    sig = noise_floor(data.outputs[:, i0:i1]) + 1e-9
    for k, n in enumerate(free):
        info = float(np.sum((Sp[:, :, k] / sig[:, None]) ** 2))
        scale = abs(p[model.param_names.index(n)]) or 1.0
        if info * scale ** 2 < 1.0:
            raise DataError(data.source, f"too little excitation to identify '{n}': the measured channels "
                                         f"{', '.join(data.output_names)} barely depend on it (information "
                                         f"{info * scale ** 2:.2g} < 1); excite it or leave it fixed"
                                         f"{_medium_hint(n, X[model.index('z_n')])}", key=n)


def _medium_hint(name: str, z: np.ndarray) -> str:
    """Why a medium's parameter has no information: the record never enters that medium (z down from the surface)."""
    if "_water" in name and np.all(z < 0.0):
        return (f" (the record is in air throughout, z {float(np.min(z)):.3g} to {float(np.max(z)):.3g} m: a water "
                f"parameter needs time under water; for an air flight fit the air ones, e.g. --fit Kt_air,Kq_air)")
    if "_air" in name and np.all(z > 0.0):
        return (f" (the record is under water throughout, z {float(np.min(z)):.3g} to {float(np.max(z)):.3g} m: an "
                f"air parameter needs time above the surface)")
    return ""


#: Symbolic models of the vehicle structures met so far (the nominal and each augmentation), so that
#: refits of the same structure reuse the model and its cached CasADi functions.
_MODEL_CACHE: "OrderedDict[bytes, VehicleModel]" = OrderedDict()


def _model(params: VehicleParams) -> VehicleModel:
    """``build_model(params)``, built once per distinct parameter set (exact, by value)."""
    key = pickle.dumps(params)
    if key in _MODEL_CACHE:
        _MODEL_CACHE.move_to_end(key)
        return _MODEL_CACHE[key]
    model = build_model(params)
    _MODEL_CACHE[key] = model
    while len(_MODEL_CACHE) > 8:
        _MODEL_CACHE.popitem(last=False)
    return model


def _refit(params: VehicleParams, effects: Sequence[tuple[str, tuple[str, ...]]], free_base: Sequence[str],
           p_prev: np.ndarray | None, prev_model: VehicleModel | None, data: Dataset, train, sigma, verbose: bool,
           label: str, nominal_base: bool = False, start: dict[str, float] | None = None, covariance: bool = True,
           max_iter: int | None = None, stop_above: tuple[int, float] | None = None,
           bounds: dict[str, tuple[float, float]] | None = None):
    """Build the augmented model and refit all free parameters (base + effects) by output error.

    ``effects`` holds (candidate name, parameters freed): a candidate may be restricted to the
    parameters that are identifiable on the measured channels (the others stay at their null value).
    The fit starts from the previous estimates ``p_prev`` (the already accepted effects and the
    base parameters ``free_base``); with ``nominal_base`` the base parameters start from their
    nominal values instead (see :func:`_refit_two_starts`); ``start`` overrides the start of the
    candidate's parameters (a profiled shape parameter and its magnitude, see :func:`_shape_start`).
    ``stop_above``: see :func:`tjff_ocp.ident.fit.fit_output_error` (a rival that cannot compete); ``bounds``: the
    same function's (a screen held in the base parameters' plausible range, :mod:`tjff_ocp.ident.triple`).
    """
    aug = augment_params(params, [e for e, _ in effects])
    model = _model(aug)
    p0 = model.p_nominal.copy()
    if p_prev is not None and prev_model is not None:
        for i, n in enumerate(prev_model.param_names):
            if n in model.param_names and not (nominal_base and n in free_base):
                p0[model.param_names.index(n)] = p_prev[i]
    from tjff_ocp.ident.candidates import REPLACES
    replaced = {n for e, _ in effects for n in REPLACES.get(e, ())}
    free = [n for n in free_base if n not in replaced]
    free += [n for n in joint_frees([e for e, _ in effects]) if n not in free and n in model.param_names]
    for e, names in effects:
        c = candidate(e)
        free += [n for n in names if n not in free and n not in c.params]     # a tabulated refit's nodes
        for k, n in enumerate(c.params):
            if n not in names:
                continue
            if n not in free:
                free.append(n)
            if c.structural and not (prev_model is not None and n in prev_model.param_names
                                     and getattr(prev_model.params, f"{c.structural}_lag") is not None):
                p0[model.param_names.index(n)] = c.start[k]
    p0 = replaced_start(model, p0, effects)
    for n, v in (start or {}).items():
        p0[model.param_names.index(n)] = v
    fit = fit_output_error(model, data, free, p0, train, sigma, verbose=verbose, label=label, covariance=covariance,
                           max_iter=FIT_MAX_ITER if max_iter is None else max_iter, stop_above=stop_above,
                           bounds=bounds)
    return model, fit


def _refit_fit(*args, **kw) -> FitResult:
    """:func:`_refit`'s fit only (a worker of :func:`tjff_ocp.ident.fit.parallel_calls` returns no model)."""
    return _refit(*args, **kw)[1]


def replaced_start(model: VehicleModel, p0: np.ndarray, effects: Sequence[tuple[str, tuple[str, ...]]]) -> np.ndarray:
    """The start ``p0`` with the base parameters a candidate replaces (:data:`candidates.REPLACES`) at their
    nominal values and the candidate's factors scaled by the ratio the current start had to nominal.

    The same model as ``p0`` (T_i = Kt eta_i ...), but a degenerate current value (Kt_water x 0.07 on a
    damaged-propeller record) is not frozen into the augmented model, where the efficiencies would have to
    carry a factor of 14, beyond their bounds. Once the candidate is in the model the replaced parameters are
    nominal and the ratio is 1.
    """
    from tjff_ocp.ident.candidates import REPLACES
    p0 = np.asarray(p0, float).copy()
    for e, names in effects:
        rep = [n for n in REPLACES.get(e, ()) if n in model.param_names]
        if not rep:
            continue
        i = model.param_names.index(rep[0])
        ratio = float(p0[i] / model.p_nominal[i]) if model.p_nominal[i] else 1.0
        for n in rep:
            p0[model.param_names.index(n)] = model.p_nominal[model.param_names.index(n)]
        for n in names:
            lo, hi = _bounds(n)
            j = model.param_names.index(n)
            p0[j] = float(np.clip(p0[j] * ratio, lo, hi))
    return p0


#: A base parameter of the current fit more than this factor away from its nominal value (either way,
#: or of the other sign) is taken to be compensating for an effect the model lacks: the refit then
#: also starts from the nominal values (:func:`_refit_two_starts`).
DRIFT_FACTOR = 10.0


def _drifted(free_base: Sequence[str], p_prev: np.ndarray, prev_model: VehicleModel) -> dict[str, float]:
    """Base parameters of the current fit beyond :data:`DRIFT_FACTOR` of their nominal value:
    {name: estimate / nominal} (parameters whose nominal value is zero are not judged)."""
    out = {}
    for n in free_base:
        i = prev_model.param_names.index(n)
        v0, v = float(prev_model.p_nominal[i]), float(p_prev[i])
        if v0 != 0.0 and not 1.0 / DRIFT_FACTOR <= v / v0 <= DRIFT_FACTOR:
            out[n] = v / v0
    return out


def _refit_two_starts(params: VehicleParams, effects: Sequence[tuple[str, tuple[str, ...]]],
                      free_base: Sequence[str], p_prev: np.ndarray, prev_model: VehicleModel, data: Dataset, train,
                      sigma, verbose: bool, label: str, log: list[str], second_start: bool = True,
                      start: dict[str, float] | None = None, stop_above: tuple[int, float] | None = None):
    """:func:`_refit` from the current fit and, if that fit's base parameters have drifted, also
    from their nominal values; the lower training cost is kept.

    The output-error cost is not convex. The warm start (the current fit) carries that fit's
    compensation for the effect it lacks, and the augmented model may not leave that basin: on
    IMU + depth data with an undeclared inflow loss the base fit raises the surge and heave damping
    to about 830 and 90 times their nominal values (the unmeasured velocities, and with them the
    velocity-dependent thrust error, are damped away); from there the refit with the inflow term
    stops at whitened cost 9.9e5 (k-step 19 x noise) whatever the start of the inflow parameters,
    from the nominal base parameters it reaches 1.04e4 (2.1 x). So when a base parameter of the
    current fit lies more than :data:`DRIFT_FACTOR` from its nominal value, the refit also starts
    from the nominal values of the base parameters (the accepted effects and the candidate as in
    the warm start). Both are fits of the same model to the same data: keeping the lower cost is a
    better optimizer, not a model choice. A start whose fit fails is kept only if both fail (then
    the refit has failed). Without drift, or with ``second_start`` false (the loop passes it for
    every candidate but the best-ranked of a round), the second start is not run (it costs one more
    fit).
    """
    jobs, drift = _start_jobs(params, effects, free_base, p_prev, prev_model, data, train, sigma, verbose, label,
                              second_start, start, stop_above)
    if not drift:
        return _refit(params, effects, free_base, p_prev, prev_model, data, train, sigma, verbose, label, start=start,
                      stop_above=stop_above)
    # the two starts are independent fits: at once, in two processes (the model built here, once)
    model = _model(augment_params(params, [e for e, _ in effects]))
    return _best_start(model, parallel_calls(jobs, label, verbose), drift, label, log, verbose)


def _start_jobs(params: VehicleParams, effects: Sequence[tuple[str, tuple[str, ...]]], free_base: Sequence[str],
                p_prev: np.ndarray, prev_model: VehicleModel, data: Dataset, train, sigma, verbose: bool, label: str,
                second_start: bool = True, start: dict[str, float] | None = None,
                stop_above: tuple[int, float] | None = None) -> tuple[list[tuple], dict[str, float]]:
    """The fits of :func:`_refit_two_starts` as jobs of :func:`tjff_ocp.ident.fit.parallel_calls` (the warm
    start, and the nominal start if the base parameters drifted) and that drift."""
    drift = _drifted(free_base, p_prev, prev_model) if second_start else {}
    args = (params, effects, free_base, p_prev, prev_model, data, train, sigma, verbose)
    jobs = [(_refit_fit, args + (label,), {"start": start, "stop_above": stop_above})]
    if drift:
        jobs.append((_refit_fit, args + (label + "[nominal start]",), {"nominal_base": True, "start": start,
                                                                        "stop_above": stop_above}))
    return jobs, drift


def _best_start(model: VehicleModel, fits: Sequence[FitResult], drift: dict[str, float], label: str, log: list[str],
                verbose: bool) -> tuple[VehicleModel, FitResult]:
    """:func:`_refit_two_starts`'s choice among the fits of its starts (:func:`_start_jobs`)."""
    if not drift:
        return model, fits[0]
    warm, nominal = (model, fits[0]), (model, fits[1])
    f_w, f_n = warm[1], nominal[1]
    _log(log, f"trace:   {label}: base parameters drifted from nominal ("
              + ", ".join(f"{n} x {r:.3g}" for n, r in drift.items())
              + f"); training cost from the current fit {f_w.cost:.2f} ({f_w.status}), from the nominal base "
              f"parameters {f_n.cost:.2f} ({f_n.status})", verbose)
    ok = [t for t in (warm, nominal) if t[1].success and np.isfinite(t[1].cost)]
    if not ok:
        return warm
    return min(ok, key=lambda t: t[1].cost)


def _prefit_round(params: VehicleParams, effects: Sequence[tuple[str, tuple[str, ...]]], to_refit: Sequence[CandidateScore],
                  free_base: Sequence[str], fit: FitResult, model: VehicleModel, data: Dataset, train, sigma,
                  verbose: bool, stop_above: tuple[int, float] | None,
                  second: Sequence[bool] | None = None) -> dict[str, tuple]:
    """All the fits of a round's refits (:func:`_refit_two_starts` of every candidate of ``to_refit``, none with a
    shape) at once, in forked processes: ``{name: (model, fits, drift)}`` for :func:`_best_start`. The same fits
    as the loop's one-after-the-other calls (the second start where ``second`` says, default the best-ranked
    candidate only)."""
    jobs, parts = [], []
    for rank_i, s in enumerate(to_refit):
        own = candidate(s.name).params if candidate(s.name).structural else s.params
        eff = list(effects) + [(s.name, own + tuple(s.shape))]
        j, drift = _start_jobs(params, eff, free_base, fit.p, model, data, train, sigma, verbose, f"fit[+{s.name}]",
                               rank_i == 0 if second is None else second[rank_i], _shape_start(s, model, fit.p),
                               stop_above)
        parts.append((s.name, _model(augment_params(params, [e for e, _ in eff])), len(jobs), len(j), drift))
        jobs += j
    fits = parallel_calls(jobs, "fit[round]", verbose, workers=len(jobs))
    return {name: (m, fits[a:a + n], drift) for name, m, a, n, drift in parts}


#: Iteration cap of the base fit and of every refit: a fit that needs more is a model that does not fit
#: (on the tether record the base fit went on for 60 iterations, drifting the damping x65-x208); it ends
#: ``Maximum_Iterations_Exceeded`` (not a success) and the verdict says so.
FIT_MAX_ITER = 40

#: Iteration limit of the fits with the shape held on the grid (they only choose the free refit's start).
HELD_SHAPE_MAX_ITER = 8


def _refit_profiled(params: VehicleParams, effects: Sequence[tuple[str, tuple[str, ...]]], free_base: Sequence[str],
                    p_prev: np.ndarray, prev_model: VehicleModel, data: Dataset, train, sigma, verbose: bool,
                    label: str, log: list[str], second_start: bool, start: dict[str, float],
                    min_relevance: float = 1.0, linear_size: float = np.inf):
    """:func:`_refit_two_starts` for a candidate with a shape parameter (the last of ``effects``).

    The output-error cost is not convex in the shape (the reach of the near-surface loss: as it
    moves, rotor samples enter and leave the range of the loss), and a Gauss-Newton fit started at
    the linearized ranking's best grid value can stop in a shallow local minimum: on the
    ``near_surface`` record from a reach of 0.12 m it stopped at 0.237 m (training cost 23083)
    while the cost with the reach held at 0.283 m is 21574. So the shape is first held at every
    value of its grid (the other parameters fitted, at most :data:`HELD_SHAPE_MAX_ITER`
    iterations: these fits only choose the start), and the free refit starts from the grid value
    of lowest training cost. If even there the candidate's other parameters stay below their
    relevance scale (times ``min_relevance``), the shape is not freed: its sensitivity vanishes
    with the magnitude (a free fit of it is singular and slow: 51 iterations, 15 s on 60 s of
    data), the held fit is converged at that grid value instead and the loop will refuse the
    candidate as negligible. When the ranking's one-step estimate (``linear_size``, in relevance
    scales) is negligible too, the held fit at the ranking's grid value is run first, to
    convergence; if it stays negligible it is the refit (one fit instead of seven).
    """
    c = candidate(effects[-1][0])
    name, grid = c.shape
    held = list(effects[:-1]) + [(effects[-1][0], tuple(n for n in effects[-1][1] if n != name))]
    others = [n for n in effects[-1][1] if n != name]
    null = {n: float(prev_model.p_nominal[prev_model.param_names.index(n)]) for n in others}

    def size_of(f: FitResult) -> float:
        return max((abs(float(f.estimate[f.free.index(n)]) - null[n]) / c.relevance_of(n) for n in others
                    if n in f.free and c.relevance_of(n) > 0), default=np.inf)

    if linear_size < min_relevance:
        m0, f0 = _refit(params, held, free_base, p_prev, prev_model, data, train, sigma, verbose,
                        f"{label}[{name} {start[name]:g}]", start=start)
        if f0.success and size_of(f0) < min_relevance:
            _log(log, f"trace:   {label}: one-step estimate {linear_size:.2g} x and fit {size_of(f0):.2g} x its "
                      f"relevance scale with {name} held at {start[name]:g}: negligible, {name} not profiled", verbose)
            return m0, f0
    costs = []
    for g in grid:
        st = dict(start)
        st[name] = g
        _, f = _refit(params, held, free_base, p_prev, prev_model, data, train, sigma, False, f"{label}[{name} {g:g}]",
                      start=st, covariance=False, max_iter=HELD_SHAPE_MAX_ITER)
        costs.append((f.cost if np.isfinite(f.cost) else np.inf, g, f))
    cost, g, f = min(costs, key=lambda t: t[0])
    _log(log, f"trace:   {label}: {name} held at " + ", ".join(f"{gg:g} (cost {cc:.1f})" for cc, gg, _ in costs)
         + (f"; best {g:g}" if np.isfinite(cost) else "; no held fit gave a cost, free refit from the ranking's start"),
         verbose)
    st = dict(start)
    if not np.isfinite(cost):
        return _refit_two_starts(params, effects, free_base, p_prev, prev_model, data, train, sigma, verbose, label,
                                 log, second_start=second_start, start=st)
    st[name] = g
    st.update({n: float(f.estimate[f.free.index(n)]) for n in others if n in f.free})
    size = size_of(f)
    if size < min_relevance:
        _log(log, f"trace:   {label}: {size:.2g} x its relevance scale at the best {name}: {name} held at {g:g}", verbose)
        return _refit_two_starts(params, held, free_base, p_prev, prev_model, data, train, sigma, verbose, label, log,
                                 second_start=second_start, start=st)
    if c.table:
        # the profile's depth dependence as a table: its nodes start on the best held profile
        nodes = c.table_start(st)
        _log(log, f"trace:   {label}: tabulated refit from the held profile at {name} {g:g} (nodes "
                  + ", ".join(f"{n} {v:.4g}" for n, v in nodes.items()) + ")", verbose)
        st_t = {n: 0.0 for n in others}
        st_t.update(nodes)
        tab = list(effects[:-1]) + [(effects[-1][0], tuple(c.table))]
        return _refit_two_starts(params, tab, free_base, p_prev, prev_model, data, train, sigma, verbose, label, log,
                                 second_start=second_start, start=st_t)
    return _refit_two_starts(params, effects, free_base, p_prev, prev_model, data, train, sigma, verbose, label, log,
                             second_start=second_start, start=st)


def _shape_start(s: CandidateScore, model: VehicleModel, p: np.ndarray) -> dict[str, float]:
    """Start of a shape candidate's refit: the shape at its best grid value, the other parameters
    at the one-step estimate of that linearization (inside their bounds). At the null value the
    shape's output sensitivity is zero, so the refit must not start there."""
    if not s.shape:
        return {}
    out = dict(s.shape)
    for n, d in zip(s.params, s.delta):
        lo, hi = _bounds(n)
        v = float(p[model.param_names.index(n)]) + float(d)
        out[n] = float(np.clip(v, lo + 0.01 * (hi - lo), hi - 0.01 * (hi - lo)))
    return out


#: Candidates fitted jointly with the base parameters, from their nominal values, in the first round when
#: the base fit alone is not a physical vehicle (outside the plausible ranges, degenerate thrusters, or not
#: converged). A damaged propeller or a payload is otherwise absorbed by the base parameters first (thrust
#: coefficient x0.1 and all damping 0, heave damping x440), and the ranking, linearized at that fit, points
#: elsewhere; a refit warm-started there stays in its basin. These are the candidates that change the static
#: balance of forces and moments, which the damping and thrust coefficients can only mimic by running away.
#: A payload is a mass *and* a lower CG: it is screened as ``payload`` + ``cg_height`` together (a member
#: that the joint fit leaves negligible or insignificant is dropped and the rest refitted).
SCREEN_JOINT: tuple[tuple[str, ...], ...] = (("rotor_efficiency",), ("payload", "cg_height"), ("cg_offset",))
#: Iterations of each screening fit; the best one (lowest training cost) is then fitted to convergence.
SCREEN_MAX_ITER = 12
#: The base fit is first run for this many iterations; if it has not converged and its base parameters are
#: already outside their plausible range, it stops there and the first round screens (:data:`SCREEN_JOINT`).
BASE_STAGE_ITER = 12


def _at_floor(tab: ErrorTable, options: IdentOptions) -> bool:
    """Every held-out channel at the noise floor, by the verdict's rule (free-run whitened MSE or k-step)."""
    mse, kf = tab.whitened_mse_free, tab.rmse_k / tab.noise
    free_ok = options.acceptance == "free_run"
    return all((free_ok and np.isfinite(m) and m <= options.unexplained_mse) or (np.isfinite(k) and k <= options.kstep_floor)
               for m, k in zip(mse, kf))


def _unscored(name: str) -> CandidateScore:
    """A placeholder score for a screened candidate the ranking could not score (no collinearity test)."""
    c = candidate(name)
    z = np.zeros(len(c.params))
    return CandidateScore(name, c.params, 0.0, 1.0, z, 0.0, 0.0, 0.0, True, 0.0, np.zeros((0, 0)))


def _screen_jobs(params: VehicleParams, batch: Sequence[tuple[str, ...]], free_base: Sequence[str],
                 model0: VehicleModel, data: Dataset, train, sigma,
                 stop_above: tuple[int, float] | None = None) -> list[tuple]:
    """The screening fits of ``batch`` (:func:`_screen_joint`) as jobs of :func:`parallel_calls` (their models
    built here, so that forked processes share them); ``stop_above``: see :func:`_refit` (the pairs' probe)."""
    for names in batch:
        _model(augment_params(params, list(names)))
    return [(_refit_fit, (params, [(n, candidate(n).params) for n in names], free_base, model0.p_nominal, model0,
                          data, train, sigma, False, f"fit[screen {' + '.join(names)}]"),
             {"nominal_base": True, "covariance": False, "max_iter": SCREEN_MAX_ITER, "stop_above": stop_above})
            for names in batch]


def _start_screens(params: VehicleParams, combos: Sequence[tuple[str, ...]], free_base: Sequence[str],
                   model0: VehicleModel, data: Dataset, train, sigma, verbose: bool) -> ParallelCalls:
    """The screens of :func:`_screen_joint` started now, all at once (they do not depend on the ranking, which the
    loop computes meanwhile); pass them to :func:`_screen_joint` as ``first``. (With one worker only the first,
    run when :func:`_screen_joint` asks for it: one screen that ends the screening leaves the others unrun.)"""
    from tjff_ocp.ident import fit as fitmod

    batch = list(combos) if fitmod.FIT_WORKERS > 1 else list(combos)[:1]
    return ParallelCalls(_screen_jobs(params, batch, free_base, model0, data, train, sigma), "fit[screen]", verbose,
                         workers=len(batch))


def _screen_joint(params: VehicleParams, combos: Sequence[tuple[str, ...]], free_base: Sequence[str],
                  model0: VehicleModel, data: Dataset, train, sigma, verbose: bool, log: list[str], state: dict,
                  first: ParallelCalls | None = None):
    """Fit each candidate set of ``combos`` jointly with the base parameters from nominal (at most
    :data:`SCREEN_MAX_ITER` iterations, no covariance); the one of lowest training cost whose base
    parameters are a physical vehicle is fitted to convergence from there (:func:`_converge`).

    Returns ``[(names, model, fit)]``: the converged fit of the best screened set (empty if none
    converged). The loop judges it like any other refit (held-out error on every fold, plausibility).
    ``first``: the screens, already started by :func:`_start_screens` with the same ``combos`` (all of them, taken
    batch by batch as if run one batch after the other).
    """
    from tjff_ocp.ident import fit as fitmod

    tries = []
    combos, stop, n_par = list(combos), False, max(1, fitmod.FIT_WORKERS)
    # the screens are independent fits: a batch of FIT_WORKERS at once, in forked processes (the models built
    # here, once); the batch's results are taken in order, so a screen that ends the screening discards the
    # rest exactly as if they had not been run
    started = None
    for b0 in range(0, len(combos), n_par):
        if deadline_passed(state):
            if first is not None and started is None:
                first.result()          # started before the deadline: waited for, not used
            state["budget_hit"] = True
            break
        batch = combos[b0:b0 + n_par]
        for names in batch:
            _log(log, f"identify: [2/3] round 1: base fit implausible, screening {' + '.join(names)} jointly with the "
                      "base parameters from nominal", verbose)
        models = [_model(augment_params(params, list(names))) for names in batch]
        if first is not None and started is None:
            started = first.result()
        got = (started[b0:b0 + len(batch)] if started is not None and b0 + len(batch) <= len(started) else
               parallel_calls(_screen_jobs(params, batch, free_base, model0, data, train, sigma), "fit[screen]", verbose))
        for names, m, f in zip(batch, models, got):
            label = " + ".join(names)
            bad = _base_checks(f, m, free_base) + _screen_inconsistent(names, m, f)
            ok = np.isfinite(f.cost) and f.status not in ("Free_Run_Diverged", "Linear_Solver_Failed")
            _log(log, f"trace:   screen {label}: training cost {f.cost:.1f} ({f.status})"
                      + (f"; {'; '.join(bad)}" if bad else ""), verbose)
            if ok:
                tries.append((0 if not bad else 1, f.cost, names, m, f))
                state.setdefault("screen_tries", []).append((names, float(f.cost)))
            if ok and f.success and not bad and f.cost <= SCREEN_ENOUGH * f.n_res:
                _log(log, f"trace:   screen {label}: converged at the noise floor with physical base parameters; the "
                          "remaining screens are skipped", verbose)
                tries, stop = tries[-1:], True
                break
        if stop:
            break
    if not tries:
        return []
    tries.sort(key=lambda t: (t[0], t[1]))
    bad, _, names, m, f = tries[0]
    if bad:
        _log(log, "trace:   screen: no screened candidate leaves the base parameters physical", verbose)
        return []
    _log(log, f"trace:   screen: best {' + '.join(names)} (training cost {f.cost:.1f}); fitted to convergence", verbose)
    m2, f2 = _converge(params, names, free_base, m, f, data, train, sigma, verbose)
    if f2.success and len(names) > 1:
        keep = tuple(n for n in names if _member_matters(n, m2, f2))
        if keep and keep != names:
            _log(log, f"trace:   screen: {', '.join(n for n in names if n not in keep)} negligible or not significant "
                      f"in the joint fit; refitted with {' + '.join(keep)}", verbose)
            names = keep
            m2, f2 = _converge(params, names, free_base, m2, f2, data, train, sigma, verbose)
    if not f2.success:
        _log(log, f"trace: joint fit with {' + '.join(names)} did not converge ({f2.status})", verbose)
        return []
    why = _screen_inconsistent(names, m2, f2)
    if why:
        _log(log, f"trace:   screen: {' + '.join(names)} not taken: {'; '.join(why)}", verbose)
        return []
    _log(log, f"trace:   screen: {' + '.join(names)} converged, training cost {f2.cost:.1f}", verbose)
    return [(names, m2, f2)]


def _screen_inconsistent(names: Sequence[str], model: VehicleModel, fit: FitResult) -> list[str]:
    """Why a screened fit of ``names`` is not the physical effect it names (empty: it is). A payload adds
    mass: a screened ``payload`` whose mass came out *below* nominal is a lighter vehicle, which on the
    record is the same static imbalance as a buoyancy excess; the screening does not name it (the ranking's
    buoyancy and payload candidates then compete on held-out data as without screening)."""
    out = []
    if "payload" in names and "m" in fit.free:
        i = model.param_names.index("m")
        dm = float(fit.p[i] - model.p_nominal[i])
        if dm < 0:
            out.append(f"a payload must add mass (the joint fit gives {dm:+.4g} kg: a lighter vehicle or more buoyancy)")
    return out


def _member_matters(name: str, model: VehicleModel, fit: FitResult) -> bool:
    """A candidate's parameters in ``fit`` move from their null value by at least its relevance scale and
    3 standard errors (the tests a single candidate's refit passes, ``judge`` in the loop)."""
    c = candidate(name)
    for n in c.params:
        if n not in fit.free:
            continue
        k = fit.free.index(n)
        null = 0.0 if c.structural else float(model.p_nominal[model.param_names.index(n)])
        d = abs(float(fit.estimate[k]) - null)
        se = max(float(fit.se_gn[k]), float(fit.se_hac[k]), 1e-300)
        if d >= c.relevance_of(n) and d / se > 3.0:
            return True
    return False


#: A screening fit that converges with a whitened training cost per residual at most this (and physical base
#: parameters) ends the screening: the others cannot do better than the noise floor.
SCREEN_ENOUGH = 1.6
#: The best-ranked rival of a screened candidate that reached the held-out noise floor is stopped once it has
#: run :data:`SCREEN_MAX_ITER` iterations with a training cost still this many times the screened fit's (a
#: fit 10x off the noise floor at that point does not come back to it: on a payload record the rival
#: ``rotor_offset`` ran its 40 iterations from both starts at 670x, 60 s of CPU, and was not accepted).
RIVAL_FACTOR = 10.0


def _converge(params: VehicleParams, names: Sequence[str], free_base: Sequence[str], m: VehicleModel, f: FitResult,
              data: Dataset, train, sigma, verbose: bool):
    """The screened fit of ``names`` continued to convergence, with its covariance (the refit the loop judges)."""
    return _refit(params, [(n, candidate(n).params) for n in names], free_base, f.p, m, data, train, sigma, verbose,
                  f"fit[+{' + '.join(names)}, joint]")


#: Pair screening (:func:`_screen_pairs`): the pool holds the best-ranked eligible candidates of round 1 (this many
#: distinct actuators or effects; both forms of the tilt servo count as one) and the screened static set of lowest
#: training cost.
PAIR_POOL = 3


def _pair_pool(eligible: Sequence[CandidateScore], state: dict) -> list[tuple[str, ...]]:
    """The items of :func:`_screen_pairs`'s pool: the best-ranked eligible candidates (:data:`PAIR_POOL` distinct
    slots, the two servo forms sharing one) and the screened set of lowest training cost (if the screening ran)."""
    items: list[tuple[str, ...]] = []
    slots: set[str] = set()
    for s in eligible:
        slot = candidate(s.name).structural or s.name
        if slot in slots or len(slots) < PAIR_POOL:
            slots.add(slot)
            items.append((s.name,))
    tries = state.get("screen_tries", [])
    if tries:
        best = tuple(min(tries, key=lambda t: t[1])[0])
        if best not in items:
            items.append(best)
    return items


def _pair_valid(a: Sequence[str], b: Sequence[str]) -> bool:
    """Two pool items make a pair: no candidate in common, not two forms of one actuator, not rivals or nested forms."""
    if set(a) & set(b):
        return False
    for x in a:
        for y in b:
            cx, cy = candidate(x), candidate(y)
            if (cx.structural and cx.structural == cy.structural) or y in RIVALS.get(x, ()) \
                    or simpler_form(x) == y or simpler_form(y) == x:
                return False
    return True


def _screen_pairs(params: VehicleParams, options: IdentOptions, eligible: Sequence[CandidateScore],
                  scores: Sequence[CandidateScore], state: dict, model0: VehicleModel, fit0: FitResult,
                  model: VehicleModel, fit: FitResult, table: ErrorTable, ho_cost: float, data: Dataset, train, hold,
                  sig: np.ndarray, judge, log: list[str], verbose: bool):
    """Round 1's last resort for two effects at once: pairs of candidates fitted jointly with the base parameters
    from nominal.

    Forward selection needs one of two effects to pass on its own first (tentatively, if only the base parameters'
    plausibility fails). When *each* single refit fails a check that is not plausibility (the other effect still
    missing leaves the held-out gain, a fold, or the refit's convergence short: a current with a rate-limited servo,
    heave damping x30 with either one alone; a servo lag with a payload, where the best-ranked refit does not
    converge), nothing starts the combination. Called only then, and only when the base fit itself is not a physical
    vehicle (:func:`_base_checks` of the base fit: something is missing). The pool (:func:`_pair_pool`): the best-
    ranked eligible candidates, the actuator lags the ranking cannot place (:func:`_blind_lags`: a damping run away
    upward), and the best screened static set (when the base fit's thrust or torque coefficient is
    implausible, the eligible actuator lags are paired with that set as well: their linearized direction scales with
    the thrust, so the ranking at such a fit cannot see them); every valid pair (:func:`_pair_valid`) is fitted
    jointly from nominal for :data:`SCREEN_MAX_ITER` iterations (as the screening, in parallel), the one of lowest
    BIC (training cost + log(n) per free parameter: a nested form with a parameter more must pay for it) whose base
    parameters are physical is fitted to convergence, a member that the joint fit leaves negligible or not
    significant is dropped (each item must keep one; if one whole item alone carries the fit, that item is judged
    by the same rules), and it is accepted only if **all** hold, stricter than for a
    single effect since it was not found by forward selection: held-out gain >= ``min_gain`` with |z| > 3 and on every
    cross-validation fold, plausible base parameters (never tentative), every held-out channel at the noise floor
    (:func:`_at_floor`; a pair that leaves the floor is what an out-of-library force could also get from two terms),
    finite numbers. Returns ``(trial + (cv_d, cv_try, cv_now), names)`` for the loop's acceptance, or None.
    """
    if not options.pair_screen or not _base_checks(fit0, model0, options.free) or deadline_passed(state):
        return None
    items = _pair_pool(eligible, state)
    lags = _blind_lags(scores, items, fit0, model0, options)
    if lags:
        # (the ranking is blind to an actuator lag behind a damping run away upward: see _blind_lags)
        items += [(n,) for n in lags]
        _log(log, f"trace:   pairs: base damping above its range ({', '.join(_damping_up(fit0, model0, options))}): "
                  f"{', '.join(lags)} added to the pool whatever its ranking", verbose)
    parts = [(tuple(a), tuple(b)) for i, a in enumerate(items) for b in items[i + 1:] if _pair_valid(a, b)]
    nom0 = dict(zip(model0.param_names, model0.p_nominal))
    thrust_off = [n for n in acceptance.implausible(options.free, [fit0.p[model0.param_names.index(n)] for n in
                                                                   options.free], nom0) if n.startswith(("Kt_", "Kq_"))]
    if thrust_off and state.get("screen_tries"):
        # an actuator lag's linearized direction is proportional to the thrust it delays or turns: at a base fit whose
        # thrust coefficient ran away (x0.07 with a payload) the ranking cannot see it, so every eligible actuator
        # candidate is also paired with the screened static set that takes the thrust's share back
        best = tuple(min(state["screen_tries"], key=lambda t: t[1])[0])
        for sc in eligible:
            pr = (best, (sc.name,))
            if candidate(sc.name).structural and _pair_valid(*pr) and pr not in parts and pr[::-1] not in parts:
                parts.append(pr)
    for pr in _current_pairs(eligible, items, fit0, model0, options):
        if pr not in parts and pr[::-1] not in parts:
            parts.append(pr)
    pairs = [a + b for a, b in parts]
    if not pairs:
        return None
    _log(log, "identify: [2/3] round 1: no single effect passes; pairs fitted jointly with the base parameters from "
              "nominal: " + ", ".join(" + ".join(p) for p in pairs), verbose)
    for names in pairs:
        _model(augment_params(params, list(names)))
    got = _pair_fits(params, pairs, options, model0, data, train, sig, state, log, verbose)
    tries, near = _sort_screened("pair", pairs, got, params, options, log, verbose)
    box = None
    if not tries:
        _log(log, "trace:   pairs: none leaves the base parameters physical", verbose)
        from tjff_ocp.ident.triple import boxed_pairs, near_pairs, triples_after_near_pair
        if near_pairs(near, options.free):
            # three effects: a pair whose base parameters are only near their range (the third one missing)
            return triples_after_near_pair(params, options, near, parts, pairs, items, eligible, scores, state, model,
                                           fit, table, ho_cost, data, train, hold, sig, judge, log, verbose)
        # every pair ran away with the damping (or did not converge): the pairs of lowest training cost screened
        # again with the base parameters held in their plausible range; the best one is judged free, as a pair
        tries, box = boxed_pairs(params, options, near, data, train, sig, state, log, verbose)
        if not tries:
            return None
    _, names, m, f = min(tries, key=lambda t: t[0])
    boxed = (names, m, f) if box else None
    halves = parts[pairs.index(names)]
    m2, f2 = _converge(params, names, options.free, m, f, data, train, sig, verbose)
    if f2.success:
        keep = tuple(n for n in names if _member_matters(n, m2, f2))
        item_kept = all(any(n in keep for n in half) for half in halves)
        whole = [h for h in halves if all(n in keep for n in h)]
        if not item_kept and len(whole) == 1:
            # one item alone carries the joint fit (rotor_lag + rotor_efficiency on a rotor-lag record whose staged
            # base fit ran away, thrust x0.25: the efficiencies came out negligible). That item, fitted jointly with
            # the base parameters from nominal, is found outside forward selection as a pair is: it is judged by the
            # pair's rules below (every fold, plausible, never tentative, the noise floor), not dropped unjudged
            _log(log, f"trace:   pair {' + '.join(names)}: a member is negligible or not significant in the joint fit "
                      f"(kept {', '.join(keep)}): {' + '.join(whole[0])} judged alone by the pair's rules", verbose)
            keep, item_kept = tuple(whole[0]), True
        if not item_kept:
            _log(log, f"trace:   pair {' + '.join(names)}: a member is negligible or not significant in the joint fit "
                      f"(kept {', '.join(keep) or 'none'}): not a pair", verbose)
            return None
        if keep != names:
            names = keep
            m2, f2 = _converge(params, names, options.free, m2, f2, data, train, sig, verbose)
    if not f2.success:
        _log(log, f"trace:   pair {' + '.join(names)}: the joint fit did not converge ({f2.status})", verbose)
        return None
    s = next((sc for sc in scores if sc.name == names[0]), None) or _unscored(names[0])
    tr = judge(s, m2, f2, names)
    if tr is None:
        return None
    cost, _, _, _, tab, _, _, z = tr
    why = _base_checks(f2, m2, options.free) + _screen_inconsistent(names, m2, f2)
    if not (cost < ho_cost * (1 - options.min_gain) and z > 3.0):
        why.append(f"does not improve the held-out error enough ({cost:.2f} vs {ho_cost:.2f}) or is not significant "
                   f"(|z| {z:.1f})")
    fin = acceptance.non_finite({"estimates": f2.estimate, "intervals": np.r_[f2.ci_low, f2.ci_high],
                                 "held-out errors": np.r_[tab.rmse_free, tab.rmse_k]})
    if fin:
        why.append("non-finite " + ", ".join(fin))
    if not why and not _at_floor(tab, options) and not _pair_current_varies(names, data, m2, f2, hold, sig, options,
                                                                           state, log, verbose):
        why.append("a pair found outside forward selection must bring every held-out channel to the noise floor")
    cv_d = cv_try = cv_now = None
    if not why:
        cv_d, cv_try, cv_now, more = _joint_folds(state, model, data, fit, table, m2, f2, tab, names, "pair", sig,
                                                  options, log, verbose)
        why += more
    if why:
        state["partial"].append(_joint_partial(names, m2, f2, cost, ho_cost, cv_d, "fitted as a pair" if len(names) > 1
                                               else "fitted alone (the pair screening's one item left)", why))
        _log(log, f"trace: pair {' + '.join(names)} not accepted: {'; '.join(why)}", verbose)
        # three effects: the best pair close but not accepted (the third one missing); the gate is cheap
        from tjff_ocp.ident.triple import pair_helps, screen_triples
        folds_failed = cv_try is not None and not np.all(cv_try.costs < cv_now.costs)
        # (a pair found in the plausible box: its triples start from the boxed fit, in the same box)
        m_t, f_t = (boxed[1], boxed[2]) if boxed is not None and boxed[0] == names else (m2, f2)
        return screen_triples(params, options, names, [h for h in ([n for n in h if n in names] for h in halves) if h],
                              m_t, f_t, cost, z > 3.0 and pair_helps(cost, ho_cost, f2.cost, fit.cost, options.min_gain),
                              not fin, folds_failed,
                              items, eligible, scores, state, model, fit, table, ho_cost, data, train, hold, sig, judge,
                              log, verbose, box=box, pair_fit=(m2, f2))
    _log(log, f"trace: pair {' + '.join(names)} passes every check (held-out cost {cost:.2f} vs {ho_cost:.2f}, every "
              "fold, plausible base parameters, noise floor)", verbose)
    return tr + (cv_d, cv_try, cv_now), names


#: The pairs' probe (:func:`_pair_fits`): every pair is first fitted for this many iterations (on the path of its
#: :data:`SCREEN_MAX_ITER`-iteration fit: half of it, where that fit leaves the approximate Jacobian); only those within
#: :data:`RIVAL_FACTOR` of the lowest training cost then run their :data:`SCREEN_MAX_ITER` iterations.
PAIR_PROBE_ITER = 6


def _sort_screened(kind: str, combos: Sequence[tuple[str, ...]], fits: Sequence[FitResult | None],
                   params: VehicleParams, options: IdentOptions, log, verbose: bool) -> tuple[list[tuple], list[tuple]]:
    """The screened joint fits (``kind``: pair, triple) of ``combos``, each logged with its training cost and BIC.

    Returns ``(tries, near)``, lists of ``(bic, names, model, fit)``: ``tries`` converged to finite costs with the
    base parameters physical and the names consistent, ``near`` finite but failing those checks. A fit that was not
    run (``None``: not continued after the pair probe) is in neither."""
    tries: list[tuple] = []
    near: list[tuple] = []
    for names, f in zip(combos, fits):
        if f is None:
            continue
        m = _model(augment_params(params, list(names)))
        bad = _base_checks(f, m, options.free) + _screen_inconsistent(names, m, f)
        ok = np.isfinite(f.cost) and f.status not in ("Free_Run_Diverged", "Linear_Solver_Failed")
        bic = float(f.cost + len(f.free) * np.log(max(f.n_res, 2))) if ok else float("inf")
        _log(log, f"trace:   {kind} {' + '.join(names)}: training cost {f.cost:.1f} ({f.status}), BIC {bic:.1f}"
                  + (f"; {'; '.join(bad)}" if bad else ""), verbose)
        if ok and not bad:
            tries.append((bic, names, m, f))
        elif ok:
            near.append((bic, names, m, f))
    return tries, near


def _joint_folds(state: dict, model: VehicleModel, data: Dataset, fit: FitResult, table, m: VehicleModel,
                 f: FitResult, tab, names: Sequence[str], kind: str, sig, options: IdentOptions, log,
                 verbose: bool) -> "tuple[dict, crossval.CrossValidation, crossval.CrossValidation, list[str]]":
    """The cross-validation of a joint fit found outside forward selection (``kind``: a pair, a triple; model ``m``,
    fit ``f``, held-out table ``tab``) against round 1's current model (``model``, ``fit``, ``table``).

    Returns ``(cv_dict, cv_joint, cv_current, why)``: ``why`` lists what fails (a fold not improved, the time budget
    reached), empty if every fold improves."""
    cv_now = _cross_validate(state, model, data, fit, _heldout_mse(table, options), sig, options,
                             "fit[round 1 current model]", log, verbose)
    cv_try = _cross_validate(state, m, data, f, _heldout_mse(tab, options), sig, options,
                             f"fit[+{' + '.join(names)}, {kind}]", log, verbose)
    why: list[str] = []
    if any(fl.fit.status == "Time_Budget_Reached" for fl in cv_now.folds + cv_try.folds):
        state["budget_hit"] = True
        why.append("time budget reached during its cross-validation")
    elif not np.all(cv_try.costs < cv_now.costs):
        why.append(f"does not improve every one of the {cv_try.costs.size} cross-validation folds (held-out cost "
                   "per fold " + ", ".join(f"{a:.2f} vs {b:.2f}" for a, b in zip(cv_try.costs, cv_now.costs)) + ")")
    return cv_try.as_dict(cv_now), cv_try, cv_now, why


def _joint_partial(names: Sequence[str], m: VehicleModel, f: FitResult, cost: float, ho_cost: float,
                   cv_d: dict | None, fitted_as: str, why: Sequence[str]) -> dict:
    """The report's record of a joint fit (a pair, a triple) that is not accepted: the best partial explanation,
    labelled as such, with the candidates' own parameters and their 95 % intervals (not "parameters": that key
    marks effects accepted on the way, tests/ident/test_combined)."""
    return {"name": " + ".join(names), "round": 1, "label": "best partial explanation (not accepted)",
            "heldout_cost": cost, "heldout_cost_before": ho_cost, "cross_validation": cv_d,
            "estimate": dict(zip(f.free, f.estimate.tolist())),
            "fitted_parameters": [{"name": n, "unit": m.param_units[m.param_names.index(n)],
                                   "estimate": float(f.estimate[k]), "ci95": [float(f.ci_low[k]), float(f.ci_high[k])]}
                                  for k, n in enumerate(f.free) if any(n in candidate(o).params for o in names)],
            "why_not_accepted": f"{fitted_as} jointly with the base parameters: " + "; ".join(why)}


def _pair_fits(params: VehicleParams, pairs: Sequence[tuple[str, ...]], options: IdentOptions, model0: VehicleModel,
               data: Dataset, train, sig: np.ndarray, state: dict, log: list[str], verbose: bool) -> list:
    """The fits of :func:`_screen_pairs` (each pair jointly with the base parameters from nominal, at most
    :data:`SCREEN_MAX_ITER` iterations), ``None`` for a pair not continued after the probe.

    With more pairs than fit workers, every pair first runs :data:`PAIR_PROBE_ITER` iterations of the same fit (its
    path is the full fit's: ``stop_above``, not a smaller iteration limit, which would switch to the exact Jacobian
    earlier). A pair whose training cost then is still :data:`RIVAL_FACTOR` x the lowest pair's is taken not to
    become the pair of lowest BIC in the iterations left, as a rival of a screened set is (blind seed 8 case 11: the
    pair ``servo_rate_limit + current`` at 1.18e5 after six iterations, converged there after ten; the seven others
    at 1.2e7-6.3e7 after six and 7.6e6-1.3e7 after twelve): it is not continued. The others (and
    only they) then run their full fit from nominal, the same fit as without the probe; a probe that ended on its
    own (converged, diverged, failed) already is that fit. A probe that diverged or failed is what the full fit
    would have done, so it drops out as before. (After three iterations the costs still jump by 30x and more
    between iterations, e.g. 4.4e8 -> 1.3e7 at twelve: too early to judge.)"""
    from tjff_ocp.ident import fit as fitmod

    def ok(f: FitResult) -> bool:
        return bool(np.isfinite(f.cost)) and f.status not in ("Free_Run_Diverged", "Linear_Solver_Failed")

    if len(pairs) <= max(1, fitmod.FIT_WORKERS) or deadline_passed(state):
        return parallel_calls(_screen_jobs(params, pairs, options.free, model0, data, train, sig), "fit[pair]", verbose)
    probe = parallel_calls(_screen_jobs(params, pairs, options.free, model0, data, train, sig,
                                        stop_above=(PAIR_PROBE_ITER, 0.0)), "fit[pair probe]", verbose)
    best = min((f.cost for f in probe if ok(f)), default=float("inf"))
    got: list = [None] * len(pairs)
    again = []
    for i, (names, f) in enumerate(zip(pairs, probe)):
        if f.status != "Not_Competitive":
            got[i] = f                      # it ended within the probe: the full fit is this one
        elif f.cost <= RIVAL_FACTOR * best:
            again.append(i)
        else:
            _log(log, f"trace:   pair {' + '.join(names)}: training cost {f.cost:.1f} after {PAIR_PROBE_ITER} "
                      f"iterations, above {RIVAL_FACTOR:g} x the lowest pair's ({best:.1f}): not continued", verbose)
    if again:
        full = parallel_calls(_screen_jobs(params, [pairs[i] for i in again], options.free, model0, data, train, sig),
                              "fit[pair]", verbose)
        for i, f in zip(again, full):
            got[i] = f
    return got


def _current_pairs(eligible: Sequence[CandidateScore], items: Sequence[tuple[str, ...]], fit0: FitResult,
                   model0: VehicleModel, options: IdentOptions) -> list[tuple[tuple[str, ...], tuple[str, ...]]]:
    """The pairs of :func:`_screen_pairs` with ``current`` when the ranking cannot place it: a current acts on the
    vehicle through the damping of the velocity relative to the water, so at a base fit whose linear damping ran
    away *upward* (x30 to absorb what is missing) the current's linearized held-out gain is that of a current seen
    through a damping 30 times too large, and says nothing (-17 % on blind seed 12 case 11, a current with a servo
    lag: ranked sixth, outside the pool of three). Then ``current``, if eligible (identifiable with the sensors,
    significant by the score test), is paired with every item of the pool. Empty otherwise."""
    cur = next((sc for sc in eligible if sc.name == "current"), None)
    if cur is None or any("current" in it for it in items):
        return []
    nom0 = dict(zip(model0.param_names, model0.p_nominal))
    up = [n for n, r in acceptance.implausible(options.free, [fit0.p[model0.param_names.index(n)] for n in options.free],
                                               nom0).items() if n.startswith("dL_") and r > 1.0]
    if not up:
        return []
    return [(("current",), tuple(it)) for it in items if _pair_valid(("current",), it)]


def _damping_up(fit0: FitResult, model0: VehicleModel, options: IdentOptions) -> list[str]:
    """The linear damping coefficients of the base fit ``fit0`` above their plausible range (run away upward to
    absorb what the model lacks)."""
    nom0 = dict(zip(model0.param_names, model0.p_nominal))
    return [n for n, r in acceptance.implausible(options.free, [fit0.p[model0.param_names.index(n)] for n in options.free],
                                                 nom0).items() if n.startswith("dL_") and r > 1.0]


def _blind_lags(scores: Sequence[CandidateScore], items: Sequence[tuple[str, ...]], fit0: FitResult,
                model0: VehicleModel, options: IdentOptions) -> list[str]:
    """The actuator lags added to :func:`_screen_pairs`'s pool when the ranking cannot place them: at a base fit
    whose linear damping ran away *upward* the damping has taken the lag's part (both slow the response to a
    command), so a lag's linearized direction there is that of a lag behind a vehicle damped x10-x30, and its score
    and sign say nothing (blind seed 13 case 11, a current with a servo lag, full state: ``servo_lag`` at LM 0.0,
    p 0.98, "unphysical sign", left out of the pool; the pairs without it all ran away). Then every form of each
    actuator that has none in the pool is added (both servo forms: the ranking cannot tell a plain lag from a
    rate-limited one, and a rate-limited servo fitted as a plain lag runs away as well: ``servo_lag + current``
    x14.8 heave damping where ``servo_rate_limit + current`` converges), if identifiable with the sensors, whatever
    its score. Empty when no damping ran away upward."""
    if not _damping_up(fit0, model0, options):
        return []
    have = {candidate(n).structural for it in items for n in it} - {""}
    return [s.name for s in scores if candidate(s.name).structural and candidate(s.name).structural not in have
            and s.identifiable]


def _pair_current_varies(names: Sequence[str], data: Dataset, model: VehicleModel, fit: FitResult, hold,
                         sig: np.ndarray, options: IdentOptions, state: dict, log: list[str], verbose: bool) -> bool:
    """A pair with ``current`` that leaves the held-out residual above the noise floor: is what it leaves the
    current's own change during the record (:func:`tjff_ocp.ident.varying.slow_current_test`, as the verdict asks
    of an accepted current, :func:`_slow_current_check`)? True only if the current wins the test on every fold and the
    held-out k-step residual with the fitted slow current removed is at the noise floor and white in every
    channel; a residual a slow force explains as well keeps the pair out."""
    if "current" not in names:
        return False
    made = _slow_current_check(data, model, fit, hold, sig, options, state, log, verbose)
    return made is not None and made[2]


def _prefer_simpler(trials: list, options: IdentOptions, log: list[str], verbose: bool) -> list:
    """``trials`` (ordered) with a simpler nested candidate (:data:`candidates.SIMPLER`: a servo lag for a rate-limited
    servo) moved before the complex one when both explain the data about equally: the simpler one's held-out cost
    within ``min_gain`` of the complex one's, or the complex one's training cost not lower by the BIC's log(n) per
    extra parameter. The loop then judges the simpler one first; if it fails a check, the complex one is next."""
    out = list(trials)
    for t in list(out):
        simple = simpler_form(t[1].name)
        u = next((x for x in out if x[1].name == simple), None)
        if u is None or out.index(u) < out.index(t):
            continue
        f_t, f_u = t[3], u[3]
        extra = max(len(f_t.free) - len(f_u.free), 1)
        bic_gain = float(f_u.cost - f_t.cost) - extra * float(np.log(max(f_t.n_res, 2)))
        tie = u[0] <= t[0] * (1 + options.min_gain)
        if tie or bic_gain <= 0:
            out.remove(u)
            out.insert(out.index(t), u)
            _log(log, f"trace:   {simple} before {t[1].name}: the simpler form explains about as well (held-out cost "
                      f"{u[0]:.2f} vs {t[0]:.2f}; training cost {f_u.cost:.1f} vs {f_t.cost:.1f}, BIC gain of the "
                      f"complex form {bic_gain:.1f})", verbose)
        else:
            _log(log, f"trace:   {t[1].name} over the simpler {simple}: held-out cost {t[0]:.2f} vs {u[0]:.2f}, BIC gain "
                      f"{bic_gain:.1f}", verbose)
    return out


def _refresh_entry(entry: dict, model: VehicleModel, fit: FitResult) -> None:
    """An accepted effect's ``parameters`` from ``fit`` (after the model it belongs to was refitted)."""
    for prm in entry.get("parameters", []):
        if prm["name"] in fit.free:
            k = fit.free.index(prm["name"])
            prm.update({"estimate": float(fit.estimate[k]), "se_gauss_newton": float(fit.se_gn[k]),
                        "se_hac": float(fit.se_hac[k]), "ci95": [float(fit.ci_low[k]), float(fit.ci_high[k])]})


def _backward_null(params: VehicleParams, effects: list, idx: Sequence[int], rest: list, model: VehicleModel) -> dict:
    """The start of a backward-elimination refit without the effects ``idx``: their parameters back at their null
    values (the warm start would copy the fitted ones)."""
    names_red = _model(augment_params(params, [e for e, _ in rest])).param_names
    return {n: float(model.p_nominal[model.param_names.index(n)]) for i in idx
            for n in set(effects[i][1]) | set(candidate(effects[i][0]).params) if n in names_red}


def _prefit_backward(params: VehicleParams, effects: list, accepted: list[dict], model: VehicleModel, fit: FitResult,
                     data: Dataset, train, sig: np.ndarray, options: IdentOptions, state: dict, log: list[str],
                     verbose: bool, stop_above: tuple[int, float] | None = None) -> dict[int, tuple]:
    """The refits of :func:`_backward_eliminate` (every round's effects removed in turn, from the final fit ``fit``)
    all at once, in forked processes: ``{round: (model, fits, drift)}`` for :func:`_best_start`, the same fits as the
    one-after-the-other calls of :func:`_refit_two_starts`. Empty when they would run one after the other anyway
    (one worker, fewer than two rounds) or the time budget is spent."""
    from tjff_ocp.ident import fit as fitmod

    rounds = sorted({a["round"] for a in accepted})
    if fitmod.FIT_WORKERS < 2 or len(rounds) < 2 or deadline_passed(state):
        return {}
    jobs, parts = [], []
    for rnd in rounds:
        idx = [i for i, a in enumerate(accepted) if a["round"] == rnd]
        rest = [e for i, e in enumerate(effects) if i not in idx]
        label = f"fit[without {' + '.join(accepted[i]['name'] for i in idx)}]"
        j, drift = _start_jobs(params, rest, options.free, fit.p, model, data, train, sig, verbose, label,
                               start=_backward_null(params, effects, idx, rest, model), stop_above=stop_above)
        parts.append((rnd, _model(augment_params(params, [e for e, _ in rest])), len(jobs), len(j), drift))
        jobs += j
    _log(log, "identify: [2/3] backward elimination: refits without " + ", ".join(
        " + ".join(a["name"] for a in accepted if a["round"] == r) for r in rounds) + " at once", verbose)
    fits = parallel_calls(jobs, "fit[backward]", verbose, workers=len(jobs))
    return {rnd: (m, fits[a:a + n], drift) for rnd, m, a, n, drift in parts}


def _backward_eliminate(params: VehicleParams, effects: list, accepted: list[dict], refused: list[dict],
                        model: VehicleModel, fit: FitResult, table: ErrorTable, X_ho, R_ho, data: Dataset, train, hold,
                        sig: np.ndarray, options: IdentOptions, state: dict, log: list[str], verbose: bool):
    """Backward elimination over the rounds' effects (``effects`` and ``accepted`` are edited in place).

    Forward selection judges each effect on top of the ones before it; an early one may have taken part of what
    a later one explains (a payload taking a buoyancy error's static imbalance before the volume is tried). So each
    round's effects, earliest first, are removed and the model refitted without them (warm from the final fit):
    they stay only if their removal raises the held-out cost by ``min_gain`` (the forward rule, in reverse) **and**
    on every cross-validation fold, or leaves implausible base parameters. Returns the final (model, fit, table,
    X_ho, R_ho)."""
    cost = float(np.sum(_heldout_mse(table, options)))
    # every round's refit at once, in forked processes (_prefit_backward), each from the final fit: exactly the
    # refits the loop below runs one after the other as long as it keeps every effect (a drop changes the model
    # the later refits start from: those are then run again, here, from the new one)
    # with the final model at the noise floor, a refit without an effect whose training cost is still RIVAL_FACTOR
    # times the final fit's after SCREEN_MAX_ITER iterations cannot come near it on held-out data: it stops there
    # (Not_Competitive, so the effect is kept, as when such a refit ends without converging)
    stop = (SCREEN_MAX_ITER, RIVAL_FACTOR * float(fit.cost)) if _at_floor(table, options) else None
    pre = _prefit_backward(params, effects, accepted, model, fit, data, train, sig, options, state, log, verbose, stop)
    fit_pre = fit
    for rnd in sorted({a["round"] for a in accepted}):
        if len({a["round"] for a in accepted}) < 2 or deadline_passed(state):
            break
        idx = [i for i, a in enumerate(accepted) if a["round"] == rnd]
        names = [accepted[i]["name"] for i in idx]
        rest = [e for i, e in enumerate(effects) if i not in idx]
        label = f"fit[without {' + '.join(names)}]"
        _log(log, f"identify: [2/3] backward elimination: refit without {' + '.join(names)}", verbose)
        if fit is fit_pre and rnd in pre:
            m_red, f_red = _best_start(*pre[rnd], label, log, verbose)
        else:
            m_red, f_red = _refit_two_starts(params, rest, options.free, fit.p, model, data, train, sig, verbose, label,
                                             log, start=_backward_null(params, effects, idx, rest, model),
                                             stop_above=(SCREEN_MAX_ITER, RIVAL_FACTOR * float(fit.cost))
                                             if _at_floor(table, options) else None)
        if not f_red.success:
            _log(log, f"trace:   backward: without {' + '.join(names)} the refit ended {f_red.status}"
                      + (f" (training cost {f_red.cost:.1f} after {f_red.iterations} iterations, more than {RIVAL_FACTOR:g} "
                         f"x the final fit's {fit.cost:.1f})" if f_red.status == "Not_Competitive" else "") + ": kept",
                 verbose)
            continue
        tab_red, Xr, Rr = error_table(m_red, data, f_red.p, hold, sig, options.horizon)
        c_red = float(np.sum(_heldout_mse(tab_red, options)))
        why_keep = []
        bad = _base_checks(f_red, m_red, options.free)
        if bad:
            why_keep.append("without it " + "; ".join(bad))
        elif not np.isfinite(c_red) or cost < c_red * (1 - options.min_gain):
            cv_full = _cross_validate(state, model, data, fit, _heldout_mse(table, options), sig, options,
                                      "fit[final model]", log, verbose)
            cv_red = _cross_validate(state, m_red, data, f_red, _heldout_mse(tab_red, options), sig, options, label,
                                     log, verbose)
            if np.all(cv_full.costs < cv_red.costs):
                why_keep.append(f"its removal raises the held-out cost ({cost:.2f} -> {c_red:.2f}) and on every fold ("
                                + ", ".join(f"{a:.2f} -> {b:.2f}" for a, b in zip(cv_full.costs, cv_red.costs)) + ")")
        if why_keep:
            _log(log, f"trace:   backward: {' + '.join(names)} kept: {'; '.join(why_keep)}", verbose)
            continue
        _log(log, f"trace:   backward: {' + '.join(names)} dropped: without it the held-out cost is {c_red:.2f} (with "
                  f"{cost:.2f}), not worse by {options.min_gain:.0%} on every fold", verbose)
        for i in idx:
            refused.append({"name": accepted[i]["name"], "round": rnd, "reason": "dropped by backward elimination: "
                            f"without it the held-out cost is {c_red:.2f} (with it {cost:.2f}); the later effects "
                            "explain what it took", "estimate": {p["name"]: p["estimate"] for p in accepted[i]["parameters"]}})
        keep = [i for i in range(len(accepted)) if i not in idx]
        effects[:] = [effects[i] for i in keep]
        accepted[:] = [accepted[i] for i in keep]
        for a in accepted:
            _refresh_entry(a, m_red, f_red)
            a["heldout_cost_after"] = c_red
        model, fit, table, X_ho, R_ho, cost = m_red, f_red, tab_red, Xr, Rr, c_red
    return model, fit, table, X_ho, R_ho


def identify(data: Dataset, params: VehicleParams, options: IdentOptions = IdentOptions(),
             sigma: np.ndarray | None = None, verbose: bool = False) -> IdentResult:
    """Run the loop on one record (within ``options.time_budget`` seconds if set).

    The verdict is decided by :func:`_finalize_verdict` (``docs/identification.md``, "When an effect
    is accepted (verdict discipline)"); ``fit_failed`` when a fit diverged or any reported number is not finite.
\n    Parameters, raises: as :func:`_identify`.
    """
    t0 = time.time()
    deadline = None if options.time_budget is None else t0 + float(options.time_budget)
    with fit_deadline(deadline), single_blas_thread():
        return _identify(data, params, options, sigma, verbose, t0, deadline)


def deadline_passed(state: dict) -> bool:
    """The time budget of the run was reached (set by the loop, or now past its deadline)."""
    d = state.get("deadline")
    return bool(state.get("budget_hit")) or (d is not None and time.time() > d)


#: What the reported 95 % intervals mean (report.json ``intervals.method``; docs/identification.md).
INTERVAL_METHOD = ("95 % interval: the model-based standard error (max(Gauss-Newton, HAC), right if the model form is "
                   "right) times one inflation factor lambda >= 1 for the whole fit, estimated from the spread of the k "
                   "fold refits (a delete-a-block jackknife that also sees model-form error: lambda^2 the mean over the "
                   "parameters of (se_fold / se_model)^2 / 1.6, the jackknife's measured excess), times Student's t "
                   "with (k-1) x n degrees of freedom for the n parameters pooled; a parameter whose fold spread is not "
                   "that of the others (F test at 1 %), or whose model-based error is zero, gets its own fold interval "
                   "(estimate +- t_(k-1) se_fold) when that is wider; a parameter whose low- and high-frequency "
                   "estimates differ (a model-form error every fold shares, ident/modelform.py) is widened to cover "
                   "both, and with a free servo rate limit every interval by its sensitivity to the knee's shape; "
                   "over repeated records it covers the truth in about 95 % of them "
                   "(benchmarks/bench_coverage.py)")


def _cv_of(state: dict, fit: FitResult) -> "crossval.CrossValidation | None":
    """The cross-validation of ``fit`` computed earlier in this run (None if none)."""
    for f, cv in state.get("cv", []):
        if f is fit:
            return cv
    return None


def _cross_validate(state: dict, model: VehicleModel, data: Dataset, fit: FitResult, mse: np.ndarray, sig: np.ndarray,
                    options: IdentOptions, label: str, log: list[str], verbose: bool) -> "crossval.CrossValidation":
    """:func:`tjff_ocp.ident.crossval.cross_validate` of ``fit`` over the run's folds, computed once per fit."""
    cv = _cv_of(state, fit)
    if cv is None:
        cv = crossval.cross_validate(model, data, fit, state["folds"], sig, mse, options.acceptance, options.horizon,
                                     label=label, verbose=verbose)
        state.setdefault("cv", []).append((fit, cv))
        _log(log, f"crossval: {label}: held-out cost per fold " + ", ".join(f"{c:.2f}" for c in cv.costs)
             + " (refits " + ", ".join(f"{f.fit.status} {f.fit.iterations} it" for f in cv.folds if not f.fold.main)
             + f"; {sum(f.fit.wall_time for f in cv.folds if not f.fold.main):.1f} s)", verbose)
    return cv


def _base_checks(fit: FitResult, model: VehicleModel, base_free: Sequence[str],
                 params: VehicleParams | None = None) -> list[str]:
    """Why a fit's base parameters are not a physical vehicle (empty: they are): outside the plausible
    range of nominal (:data:`tjff_ocp.ident.acceptance.PLAUSIBLE_FACTOR`), a non-passive damping
    matrix, thrust near zero.

    ``params`` is the nominal vehicle the ranges are relative to (default: ``model``'s own nominal values).
    A discovered term's model is built at the fitted values of the fit it extends (ident/discovery.py), so
    its own nominal values are not the user's: the verdict passes the nominal vehicle."""
    vals = {n: float(fit.p[model.param_names.index(n)]) for n in model.param_names}
    ref = model if params is None else _model(params)
    nom = {n: float(v) for n, v in zip(ref.param_names, ref.p_nominal)}
    nom = {n: nom.get(n, float(v)) for n, v in zip(model.param_names, model.p_nominal)}
    out = []
    bad = acceptance.implausible(list(base_free), [vals[n] for n in base_free], nom)
    # a parameter the record does not determine (it shrank, but its 95 % interval reaches into the plausible
    # range: heave damping 0.031 +- 0.21 with nominal 0.39 when the autopilot holds the depth) is not implausible
    bad = {n: r for n, r in bad.items() if not acceptance.undetermined(n, r, _ci_high(fit, n), nom.get(n, 0.0))}
    if bad:
        out.append("base parameters outside their plausible range of nominal ("
                   + ", ".join(f"{n} x {r:.3g} (allowed x{acceptance.plausible_factor(n):g})" for n, r in bad.items())
                   + ")")
    lam = acceptance.passivity_violation(vals)
    if lam < 0:
        out.append(f"damping matrix indefinite at low rates (smallest eigenvalue of its symmetric part {lam:.3g}): "
                   "the model would inject energy")
    deg = acceptance.degenerate(vals, nom)
    if deg:
        out.append("degenerate thrusters (" + ", ".join(f"{n} x {r:.3g} of nominal" for n, r in deg.items()) + ")")
    return out + acceptance.efficiency_violation(vals)


def _ci_high(fit: FitResult, name: str) -> float:
    """Upper end of a free parameter's 95 % interval in ``fit`` (nan if it is not free or not known)."""
    free, hi = list(getattr(fit, "free", ()) or ()), getattr(fit, "ci_high", None)
    if name not in free or hi is None or len(hi) != len(free):
        return float("nan")
    return float(hi[free.index(name)])


def _runaway(fit: FitResult, model: VehicleModel, base_free: Sequence[str]) -> bool:
    """The base fit absorbs a static fault by running away: its thrusters are degenerate, its damping is
    non-passive, or a base parameter grew beyond its plausible range (converged or not). A fit that merely
    did not converge with plausible parameters (a short record), or a damping coefficient that merely shrank
    toward its lower bound (a short record that cannot see it), is not a runaway, and does not start the
    screening of :data:`SCREEN_JOINT`."""
    vals = {n: float(fit.p[model.param_names.index(n)]) for n in model.param_names}
    nom = {n: float(v) for n, v in zip(model.param_names, model.p_nominal)}
    bad = acceptance.implausible(list(base_free), [vals[n] for n in base_free], nom)
    return (any(r > 1.0 for r in bad.values()) or acceptance.passivity_violation(vals) < 0
            or bool(acceptance.degenerate(vals, nom)) or bool(acceptance.efficiency_violation(vals)))


def _identify(data: Dataset, params: VehicleParams, options: IdentOptions, sigma: np.ndarray | None,
              verbose: bool, t0: float, deadline: float | None) -> IdentResult:
    """Run the loop on one record.

    Parameters
    ----------
    data : the record (validated)
    params : the nominal vehicle
    options : see :class:`IdentOptions`
    sigma : noise standard deviation per channel (default: estimated from the data, robust third
        differences)
    verbose : progress on stderr

    Raises
    ------
    DataError
        too little excitation for a requested parameter, bad options.
    SolveError
        the base fit did not converge.
    """
    log: list[str] = []
    train, hold = split_segments(data.n, options.holdout)
    sig = noise_floor(data.outputs) if sigma is None else np.asarray(sigma, float)
    sig = np.maximum(sig, 1e-6)
    model0 = _model(params)
    unknown = [n for n in options.free if n not in model0.param_names]
    if unknown:
        raise DataError("--fit", f"unknown parameter(s) {', '.join(unknown)}; known: {', '.join(model0.param_names)}",
                        key=unknown[0])
    _check_excitation(model0, data, options.free, model0.p_nominal, train[0])
    _log(log, f"identify: {data.n} samples at {1 / data.dt:.0f} Hz, sensor set {data.sensor_set}, train "
              f"{train}, held out {hold}; noise floor {np.round(sig, 4).tolist()}", verbose)
    # 1. equation error to start (full state), then output error
    p_ee = fit_equation_error(model0, data, options.free, model0.p_nominal, train)
    nom0 = dict(zip(model0.param_names, model0.p_nominal))
    far = acceptance.implausible(options.free, [p_ee[model0.param_names.index(n)] for n in options.free], nom0)
    # a thrust or torque coefficient already implausible in the equation-error regression (x0.2 on a damaged-
    # propeller record) is a static fault absorbed by the thrusters: only then is the base fit staged
    thrust_far = any(n.startswith(("Kt_", "Kq_")) for n in far)
    if far:
        # an equation-error start outside the plausible ranges (thrust x0.2, damping 0 on a damaged-propeller
        # record) is the regression absorbing what the model lacks: output error starts from nominal instead
        _log(log, "identify: equation-error start implausible (" + ", ".join(f"{n} x {r:.3g}" for n, r in far.items())
             + "); the output-error fit starts from the nominal values", verbose)
        p_ee = model0.p_nominal.copy()
    _log(log, f"identify: [1/3] base fit ({time.time() - t0:.0f} s)", verbose)
    # the base fit is staged (to stop it early) only on the damaged-propeller signature: a restarted Gauss-Newton
    # fit does not continue the same path (on a short surface-loss record the staged fit ended with dL_yaw x12.5
    # where the plain one converged), and a buoyancy record's base fit passes through implausible damping on its way
    staged = options.screen and options.stop_implausible_base and thrust_far
    fit0 = fit_output_error(model0, data, options.free, p_ee, train, sig, verbose=verbose, label="fit[base]",
                            max_iter=BASE_STAGE_ITER if staged else FIT_MAX_ITER)
    if staged and fit0.status == "Maximum_Iterations_Exceeded":
        stage_bad = _base_checks(fit0, model0, options.free)
        if stage_bad:
            # the base parameters are running away to absorb what the model lacks: the rest of the base fit
            # would only take them further (38 iterations, 390 s on a damaged-propeller record); the first
            # round screens the static candidates jointly with the base parameters instead (_screen_joint)
            _log(log, f"identify: base fit stopped after {BASE_STAGE_ITER} iterations: {'; '.join(stage_bad)}",
                 verbose)
        else:
            fit0 = fit_output_error(model0, data, options.free, fit0.p, train, sig, X_init=fit0.X, verbose=verbose,
                                    label="fit[base]", max_iter=FIT_MAX_ITER - BASE_STAGE_ITER)
    if not fit0.success:
        _log(log, f"identify: WARNING base output-error fit did not converge ({fit0.status}); a strongly "
                  f"mis-specified model is itself a symptom, the loop goes on and the report says so", verbose)
    if options.acceptance not in ("free_run", "kstep"):
        raise DataError("--acceptance", f"expected free_run or kstep, got {options.acceptance!r}", key="acceptance")
    if options.acceptance == "kstep" and not fit0.success:
        raise SolveError(f"the base fit did not converge ({fit0.status}, whitened cost {fit0.cost / max(fit0.n_res, 1):.3g} "
                         f"per residual): the model does not follow this record (ground contact, a wrong vehicle file "
                         f"or rotor-speed calibration?); no estimates are reported")
    with np.errstate(all="ignore"):
        before, X_ho, R_ho = error_table(model0, data, fit0.p, hold, sig, options.horizon)
    _log(log, f"identify: base model held-out whitened MSE (free run) {np.round(before.whitened_mse_free, 2).tolist()}",
         verbose)
    if options.acceptance == "free_run" and _free_run_diverged(before):
        worst = int(np.argmin(np.nan_to_num(before.fit_free, nan=-np.inf)))
        raise SolveError(f"the free run of the base fit diverges (held-out {before.channels[worst]}: fit "
                         f"{before.fit_free[worst]:.3g} %): closed-loop data of an unstable vehicle; use k-step "
                         f"acceptance (--acceptance kstep)")
    state = {"budget_hit": False, "unscored": [], "partial": [], "deadline": deadline,
             "folds": crossval.make_folds(data.n, train, hold, options.folds), "cv": []}
    base_bad = acceptance.non_finite({"held-out errors": _reported_errors(before, options),
                                      "base estimates": fit0.estimate})
    if fit0.status in ("Free_Run_Diverged", "Linear_Solver_Failed") or base_bad:
        why = (f"the base fit ended {fit0.status}" + (f"; non-finite {', '.join(base_bad)}" if base_bad else ""))
        if options.acceptance == "free_run" and not np.all(np.isfinite(before.rmse_free)):
            why += " (a free run that leaves the data: for closed-loop data of an unstable vehicle use --acceptance kstep)"
        _log(log, f"identify: {why}: no candidate can be judged against it", verbose)
        return _finalize_verdict(data, params, options, log, t0, fit0, fit0, model0, before, before, X_ho, R_ho, hold,
                                 sig, train, [], [], [], [], [], None, state, failure=why, verbose=verbose)
    effects: list[tuple[str, tuple[str, ...]]] = []
    refused: list[dict] = []
    failed: dict | None = None
    accepted: list[dict] = []
    ranking: list[list[dict]] = []
    collinear: list[dict] = []
    model, fit, table = model0, fit0, before
    remaining = [candidate(n) for n in options.candidates]
    open_tentative: list[tuple[tuple[str, ...], bool]] = []      # (names, screened above the floor) not yet confirmed
    snapshot = None
    chosen_soft: list[str] = []
    ho_cost = float(np.sum(_heldout_mse(before, options)))
    for rnd in range(options.max_effects):
        # (max_effects counts effects: a triple accepted in round 1 leaves no round 2 to rank and refit)
        if not remaining or len(effects) >= options.max_effects:
            break
        if deadline is not None and time.time() > deadline:
            state["budget_hit"] = True
            break
        screen_now = rnd == 0 and options.screen and _runaway(fit0, model0, options.free)
        first_screens = None
        if screen_now and not deadline_passed(state):
            # the first screens do not depend on the ranking: started now, they run beside it
            left = [r.name for r in remaining]
            first_screens = _start_screens(params, [c for c in SCREEN_JOINT if all(n in left for n in c)],
                                           options.free, model0, data, train, sig, verbose)
        _log(log, f"identify: [2/3] round {rnd + 1}: ranking {len(remaining)} candidates ({time.time() - t0:.0f} s)", verbose)
        skipped: list[dict] = []
        scores = score_candidates(model, data, fit, fit.free, remaining, hold, X_ho, R_ho, verbose=verbose,
                                  skipped=skipped)
        for sk in skipped:
            sk = dict(sk, round=rnd + 1)
            state["unscored"].append(sk)
            _log(log, f"trace: {sk['name']} {sk['reason']}", verbose)
        ranking.append([s.as_dict() for s in scores])
        for s in scores:
            if not s.identifiable and s.name not in [r["name"] for r in refused]:
                refused.append({"name": s.name, "round": rnd + 1, "reason": "structurally unidentifiable on the "
                                f"measured channels ({', '.join(data.output_names)}): its output sensitivity lies in "
                                "the span of the initial-state and free-parameter sensitivities",
                                "relative_sensitivity": dict(zip(candidate(s.name).params, s.rel_sensitivity))})
                _log(log, f"trace: {s.name} refused: structurally unidentifiable with sensor set {data.sensor_set}",
                     verbose)
            elif s.unidentifiable:
                _log(log, f"trace: {s.name}: {', '.join(s.unidentifiable)} unidentifiable with sensor set "
                          f"{data.sensor_set}; only {', '.join(s.params)} considered", verbose)
        # eligible: identifiable, physical sign, significant by the robust score test; the linearized
        # held-out gain only orders them (it is a first-order prediction along the current model's
        # free run, unreliable when that run is far off), the nonlinear refit's held-out error judges
        eligible = [s for s in scores if s.identifiable and s.physical and s.p_value < options.alpha]
        # Candidates with no useful linearized held-out gain are ordered by their effect size: the
        # linearized fraction of the training residual they explain (``train_gain``; the capped
        # ``effect_size`` in the report is the same order). Significance is already settled by the
        # score test; which candidate to refit is a question of how much of the residual it takes.
        # The score statistic per parameter (the former rule) halved the statistic of every
        # two-parameter candidate whatever its second parameter contributed: on full-state data
        # the two-parameter inflow term explained 0.86 of the excess residual against <= 0.40 for
        # the others and was ranked last of 7 (docs/notes/identification-history.md, "The loop in detail").
        eligible.sort(key=lambda s: (True, s.heldout_gain) if s.heldout_gain > options.min_gain / 2
                      else (False, s.train_gain), reverse=True)

        def judge(s: CandidateScore, m_try: VehicleModel, f_try: FitResult, names: tuple[str, ...] = ()):
            """The trial of a converged refit with candidate ``s`` (and the other candidates ``names`` of a
            screened set) (None: physically negligible)."""
            owner = {n: candidate(o) for o in names for n in candidate(o).params}
            c = candidate(s.name)
            # the candidate's parameters as refitted (a shape candidate's magnitude, or its table's nodes)
            extra = set(joint_frees([e for e, _ in effects] + [s.name, *names]))      # base parameters, not its own
            judged = [n for n in f_try.free if n not in fit.free and n != c.shape_param and n not in extra] \
                or list(s.params)
            # (a candidate that declares which of its parameters decide, the servo's rate limit: those only)
            judged = [n for n in judged if n in c.judged] or judged
            k_idx = [f_try.free.index(n) for n in judged]
            est = f_try.estimate[k_idx]
            se = np.fmax(f_try.se_gn[k_idx], f_try.se_hac[k_idx])
            null = np.array([0.0 if c.structural else float(model.p_nominal[model.param_names.index(n)])
                             if n in model.param_names else 0.0 for n in judged])
            z = float(np.max(np.abs(est - null) / np.maximum(se, 1e-300)))
            scale = np.array([owner.get(n, c).relevance_of(n) for n in judged])
            rel = float(np.max(np.abs(est - null) / scale)) if np.all(scale > 0) else np.inf
            if rel < options.min_relevance:
                # it names nothing physical, whatever it does to the held-out error: it absorbs what another term
                # leaves (its held-out error table, a smoother and k-step predictions, is not computed for it)
                _log(log, f"trace:   refit +{s.name}: max |z| {z:.1f}, size {rel:.2g} x its relevance scale", verbose)
                if s.name not in [r["name"] for r in refused]:
                    moved = ", ".join(f"{n} {e - n0:.3g} vs {sc:g}" for n, e, n0, sc in zip(judged, est, null, scale))
                    refused.append({"name": s.name, "round": rnd + 1,
                                    "reason": f"physically negligible: the refit moves every parameter by less than "
                                              f"{options.min_relevance:g} x its relevance scale ({moved}): it would "
                                              "absorb residual without naming an effect (its held-out error is not "
                                              "computed)",
                                    "estimate": dict(zip(judged, est.tolist()))})
                _log(log, f"trace:   {s.name} is physically negligible ({rel:.2g} x its relevance scale): not accepted",
                     verbose)
                return None
            tab, Xh, Rh = error_table(m_try, data, f_try.p, hold, sig, options.horizon)
            cost = float(np.sum(_heldout_mse(tab, options)))
            _log(log, f"trace:   refit +{s.name}: held-out cost {cost:.2f} (current {ho_cost:.2f}), max |z| {z:.1f}, "
                      f"size {rel:.2g} x its relevance scale", verbose)
            return (cost, s, m_try, f_try, tab, Xh, Rh, z)

        trials = []
        screened = []
        screened_sets: dict[int, tuple[str, ...]] = {}     # the candidates of a screened trial (a payload: two)
        floor_tentative: set[int] = set()                  # screened trials above the noise floor (tentative only)
        if screen_now:
            left = [r.name for r in remaining]
            screened = _screen_joint(params, [c for c in SCREEN_JOINT if all(n in left for n in c)],
                                     options.free, model0, data, train, sig, verbose, log, state, first=first_screens)
            for names, m_try, f_try in screened:
                s = next((sc for sc in scores if sc.name == names[0]), None) or _unscored(names[0])
                tr = judge(s, m_try, f_try, names)
                if tr is not None and not _at_floor(tr[4], options) and options.tentative \
                        and rnd + 1 < options.max_effects:
                    # found outside the ranking, a screened set that does not explain the whole residual is taken
                    # only tentatively: a partial fit of a static term is also what an out-of-library force (a
                    # tether) gets from it, so it stays only if a later round brings the model to the noise floor
                    _log(log, f"trace: screened {' + '.join(names)} leaves the held-out residual above the noise floor: "
                              "a tentative trial (kept only if a later round reaches the floor)", verbose)
                    floor_tentative.add(id(tr))
                elif tr is not None and not _at_floor(tr[4], options):
                    # found outside the ranking, a screened set must explain the whole residual: a partial fit of
                    # a static term is what an out-of-library force (a tether) also gets from it
                    _log(log, f"trace: screened {' + '.join(names)} not taken: it leaves the held-out residual above "
                              "the noise floor", verbose)
                    state["partial"].append({"name": " + ".join(names), "round": 1,
                                             "label": "best partial explanation (not accepted)",
                                             "heldout_cost": tr[0], "heldout_cost_before": ho_cost,
                                             "estimate": dict(zip(f_try.free, f_try.estimate.tolist())),
                                             "why_not_accepted": "screened jointly with the base parameters, but the "
                                                                 "held-out residual stays above the noise floor"})
                    tr = None
                if tr is not None:
                    trials.append(tr)
                    screened_sets[id(tr)] = names
        if not eligible and not trials:
            _log(log, "trace: no candidate is significant, physical and helpful on held-out data", verbose)
            break
        done = {n for names, _, _ in screened for n in names}
        to_refit = [e for e in eligible if e.name not in done][:options.top_k]
        rival_stop = None
        if any(id(t) not in floor_tentative for t in trials):
            # a screened candidate already brings every held-out channel to the noise floor; the ranking's best
            # candidate is still refitted, so that a collinear rival (a buoyancy error against a payload: both
            # change the static balance) competes on held-out data instead of losing by default
            _log(log, "trace: a screened candidate reaches the held-out noise floor; only the best-ranked rival is "
                      "refitted", verbose)
            to_refit = to_refit[:1]
            # that rival matters only if it comes near the screened fit: once it has run SCREEN_MAX_ITER iterations
            # and its training cost is still RIVAL_FACTOR times the screened one's, it stops (Not_Competitive)
            rival_stop = (SCREEN_MAX_ITER, RIVAL_FACTOR * min(t[3].cost for t in trials if id(t) not in floor_tentative))
            # and the rival physics of a screened static term (a buoyancy error for a payload): the held-out data,
            # not the order of the screening, decide which of the two is named (candidates.RIVALS)
            rivals = {r for names, _, _ in screened for n in names for r in RIVALS.get(n, ())} - done
            # (whatever the sign of its linearization at the runaway base fit: the refit judges it)
            to_refit += [sc for sc in scores if sc.name in rivals and sc.identifiable
                         and sc.name not in [t.name for t in to_refit]]
        # the second start for the best-ranked candidate, and for a screened term's rival
        second = [rank_i == 0 or (bool(trials) and s.name in RIVALS) for rank_i, s in enumerate(to_refit)]
        pre: dict[str, tuple] = {}
        if len(to_refit) > 1 and not any(s.shape for s in to_refit) and not deadline_passed(state):
            # the round's refits are independent fits: all of them at once, in forked processes; the loop below
            # takes them in rank order as if they had run one after the other (a fit it would not have run,
            # after the best-ranked one failed, is discarded)
            _log(log, f"identify: [2/3] round {rnd + 1}: refits with {', '.join(s.name for s in to_refit)} at once "
                      f"({time.time() - t0:.0f} s)", verbose)
            pre = _prefit_round(params, effects, to_refit, options.free, fit, model, data, train, sig, verbose,
                                rival_stop, second)
        for rank_i, s in enumerate(to_refit):
            if deadline is not None and time.time() > deadline:
                state["budget_hit"] = True
                break
            _log(log, f"identify: [2/3] round {rnd + 1}: refit with {s.name} ({time.time() - t0:.0f} s)", verbose)
            # the second start only for the best-ranked candidate: over the slow suite it changed the
            # outcome of no other refit (docs/notes/identification-history.md, "Open"), and it costs one more fit
            kw = {}
            if s.shape:
                cs = candidate(s.name)
                lin = [abs(d) / cs.relevance_of(n) for n, d in zip(s.params, s.delta) if cs.relevance_of(n) > 0]
                kw = {"min_relevance": options.min_relevance, "linear_size": max(lin, default=np.inf)}
            refit = _refit_profiled if s.shape else _refit_two_starts
            if rival_stop is not None and not s.shape:
                kw["stop_above"] = rival_stop
            # (a lag is ranked by one small-lag direction; its refit frees all the candidate's parameters)
            own = candidate(s.name).params if candidate(s.name).structural else s.params
            if s.name in pre:
                m_try, f_try = _best_start(*pre[s.name], f"fit[+{s.name}]", log, verbose)
            else:
                m_try, f_try = refit(params, effects + [(s.name, own + tuple(s.shape))], options.free, fit.p, model,
                                     data, train, sig, verbose, f"fit[+{s.name}]", log, second_start=second[rank_i],
                                     start=_shape_start(s, model, fit.p), **kw)
            if not f_try.success:
                _log(log, f"trace: refit with {s.name} did not converge ({f_try.status})", verbose)
                if rank_i == 0:
                    # the best-ranked explanation cannot be fitted: do not fall back to a worse-ranked one
                    failed = {"name": s.name, "round": rnd + 1, "status": f_try.status,
                              "estimate": dict(zip(f_try.free, f_try.estimate.tolist()))}
                    break
                continue
            tr = judge(s, m_try, f_try)
            if tr is not None:
                trials.append(tr)
        chosen, pair_tried = None, False
        if (failed is not None and not screened) or not trials:
            # nothing of the round can be accepted: two effects at once, or the loop ends (_screen_pairs)
            pick, pair_tried = (_screen_pairs(params, options, eligible, scores, state, model0, fit0, model, fit, table,
                                              ho_cost, data, train, hold, sig, judge, log, verbose)
                                if rnd == 0 else None), True
            if pick is None:
                break
            chosen, chosen_key, chosen_soft = pick[0], id(pick[0]), []
            screened_sets[chosen_key] = pick[1]
        # a tentative trial may be accepted only if another round can follow, to confirm it
        may_tentate = options.tentative and rnd + 1 < options.max_effects and len(remaining) > 1
        soft_of = {id(t): _base_checks(t[3], t[2], options.free) + (
            ["a screened set that leaves the held-out residual above the noise floor"] if id(t) in floor_tentative
            else []) for t in trials}
        # the trials that pass on their own first (lowest held-out cost first), then those that could only be
        # tentative; a simpler nested candidate that explains about as well goes before the complex one
        trials.sort(key=lambda t: (bool(soft_of[id(t)]), t[0]))
        trials = _prefer_simpler(trials, options, log, verbose)
        for tr in trials:
            cost, s, m_try, f_try, tab, Xh, Rh, z = tr
            why = []
            if not (cost < ho_cost * (1 - options.min_gain) and z > 3.0):
                why.append(f"does not improve the held-out error enough ({cost:.2f} vs {ho_cost:.2f}) or is not "
                           f"significant (|z| {z:.1f})")
            soft = soft_of[id(tr)]
            if not may_tentate:
                why += soft
            fin = acceptance.non_finite({"estimates": f_try.estimate, "intervals": np.r_[f_try.ci_low, f_try.ci_high],
                                         "held-out errors": np.r_[tab.rmse_free, tab.rmse_k]})
            if fin:
                why.append("non-finite " + ", ".join(fin))
            cv_d = None
            if not why:
                # cross-validation (the costly check, last): the current model and the candidate's, each refitted
                # on every fold's training part and scored on its held-out block
                cv_now = _cross_validate(state, model, data, fit, _heldout_mse(table, options), sig, options,
                                         f"fit[round {rnd + 1} current model]", log, verbose)
                cv_try = _cross_validate(state, m_try, data, f_try, _heldout_mse(tab, options), sig, options,
                                         f"fit[+{s.name}]", log, verbose)
                cv_d = cv_try.as_dict(cv_now)
                fc, folds_now = cv_try.costs, cv_now.costs
                if any(f.fit.status == "Time_Budget_Reached" for f in cv_now.folds + cv_try.folds):
                    state["budget_hit"] = True
                    why.append("time budget reached during its cross-validation")
                elif not np.all(fc < folds_now):
                    why.append(f"does not improve every one of the {fc.size} cross-validation folds (held-out cost "
                               "per fold " + ", ".join(f"{a:.2f} vs {b:.2f}" for a, b in zip(fc, folds_now)) + ")")
            if not why:
                chosen, chosen_key = tr + (cv_d, cv_try, cv_now), id(tr)
                chosen_soft = list(soft) if may_tentate else []
                break
            state["partial"].append({"name": s.name, "round": rnd + 1, "label": "best partial explanation (not accepted)",
                                     "heldout_cost": cost, "heldout_cost_before": ho_cost,
                                     "cross_validation": cv_d,
                                     "estimate": dict(zip(f_try.free, f_try.estimate.tolist())),
                                     "why_not_accepted": "; ".join(why + (soft if may_tentate else []))})
            _log(log, f"trace: {s.name} not accepted: {'; '.join(why)}", verbose)
        if chosen is None and rnd == 0 and not pair_tried:
            pick = _screen_pairs(params, options, eligible, scores, state, model0, fit0, model, fit, table, ho_cost,
                                 data, train, hold, sig, judge, log, verbose)
            if pick is not None:
                chosen, chosen_key, chosen_soft = pick[0], id(pick[0]), []
                screened_sets[chosen_key] = pick[1]
        if chosen is None:
            break
        if failed is not None:
            _log(log, f"trace: the refit with {failed['name']} did not converge, but {chosen[1].name}, fitted jointly "
                      "with the base parameters from nominal, passed every check", verbose)
            failed = None
        cost, s, m_try, f_try, tab, Xh, Rh, z, cv_d, cv_try, cv_now = chosen
        fc_after, folds_now = cv_try.costs, cv_now.costs
        # collinearity: other eligible candidates nearly parallel to the accepted one
        pair = None
        # a rival physics refitted beside it (a payload for a buoyancy error): named over it only if the rival's
        # held-out cost is higher by min_gain on the split and on every cross-validation fold (the acceptance rule)
        rival_won: dict = {}
        for o_tr in [t for t in trials if t[1].name in RIVALS.get(s.name, ())]:
            if o_tr[0] <= cost * (1 + options.min_gain) or deadline_passed(state):
                continue
            cv_o = _cross_validate(state, o_tr[2], data, o_tr[3], _heldout_mse(o_tr[4], options), sig, options,
                                   f"fit[+{o_tr[1].name}]", log, verbose)
            if np.all(cv_o.costs > fc_after * (1 + options.min_gain)):
                rival_won = {"rival": o_tr[1].name, "heldout_cost": [cost, o_tr[0]],
                             "fold_costs": [fc_after.tolist(), cv_o.costs.tolist()],
                             "note": f"{s.name} named over its rival {o_tr[1].name}: held-out cost {cost:.2f} vs "
                                     f"{o_tr[0]:.2f}, and lower by {options.min_gain:.0%} on every fold ("
                                     + ", ".join(f"{a:.2f} vs {b:.2f}" for a, b in zip(fc_after, cv_o.costs)) + ")"}
                _log(log, f"trace:   {rival_won['note']}", verbose)
        for o in eligible:
            if o.name == s.name or s.S_perp.size == 0 or o.S_perp.size == 0:
                continue
            if rival_won and o.name == rival_won["rival"]:
                continue
            cc = canonical_correlation(s.S_perp, o.S_perp)
            other = next((t for t in trials if t[1].name == o.name), None)
            # "explain about equally well": held-out whitened MSE within 10% or within a quarter of the
            # noise variance per channel
            close = other is not None and other[0] - cost < max(0.1 * cost, options.equal_margin * len(tab.channels))
            # both refits bring every held-out channel to the noise floor: the data cannot tell them apart
            both_adequate = other is not None and bool(np.all(_heldout_mse(tab, options) <= options.unexplained_mse)) \
                and bool(np.all(_heldout_mse(other[4], options) <= options.unexplained_mse))
            _log(log, f"trace:   {s.name} vs {o.name}: canonical correlation {cc:.3f}"
                      + (f", held-out cost {other[0]:.2f} vs {cost:.2f}" if other else ""), verbose)
            # (the linearized gains compare only when positive, and not for a screened trial: they come from the
            # linearization at the implausible base fit)
            # (nor for two forms of one actuator, the servo lag with and without its rate limit: ranked by the same
            # small-lag direction, their linearized gains are equal by construction; their refits decide)
            same_dir = bool(candidate(s.name).structural) and candidate(s.name).structural == candidate(o.name).structural
            lin_close = (s.heldout_gain > 0 and o.heldout_gain > 0.7 * s.heldout_gain and chosen_key not in screened_sets
                         and not same_dir)
            # (a candidate and the simpler one nested in it are not a collinear pair: _prefer_simpler chose)
            nested = simpler_form(s.name) == o.name or simpler_form(o.name) == s.name
            if cc > options.collinear_threshold and (close or both_adequate or lin_close) and not nested:
                combo = ""
                if s.S_perp.shape[1] == 1 and o.S_perp.shape[1] == 1:
                    a = float(np.linalg.lstsq(s.S_perp, o.S_perp, rcond=None)[0][0, 0])
                    combo = f"{s.params[0]} + ({a:.4g}) * {o.params[0]}"
                pair = {"candidates": [s.name, o.name], "canonical_correlation": cc,
                        "heldout_cost": [cost, other[0] if other else None], "identified_combination": combo,
                        "note": f"{s.name} and {o.name} are collinear on this data (canonical correlation "
                                f"{cc:.3f}): the data determine their combination"
                                f"{' ' + combo if combo else ''}, not each; the model keeps {s.name} "
                                f"(lower held-out error) but the attribution is ambiguous"
                                + (f"; {s.name} or {o.name}: not distinguishable on this record" if o.name in
                                   RIVALS.get(s.name, ()) else "")}
                collinear.append(pair)
                _log(log, "trace: collinear pair " + " ~ ".join(pair["candidates"]) + f" (corr {cc:.3f})", verbose)
                break
        rival_tr = next((t for t in trials if t[1].name in RIVALS.get(s.name, ())), None)
        if pair is None and rival_tr is not None and not rival_won:
            # a rival physics refitted beside it and not beaten on every fold: the data do not decide the name
            o = rival_tr[1]
            cc = canonical_correlation(s.S_perp, o.S_perp) if s.S_perp.size and o.S_perp.size else float("nan")
            pair = {"candidates": [s.name, o.name], "canonical_correlation": cc,
                    "heldout_cost": [cost, rival_tr[0]], "identified_combination": "",
                    "note": f"{s.name} or {o.name}: not distinguishable on this record (held-out cost {cost:.2f} vs "
                            f"{rival_tr[0]:.2f}, not lower by {options.min_gain:.0%} on every cross-validation fold); "
                            f"the model keeps {s.name} (lower held-out error) but the attribution is ambiguous"}
            collinear.append(pair)
            _log(log, f"trace: rival pair {s.name} ~ {o.name}: not distinguishable on this record", verbose)
        names = screened_sets.get(chosen_key, (s.name,))
        extra = set(joint_frees([e for e, _ in effects] + list(names)))
        new_params = [n for n in f_try.free if n not in fit.free and n not in extra]
        for name in names:
            c = candidate(name)
            # a screened set's members each get their own parameters (the first also any table nodes)
            mine = [n for n in new_params if n in c.params or (name == names[0] and
                                                               not any(n in candidate(o).params for o in names))]
            effects.append((name, tuple(mine)))
            entry = {"name": name, "title": c.title, "equation": c.equation, "round": rnd + 1,
                     "unidentifiable_params": list(s.unidentifiable) if name == s.name else [],
                     "heldout_cost_before": ho_cost, "heldout_cost_after": cost,
                     "fold_costs_before": folds_now.tolist(), "fold_costs_after": fc_after.tolist(),
                     "fold_gain_spread": [float(np.min(1 - fc_after / folds_now)), float(np.max(1 - fc_after / folds_now))],
                     "cross_validation": cv_d,
                     "ambiguous_with": pair["candidates"][1] if pair else None,
                     "attribution": "ambiguous" if pair else "unique",
                     "identified_combination": pair["identified_combination"] if pair else "", "parameters": []}
            if len(names) > 1:
                entry["fitted_jointly_with"] = [o for o in names if o != name]
            if rival_won and name == s.name:
                entry["named_over_rival"] = rival_won
            if chosen_key in screened_sets:
                entry["screened"] = ("fitted jointly with the base parameters from nominal: the base fit alone was "
                                     "not a physical vehicle")
            for n in mine:
                k = f_try.free.index(n)
                entry["parameters"].append({"name": n, "unit": m_try.param_units[m_try.param_names.index(n)],
                                            "estimate": float(f_try.estimate[k]), "se_gauss_newton": float(f_try.se_gn[k]),
                                            "se_hac": float(f_try.se_hac[k]),
                                            "ci95": [float(f_try.ci_low[k]), float(f_try.ci_high[k])]})
            if chosen_soft:
                entry["tentative"] = "; ".join(chosen_soft)
            accepted.append(entry)
            _log(log, f"trace: accepted {name} ({c.title})" + (f" tentatively: {'; '.join(chosen_soft)}; the next "
                                                              "round refits the rest on top of it" if chosen_soft else ""),
                 verbose)
        if chosen_soft and not open_tentative:
            # the state to roll back to if the tentative effects are never confirmed
            snapshot = (model, fit, table, X_ho, R_ho, ho_cost, len(effects) - len(names), len(collinear) - bool(pair))
        model, fit, table, X_ho, R_ho, ho_cost = m_try, f_try, tab, Xh, Rh, cost
        if chosen_soft:
            open_tentative.append((names, chosen_key in floor_tentative))
        elif open_tentative:
            # confirmed by a later model: plausible base parameters (and the noise floor for a screened set)
            if not _base_checks(fit, model, options.free) and (
                    not any(fl for _, fl in open_tentative) or _at_floor(table, options)):
                _log(log, "trace: tentative " + ", ".join(" + ".join(n) for n, _ in open_tentative)
                     + f" confirmed: with {' + '.join(names)} the base parameters are plausible", verbose)
                for a in accepted:
                    if a.pop("tentative", None):
                        a["confirmed_in_round"] = rnd + 1
                open_tentative, snapshot = [], None
            else:
                open_tentative.append((names, False))
        drop = set(names)
        if pair:
            drop.add(pair["candidates"][1])
        if rival_won:
            drop.add(rival_won["rival"])         # decided head to head: not tried again on top
        remaining = [r for r in remaining if r.name not in drop and not (r.structural and r.structural in
                     [candidate(e).structural for e, _ in effects])]
    if open_tentative and snapshot is not None:
        # tentative effects never confirmed: back to the model before them (discovery then sees the residual
        # unmasked: a static term must not keep part of an out-of-library force)
        model, fit, table, X_ho, R_ho, ho_cost, n_eff, n_col = snapshot
        for a in accepted[n_eff:]:
            state["partial"].append(dict(a, label="best partial explanation (not accepted)",
                                         why_not_accepted="accepted tentatively (" + a.get("tentative", "on top of a "
                                         "tentative effect") + "), never confirmed by a later round: rolled back"))
        _log(log, "trace: tentative " + ", ".join(a["name"] for a in accepted[n_eff:]) + " not confirmed by a later "
                  "round: rolled back", verbose)
        del effects[n_eff:], accepted[n_eff:], collinear[n_col:]
    if options.backward and len({a["round"] for a in accepted}) > 1 and not deadline_passed(state):
        model, fit, table, X_ho, R_ho = _backward_eliminate(params, effects, accepted, refused, model, fit, table, X_ho,
                                                            R_ho, data, train, hold, sig, options, state, log, verbose)
    # final: accepted effects are already refitted with all free parameters (the last refit)
    return _finalize_verdict(data, params, options, log, t0, fit0, fit, model, before, table, X_ho, R_ho, hold, sig,
                             train, effects, accepted, ranking, collinear, refused, failed, state, verbose=verbose)


def _finalize_verdict(data: Dataset, params: VehicleParams, options: IdentOptions, log: list[str], t0: float,
                      fit0: FitResult, fit: FitResult, model: VehicleModel, before: ErrorTable, after: ErrorTable,
                      X_ho, R_ho, hold, sig: np.ndarray, train, effects, accepted: list[dict], ranking, collinear,
                      refused, failed: dict | None, state: dict, failure: str = "", verbose: bool = False) -> IdentResult:
    """The verdict, by the rules of ``docs/identification.md`` ("When an effect is accepted (verdict discipline)").

    * ``fit_failed``: the base fit diverged, or any reported error, estimate or interval is not
      finite (``failure`` says which); nothing is concluded.
    * ``no_effect_needed`` / ``effect_found``: only if the final fit converged, every held-out channel
      is at the noise floor (whitened MSE <= ``unexplained_mse``) and its residual is white
      (:func:`tjff_ocp.ident.acceptance.whiteness`), and every accepted effect passed its checks.
    * otherwise ``unexplained_residual``; the effects accepted on the way are then reported as the
      "best partial explanation (not accepted)". This is where discovery beyond the library hooks in.
    """
    reasons: list[str] = []
    checks: dict = {}
    accepted_in = list(accepted)
    if not failure:
        bad = acceptance.non_finite({"held-out errors before": _reported_errors(before, options),
                                     "held-out errors after": _reported_errors(after, options),
                                     "estimates": fit.estimate, "95% intervals": np.r_[fit.ci_low, fit.ci_high]
                                     if fit.free else np.zeros(0)})
        if fit.status in ("Free_Run_Diverged", "Linear_Solver_Failed"):
            failure = f"the final fit ended {fit.status}"
        elif bad:
            failure = "non-finite " + ", ".join(bad)
    unexplained: dict = {}
    partial = list(state.get("partial", []))
    if failure:
        verdict = FAILED
        reasons.append(failure)
        if effects:
            partial += [dict(a, label="best partial explanation (not accepted)") for a in accepted]
            accepted = []
    else:
        mse = after.whitened_mse_free
        kf = after.rmse_k / after.noise
        # at the noise floor: the free run's whitened MSE, or the k-step error (which a drift of the
        # unmeasured states does not accumulate into), within its threshold
        free_ok = options.acceptance == "free_run"      # under k-step acceptance the free run does not count
        excess = [c for c, m, k in zip(after.channels, mse, kf)
                  if not ((free_ok and np.isfinite(m) and m <= options.unexplained_mse)
                          or (np.isfinite(k) and k <= options.kstep_floor))]
        # whiteness of the k-step prediction residual (the prediction-error method's test): the free run of a
        # neutrally stable DOF (yaw) integrates a tiny moment error into a drift that no white test passes
        white = acceptance.whiteness(after.r_k or R_ho, data.dt, after.channels, options.folds)
        white["residual"] = "k-step" if after.r_k else "free run"
        checks = {"noise_floor": {"threshold_whitened_mse": options.unexplained_mse,
                                  "whitened_mse": dict(zip(after.channels, map(float, mse))),
                                  "threshold_k_step_factor": options.kstep_floor,
                                  "k_step_factor": dict(zip(after.channels, map(float, kf))), "above": excess},
                  "whiteness": white}
        not_white = white["failed"] if options.white_test else []
        base_bad = _base_checks(fit, model, options.free, params)
        if (not_white or excess) and not base_bad and fit.success:
            excess, not_white = _varying_current(data, model, fit, hold, sig, options, effects, accepted, checks,
                                                 excess, not_white, state, log, verbose)
        if excess or not_white:
            unexplained = signature(data, R_ho, hold, X_ho, model.state_names, options.unexplained_mse)
        if failed is not None and (effects or _failed_negligible(failed, model, options)) and not excess \
                and not not_white and not base_bad and fit.success:
            # a later round's best-ranked refit that did not converge, on top of accepted effects whose model is
            # already at the noise floor with a white residual: there is no residual left for it to be the name of,
            # and no worse-ranked candidate was taken in its place (the loop stopped); the accepted effects stand
            # (as before 4486166; on the constant-current record servo_lag's free run diverges in round 2)
            unexplained["failed_refit"] = failed
            unexplained["note"] = (f"a further candidate, {failed['name']}, ranked best in round {failed['round']}, "
                                   f"could not be fitted (output error {failed['status']}); the model with the "
                                   "accepted effects is at the noise floor and white without it" if effects else
                                   f"the best-ranked candidate, {failed['name']}, could not be fitted (output error "
                                   f"{failed['status']}) and was heading for a physically negligible effect (every "
                                   "parameter within its relevance scale of null); the model is at the noise floor "
                                   "and white without it")
        elif failed is not None:
            unexplained = unexplained or signature(data, R_ho, hold, X_ho, model.state_names, options.unexplained_mse)
            unexplained["failed_refit"] = failed
            reasons.append(f"the best-ranked candidate {failed['name']} could not be fitted (output error "
                           f"{failed['status']}); its name is not given to the residual")
        if excess:
            reasons.append("held-out residual above the noise floor in " + ", ".join(excess))
        if not_white:
            # a label, not a test: how much of what fails is slow (slower than the whiteness test's lags)
            slow = acceptance.slow_share(after.r_k or R_ho, data.dt, after.channels, options.folds)
            white["slow_share"] = {c: slow[c] for c in not_white}
            slow_txt = [f"{c} {100 * slow[c]:.0f} %" for c in not_white if slow[c] >= SLOW_LABEL]
            reasons.append(f"held-out residual not white in {', '.join(not_white)} (RMS autocorrelation over lags "
                           f"1-{white['max_lag']} above {white['band']:.2f})"
                           + (f"; its variance slower than {acceptance.WHITE_MAX_LAG_S:g} s: {', '.join(slow_txt)} (a "
                              f"white residual keeps {100 * data.dt / acceptance.WHITE_MAX_LAG_S:.0f} %): a slow "
                              "disturbance the model does not carry, such as a current or force that changes during "
                              "the record" if slow_txt else ""))
        if base_bad:
            reasons += base_bad
        if not fit.success:
            reasons.append(f"the final fit did not converge ({fit.status})")
        if state.get("budget_hit") or fit.status == "Time_Budget_Reached" or \
                (failed is not None and failed["status"] == "Time_Budget_Reached"):
            state["budget_hit"] = True
            reasons.append("time budget reached before the loop finished")
        if not reasons:
            verdict = "effect_found" if effects else "no_effect_needed"
        else:
            verdict = "unexplained_residual"
            if effects:
                partial += [dict(a, label="best partial explanation (not accepted)") for a in accepted]
                accepted = []
            unexplained["note"] = "; ".join(reasons)
    if verdict == "no_effect_needed" and options.discover and "z" in data.output_names \
            and not state.get("depth_probe_done") and not deadline_passed(state):
        res = _depth_probe(data, params, options, log, t0, fit0, fit, model, before, after, hold, sig, train, effects,
                           accepted_in, ranking, collinear, refused, state, checks, verbose)
        if res is not None:
            return res
    if verdict == "unexplained_residual" and options.discover and not state.get("discovery_done") \
            and not deadline_passed(state):
        # discovery beyond the library (ident/discovery.py): a stable generic term, accepted by held-out error;
        # the model with it (and the library effects accepted before) is judged by the same rules as any other
        state["discovery_done"] = True
        ho_cost = float(np.sum(_heldout_mse(after, options)))
        m_nom = _model(params)
        nom_h = float(m_nom.p_nominal[m_nom.param_names.index("dL_heave")])
        heave_x = float(fit.p[model.param_names.index("dL_heave")]) / nom_h if "dL_heave" in options.free else 1.0
        probe = heave_x > acceptance.plausible_factor("dL_heave") and "z" in data.output_names \
            and _z_unexplained(checks) and not state.get("depth_probe_done")
        # the depth probe below runs if discovery accepts nothing: its two refits (no smoother, so the same numbers
        # in any process at any time) start now in another process, beside discovery (blind seed 23 case 3003, three
        # effects: the probe's 3.5 s of fits beside discovery's 10 s in this process)
        pending = _start_depth_probe_fits(model, fit, data, train, sig, options, nom_h, verbose) if probe else None
        found = discovery_step(model, fit, data, train, hold, sig, ho_cost, options.horizon, options.min_gain,
                               log, verbose, heldout=lambda tab: _heldout_mse(tab, options))
        if found["accepted"]:
            res = _finalize_verdict(data, params, options, log, t0, fit0, found["fit"], found["model"], before,
                                    found["table"], found["X_ho"], found["R_ho"], hold, sig, train,
                                    list(effects) + [(found["entry"]["name"], ())], accepted_in + [found["entry"]],
                                    ranking, collinear, refused, None, state, verbose=verbose)
            res.unexplained["discovery"] = found["report"]
            if failed is not None:
                res.unexplained.setdefault("failed_refit", failed)
            _discard(pending)
            return res
        unexplained["discovery"] = found["report"]
        if probe and not deadline_passed(state):
            # the heave damping ran away upward, the depth left unexplained: the unstable spring of a hull that loses
            # buoyancy with depth, which a larger damping slows (blind out-of-library seeds 5, 6: x4.2-x7.9)
            _log(log, f"identify: heave damping x {heave_x:.3g} of nominal with the depth unexplained: probing for a "
                      "vertical force that grows with depth, dL_heave held at nominal", verbose)
            res = _depth_probe(data, params, options, log, t0, fit0, fit, model, before, after, hold, sig, train,
                               effects, accepted_in, ranking, collinear, refused, state, checks, verbose,
                               hold_nominal={"dL_heave": nom_h}, force=True,
                               fits=None if pending is None else pending.result()[0])
            if res is not None:
                res.unexplained.setdefault("discovery", found["report"])
                return res
        else:
            _discard(pending)
    intervals = _calibrate_intervals(state, model, data, fit, after, sig, options, accepted_in, verdict, log, verbose)
    final = not (state.get("budget_hit") and verdict not in ("effect_found", "no_effect_needed"))
    not_obs = not_observable(ranking, data.sensor_set)
    if not_obs and verdict in ("no_effect_needed", "effect_found"):
        # the verdict rests on the measured channels: what they cannot see is neither found nor excluded
        reasons.append(f"{'no effect is needed' if verdict == 'no_effect_needed' else 'the accepted effects suffice'} "
                       f"to explain the measured channels ({', '.join(data.output_names)}); not observable with "
                       "them, so neither found nor excluded: "
                       + ", ".join(f"{o['name']} ({', '.join(o['params'])})" for o in not_obs))
    reason = "; ".join(reasons)
    pa = model.params
    if intervals.get("words_updated") and pa.generic_terms:
        pa = pa.replace(generic_terms=tuple(_reworded(t, intervals["words_updated"]) for t in pa.generic_terms))
    p_after = params_from_vector(pa, fit.p, model.param_names)
    _log(log, f"identify: [3/3] verdict {verdict}{'' if final else ' (not final: time budget reached)'}; "
              f"effects {[a['name'] for a in accepted] or 'none'}"
              + (f"; best partial explanation (not accepted): {[a['name'] for a in partial]}" if partial else "")
              + (f"; why: {reason}" if reason else "") + f" ({time.time() - t0:.1f} s)", verbose)
    res = IdentResult(verdict, accepted, ranking, collinear, before, after, fit0, fit, p_after, model, unexplained,
                      sig, train, hold, log, time.time() - t0, refused)
    res.final, res.reason, res.partial, res.unscored, res.checks = final, reason, partial, state.get("unscored", []), checks
    res.not_observable = not_obs
    res.intervals = intervals
    return res


def _reworded(t, pairs):
    """A generic term with the intervals in its words replaced (``pairs``: (old, new) text of
    :func:`_calibrate_intervals`)."""
    from dataclasses import replace

    d = t.description
    for a, b in pairs:
        d = d.replace(a, b)
    return replace(t, description=d) if d != t.description else t


def _z_unexplained(checks: dict) -> bool:
    """The verdict's checks left the depth channel above the noise floor or not white."""
    return "z" in checks.get("noise_floor", {}).get("above", []) or "z" in checks.get("whiteness", {}).get("failed", [])


def _failed_negligible(failed: dict, model: VehicleModel, options: IdentOptions) -> bool:
    """The best-ranked refit that did not converge was heading for a physically negligible effect: every one of
    its candidate's parameters at its last iterate within ``min_relevance`` x its relevance scale of the null value
    (a servo lag of 3.7 ms against 10 ms, whose free run diverged on a no-effect record: blind negative control seed
    103 case 1000). On a model at the noise floor and white it is then no sign of a missing effect."""
    c = candidate(failed["name"])
    est = failed.get("estimate", {})
    if not all(n in est for n in c.params):
        return False
    for n in c.params:
        null = 0.0 if c.structural else float(model.p_nominal[model.param_names.index(n)]) \
            if n in model.param_names else 0.0
        scale = c.relevance_of(n)
        if not (scale > 0 and np.isfinite(est[n]) and abs(est[n] - null) < options.min_relevance * scale):
            return False
    return True


def _start_depth_probe_fits(model: VehicleModel, fit: FitResult, data: Dataset, train, sig: np.ndarray,
                            options: IdentOptions, nom_h: float, verbose: bool) -> "ParallelCalls | None":
    """The forced depth probe's refits (:func:`tjff_ocp.ident.discovery.depth_probe_fits`, dL_heave held at
    nominal) started in a forked process; None where they would run serially anyway (one fit worker, inside a
    worker, no fork): then :func:`_depth_probe` fits them itself, when needed."""
    from tjff_ocp.ident.discovery import DEPTH_PROBE_STOP_FACTOR, depth_probe_fits

    pc = ParallelCalls([(depth_probe_fits, (model, fit, data, train, sig, {"dL_heave": nom_h},
                                            DEPTH_PROBE_STOP_FACTOR * options.unexplained_mse, verbose), {})],
                       label="fit[depth probe, beside discovery]", verbose=verbose, background=True)
    return pc if pc.futs is not None else None


def _discard(pending: "ParallelCalls | None") -> None:
    """Wait for started fits whose result is not needed (their process ends; nothing is used)."""
    if pending is not None:
        pending.result()


def _depth_probe(data: Dataset, params: VehicleParams, options: IdentOptions, log: list[str], t0: float,
                 fit0: FitResult, fit: FitResult, model: VehicleModel, before: ErrorTable, after: ErrorTable, hold,
                 sig: np.ndarray, train, effects, accepted_in: list[dict], ranking, collinear, refused, state: dict,
                 checks: dict, verbose: bool, hold_nominal: dict[str, float] | None = None,
                 force: bool = False, fits: dict | None = None) -> IdentResult | None:
    """A ``no_effect_needed`` verdict whose depth free run is off its floor (whitened MSE above
    :data:`tjff_ocp.ident.discovery.DEPTH_PROBE_FACTOR` x ``unexplained_mse``, every channel passing by its k-step
    error): is there a vertical force growing with depth (a hull losing buoyancy with depth,
    :func:`tjff_ocp.ident.discovery.depth_probe`)? Its term is accepted only if it also lowers the held-out cost of
    the longer predictions by ``min_gain`` on every cross-validation fold, with one sign of its coefficient on all;
    the model with it is then judged by the verdict's rules (the result returned). None:
    the verdict stands (the probe's numbers in ``checks['depth_probe']``)."""
    from tjff_ocp.ident.discovery import (DEPTH_PROBE_FACTOR, DEPTH_PROBE_HORIZON, DEPTH_PROBE_STOP_FACTOR, depth_probe,
                                          relabel_depth_term)

    state["depth_probe_done"] = True
    mse_z = float(after.whitened_mse_free[after.channels.index("z")])
    if not force:
        if not mse_z > DEPTH_PROBE_FACTOR * options.unexplained_mse:
            return None
        _log(log, f"identify: depth free run off its floor (whitened MSE {mse_z:.3g}) with every 0.5 s prediction at "
                  "the floor: probing for a vertical force that grows with depth", verbose)
    ho_cost = float(np.sum(_heldout_mse(after, options)))
    found = depth_probe(model, fit, data, train, hold, sig, ho_cost, options.horizon, options.min_gain,
                        lambda tab: _heldout_mse(tab, options), log, verbose, hold_nominal=hold_nominal,
                        stop_cost=DEPTH_PROBE_STOP_FACTOR * options.unexplained_mse, fits=fits)
    checks["depth_probe"] = found["report"]
    if not found["accepted"]:
        return None
    # every fold, by the probe's own measure (the longer predictions: an unstable spring's free run is ill-posed)
    cvs = [crossval.cross_validate(m, data, f, state["folds"], sig, mse, "kstep", DEPTH_PROBE_HORIZON, label=lab,
                                   verbose=verbose)
           for m, f, mse, lab in ((model, fit, found["mse_long_before"], "fit[model without the depth term]"),
                                  (found["model"], found["fit"], found["mse_long"], "fit[+depth spring]"))]
    cv_now, cv_try = cvs
    found["entry"]["cross_validation"] = cv_try.as_dict(cv_now)
    k = cv_try.free.index(found["name"])
    signs = np.sign(cv_try.estimates[:, k])
    gain = 1.0 - cv_try.costs / cv_now.costs
    _log(log, f"crossval: depth probe ({DEPTH_PROBE_HORIZON:g} s predictions): held-out cost per fold "
              + ", ".join(f"{a:.3g} vs {b:.3g}" for a, b in zip(cv_try.costs, cv_now.costs))
              + "; coefficient per fold " + ", ".join(f"{v:.3g}" for v in cv_try.estimates[:, k]), verbose)
    if any(f.fit.status == "Time_Budget_Reached" for f in cv_now.folds + cv_try.folds) \
            or not np.all(gain >= options.min_gain) or not np.all(signs == signs[0]):
        found["report"]["decision"] = (f"not accepted: does not lower the held-out cost of the {DEPTH_PROBE_HORIZON:g} "
                                       f"s predictions by {100 * options.min_gain:.0f} % on every one of the "
                                       f"{cv_try.costs.size} cross-validation folds with one sign of the coefficient ("
                                       + ", ".join(f"{a:.3g} vs {b:.3g}" for a, b in zip(cv_try.costs, cv_now.costs))
                                       + "; coefficient " + ", ".join(f"{v:.3g}" for v in cv_try.estimates[:, k]) + ")")
        _log(log, "discovery: depth probe " + found["report"]["decision"], verbose)
        return None
    ci = crossval.calibrated_intervals(found["fit"], cv_try)
    found = relabel_depth_term(found, (float(ci["low"][k]), float(ci["high"][k])))
    # an unstable spring's model-based (multiple-shooting) standard error is not meaningful (2e-7 N/m against a fold
    # spread of 0.05): the reported interval is the folds' (crossval.combine_intervals: its own folds)
    found["report"].update(ci95=[float(ci["low"][k]), float(ci["high"][k])], se_fold=float(ci["se_fold"][k]),
                           interval_source=str(ci["source"][k]), model_se_consistent=not bool(ci["own"][k]))
    for prm in found["entry"]["parameters"]:
        if prm["name"] == found["name"]:
            prm.update(ci95=[float(ci["low"][k]), float(ci["high"][k])], se_fold=float(ci["se_fold"][k]),
                       interval_source=str(ci["source"][k]))
    found["report"]["decision"] = "accepted: every fold; " + found["report"]["words"]
    res = _finalize_verdict(data, params, options, log, t0, fit0, found["fit"], found["model"], before, found["table"],
                            found["X_ho"], found["R_ho"], hold, sig, train, list(effects) + [(found["entry"]["name"], ())],
                            accepted_in + [found["entry"]], ranking, collinear, refused, None, state, verbose=verbose)
    res.checks["depth_probe"] = found["report"]
    return res


def _varying_current(data: Dataset, model: VehicleModel, fit: FitResult, hold, sig: np.ndarray, options: IdentOptions,
                     effects, accepted: list[dict], checks: dict, excess: list[str], not_white: list[str],
                     state: dict, log: list[str], verbose: bool) -> tuple[list[str], list[str]]:
    """A model with an accepted constant ``current`` whose held-out residual is above the noise floor or not
    white: is the slow residual the current's own change during the record, rather than a force's
    (:func:`_slow_current_check`)? If so, the channels pass (the accepted current's entry says it varies; its
    estimate is the record's mean). Returns the channels still (above the floor, not white)."""
    if not any(n == "current" for n, _ in effects):
        return excess, not_white
    made = _slow_current_check(data, model, fit, hold, sig, options, state, log, verbose)
    if made is None:
        return excess, not_white
    test, rep, passes = made
    if passes:
        excess, not_white = [], []
        for a in accepted:
            if a.get("name") == "current":
                a["varying_during_record"] = {"amplitude_m_s": test.amplitude, "knots_s": rep["knots_s"],
                                              "dvc_n_m_s": rep["dvc_n_m_s"], "dvc_e_m_s": rep["dvc_e_m_s"],
                                              "note": "the estimate is the record's mean current; it changes by "
                                                      f"up to {test.amplitude:.3g} m/s during the record"}
    checks["varying_current"] = rep
    return excess, not_white


def _slow_current_check(data: Dataset, model: VehicleModel, fit: FitResult, hold, sig: np.ndarray,
                        options: IdentOptions, state: dict, log: list[str], verbose: bool) -> tuple | None:
    """The varying-current test (:func:`tjff_ocp.ident.varying.slow_current_test`) of a model with a free
    constant current: ``(test, report, passes)``, ``passes`` when the slow current wins the test and the held-out
    k-step residual with it removed is at the noise floor (k-step RMSE <= ``kstep_floor``) and white in every
    channel; ``None`` when the test cannot be made (no free horizontal current, no horizontal channel, the
    deadline passed, or it failed). One test per fit (``state["varying_tests"]``): a pair's test is the
    verdict's if nothing follows."""
    if "vc_n" not in fit.free or "vc_e" not in fit.free or not {"x", "y", "u", "v"} & set(data.output_names) \
            or deadline_passed(state):
        return None
    from tjff_ocp.ident.varying import slow_current_test
    t1 = time.time()
    cache = state.setdefault("varying_tests", [])       # (fit, test)
    test = next((t for f, t in cache if f is fit), None)
    try:
        if test is None:
            test = slow_current_test(model, data, fit.p, [(0, data.n)], hold, sig, options.horizon,
                                     free=[n for n in fit.free if n not in ("vc_n", "vc_e", "vc_d")])
            cache.append((fit, test))
    except (ValueError, np.linalg.LinAlgError, RuntimeError) as err:     # the test could not be made: no change
        _log(log, f"trace: varying-current test not made ({err})", verbose)
        return None
    rep = test.as_dict()
    passes = False
    if test.varying and test.r_k_corrected:
        w2 = acceptance.whiteness(test.r_k_corrected, data.dt, data.output_names, options.folds)
        kf2 = np.sqrt(np.mean(np.hstack(test.r_k_corrected) ** 2, axis=1))
        rep["whiteness_corrected"] = w2
        rep["k_step_factor_corrected"] = dict(zip(data.output_names, map(float, kf2)))
        passes = bool(w2["white"] and np.all(kf2 <= options.kstep_floor))
    _log(log, f"trace: {test.reason}; " + ("the held-out residual with it removed is white: the current varies "
                                           f"during the record (up to {test.amplitude:.3g} m/s)" if passes else
                                           "the verdict's noise-floor and whiteness tests stand")
         + f" ({time.time() - t1:.1f} s)", verbose)
    return test, rep, passes


#: A channel that fails the whiteness test with at least this share of its residual variance slower than the test's
#: lags (:func:`tjff_ocp.ident.acceptance.slow_share`) is labelled slowly coloured in the verdict's reason.
SLOW_LABEL = 0.5


def not_observable(ranking: list[list[dict]], sensor_set: str) -> list[dict]:
    """Library effects (or their parameters) the measured channels cannot see, from the first round's
    identifiability analysis: ``[{"name", "params", "sensor_set", "why"}]`` (a horizontal current on IMU +
    depth data: a shift of the unmeasured initial velocity absorbs it exactly)."""
    out = []
    for r in (ranking[0] if ranking else []):
        if not r.get("identifiable", True) or r.get("unidentifiable_params"):
            prm = list(r.get("unidentifiable_params") or candidate(r["name"]).params)
            out.append({"name": r["name"], "params": prm, "sensor_set": sensor_set,
                        "why": "structurally unidentifiable: its output sensitivity lies in the span of the "
                               "initial-state and free-parameter sensitivities on every 2 s window"})
    return out


def _model_form_entry(fit: FitResult, ci: dict) -> dict:
    """report.json ``intervals.model_form``: the frequency-split test of the final fit (ident/modelform.py), the
    parameters it flags, their widening factors, and the words the interval label carries when it flags any."""
    t = ci["model_form"]
    flagged = [n for n, f in zip(fit.free, ci["flagged"]) if f]
    per = {n: {"z": float(t["z"][k]), "low_band_estimate": float(fit.estimate[k] + t["delta_low"][k]),
               "high_band_estimate": float(fit.estimate[k] + t["delta_high"][k]), "split_hz": float(t["split_hz"][k]),
               "servo_knee_shift": float(t.get("knee_shift", np.zeros(len(fit.free)))[k]),
               "flagged": bool(ci["flagged"][k]), "widening_factor": float(ci["widening"][k])}
           for k, n in enumerate(fit.free)}
    band = [n for n, f in zip(fit.free, ci["flagged_band"]) if f]
    knee = [n for n, f in zip(fit.free, ci["flagged_knee"]) if f]
    words = []
    if band:
        words.append("the estimates of " + ", ".join(band) + " differ between the low- and the high-frequency half of "
                     f"the record's information by more than the noise explains (|z| > {ci['model_form_threshold']:.2f}): "
                     "their intervals are widened to cover both halves' estimates")
    if knee:
        words.append("the estimates of " + ", ".join(knee) + " depend on the servo rate limit's knee, a shape the model "
                     "fixes: their intervals are widened by the shift a softer knee or a hard clip would give")
    # a detected error (the frequency split) or only the knee's assumed shape (widened for, first order)
    label = (("MODEL-FORM ERROR FLAGGED" if band else "MODEL-FORM ASSUMPTION (the servo knee)")
             + " (ident/modelform.py): " + "; ".join(words) + " (widening x "
             + ", ".join(f"{n} {per[n]['widening_factor']:.2f}" for n in flagged) + "). ALL intervals are of the "
             "model's form: they do NOT cover the error of a truth whose form differs (the values are effective "
             "ones)" + ("" if band else ", beyond the knee's shape to first order")) if flagged else ""
    if not t["ok"]:
        label = ("the model-form test (ident/modelform.py) could not run" + (f" ({t['error']})" if t.get("error") else "")
                 + ": the intervals are not checked for a model-form error that every fold shares")
    return {"test": "frequency split of the fit's information (ident/modelform.py)", "ok": bool(t["ok"]),
            "threshold": float(ci["model_form_threshold"]), "flagged": flagged, "flagged_frequency_split": band,
            "flagged_servo_knee": knee, "parameters": per, "label": label}


def _calibrate_intervals(state: dict, model: VehicleModel, data: Dataset, fit: FitResult, after: ErrorTable,
                         sig: np.ndarray, options: IdentOptions, entries: Sequence[dict], verdict: str,
                         log: list[str], verbose: bool) -> dict:
    """The reported 95 % intervals of the final fit, calibrated by cross-validation (:data:`INTERVAL_METHOD`).

    The final fit's cross-validation is the one its acceptance computed (the last accepted effect's), or is
    computed here (the base model of ``no_effect_needed``, a discovered term). ``fit.ci_low`` / ``ci_high``
    and the accepted effects' ``parameters`` entries (estimate, ``ci95``, ``se_fold``, ``interval_source``)
    are updated in place. Not done for ``fit_failed``, with ``options.fold_intervals`` off, or once the time
    budget is spent (the intervals are then the model-based ones, and ``intervals.method`` says so)."""
    if verdict == FAILED or not fit.free:
        return {}
    model_only = {"method": "model-based only (Gauss-Newton / HAC), not calibrated by cross-validation: "
                            + ("switched off" if not options.fold_intervals else "time budget reached"),
                  "calibrated": False}
    if not options.fold_intervals or deadline_passed(state):
        return model_only
    cv = _cross_validate(state, model, data, fit, _heldout_mse(after, options), sig, options, "fit[final model]",
                         log, verbose)
    if any(f.fit.status == "Time_Budget_Reached" for f in cv.folds):
        state["budget_hit"] = True
        return model_only
    ci = crossval.calibrated_intervals(fit, cv, model=model, data=data)
    if ci["dof"] == 0:
        return {"method": "model-based only (Gauss-Newton / HAC): fewer than two usable cross-validation folds "
                          f"({len(cv.folds)} of {options.folds})", "calibrated": False,
                "cross_validation": cv.as_dict()}
    fit.ci_low, fit.ci_high = ci["low"], ci["high"]
    words_updated = []
    for a in entries:
        for prm in a.get("parameters", []):
            if prm.get("name") not in fit.free:
                continue
            k = fit.free.index(prm["name"])
            old = prm.get("ci95")
            prm.update({"estimate": float(fit.estimate[k]), "se_fold": float(ci["se_fold"][k]),
                        "interval_source": str(ci["source"][k]), "ci95": [float(ci["low"][k]), float(ci["high"][k])]})
            if a.get("attribution") == "discovered" and old is not None:
                # a discovered term's words carry its interval: the reported (calibrated) one, as everywhere else
                pair = (f" [{old[0]:.4g}, {old[1]:.4g}]", f" [{ci['low'][k]:.4g}, {ci['high'][k]:.4g}]")
                if pair[0] != pair[1] and any(pair[0] in str(a.get(key, "")) for key in ("name", "description")):
                    words_updated.append(pair)
                    for key in ("name", "description"):
                        if key in a:
                            a[key] = a[key].replace(*pair)
    per = {n: {"estimate": float(fit.estimate[k]), "se_model": float(ci["se_model"][k]),
               "se_fold": float(ci["se_fold"][k]), "ci95": [float(ci["low"][k]), float(ci["high"][k])],
               "source": str(ci["source"][k]),
               "fold_estimates": [float(v) for v in cv.estimates[:, k]]}
           for k, n in enumerate(fit.free)}
    _log(log, f"identify: 95 % intervals calibrated by {len(cv.folds)}-fold cross-validation (inflation "
              f"{ci['inflation']:.2f}, t {ci['t_pooled']:.2f} with {ci['pooled_dof']} dof; own folds t {ci['t']:.2f}): " + ", ".join(f"{n} [{v['ci95'][0]:.4g}, {v['ci95'][1]:.4g}] ({v['source']})"
                                                             for n, v in per.items()), verbose)
    mf = _model_form_entry(fit, ci)
    if mf["label"]:
        _log(log, "identify: " + mf["label"], verbose)
    return {"method": INTERVAL_METHOD + (". " + mf["label"] if mf["label"] else ""), "calibrated": True,
            "covers_model_form": (not mf["flagged"]) if mf["ok"] else None, "model_form": mf, "folds": len(cv.folds),
            "dof": ci["dof"],
            "t_quantile": ci["t"], "z_quantile": ci["z"], "inflation": ci["inflation"],
            "pooled_dof": ci["pooled_dof"], "t_pooled": ci["t_pooled"], "parameters": per,
            "words_updated": words_updated,
            "cross_validation": cv.as_dict()}
