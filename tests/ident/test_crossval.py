"""Cross-validation folds and the calibrated intervals (tjff_ocp.ident.crossval): the fold geometry,
the delete-a-block jackknife's scaling and t quantile, checked numerically on estimators whose
sampling distribution is known; one refit of a real fit per fold."""
import numpy as np
import pytest
from scipy.stats import t as student_t

from tjff_ocp.ident import crossval
from tjff_ocp.ident.crossval import CrossValidation, Fold, FoldFit, calibrated_intervals, fold_se, make_folds
from tjff_ocp.ident.fit import FitResult


def _fit(est, se=0.0, segs=((0, 70),)):
    est = np.atleast_1d(np.asarray(est, float))
    z = np.full(est.size, float(se))
    return FitResult(p=est, free=tuple(f"p{i}" for i in range(est.size)), estimate=est, se_gn=z, se_hac=z,
                     ci_low=est - 1.96 * z, ci_high=est + 1.96 * z, success=True, status="Solve_Succeeded",
                     iterations=1, cost=0.0, n_res=1, X=[], residual=[], segments=list(segs), sigma=np.ones(1))


def test_folds_hold_out_blocks_as_long_as_the_split_and_the_last_is_the_loop_split():
    f = make_folds(100, [(0, 70)], [(70, 100)], 3)
    assert [x.held for x in f] == [(0, 30), (35, 65), (70, 100)]
    assert [x.train for x in f] == [((30, 100),), ((0, 35), (65, 100)), ((0, 70),)]
    assert [x.main for x in f] == [False, False, True]
    for x in f:                                   # a fold never trains on its held-out block
        assert all(b <= x.held[0] or a >= x.held[1] for a, b in x.train)
    assert make_folds(100, [(0, 70)], [(70, 100)], 1) == [Fold(((0, 70),), (70, 100), True)]
    # a training piece shorter than MIN_SEGMENT samples is left out
    f5 = make_folds(100, [(0, 70)], [(70, 100)], 5)
    assert [x.held[0] for x in f5] == [0, 18, 35, 52, 70]
    assert f5[1].train == ((48, 100),) and f5[1].held == (18, 48)


def test_fold_se_is_the_block_jackknife_of_the_loop_estimate():
    """Three folds of 30 %: the training parts overlap by 40 % of the record each, so the sample variance
    of the fold estimates is 3/7 of the variance of one 70 % estimate (module text): se^2 = 7/3 s^2."""
    folds = make_folds(100, [(0, 70)], [(70, 100)], 3)
    est = [[1.0, 10.0], [1.3, 10.0], [0.7, 10.2]]
    cv = CrossValidation([FoldFit(fo, _fit(e), np.zeros(1)) for fo, e in zip(folds, est)], ("p0", "p1"))
    se, dof = fold_se(cv)
    assert dof == 2
    s2 = np.var(np.array(est), axis=0, ddof=1)
    assert se == pytest.approx(np.sqrt(7.0 / 3.0 * s2), rel=1e-12)
    # the interval before s12-calib8 (method "wider"): the wider of 1.96 se_model and t_2 se_fold, per parameter
    main = cv.main.fit
    main.se_gn = main.se_hac = np.array([0.01, 1.0])
    ci = calibrated_intervals(main, cv, method="wider")
    t2 = student_t.ppf(0.975, 2)
    assert ci["t"] == pytest.approx(t2) and t2 == pytest.approx(4.303, abs=1e-3)
    assert ci["z"] == pytest.approx(1.96, abs=1e-4)
    assert ci["half_width"] == pytest.approx([t2 * se[0], ci["z"] * 1.0], rel=1e-9)
    assert ci["source"].tolist() == ["folds", "model"]
    assert ci["low"] == pytest.approx(np.array([0.7, 10.2]) - ci["half_width"])
    # a failed fold refit is not used; with one usable fold there is no fold interval
    cv1 = CrossValidation([FoldFit(folds[0], _fit([1.0, 1.0]), np.zeros(1), refitted=False), cv.folds[2]], ("p0", "p1"))
    assert fold_se(cv1)[1] == 0
    assert calibrated_intervals(main, cv1)["half_width"] == pytest.approx(ci["z"] * main.se_gn)


@pytest.mark.parametrize("k, rho", [(3, 0.0), (3, 0.9), (4, 0.5)])
def test_fold_intervals_cover_the_truth_95_percent_of_repeated_records(k, rho):
    """The widening machinery on an estimator whose truth is known: the mean of a record of n samples
    (white, or AR(1) autocorrelated with coefficient rho, where a white-noise standard error is
    sqrt((1 + rho) / (1 - rho)) = 4.4 x too small at rho = 0.9), estimated on each fold's training part.
    :func:`calibrated_intervals` is called on the first 200 records (the model-based interval set to
    zero) and must equal the closed form t_(k-1) sqrt(c s^2); over 20000 records that interval covers
    the truth in 94-97.5 % (about 96 %: the reported estimate is one of the folds, so it is not quite
    independent of their spread), and its median half-width is within 15 % of the t quantile times the
    true standard error times the median of sqrt(chi2_(k-1) / (k-1))."""
    rng = np.random.default_rng(k * 10 + int(10 * rho))
    n, reps = 200, 20000
    folds = make_folds(n, [(0, 140)], [(140, n)], k)
    main = [i for i, fo in enumerate(folds) if fo.main][0]
    x = np.empty((reps, n))
    e = rng.standard_normal((reps, n))
    x[:, 0] = e[:, 0] / np.sqrt(1 - rho ** 2)
    for i in range(1, n):
        x[:, i] = rho * x[:, i - 1] + e[:, i]
    E = np.stack([np.mean(np.hstack([x[:, a:b] for a, b in fo.train]), axis=1) for fo in folds], axis=1)
    s2 = np.var(E, axis=1, ddof=1)
    c = None
    for r in range(200):
        cv = CrossValidation([FoldFit(fo, _fit([E[r, j]], segs=fo.train), np.zeros(1)) for j, fo in enumerate(folds)],
                             ("mu",))
        ci = calibrated_intervals(cv.main.fit, cv)
        c = ci["se_fold"][0] ** 2 / s2[r] if c is None else c
        assert ci["half_width"][0] == pytest.approx(student_t.ppf(0.975, k - 1) * np.sqrt(c * s2[r]), rel=1e-9)
        assert ci["low"][0] == pytest.approx(E[r, main] - ci["half_width"][0], rel=1e-12)
    half = student_t.ppf(0.975, k - 1) * np.sqrt(c * s2)
    cover = np.mean(np.abs(E[:, main]) <= half)
    assert 0.94 <= cover <= 0.975, cover
    # exact standard error of a mean over 140 AR(1) samples
    m = 140
    lags = np.arange(1, m)
    var_true = (1 + 2 * np.sum((1 - lags / m) * rho ** lags)) / (1 - rho ** 2) / m
    med_scale = np.sqrt(np.median(rng.chisquare(k - 1, 200000)) / (k - 1))
    expect = student_t.ppf(0.975, k - 1) * np.sqrt(var_true) * med_scale
    assert np.median(half) == pytest.approx(expect, rel=0.15)


def _buoyancy_fit(model, seed: int):
    """An 8 s record at 20 Hz with a 40 mL bubble, its volume fitted on the leading 70 %: the record, its data
    and noise floor, the training and held-out segments, the fit and its held-out MSE."""
    from tjff_ocp.ident.data import noise_floor
    from tjff_ocp.ident.fit import fit_output_error
    from tjff_ocp.ident.synth import SynthConfig, synthesize

    r = synthesize(SynthConfig(duration=8.0, rate=20.0, effects={"buoyancy": (4e-5,)}, seed=seed))
    data = r.data
    sig = noise_floor(data.outputs)
    n = data.n
    train, hold = [(0, n - int(round(0.3 * n)))], [(n - int(round(0.3 * n)), n)]
    f = fit_output_error(model, data, ("V",), model.p_nominal, train, sig)
    return r, data, sig, train, hold, f, crossval.heldout_mse(model, data, f.p, hold[0], sig)


def test_cross_validate_refits_every_fold_on_its_training_part_only(model):
    """A short record: the two extra folds are refitted (warm-started, capped iterations) on their own
    training parts and scored on their blocks; the loop's fold is the loop's fit, untouched."""
    r, data, sig, train, hold, f, mse = _buoyancy_fit(model, seed=2)
    n = data.n
    assert f.success
    cv = crossval.cross_validate(model, data, f, make_folds(n, train, hold, 3), sig, mse)
    assert len(cv.folds) == 3 and cv.main.fit is f and np.array_equal(cv.main.mse, mse)
    for ff in cv.folds[:2]:
        assert ff.refitted and ff.fit.segments == list(ff.fold.train) and ff.fit.iterations <= crossval.FOLD_MAX_ITER
        assert np.all(np.isfinite(ff.mse)) and ff.mse.shape == (len(data.output_names),)
    # the volume is estimated on every fold near the truth (its equivalent of the 40 mL bubble), each from
    # different data
    est = cv.estimates[:, 0]
    assert np.all(np.abs(est - r.truth["buoyancy"]["V"]) < 1e-5), (est, r.truth)
    assert np.ptp(est) > 0
    d = cv.as_dict(cv)
    assert d["k"] == 3 and d["gain_spread"]["max"] == 0.0 and set(d["estimate_spread"]) == {"V"}


def test_fold_refits_in_processes_equal_the_serial_ones(model, monkeypatch):
    """The folds' refits run at once in forked processes (``fit.parallel_calls``): the same fits,
    estimates and held-out scores as one after the other."""
    from tjff_ocp.ident import fit as fitmod

    r, data, sig, train, hold, f, mse = _buoyancy_fit(model, seed=3)
    n = data.n
    folds = make_folds(n, train, hold, 3)
    monkeypatch.setattr(fitmod, "FIT_WORKERS", 1)
    serial = crossval.cross_validate(model, data, f, folds, sig, mse)
    monkeypatch.setattr(fitmod, "FIT_WORKERS", 2)
    par = crossval.cross_validate(model, data, f, folds, sig, mse)
    assert np.array_equal(serial.estimates, par.estimates) and np.array_equal(serial.costs, par.costs)
    assert [ff.fit.iterations for ff in serial.folds] == [ff.fit.iterations for ff in par.folds]
    assert np.all(np.isfinite(par.costs)) and np.ptp(par.estimates[:, 0]) > 0


def test_calibrated_intervals_pool_one_inflation_factor_and_give_an_outlier_its_own_folds():
    """The reported combination (s12-calib8, :func:`crossval.combine_intervals`) against numbers worked by hand.

    Three folds (2 degrees of freedom per parameter). Five parameters whose fold spread is 1.5 x, 1 x, 2 x, 0.5 x
    and 1 x their model-based standard error: F = 2.25, 1, 4, 0.25, 1, none is an outlier (the largest, 4, over
    the robust pool estimate median(F) / median(chi2_2 / 2) = 1 / ln 2 = 1.443 is 2.77, below the 99 % quantile of
    F(2, 8), 8.65), so the inflation factor is sqrt(mean F) = sqrt(1.7) and every interval is
    t_10 sqrt(1.7) se_model (t_10 = 2.228). A sixth parameter with a fold spread 100 x its model-based standard
    error (the depth probe's spring: 2e-7 against 0.05 N/m is 250000 x) is judged on its own folds: t_2 se_fold
    (t_2 = 4.303), and does not inflate the others. A fit whose folds agree with the model (all F < 1) keeps
    lambda = 1: t_(2 n) se_model, never narrower than the model-based interval's own t. (These are s12-calib8's
    numbers, ``fold_excess=1``; the default divides F by the jackknife's measured excess, see the next test.)"""
    se_m = np.array([1.0, 2.0, 0.5, 4.0, 1.0])
    se_f = se_m * np.array([1.5, 1.0, 2.0, 0.5, 1.0])
    c = crossval.combine_intervals(se_m, se_f, 2, fold_excess=1.0)
    assert c["inflation"] == pytest.approx(np.sqrt(1.7), rel=1e-12)
    assert c["pooled_dof"] == 10 and c["t_pooled"] == pytest.approx(2.2281, abs=1e-4)
    assert c["t"] == pytest.approx(4.3027, abs=1e-4) and c["z"] == pytest.approx(1.95996, abs=1e-5)
    np.testing.assert_allclose(c["half_width"], 2.228139 * np.sqrt(1.7) * se_m, rtol=1e-6)
    assert c["source"].tolist() == ["inflated"] * 5 and not c["own"].any()
    # an outlier: its own fold interval; the pool (and its t) as before
    c6 = crossval.combine_intervals(np.r_[se_m, 1e-3], np.r_[se_f, 0.1], 2, fold_excess=1.0)
    assert c6["own"].tolist() == [False] * 5 + [True]
    assert c6["inflation"] == pytest.approx(np.sqrt(1.7)) and c6["pooled_dof"] == 10
    assert c6["half_width"][5] == pytest.approx(4.302653 * 0.1, rel=1e-6) and c6["source"][5] == "folds"
    np.testing.assert_allclose(c6["half_width"][:5], c["half_width"], rtol=1e-12)
    # a zero model-based standard error (an unstable mode): the folds only
    c0 = crossval.combine_intervals(np.array([0.0, 1.0, 1.0]), np.array([0.05, 0.5, 0.5]), 2)
    assert c0["own"].tolist() == [True, False, False] and c0["half_width"][0] == pytest.approx(4.302653 * 0.05)
    # folds narrower than the model: lambda 1, t_(2 n) se_model (n = 2 pooled: t_4 = 2.776)
    c1 = crossval.combine_intervals(np.array([1.0, 1.0]), np.array([0.3, 0.9]), 2)
    assert c1["inflation"] == 1.0 and c1["source"].tolist() == ["model", "model"]
    np.testing.assert_allclose(c1["half_width"], 2.776445, rtol=1e-6)
    # the earlier method, and no folds at all
    w = crossval.combine_intervals(np.array([1.0, 1.0]), np.array([0.3, 0.9]), 2, method="wider")
    np.testing.assert_allclose(w["half_width"], [1.959964, 4.302653 * 0.9], rtol=1e-6)
    n0 = crossval.combine_intervals(np.array([1.0]), np.array([np.nan]), 0)
    assert n0["half_width"][0] == pytest.approx(1.959964, rel=1e-6) and n0["source"][0] == "model"
    with pytest.raises(ValueError, match="method"):
        crossval.combine_intervals(se_m, se_f, 2, method="narrow")


def test_the_fold_spread_is_compared_with_the_jackknifes_measured_excess():
    """s12-calib9: under a right model the fold jackknife's variance is 1.6 x the actual one
    (:data:`crossval.FOLD_EXCESS`, measured on s12-calib8's coverage records), so the default rule divides
    F = (se_fold / se_model)^2 by 1.6 before pooling. The five parameters of the previous test (mean F 1.7) now
    inflate by sqrt(1.7 / 1.6) = 1.0308 instead of sqrt(1.7) = 1.3038; a fit whose fold spread is just the
    jackknife's excess (F = 1.6 for all) keeps lambda = 1 (before: sqrt(1.6) = 1.265); twice the excess
    (F = 3.2) gives sqrt(2)."""
    assert crossval.FOLD_EXCESS == 1.6
    se_m = np.array([1.0, 2.0, 0.5, 4.0, 1.0])
    se_f = se_m * np.array([1.5, 1.0, 2.0, 0.5, 1.0])
    c = crossval.combine_intervals(se_m, se_f, 2)
    assert c["inflation"] == pytest.approx(np.sqrt(1.7 / 1.6), rel=1e-12) and c["pooled_dof"] == 10
    np.testing.assert_allclose(c["half_width"], 2.228139 * np.sqrt(1.7 / 1.6) * se_m, rtol=1e-6)
    ones = np.ones(4)
    c1 = crossval.combine_intervals(ones, np.sqrt(1.6) * ones, 2)
    assert c1["inflation"] == 1.0 and c1["source"].tolist() == ["model"] * 4
    assert crossval.combine_intervals(ones, np.sqrt(1.6) * ones, 2, fold_excess=1.0)["inflation"] == \
        pytest.approx(np.sqrt(1.6))
    c2 = crossval.combine_intervals(ones, np.sqrt(3.2) * ones, 2)
    assert c2["inflation"] == pytest.approx(np.sqrt(2.0)) and c2["source"].tolist() == ["inflated"] * 4


def test_folds_that_reject_the_model_based_errors_give_every_parameter_at_least_its_own_fold_interval():
    """A degenerate fit (s12-calib9: a current on IMU + depth, the folds 10-1000 x the model-based errors apart):
    se_model 1, se_fold 10, 20, 40, 5. F / 1.6 = 62.5, 250, 1000, 15.6: no outlier (over the robust pool estimate
    225 the largest is 4.4, below F(2, 6)'s 99 % quantile 10.9), lambda^2 = 332 far above chi2_8's 99.9 % quantile
    / 8 = 3.27: rejected. The pooled interval t_8 sqrt(332) = 42.0 stays for the fourth parameter (its own fold
    interval t_2 x 5 = 21.5 is narrower), the others get their own: 4.303 x 10, 20, 40."""
    assert crossval.REJECT_ALPHA == 1e-3
    c = crossval.combine_intervals(np.ones(4), np.array([10.0, 20.0, 40.0, 5.0]), 2)
    assert c["model_rejected"] and c["inflation"] == pytest.approx(np.sqrt(1328.125 / 4))
    np.testing.assert_allclose(c["half_width"], [43.02653, 86.05305, 172.1061, 2.306004 * np.sqrt(1328.125 / 4)],
                               rtol=1e-5)
    assert c["source"].tolist() == ["folds", "folds", "folds", "inflated"]
    assert not crossval.combine_intervals(np.ones(4), np.full(4, 1.5), 2)["model_rejected"]
