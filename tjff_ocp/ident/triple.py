"""Triple screening: three effects at once, when the best pair is close but not accepted (issue 12).

The pair screening (:func:`tjff_ocp.ident.pipeline._screen_pairs`) fits pairs of candidates jointly with the base
parameters when no single effect of round 1 can be accepted. With three effects in the record the best pair cannot
be accepted either: the third one still missing makes the base parameters absorb it (blind seed 21 case 3000, a
rotor lag, a CG shift and a current: the pair ``current + cg_offset`` converged with only the heave damping x3.58
and the yaw damping x0.27 out of their x3 range) or leaves the held-out residual above the noise floor. Two entry
points, both in the pair screening after it has refused everything: :func:`screen_triples` after the best pair
converged and failed a check, :func:`triples_after_near_pair` when no pair screen left the base parameters physical
but one converged with them near their range (:func:`near_pairs`). Then, and only then (:func:`triple_gate`), each
remaining item of the pair screening's pool, and each eligible actuator lag,
is added to the converged pair and the three are refitted jointly, warm from the pair's fit
(:data:`tjff_ocp.ident.pipeline.SCREEN_MAX_ITER` iterations each, in parallel); the one of lowest BIC whose base
parameters are physical is fitted to convergence and accepted only by the pair's rules, plus one of its own:

- every one of the three moves its parameters by its relevance scale and 3 standard errors (none is dropped: a
  negligible member means the triple is not the explanation, and the pair stays refused);
- held-out gain >= ``min_gain`` over the model of round 1 with |z| > 3, **and** >= ``min_gain`` over the pair
  (the third effect must earn its place);
- plausible base parameters (never tentative), a passive damping matrix, finite numbers;
- every held-out channel at the noise floor (a current whose own slow change is what is left: the varying-current
  test, as for a pair);
- every cross-validation fold improved over the model of round 1.

Otherwise the triple closest to acceptance is listed as the best partial explanation (not accepted) and the verdict
is decided without it, as before. The gate costs nothing on a record with one or two effects: the pair screening
runs only when round 1 accepts nothing with a run-away base fit, and the gate only after its best pair failed.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tjff_ocp.ident import acceptance
from tjff_ocp.ident.candidates import augment_params, candidate

__all__ = ["NEAR_FACTOR", "TRAIN_FRACTION", "TRIPLE_MAX", "BOX_PAIRS", "plausible_box", "boxed_pairs", "pair_helps", "near_plausible", "triple_gate", "third_items", "screen_triples", "near_pairs",
           "triples_after_near_pair"]

#: The pair is "close" when every base parameter outside its plausible range is within this factor beyond the
#: range's edge (damping x3 allowed: x0.111-x9). A pair whose base parameters ran away further than that is not
#: a vehicle with one effect missing.
NEAR_FACTOR = 3.0
#: Or the pair is "close" when its training cost is at most this fraction of round 1's model's: a base fit run away
#: x30 to damp everything has a free run that stays near the data, so a pair with plausible damping whose third
#: effect is missing can have the higher *held-out* free-run cost (seed 21 case 3000: 76845 against 19452) while it
#: explains most of the training record (2.30e6 against 2.06e7).
TRAIN_FRACTION = 0.5
#: Most third items tried (each one 12-iteration fit, two at once on two cores).
TRIPLE_MAX = 4
#: When no pair screen is close, this many pairs (lowest training cost of their free screens first) are screened
#: again with the base parameters held in their plausible range (:func:`plausible_box`, :func:`boxed_pairs`).
BOX_PAIRS = 3


def plausible_box(free_base: Sequence[str], model) -> dict[str, tuple[float, float]]:
    """Bounds that hold the base parameters ``free_base`` of ``model`` in their plausible range of nominal
    (:func:`tjff_ocp.ident.acceptance.plausible_factor`) during a screen: a thrust or torque coefficient both ways,
    a damping coefficient only upward (below its range down to the estimator's bound, as :func:`near_plausible`
    allows it: a damping the record hardly excites shrinks, the converged fit's interval judges it). A base fit
    run away upward absorbs whatever effect is missing in its damping (x10-x30), so free screens of two effects out
    of three all run away too and none comes near a vehicle; in the box the damping cannot take the missing
    effect's part, and the screens are ranked by what the *effects* explain. A boxed fit is only a ranking: the one
    picked is fitted again without the box (:func:`tjff_ocp.ident.pipeline._converge`) and judged free."""
    from tjff_ocp.ident.fit import _bounds

    out: dict[str, tuple[float, float]] = {}
    for n in free_base:
        f = acceptance.plausible_factor(n)
        if f is None or n not in model.param_names:
            continue
        v0 = float(model.p_nominal[model.param_names.index(n)])
        if not v0 > 0:
            continue
        lo_est, _ = _bounds(n, v0)
        out[n] = (lo_est if n.startswith("dL_") else v0 / f, v0 * f)
    return out


def near_plausible(names: Sequence[str], values: Sequence[float], nominal: dict[str, float],
                   factor: float = NEAR_FACTOR) -> bool:
    """Every base parameter of ``names`` within ``factor`` beyond its plausible range of nominal
    (:func:`tjff_ocp.ident.acceptance.plausible_factor`); True also when all are inside it. A damping coefficient
    *below* its range is not limited (down to the estimator's bound): a damping that the record hardly excites
    shrinks (heave x0.075 with the depth held), and the converged fit's interval decides whether that is
    implausible (:func:`tjff_ocp.ident.acceptance.undetermined`); a damping that compensates for a missing effect
    grows. Thrust and torque coefficients are limited both ways (a shrunk thrust is a static fault absorbed)."""
    for n, v in zip(names, values):
        f = acceptance.plausible_factor(n)
        v0 = nominal.get(n, 0.0)
        if f is None or v0 <= 0:
            continue
        r = float(v) / v0
        low = 0.0 if n.startswith("dL_") else 1.0 / (f * factor)
        if not (np.isfinite(r) and r > 0 and low <= r <= f * factor):
            return False
    return True


def pair_helps(cost: float, ho_cost: float, train_cost: float, train_cost_before: float, min_gain: float) -> bool:
    """The gate's gain: the pair lowers round 1's held-out cost by ``min_gain``, or its training cost to at most
    :data:`TRAIN_FRACTION` of round 1's model's (see there). False for non-finite costs."""
    if not all(np.isfinite(v) for v in (cost, ho_cost, train_cost, train_cost_before)):
        return False
    return bool(cost < ho_cost * (1 - min_gain) or train_cost <= TRAIN_FRACTION * train_cost_before)


def triple_gate(enabled: bool, gain_ok: bool, finite_ok: bool, folds_failed: bool, near: bool, passive: bool,
                n_third: int, time_left: bool) -> bool:
    """Whether a failed best pair is close enough for the triple screening.

    Parameters
    ----------
    enabled : the option (``IdentOptions.triple_screen``)
    gain_ok : the pair helps (:func:`pair_helps`; after a converged pair also with |z| > 3)
    finite_ok : every estimate, interval and held-out error of the pair is finite
    folds_failed : the pair's cross-validation ran and a fold was not improved (a pair that got that far is not
        missing an effect: it fails on held-out data)
    near : its base parameters are within :data:`NEAR_FACTOR` of their plausible range (:func:`near_plausible`)
    passive : its damping matrix is passive, its thrusters not degenerate, its names consistent with its fit (a
        payload that adds mass)
    n_third : the number of third items that make a valid triple with it
    time_left : the time budget is not spent
    """
    return bool(enabled and gain_ok and finite_ok and not folds_failed and near and passive and n_third > 0
                and time_left)


def third_items(names: Sequence[str], halves: Sequence[Sequence[str]], items: Sequence[tuple[str, ...]],
                eligible_names: Sequence[str], valid) -> list[tuple[str, ...]]:
    """The items added to the pair ``names`` (made of ``halves``): the pool's other items, then ``current`` if
    eligible (its ranking is blind at a run-away damping, :func:`tjff_ocp.ident.pipeline._current_pairs`), then every
    eligible actuator lag (their linearized direction scales with the thrust, which a run-away base fit changes),
    each valid with both halves by ``valid`` (:func:`tjff_ocp.ident.pipeline._pair_valid`); at most
    :data:`TRIPLE_MAX`."""
    out: list[tuple[str, ...]] = []
    cands = ([tuple(it) for it in items] + [("current",)] * ("current" in eligible_names)
             + [(n,) for n in eligible_names if candidate(n).structural])
    slots = {candidate(n).structural for n in names} - {""}
    for it in cands:
        slot = {candidate(n).structural for n in it} - {""}
        if it in out or set(it) & set(names) or slot & slots or not all(valid(tuple(h), it) for h in halves):
            continue
        slots |= slot           # one form of each actuator (the two servo forms: the better-ranked one)
        out.append(it)
    return out[:TRIPLE_MAX]


def screen_triples(params, options, names: tuple[str, ...], halves, m2, f2, cost_pair: float, gain_ok: bool,
                   finite_ok: bool, folds_failed: bool, items, eligible, scores, state: dict, model, fit, table,
                   ho_cost: float, data, train, hold, sig: np.ndarray, judge, log: list[str], verbose: bool,
                   box: dict[str, tuple[float, float]] | None = None, pair_fit: tuple | None = None):
    """The triple screening after the best pair ``names`` (model ``m2``, converged fit ``f2``, held-out cost
    ``cost_pair``) failed (see the module text). Returns the loop's pick ``(trial + (cv_d, cv_try, cv_now),
    names3)`` or None (also when the gate is closed: nothing is fitted then). ``box``: the pair was screened with
    the base parameters held in their plausible range (:func:`boxed_pairs`); its triples are screened in the same
    box, and the one picked is fitted to convergence without it and judged free. ``pair_fit``: ``(model, fit)`` of
    the pair converged free (default ``m2, f2``): the triple must improve on its held-out error only if its base
    parameters are plausible; a pair whose damping ran away has a free run that the damping keeps near the data
    (the reason for :data:`TRAIN_FRACTION`), so against it the third effect must lower the *training* cost by
    ``min_gain`` instead (blind seed 22 case 3000: the right triple, converged with every base parameter
    plausible, held-out 12536 against the pair's 2214, whose heave damping was x11.3)."""
    from tjff_ocp.ident import pipeline as pl
    from tjff_ocp.ident.fit import parallel_calls

    nom = {n: float(v) for n, v in zip(m2.param_names, m2.p_nominal)}
    vals = {n: float(f2.p[m2.param_names.index(n)]) for n in m2.param_names}
    near = near_plausible(options.free, [vals[n] for n in options.free], nom)
    passive = (acceptance.passivity_violation(vals) >= 0 and not acceptance.degenerate(vals, nom)
               and not pl._screen_inconsistent(names, m2, f2))
    thirds = third_items(names, halves, items, [s.name for s in eligible], pl._pair_valid)
    if not triple_gate(getattr(options, "triple_screen", True), gain_ok, finite_ok, folds_failed, near, passive,
                       len(thirds), not pl.deadline_passed(state)):
        return None
    triples = [tuple(names) + it for it in thirds]
    pl._log(log, f"identify: [2/3] round 1: the best pair {' + '.join(names)} is close (held-out cost {cost_pair:.2f} vs "
                 f"{ho_cost:.2f}, base parameters within x{NEAR_FACTOR:g} of their range"
                 + ("; screened in the plausible box" if box else "") + "); triples fitted jointly, warm "
                 "from it" + (", in the same box" if box else "") + ": " + ", ".join(" + ".join(t) for t in triples),
            verbose)
    for t in triples:
        pl._model(augment_params(params, list(t)))
    jobs = [(pl._refit_fit, (params, [(n, candidate(n).params) for n in t], options.free, f2.p, m2, data, train, sig,
                             False, f"fit[triple {' + '.join(t)}]"),
             {"covariance": False, "max_iter": pl.SCREEN_MAX_ITER, "bounds": box}) for t in triples]
    got = parallel_calls(jobs, "fit[triple]", verbose)
    tries, close = pl._sort_screened("triple", triples, got, params, options, log, verbose)
    if not tries:
        # a screen has no covariance, so a damping the record does not determine (heave with the depth held,
        # below its range: acceptance.undetermined) counts as implausible there; a close triple is converged with
        # its covariance and judged by the full checks
        tries = near_pairs(close, options.free)
        if not tries and box:
            # in the box a screen that has not converged in its iterations is still a ranking (the box keeps its
            # base parameters in range): the best passive one is converged free and judged by the full checks
            tries = sorted((t for t in close if _box_ok(t[1], t[2], t[3])), key=lambda t: t[0])[:1]
        if not tries:
            pl._log(log, "trace:   triples: none leaves the base parameters physical or near their range", verbose)
            return None
        pl._log(log, f"trace:   triples: none physical in the screen; {' + '.join(tries[0][1])} is "
                     + ("the lowest BIC in the plausible box" if box else "near its range")
                     + " and converged with its covariance", verbose)
    _, t3, m, f = min(tries, key=lambda x: x[0])
    m3, f3 = pl._converge(params, t3, options.free, m, f, data, train, sig, verbose)
    why: list[str] = []
    if not f3.success:
        pl._log(log, f"trace:   triple {' + '.join(t3)}: the joint fit did not converge ({f3.status})", verbose)
        return None
    weak = [n for n in t3 if not pl._member_matters(n, m3, f3)]
    if weak:
        why.append(f"{', '.join(weak)} negligible or not significant in the joint fit")
    s = next((sc for sc in scores if sc.name == t3[0]), None) or pl._unscored(t3[0])
    tr = judge(s, m3, f3, t3)
    if tr is None:
        return None
    cost, _, _, _, tab, _, _, z = tr
    why += pl._base_checks(f3, m3, options.free) + pl._screen_inconsistent(t3, m3, f3)
    if not (cost < ho_cost * (1 - options.min_gain) and z > 3.0):
        why.append(f"does not improve the held-out error enough ({cost:.2f} vs {ho_cost:.2f}) or is not significant "
                   f"(|z| {z:.1f})")
    mp, fp = pair_fit if pair_fit is not None else (m2, f2)
    if not pl._base_checks(fp, mp, options.free):
        if not cost < cost_pair * (1 - options.min_gain):
            why.append(f"does not improve on the pair {' + '.join(names)} by {options.min_gain:.0%} (held-out cost "
                       f"{cost:.2f} vs {cost_pair:.2f})")
    elif not f3.cost < fp.cost * (1 - options.min_gain):
        why.append(f"does not improve on the pair {' + '.join(names)} (its base parameters implausible) by "
                   f"{options.min_gain:.0%} in training cost ({f3.cost:.1f} vs {fp.cost:.1f})")
    fin = acceptance.non_finite({"estimates": f3.estimate, "intervals": np.r_[f3.ci_low, f3.ci_high],
                                 "held-out errors": np.r_[tab.rmse_free, tab.rmse_k]})
    if fin:
        why.append("non-finite " + ", ".join(fin))
    if not why and not pl._at_floor(tab, options) and not pl._pair_current_varies(t3, data, m3, f3, hold, sig, options,
                                                                                  state, log, verbose):
        why.append("a triple found outside forward selection must bring every held-out channel to the noise floor")
    cv_d = cv_try = cv_now = None
    if not why:
        cv_d, cv_try, cv_now, more = pl._joint_folds(state, model, data, fit, table, m3, f3, tab, t3, "triple", sig,
                                                     options, log, verbose)
        why += more
    if why:
        state["partial"].append(pl._joint_partial(t3, m3, f3, cost, ho_cost, cv_d, "fitted as a triple (the pair "
                                                  f"{' + '.join(names)} plus one)", why))
        pl._log(log, f"trace: triple {' + '.join(t3)} not accepted: {'; '.join(why)}", verbose)
        return None
    pl._log(log, f"trace: triple {' + '.join(t3)} passes every check (held-out cost {cost:.2f} vs {ho_cost:.2f}, pair "
                 f"{cost_pair:.2f}, every fold, plausible base parameters, noise floor)", verbose)
    return tr + (cv_d, cv_try, cv_now), t3


def near_pairs(near: Sequence[tuple], free_base: Sequence[str]) -> list[tuple]:
    """The pair screens of ``near`` (``(bic, names, model, fit)``, each refused for its base parameters) that are
    *close*: converged within the screening's iterations, every base parameter within :data:`NEAR_FACTOR` of its
    plausible range, a passive damping matrix, thrusters not degenerate; lowest BIC first."""
    from tjff_ocp.ident import pipeline as pl

    out = []
    for bic, names, m, f in near:
        nom = {n: float(v) for n, v in zip(m.param_names, m.p_nominal)}
        vals = {n: float(f.p[m.param_names.index(n)]) for n in m.param_names}
        if (f.success and near_plausible(free_base, [vals[n] for n in free_base], nom)
                and acceptance.passivity_violation(vals) >= 0 and not acceptance.degenerate(vals, nom)
                and not acceptance.efficiency_violation(vals) and not pl._screen_inconsistent(names, m, f)):
            out.append((bic, names, m, f))
    return sorted(out, key=lambda t: t[0])


def triples_after_near_pair(params, options, near: Sequence[tuple], parts, pairs, items, eligible, scores,
                            state: dict, model, fit, table, ho_cost: float, data, train, hold, sig: np.ndarray, judge,
                            log: list[str], verbose: bool):
    """The triple screening when no pair screen left the base parameters physical, from the best *close* one
    (:func:`near_pairs`: on blind seed 21 case 3000 ``current + cg_offset`` converged in the screening with the heave
    damping x3.58 and the yaw damping x0.27, every other pair x5-x30 or non-passive). Its held-out cost must improve
    on round 1's model by ``min_gain`` (the gate's gain); then :func:`screen_triples`. None when no pair is close
    (nothing else is computed then)."""
    from tjff_ocp.ident import pipeline as pl

    if not getattr(options, "triple_screen", True) or pl.deadline_passed(state):
        return None
    close = near_pairs(near, options.free)
    if not close:
        return None
    _, names, m, f = close[0]
    tab, _, _ = pl.error_table(m, data, f.p, hold, sig, options.horizon)
    cost = float(np.sum(pl._heldout_mse(tab, options)))
    finite_ok = bool(np.isfinite(cost) and np.all(np.isfinite(f.estimate)))
    pl._log(log, f"trace:   pair {' + '.join(names)} is close (screen converged, base parameters within "
                 f"x{NEAR_FACTOR:g} of their range): held-out cost {cost:.2f} vs {ho_cost:.2f}, training cost "
                 f"{f.cost:.1f} vs {fit.cost:.1f}", verbose)
    halves = parts[pairs.index(names)]
    return screen_triples(params, options, names, halves, m, f, cost, pair_helps(cost, ho_cost, f.cost, fit.cost,
                                                                                 options.min_gain),
                          finite_ok, False, items, eligible, scores, state, model, fit, table, ho_cost, data, train,
                          hold, sig, judge, log, verbose)


def boxed_pairs(params, options, near: Sequence[tuple], data, train, sig: np.ndarray, state: dict, log: list[str],
                verbose: bool) -> tuple[list[tuple], dict | None]:
    """When no pair screen is physical or close (:func:`near_pairs`: all ran away x10-x30 or did not converge in
    the screen's iterations), the :data:`BOX_PAIRS` pairs of ``near`` of lowest training cost screened again from
    nominal
    with the base parameters held in their plausible range (:func:`plausible_box`;
    :data:`tjff_ocp.ident.pipeline.SCREEN_MAX_ITER` iterations, in parallel). Returns ``(close, box)``: the boxed
    screens that ended finite, passive, with thrusters not degenerate and names consistent with the fit, lowest BIC
    first, and the box; ``([], None)`` if none (or the time budget is spent)."""
    from tjff_ocp.ident import pipeline as pl
    from tjff_ocp.ident.fit import parallel_calls

    if pl.deadline_passed(state):
        return [], None
    cands = sorted((t for t in near if np.isfinite(t[3].cost)), key=lambda t: t[3].cost)[:BOX_PAIRS]
    if not cands:
        return [], None
    box = plausible_box(options.free, cands[0][2])
    pl._log(log, "trace:   pairs: none is close; the pairs of lowest training cost screened again from nominal with "
                 "the base parameters held in their plausible range: " + ", ".join(" + ".join(t[1]) for t in cands),
            verbose)
    jobs = [(pl._refit_fit, (params, [(n, candidate(n).params) for n in names], options.free, m.p_nominal, m, data,
                             train, sig, False, f"fit[boxed pair {' + '.join(names)}]"),
             {"nominal_base": True, "covariance": False, "max_iter": pl.SCREEN_MAX_ITER, "bounds": box})
            for _, names, m, _ in cands]
    got = parallel_calls(jobs, "fit[boxed pair]", verbose)
    out = []
    for (_, names, m, _), f in zip(cands, got):
        ok = bool(np.isfinite(f.cost)) and f.status not in ("Free_Run_Diverged", "Linear_Solver_Failed")
        good = ok and _box_ok(names, m, f)
        bic = float(f.cost + len(f.free) * np.log(max(f.n_res, 2))) if ok else float("inf")
        pl._log(log, f"trace:   boxed pair {' + '.join(names)}: training cost {f.cost:.1f} ({f.status}), BIC {bic:.1f}"
                     + ("" if good else "; not passive, degenerate or inconsistent"), verbose)
        if good:
            out.append((bic, names, m, f))
    return sorted(out, key=lambda t: t[0]), (box if out else None)


def _box_ok(names: Sequence[str], m, f) -> bool:
    """A boxed screen that may be converged free and judged: finite, its damping matrix passive, its thrusters and
    rotor efficiencies not degenerate, its names consistent with the fit (a payload that adds mass)."""
    from tjff_ocp.ident import pipeline as pl

    if not np.isfinite(f.cost) or f.status in ("Free_Run_Diverged", "Linear_Solver_Failed"):
        return False
    vals = {n: float(f.p[m.param_names.index(n)]) for n in m.param_names}
    nom = {n: float(v) for n, v in zip(m.param_names, m.p_nominal)}
    return bool(acceptance.passivity_violation(vals) >= 0 and not acceptance.degenerate(vals, nom)
                and not acceptance.efficiency_violation(vals) and not pl._screen_inconsistent(names, m, f))
