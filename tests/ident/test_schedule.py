"""How the loop schedules its independent fits (ident/pipeline.py, ident/fit.py): the screens of a batch and
a round's refits run at once in forked processes and give the same fits as one after the other; a fit that
cannot compete stops early and says so."""
import numpy as np
import pytest

from tjff_ocp.ident import fit as fitmod
from tjff_ocp.ident import pipeline
from tjff_ocp.ident.data import noise_floor
from tjff_ocp.ident.fit import fit_output_error, parallel_calls, wrap_output_error
from tjff_ocp.ident.pipeline import DEFAULT_FREE, split_segments
from tjff_ocp.ident.synth import SynthConfig, synthesize
from tjff_ocp.ident.trace import score_candidates
from tjff_ocp.ident.candidates import candidate
from tjff_ocp.params import load_vehicle


@pytest.fixture(scope="module")
def record():
    r = synthesize(SynthConfig(duration=6.0, rate=20.0, effects={"buoyancy": (4e-5,)}, seed=5))
    data = r.data
    train, hold = split_segments(data.n, 0.3)
    return data, noise_floor(data.outputs), train, hold


def test_parallel_calls_with_more_processes_than_workers_equal_serial(monkeypatch):
    E = np.array([[0.5, 7.0, -7.0], [1.0, 2.0, 3.0]])
    jobs = [(wrap_output_error, (E * k, ("psi", "z")), {}) for k in (1.0, 2.0, 3.0)]
    monkeypatch.setattr(fitmod, "FIT_WORKERS", 1)
    serial = parallel_calls(jobs)
    monkeypatch.setattr(fitmod, "FIT_WORKERS", 2)
    par = parallel_calls(jobs, workers=3)
    assert all(np.array_equal(a, b) for a, b in zip(serial, par))
    assert np.all(np.abs(par[2][0]) <= np.pi) and par[2][1].tolist() == [3.0, 6.0, 9.0]


def test_stop_above_ends_a_fit_that_cannot_compete(model, record):
    data, sig, train, _ = record
    full = fit_output_error(model, data, ("V", "dL_heave"), model.p_nominal, train, sig)
    assert full.success and full.iterations > 2
    # a level it never reaches: it stops after 2 iterations, not a success, with its own status
    low = fit_output_error(model, data, ("V", "dL_heave"), model.p_nominal, train, sig, stop_above=(2, 0.0))
    assert (low.status, low.success, low.iterations) == ("Not_Competitive", False, 2)
    # a level it stays below: the same fit as without the rule
    high = fit_output_error(model, data, ("V", "dL_heave"), model.p_nominal, train, sig, stop_above=(2, 1e300))
    assert high.status == full.status and high.iterations == full.iterations
    assert np.array_equal(high.estimate, full.estimate)


def test_screens_and_round_refits_in_processes_equal_the_serial_ones(model, record, monkeypatch):
    """``_screen_joint`` (batches of FIT_WORKERS screens) and ``_prefit_round`` (a round's refits at once) give
    bit-identical fits to the one-after-the-other calls."""
    data, sig, train, hold = record
    params = load_vehicle("problems/vehicles/tjff.yaml")
    base = fit_output_error(model, data, DEFAULT_FREE, model.p_nominal, train, sig)
    combos = [("rotor_efficiency",), ("cg_offset",), ("buoyancy",)]

    def screens(started: bool = False):
        log: list[str] = []
        # ``started``: the first batch started before (as the loop does, beside the ranking)
        first = pipeline._start_screens(params, combos, DEFAULT_FREE, model, data, train, sig, False) if started else None
        out = pipeline._screen_joint(params, combos, DEFAULT_FREE, model, data, train, sig, False, log,
                                     {"deadline": None}, first=first)
        return out, [m for m in log if "training cost" in m]

    monkeypatch.setattr(fitmod, "FIT_WORKERS", 1)
    s_ser, log_ser = screens()
    s_ser1, log_ser1 = screens(started=True)           # one worker: only the first screen started before
    assert log_ser1 == log_ser
    monkeypatch.setattr(fitmod, "FIT_WORKERS", 2)
    for s_par, log_par in (screens(), screens(started=True)):
        assert log_par == log_ser and len(log_ser) >= 2          # the same screens, costs and statuses, in order
        assert [n for n, _, _ in s_par] == [n for n, _, _ in s_ser]
        for (_, _, a), (_, _, b) in zip(s_ser, s_par):
            assert np.array_equal(a.estimate, b.estimate) and a.iterations == b.iterations

    from tjff_ocp.ident.residual import error_table
    _, X_ho, R_ho = error_table(model, data, base.p, hold, sig)
    scores = score_candidates(model, data, base, DEFAULT_FREE, [candidate("buoyancy"), candidate("payload")], hold,
                              X_ho, R_ho)
    pre = pipeline._prefit_round(params, [], scores, DEFAULT_FREE, base, model, data, train, sig, False, None)
    for rank_i, s in enumerate(scores):
        own = s.params
        m1, f1 = pipeline._refit_two_starts(params, [(s.name, own)], DEFAULT_FREE, base.p, model, data, train, sig,
                                            False, f"fit[+{s.name}]", [], second_start=rank_i == 0)
        m2, f2 = pipeline._best_start(*pre[s.name], f"fit[+{s.name}]", [], False)
        assert m2 is m1 and f2.status == f1.status and f2.iterations == f1.iterations
        assert np.array_equal(f2.estimate, f1.estimate) and f2.cost == f1.cost


@pytest.mark.parametrize("order", [("V",), ("x_G", "y_G")])
def test_backward_elimination_in_processes_equals_the_serial_one(model, record, monkeypatch, order):
    """``_backward_eliminate`` with every round's refit at once (``_prefit_backward``, FIT_WORKERS 2) keeps or drops
    the same effects as one refit after the other (FIT_WORKERS 1), with bit-identical final estimates and the same
    log; both orders of the rounds (the effect kept first, or the one the data do not need first)."""
    from tjff_ocp.ident import crossval
    from tjff_ocp.ident.residual import error_table

    data, sig, train, hold = record
    params = load_vehicle("problems/vehicles/tjff.yaml")
    opts = pipeline.IdentOptions()
    rounds = [("buoyancy", ("V",)), ("cg_offset", ("x_G", "y_G"))]
    rounds.sort(key=lambda e: e[1] != order)
    m2, f2 = pipeline._refit(params, rounds, DEFAULT_FREE, None, None, data, train, sig, False, "fit[both]")
    assert f2.success
    tab, X_ho, R_ho = error_table(m2, data, f2.p, hold, sig, opts.horizon)

    def run(workers: int):
        monkeypatch.setattr(fitmod, "FIT_WORKERS", workers)
        effects = list(rounds)
        accepted = [{"name": e, "round": k + 1, "parameters": [{"name": n, "estimate": float(f2.p[m2.param_names.index(n)])}
                                                                for n in names]} for k, (e, names) in enumerate(rounds)]
        state = {"deadline": None, "budget_hit": False, "cv": [],
                 "folds": crossval.make_folds(data.n, train, hold, opts.folds)}
        refused, log = [], []
        m, f, t, _, _ = pipeline._backward_eliminate(params, effects, accepted, refused, m2, f2, tab, X_ho, R_ho, data,
                                                     train, hold, sig, opts, state, log, False)
        return m, f, t, [a["name"] for a in accepted], [r["name"] for r in refused], log

    ser, par = run(1), run(2)
    assert par[0] is ser[0] and par[3] == ser[3] and par[4] == ser[4]
    assert par[1].free == ser[1].free and np.array_equal(par[1].estimate, ser[1].estimate)
    assert np.array_equal(par[1].ci_low, ser[1].ci_low) and par[1].cost == ser[1].cost
    assert np.array_equal(par[2].rmse_free, ser[2].rmse_free)
    # the same log but the line that says the refits ran at once
    assert [m for m in par[5] if not m.endswith(" at once")] == ser[5] and any("backward" in m for m in ser[5])
    assert sum(m.endswith(" at once") for m in par[5]) == 1
    # the buoyancy record needs its volume: it is never dropped
    assert "buoyancy" in ser[3]


def test_ranking_with_the_shape_profile_in_a_process_equals_the_serial_one(model, record, monkeypatch):
    """``score_candidates`` profiles a shape candidate (the near-surface loss over its grid of reaches) in a forked
    process beside the plain candidates' scores: the same scores, bit for bit, in the same order, as in one process."""
    from tjff_ocp.ident.residual import error_table

    data, sig, train, hold = record
    base = fit_output_error(model, data, DEFAULT_FREE, model.p_nominal, train, sig)
    _, X_ho, R_ho = error_table(model, data, base.p, hold, sig)
    cands = [candidate(n) for n in ("buoyancy", "surface_loss", "payload")]
    assert candidate("surface_loss").shape

    def rank(workers: int):
        monkeypatch.setattr(fitmod, "FIT_WORKERS", workers)
        skipped: list[dict] = []
        return score_candidates(model, data, base, DEFAULT_FREE, cands, hold, X_ho, R_ho, skipped=skipped), skipped

    (ser, sk_ser), (par, sk_par) = rank(1), rank(2)
    assert [s.name for s in par] == [s.name for s in ser] and sk_par == sk_ser
    assert "surface_loss" in [s.name for s in ser]
    for a, b in zip(ser, par):
        assert (a.lm_robust, a.p_value, a.train_gain, a.heldout_gain, a.dbic, a.shape, a.shape_profile) == \
            (b.lm_robust, b.p_value, b.train_gain, b.heldout_gain, b.dbic, b.shape, b.shape_profile)
        assert np.array_equal(a.delta, b.delta) and np.array_equal(a.S_perp, b.S_perp)
    sl = next(s for s in ser if s.name == "surface_loss")
    assert len(sl.shape_profile) > 1 and np.isfinite(sl.lm_robust)


def test_backward_refit_that_cannot_compete_stops_and_keeps_the_effect(model, record, monkeypatch):
    """With the final model at the noise floor, a backward-elimination refit whose training cost after
    ``SCREEN_MAX_ITER`` iterations is still ``RIVAL_FACTOR`` times the final fit's stops (``Not_Competitive``) and the
    effect is kept; here forced by a factor of 1e-9 (every refit is above it) after 1 iteration."""
    from tjff_ocp.ident import crossval
    from tjff_ocp.ident.residual import error_table

    data, sig, train, hold = record
    params = load_vehicle("problems/vehicles/tjff.yaml")
    opts = pipeline.IdentOptions()
    rounds = [("buoyancy", ("V",)), ("cg_offset", ("x_G", "y_G"))]
    m2, f2 = pipeline._refit(params, rounds, DEFAULT_FREE, None, None, data, train, sig, False, "fit[both]")
    tab, X_ho, R_ho = error_table(m2, data, f2.p, hold, sig, opts.horizon)
    assert pipeline._at_floor(tab, opts)
    monkeypatch.setattr(pipeline, "RIVAL_FACTOR", 1e-9)
    monkeypatch.setattr(pipeline, "SCREEN_MAX_ITER", 1)
    effects = list(rounds)
    accepted = [{"name": e, "round": k + 1, "parameters": []} for k, (e, _) in enumerate(rounds)]
    state = {"deadline": None, "budget_hit": False, "cv": [], "folds": crossval.make_folds(data.n, train, hold, opts.folds)}
    log: list[str] = []
    m, f, *_ = pipeline._backward_eliminate(params, effects, accepted, [], m2, f2, tab, X_ho, R_ho, data, train, hold,
                                            sig, opts, state, log, False)
    assert m is m2 and f is f2 and [a["name"] for a in accepted] == ["buoyancy", "cg_offset"]
    kept = [line for line in log if "Not_Competitive" in line and line.endswith(": kept")]
    assert len(kept) == 2 and "after 1 iterations" in kept[0]


def test_pair_probe_continues_only_the_competitive_pairs_with_their_full_fits(model, record, monkeypatch):
    """``_pair_fits``: with more pairs than fit workers every pair first runs ``PAIR_PROBE_ITER`` iterations; the pairs
    within ``RIVAL_FACTOR`` of the lowest probe cost then get exactly the fit they get without the probe (the same
    status, iterations, cost and estimates), the others None: a factor of 1 keeps only the lowest pair. A probe that
    ends on its own (longer than every fit here) is the pair's fit."""
    data, sig, train, _ = record
    params = load_vehicle("problems/vehicles/tjff.yaml")
    model0 = pipeline._model(params)
    opts = pipeline.IdentOptions()
    pairs = [("buoyancy", "cg_offset"), ("cg_offset", "rotor_efficiency"), ("buoyancy", "rotor_efficiency")]
    monkeypatch.setattr(fitmod, "FIT_WORKERS", 2)
    full = parallel_calls(pipeline._screen_jobs(params, pairs, opts.free, model0, data, train, sig))
    probe = parallel_calls(pipeline._screen_jobs(params, pairs, opts.free, model0, data, train, sig,
                                                 stop_above=(3, 0.0)))
    assert [f.status for f in probe] == ["Not_Competitive"] * 3
    assert [f.iterations for f in probe] == [3] * 3
    assert all(f.iterations >= 3 for f in full)
    best = int(np.argmin([f.cost for f in probe]))
    state = {"deadline": None, "budget_hit": False}
    # (a probe longer than every fit: each ends on its own within it, and is taken as the pair's fit)
    for factor, kept, n_probe in ((1.0, {best}, 3), (1.0, {0, 1, 2}, 100)):
        monkeypatch.setattr(pipeline, "RIVAL_FACTOR", factor)
        monkeypatch.setattr(pipeline, "PAIR_PROBE_ITER", n_probe)
        log: list[str] = []
        got = pipeline._pair_fits(params, pairs, opts, model0, data, train, sig, state, log, False)
        assert {i for i, f in enumerate(got) if f is not None} == kept
        for i in kept:
            assert (got[i].status, got[i].iterations, got[i].cost) == (full[i].status, full[i].iterations, full[i].cost)
            assert np.array_equal(got[i].estimate, full[i].estimate)
        assert sum("not continued" in line for line in log) == 3 - len(kept)
