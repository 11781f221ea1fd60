"""Calibrated intervals over repeated records (issue 12, item 2): over independent records of an effect
with a known truth, the reported 95 % intervals cover the truth in about 95 % of them.

The records come from the blind evaluation's independent truth simulator (``benchmarks/blind/truth.py``:
its own RK4 integration at 1 kHz, its own actuator and effect forms, a gentle LQR autopilot, its own
sensor noise), not from ``tjff_ocp.ident.synth``. The effect is the issue's combined case, a rotor lag of
0.095 s and a CG shift of (-1.8, +2.4) mm, where the Gauss-Newton interval was once about 10 x too narrow
(0.0939 [0.0937, 0.0940]). Each record is fitted with the library's ``rotor_lag`` and ``cg_offset`` terms
and the default base parameters by the loop's own refit (``pipeline._refit``), and its intervals are the
loop's: ``crossval.calibrated_intervals`` over the loop's 3 folds (``pipeline`` does exactly this for an
accepted effect). The ranking and acceptance are not part of this test (they are in test_loop.py).
"""

import numpy as np
import pytest
from scipy.stats import binom

from tjff_ocp.ident import crossval
from tjff_ocp.ident.data import dataset_from_columns, dataset_noise_floor, decimate
from tjff_ocp.ident.pipeline import IdentOptions, _refit, split_segments
from tjff_ocp.params import load_vehicle

from tjff_blind.truth import Effect, TruthConfig, simulate_record

#: Independent records (noise and excitation seeds; the excitation family cycles through all three).
N_RECORDS = 20
TAU, DX, DY = 0.095, -1.8e-3, 2.4e-3


@pytest.mark.slow
def test_95_percent_intervals_cover_the_truth_over_repeated_blind_records():
    """At least 16 of 20 (80 %) per parameter: a calibrated 95 % interval covers fewer with probability
    0.3 % (binomial), an interval 10 x too narrow (coverage about 16 %) essentially never reaches it; every
    interval finite, and not absurdly wide: median half-width below 10 % of the value. The model-based
    (Gauss-Newton / HAC) coverage is printed for comparison."""
    P = load_vehicle()
    truth = {"tau_rotor": TAU, "x_G": float(P.r_g[0]) + DX, "y_G": float(P.r_g[1]) + DY}
    opts = IdentOptions()
    hits = {n: 0 for n in truth}
    hits_model = {n: 0 for n in truth}
    half = {n: [] for n in truth}
    for i in range(N_RECORDS):
        cfg = TruthConfig(effects=(Effect("rotor_lag", {"tau": TAU}), Effect("cg_shift", {"dx": DX, "dy": DY})),
                          duration=30.0, rate=100.0, sensors="full_state",
                          excitation=("multisine", "steps", "doublets")[i % 3], seed=5000 + 17 * i)
        ds = dataset_from_columns(simulate_record(cfg).columns)
        sig = dataset_noise_floor(ds)
        ds = decimate(ds, 4)                                          # the default fit rate, 25 Hz
        train, hold = split_segments(ds.n, opts.holdout)
        m, f = _refit(P, [("rotor_lag", ("tau_rotor",)), ("cg_offset", ("x_G", "y_G"))], opts.free, None, None, ds,
                      train, sig, False, "fit")
        assert f.success, f.status
        mse = crossval.heldout_mse(m, ds, f.p, hold[0], sig)
        cv = crossval.cross_validate(m, ds, f, crossval.make_folds(ds.n, train, hold, opts.folds), sig, mse)
        ci = crossval.calibrated_intervals(f, cv)
        assert ci["dof"] == opts.folds - 1
        row = []
        for n, v in truth.items():
            k = f.free.index(n)
            assert np.isfinite(ci["low"][k]) and np.isfinite(ci["high"][k])
            hits[n] += int(ci["low"][k] <= v <= ci["high"][k])
            hits_model[n] += int(abs(f.estimate[k] - v) <= ci["z"] * ci["se_model"][k])
            half[n].append(float(ci["half_width"][k]) / abs(v))
            row.append(f"{n} {f.estimate[k]:.6g} [{ci['low'][k]:.6g}, {ci['high'][k]:.6g}] ({ci['source'][k]}, "
                       f"z_model {(f.estimate[k] - v) / ci['se_model'][k]:+.2f})")
        print(f"COVERAGE record {i} ({cfg.excitation}): " + "; ".join(row), flush=True)
    print(f"COVERAGE calibrated {hits} model-based {hits_model} of {N_RECORDS}; median relative half-width "
          + ", ".join(f"{n} {np.median(h):.3g}" for n, h in half.items()))
    need = int(np.ceil(0.8 * N_RECORDS))
    assert binom.cdf(need - 1, N_RECORDS, 0.95) < 0.005
    assert all(h >= need for h in hits.values()), hits
    assert all(np.median(h) < 0.10 for h in half.values()), {n: np.median(h) for n, h in half.items()}


@pytest.mark.slow
def test_single_effect_intervals_cover_every_free_parameter_on_short_blind_records():
    """The coverage benchmark in small (``python3 -m benchmarks.blind.coverage --effect rotor_lag --records 4
    --duration 20``): a rotor lag of 0.12 s on four 20 s records of the independent truth (multisine, steps,
    doublets, multisine). Every free parameter is counted, the base ones against the nominal vehicle file the
    truth integrates: at least 24 of the 28 intervals cover the truth (a calibrated 95 % interval covers fewer
    with probability 1.2 %), the rotor lag's in at least 3 of 4, and the lag's interval stays narrow (median
    half-width below 5 % of the value)."""
    from tjff_blind.coverage import CASES, record_intervals, summarize

    rows = [r for i in range(4) for r in record_intervals(CASES["rotor_lag"], i, duration=20.0)]
    s = summarize(rows)
    assert {n for n in s} >= {"tau_rotor", "Kt_water", "dL_heave"} and all(v["records"] == 4 for v in s.values())
    assert all(np.isfinite(r["low"]) and np.isfinite(r["high"]) and r["low"] < r["high"] for r in rows)
    assert sum(r["covers"] for r in rows) >= 24, [(r["record"], r["param"], r["z_model"]) for r in rows if not r["covers"]]
    assert s["tau_rotor"]["covers"] >= 3, s["tau_rotor"]
    assert s["tau_rotor"]["median_rel_half_width"] < 0.05, s["tau_rotor"]
    assert binom.cdf(23, 28, 0.95) < 0.02


def test_coverage_summary_counts_per_parameter():
    """The coverage benchmark's summary (benchmarks/blind/coverage.py): per parameter the reported, model-based and
    fold coverage counts, the exact (Clopper-Pearson) 95 % interval of the coverage (19 of 20: [0.751, 0.999]) and
    the probability of so few covering if the intervals were calibrated (15 of 20: 0.26 %)."""
    from tjff_blind.coverage import summarize

    def row(i, n, covers, z, source="folds"):
        return {"record": i, "param": n, "effect_param": n == "tau_rotor", "truth": 0.1, "covers": covers,
                "covers_model": abs(z) <= 1.96, "covers_folds": covers, "source": source, "z_model": z,
                "rel_half_width": 0.01 * (i + 1)}

    rows = [row(i, "tau_rotor", i != 3, 3.0 if i == 3 else 0.5) for i in range(20)]
    rows += [row(i, "dL_heave", i >= 5, -1.0, "model") for i in range(20)]
    s = summarize(rows)
    t = s["tau_rotor"]
    assert (t["covers"], t["records"], t["covers_model"], t["source_folds"]) == (19, 20, 19, 20)
    np.testing.assert_allclose(t["coverage_ci95"], [0.7513, 0.9987], atol=1e-4)
    np.testing.assert_allclose(t["rms_z_model"], np.sqrt((19 * 0.25 + 9.0) / 20))
    np.testing.assert_allclose(t["median_rel_half_width"], 0.105)
    h = s["dL_heave"]
    assert h["covers"] == 15 and h["source_folds"] == 0 and not h["effect_param"]
    np.testing.assert_allclose(h["p_this_low_if_calibrated"], 0.002574, rtol=1e-3)
    assert h["bias_over_se_model"] == -1.0


@pytest.mark.slow
def test_payload_intervals_cover_mass_cg_height_and_inertia_on_ten_short_records():
    """The case that was miscalibrated (s12-calib8; blind seed 13: the payload's mass and CG height missed in 3 of
    4): a point mass of 0.08-0.2 kg hung 2-4 cm below the CG (drawn per record from the blind ranges) on ten 30 s
    records of the independent truth, refitted as the loop refits ``payload + cg_height`` (which frees the roll and
    pitch inertia too, ``candidates.JOINT_FREES``) with the loop's calibrated intervals. Truth: the total mass, the
    combined CG height z_G0 + m_p dz / (m0 + m_p) and the inertia about it, I + m0 m_p dz^2 / (m0 + m_p). Each of
    m, z_G, I_xx, I_yy covers in at least 7 of 10 (a calibrated 95 % interval covers fewer with probability 0.1 %;
    before the inertia was freed z_G covered in 2 and m in 6, ``benchmarks/bench_coverage.py``), and the intervals
    stay useful: the median half-width of m below 0.05 % of the value and of z_G below 3 %, and below 10 x their
    actual error in the median (a calibrated normal interval: about 2.9 x)."""
    from tjff_ocp.ident.candidates import joint_frees
    from tjff_ocp.model import build_model

    assert joint_frees(["payload", "cg_height"]) == ("I_xx", "I_yy") and joint_frees(["payload"]) == ()
    P = load_vehicle()
    base = dict(zip(build_model(P).param_names, map(float, build_model(P).p_nominal)))
    opts = IdentOptions()
    names = ("m", "z_G", "I_xx", "I_yy")
    hits = {n: 0 for n in names}
    rel, ratio = {n: [] for n in names}, {n: [] for n in names}
    for i in range(10):
        rng = np.random.default_rng(9100 + 17 * i)
        mp, dz = rng.uniform(0.08, 0.2), rng.uniform(0.02, 0.04)
        m0 = base["m"]
        truth = {"m": m0 + mp, "z_G": base["z_G"] + mp * dz / (m0 + mp),
                 "I_xx": base["I_xx"] + m0 * mp * dz ** 2 / (m0 + mp), "I_yy": base["I_yy"] + m0 * mp * dz ** 2 / (m0 + mp)}
        cfg = TruthConfig(effects=(Effect("payload", {"m": mp, "dz": dz}),), duration=30.0, rate=100.0,
                          sensors="full_state", excitation=("multisine", "steps", "doublets")[i % 3], seed=9100 + 17 * i)
        ds = dataset_from_columns(simulate_record(cfg).columns)
        sig = dataset_noise_floor(ds)
        ds = decimate(ds, 4)
        train, hold = split_segments(ds.n, opts.holdout)
        m, f = _refit(P, [("payload", ("m",)), ("cg_height", ("z_G",))], opts.free, None, None, ds, train, sig, False,
                      "fit")
        assert f.success, f.status
        assert set(names) <= set(f.free)
        mse = crossval.heldout_mse(m, ds, f.p, hold[0], sig)
        cv = crossval.cross_validate(m, ds, f, crossval.make_folds(ds.n, train, hold, opts.folds), sig, mse)
        ci = crossval.calibrated_intervals(f, cv)
        row = []
        for n in names:
            k = f.free.index(n)
            err = abs(float(f.estimate[k]) - truth[n])
            h = float(ci["half_width"][k])
            assert np.isfinite(h) and h > 0
            hits[n] += int(err <= h)
            rel[n].append(h / abs(truth[n]))
            ratio[n].append(h / max(err, 1e-300))
            row.append(f"{n} {f.estimate[k]:.6g} +- {h:.3g} (truth {truth[n]:.6g}, {ci['source'][k]})")
        print(f"PAYLOAD record {i} ({cfg.excitation}, m_p {mp:.3f}, dz {dz:.4f}): " + "; ".join(row), flush=True)
    print(f"PAYLOAD covers {hits} of 10")
    assert binom.cdf(6, 10, 0.95) < 0.002
    assert all(h >= 7 for h in hits.values()), hits
    assert np.median(rel["m"]) < 5e-4 and np.median(rel["z_G"]) < 0.03, {n: np.median(v) for n, v in rel.items()}
    assert all(np.median(ratio[n]) < 10.0 for n in ("m", "z_G")), {n: np.median(v) for n, v in ratio.items()}


def test_a_discovered_terms_words_carry_the_reported_interval():
    """A discovered term's words are written with its refit's interval; once the intervals are calibrated the loop
    replaces that interval in the words (entry name, description, the vehicle file's term description) by the
    reported one (``pipeline._calibrate_intervals``, ``pipeline._reworded``): one interval in every place."""
    from tjff_ocp.ident.pipeline import _reworded
    from tjff_ocp.model.generic import GenericTerm, term_words

    t = GenericTerm("x_n", "x_n", -1.1, 1.0)
    t = GenericTerm(t.target, t.feature, t.coefficient, t.anchor, term_words(t, (-1.1021, -1.0979)))
    assert " [-1.102, -1.098] N/m" in t.description
    new = _reworded(t, [(" [-1.102, -1.098]", " [-1.121, -1.079]")])
    assert new.description == t.description.replace("[-1.102, -1.098]", "[-1.121, -1.079]")
    assert (new.coefficient, new.anchor, new.target) == (-1.1, 1.0, "x_n")
    assert _reworded(t, [(" [0, 1]", " [0, 2]")]) is t
