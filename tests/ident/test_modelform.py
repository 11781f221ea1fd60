"""The model-form test that every cross-validation fold shares (ident/modelform.py, s12-calib9): the estimate from
the low- and the high-frequency half of the fit's information, and the widening of a flagged parameter's interval.

The records come from the blind evaluation's independent truth (benchmarks/blind/truth.py, as ``tjff_blind``): a
one-pole rotor lag fitted by the library's one-pole ``rotor_lag`` (the right form), and the same lag behind the
ESC's own pole (two poles, ``tau_esc``), fitted by the same one-pole form: a model-form error every fold shares.
"""
import numpy as np
import pytest

from tjff_ocp.ident import crossval, modelform
from tjff_ocp.ident.data import dataset_from_columns, dataset_noise_floor, decimate
from tjff_ocp.ident.pipeline import IdentOptions, _model_form_entry, _refit, split_segments
from tjff_ocp.params import load_vehicle

from tjff_blind.truth import Effect, TruthConfig, simulate_record


def test_widening_of_a_flagged_parameter_worked_by_hand():
    """Three parameters: the flag's threshold is the two-sided 1 % quantile with Bonferroni over 3,
    ndtri(1 - 0.01 / 6) = 2.935. z = 0.5 is not flagged; z = 4 is, and its half-width 1 grows by the larger
    band shift, 1.5, to 2.5 (widening factor 2.5); a parameter without a test (NaN) is left alone."""
    assert modelform.flag_threshold(3) == pytest.approx(2.9352, abs=1e-4)
    assert modelform.flag_threshold(9) == pytest.approx(3.2608, abs=1e-4)
    w = modelform.widen_for_model_form(np.ones(3), {"z": np.array([0.5, 4.0, np.nan]),
                                                     "delta_low": np.array([0.1, -0.5, np.nan]),
                                                     "delta_high": np.array([-0.1, 1.5, np.nan])})
    assert w["flagged"].tolist() == [False, True, False]
    np.testing.assert_allclose(w["half_width"], [1.0, 2.5, 1.0])
    np.testing.assert_allclose(w["factor"], [1.0, 2.5, 1.0])
    # the servo knee's sensitivity is added to every interval, and labelled where it is above 10 % of it
    k = modelform.widen_for_model_form(np.ones(3), {"z": np.array([0.5, 4.0, np.nan]),
                                                     "delta_low": np.array([0.1, -0.5, np.nan]),
                                                     "delta_high": np.array([-0.1, 1.5, np.nan]),
                                                     "knee_shift": np.array([0.05, 0.0, 0.3])})
    np.testing.assert_allclose(k["half_width"], [1.05, 2.5, 1.3])
    assert k["flagged_band"].tolist() == [False, True, False] and k["flagged_knee"].tolist() == [False, False, True]
    assert k["flagged"].tolist() == [False, True, True]


def _fit(effect: Effect, seed: int, structure=(("rotor_lag", ("tau_rotor",)),), duration: float = 20.0,
         excitation: str = "multisine"):
    P = load_vehicle()
    opts = IdentOptions()
    cfg = TruthConfig(effects=(effect,), duration=duration, rate=100.0, sensors="full_state", excitation=excitation,
                      seed=seed)
    ds = dataset_from_columns(simulate_record(cfg).columns)
    sig = dataset_noise_floor(ds)
    ds = decimate(ds, 4)                                           # the default fit rate, 25 Hz
    train, hold = split_segments(ds.n, opts.holdout)
    m, f = _refit(P, list(structure), opts.free, None, None, ds, train, sig, False, "fit")
    assert f.success, f.status
    mse = crossval.heldout_mse(m, ds, f.p, hold[0], sig)
    cv = crossval.cross_validate(m, ds, f, crossval.make_folds(ds.n, train, hold, opts.folds), sig, mse)
    return f, crossval.calibrated_intervals(f, cv, model=m, data=ds)


def test_a_rotor_lag_with_an_esc_pole_is_flagged_and_its_interval_widened_to_cover_the_effective_lag():
    """20 s of multisines at 100 Hz, fitted at 25 Hz with the loop's refit and intervals.

    Right form (one pole, tau 0.10 s): no parameter flagged (every |z| below 3.0; the threshold for 7 parameters is 3.19), nothing widened, the lag's
    interval covers 0.10. Two poles (tau 0.12 s behind an ESC pole of 0.025 s): the one-pole lag's estimate from
    the low half of the spectrum is shorter than from the high half (z about -11), the flag fires, the lag's
    interval (0.154 +- 0.067 s) is widened about 1.45 x and covers the one-pole equivalent with the same mean delay, 0.145 s; the
    interval label (report.json ``intervals.method``) then says that the intervals do not cover model-form error."""
    f, ci = _fit(Effect("rotor_lag", {"tau": 0.10}), 12100)
    k = f.free.index("tau_rotor")
    assert ci["model_form"]["ok"] and not ci["flagged"].any(), ci["model_form"]["z"]
    assert np.all(np.abs(ci["model_form"]["z"]) < 3.0)
    np.testing.assert_array_equal(ci["widening"], 1.0)
    assert ci["low"][k] <= 0.10 <= ci["high"][k]
    assert _model_form_entry(f, ci)["label"] == ""

    f, ci = _fit(Effect("rotor_lag", {"tau": 0.12, "tau_esc": 0.025}), 12100)
    k = f.free.index("tau_rotor")
    z = ci["model_form"]["z"][k]
    print(f"ESC: tau_rotor {f.estimate[k]:.5g} [{ci['low'][k]:.5g}, {ci['high'][k]:.5g}], z {z:.2f}, widening "
          f"{ci['widening'][k]:.3f}, flagged {[n for n, fl in zip(f.free, ci['flagged']) if fl]}")
    assert ci["flagged"][k] and z < -5.0, z
    assert 1.3 < ci["widening"][k] < 3.0, ci["widening"][k]
    assert ci["source"][k] == "model_form"
    assert ci["low"][k] <= 0.145 <= ci["high"][k], (ci["low"][k], ci["high"][k])
    entry = _model_form_entry(f, ci)
    assert "tau_rotor" in entry["flagged"] and "do NOT cover the error of a truth whose form differs" in entry["label"]


@pytest.mark.slow
def test_the_servo_knee_widens_the_rate_limits_interval_to_cover_the_hard_clip():
    """The blind truth clips its tilt servo hard at 2 rad/s; the model's rate limit has a smooth 32nd-power knee
    (model.vehicle.servo_rate): every fold is biased the same way (k_servo below 1/2 s/rad on every record of the
    coverage benchmark). Record 2 of ``bench_coverage --effect servo_knee`` (30 s of doublets, tau 0.0681 s):
    k_servo 0.49783 misses 0.5 by 6.5 model-based errors and by more than its calibrated half-width (0.0017); the
    knee's sensitivity (a softer knee or a hard clip would move it by 0.0005) widens it to [0.49560, 0.50006]:
    it covers, just (the first-order shift is smaller than the actual bias, 0.0022), and the label names the
    knee."""
    import pytest as _pytest

    seed = 7100 + 1000 * 6 + 17 * 2
    tau = float(np.random.default_rng(seed).uniform(0.04, 0.12))
    assert tau == _pytest.approx(0.06812, abs=1e-5)
    f, ci = _fit(Effect("servo_lag", {"tau": tau}), seed, (("servo_rate_limit", ("tau_servo", "k_servo")),), 30.0,
                 "doublets")
    k = f.free.index("k_servo")
    err = abs(f.estimate[k] - 0.5)
    knee = ci["model_form"]["knee_shift"][k]
    print(f"KNEE: k_servo {f.estimate[k]:.6g}, unwidened +-{ci['half_unwidened'][k]:.3g}, knee shift {knee:.3g}, "
          f"reported [{ci['low'][k]:.6g}, {ci['high'][k]:.6g}]")
    assert f.estimate[k] < 0.5 and err > ci["half_unwidened"][k]
    assert ci["flagged_knee"][k] and knee > 0.1 * ci["half_unwidened"][k]
    assert ci["low"][k] <= 0.5 <= ci["high"][k] and ci["widening"][k] < 2.0
    entry = _model_form_entry(f, ci)
    assert "k_servo" in entry["flagged_servo_knee"] and "servo rate limit's knee" in entry["label"]


def _stored_rows(name: str) -> list[dict]:
    """The rows of a stored coverage run (benchmarks/results/NAME/*.csv) with the reported intervals recomputed
    from their stored standard errors and model-form tests (as ``benchmarks/bench_coverage.py --recompute``)."""
    import csv
    from pathlib import Path

    d = Path(__file__).resolve().parents[2] / "benchmarks" / "results" / name
    rows = [r for p in sorted(d.glob("*.csv")) for r in csv.DictReader(open(p)) if not r["param"].startswith("boot")]
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["effect"], r["record"]), []).append(r)
    for rs in groups.values():
        num = lambda key: np.array([float(r[key]) for r in rs])          # noqa: E731
        c = crossval.combine_intervals(num("se_model"), num("se_fold"), int(rs[0]["dof"]))
        w = crossval.combine_intervals(num("se_model"), num("se_fold"), int(rs[0]["dof"]), method="wider")
        half = c["half_width"]
        if rs[0].get("mf_z", "") != "":
            half = modelform.widen_for_model_form(half, {k: num(f"mf_{k}") for k in ("z", "delta_low", "delta_high")}
                                                  | ({"knee_shift": num("mf_knee_shift")} if "mf_knee_shift" in rs[0]
                                                     else {}))["half_width"]
        for r, h, hw in zip(rs, half, w["half_width"]):
            r.update(err=float(r["abs_error"]), half=float(h), covers=float(r["abs_error"]) <= h,
                     covers_wider=float(r["abs_error"]) <= hw)
    return rows


def test_the_reported_rule_on_the_stored_coverage_records():
    """Coverage on a fixed set: the 900 intervals of s12-calib8's 100 coverage records (30 s, full state, five
    effects x 20 records; benchmarks/results/coverage_s12-calib8, their standard errors stored), recomputed with
    the reported rule. s12-calib8's rule (``fold_excess`` 1) covered 893 (99.2 %, conservative); with the
    jackknife's measured excess 877 (97.4 %, exact 95 % interval [0.961, 0.983]), and no effect below 92 % of its
    intervals (the tether 212 of 220): narrower (median half-width 3.5 x the actual error instead of 4.1 x; 2.9 x
    is exactly calibrated), still not under-covering."""
    rows = _stored_rows("coverage_s12-calib8")
    assert len(rows) == 900
    per = {}
    for r in rows:
        per.setdefault(r["effect"], []).append(r["covers"])
    assert {e: sum(v) for e, v in per.items()} == {"cg_shift": 157, "current": 176, "payload": 195, "rotor_lag": 137,
                                                   "tether": 212}
    assert sum(r["covers_wider"] for r in rows) == 896          # the "wider" rule before s12-calib8
    ratio = np.median([r["half"] / max(r["err"], 1e-300) for r in rows])
    assert 3.0 < ratio < 3.7, ratio


def test_a_check_that_could_not_run_is_said_so_in_the_label():
    """When the model-form test cannot run (``ok`` False, e.g. non-finite sensitivities), the intervals stand
    without it and the label says so; nothing is flagged or widened."""
    from types import SimpleNamespace

    nan = np.full(2, np.nan)
    ci = {"model_form": {"z": nan, "delta_low": nan, "delta_high": nan, "se_diff": nan, "split_hz": nan,
                         "ok": False, "error": "ValueError: x"},
          "flagged": np.zeros(2, bool), "flagged_band": np.zeros(2, bool), "flagged_knee": np.zeros(2, bool),
          "widening": np.ones(2), "model_form_threshold": 2.8}
    e = _model_form_entry(SimpleNamespace(free=("a", "b"), estimate=np.array([1.0, 2.0])), ci)
    assert e["flagged"] == [] and not e["ok"]
    assert e["label"].startswith("the model-form test (ident/modelform.py) could not run (ValueError: x)")
    w = modelform.widen_for_model_form(np.array([1.0, 2.0]), ci["model_form"])
    np.testing.assert_array_equal(w["half_width"], [1.0, 2.0])
