"""Verdict discipline, command timing, yaw wrap and the fault candidates (issue 12, items 1, 2, 4, 5).

Fast: each rule on a small case. Slow: records with effects written outside the library's forms
(``wrench_truth``: a tether, a hanging payload, a weak propeller), and a no-effect record with a new
tilt command every sample, asserting the verdict is right or honestly ``unexplained_residual``.
"""
import argparse

import numpy as np
import pytest
from wrench_truth import payload, record, tether, weak_rotor

from tjff_ocp.errors import ParameterFileError
from tjff_ocp.ident import acceptance, pipeline
from tjff_ocp.ident.cli import register
from tjff_ocp.ident.data import decimate, write_data_csv
from tjff_ocp.ident.fit import DiscreteModel, fit_output_error, wrap_output_error
from tjff_ocp.ident.pipeline import DEFAULT_FREE, IdentOptions, identify, split_segments
from tjff_ocp.ident.report import write_vehicle
from tjff_ocp.ident.residual import error_table
from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle, load_vehicle_file


def _run_cli(argv):
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers())
    a = ap.parse_args(argv)
    return a.func(a)


@pytest.fixture(scope="module")
def P():
    return load_vehicle()


@pytest.fixture(scope="module")
def short(P):
    """8 s at 25 Hz, full state, no effect."""
    return record(P, duration=8.0, rate=25.0, seed=2)


def test_nan_error_is_a_failure_and_the_cli_exits_1(P, short, tmp_path, monkeypatch, capsys):
    real = pipeline.error_table

    def nan_table(*a, **k):
        tab, X, R = real(*a, **k)
        tab.rmse_free[0] = np.nan          # the `m > unexplained_mse` comparison is False for NaN
        return tab, X, R

    monkeypatch.setattr(pipeline, "error_table", nan_table)
    res = identify(short.data, P, IdentOptions(max_effects=1), sigma=short.sigma)
    assert res.verdict == "fit_failed" and res.failed
    assert "non-finite" in res.reason
    path = write_data_csv(tmp_path / "d.csv", short.data)
    rc = _run_cli(["identify", str(path), "--out", str(tmp_path / "out"), "--fit-rate", "25", "--max-effects", "1"])
    assert rc == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("identify: failed:") and "non-finite" in err
    # no vehicle file for a failure, and the report says why
    assert not (tmp_path / "out" / "vehicle_augmented.yaml").exists()
    assert "no vehicle file written" in (tmp_path / "out" / "report.md").read_text()


def test_no_effect_cli_exits_0_and_writes_a_loadable_vehicle(P, short, tmp_path):
    path = write_data_csv(tmp_path / "d.csv", short.data)
    rc = _run_cli(["identify", str(path), "--out", str(tmp_path / "out"), "--fit-rate", "25", "--max-effects", "1"])
    assert rc == 0
    v = load_vehicle(tmp_path / "out" / "vehicle_augmented.yaml")
    assert v.thruster_water.K_t[0] > 0
    assert not list((tmp_path / "out").glob(".*tmp*"))


def test_time_budget_stops_cleanly_and_is_not_final(P, short, tmp_path, capsys):
    path = write_data_csv(tmp_path / "d.csv", short.data)
    rc = _run_cli(["identify", str(path), "--out", str(tmp_path / "out"), "--fit-rate", "25", "--time-budget", "0.01"])
    res_err = capsys.readouterr().err
    # the budget is over before the base fit's first iteration: the fit stops, not a success
    assert rc in (1, 3)
    assert ("time budget reached" in res_err) or ("Time_Budget_Reached" in res_err)


def test_time_budget_is_the_whole_commands_with_a_share_for_the_report(P, short, tmp_path, monkeypatch):
    seen = {}

    class Stop(Exception):
        pass

    def fake_identify(ds, params, options, sigma=None, verbose=False):
        seen["budget"] = options.time_budget
        raise Stop

    monkeypatch.setattr(pipeline, "identify", fake_identify)
    path = write_data_csv(tmp_path / "d.csv", short.data)
    with pytest.raises(Stop):
        _run_cli(["identify", str(path), "--out", str(tmp_path / "out"), "--fit-rate", "25", "--time-budget", "40"])
    # 40 s for the command: the loop gets what loading left, minus a tenth (4 s) for the report
    assert 0.0 < seen["budget"] <= 36.0
    with pytest.raises(Stop):
        _run_cli(["identify", str(path), "--out", str(tmp_path / "out2"), "--fit-rate", "25", "--time-budget", "0.5"])
    assert seen["budget"] == 0.0          # at least 1 s is kept for the report: nothing is left for the loop


def test_vehicle_that_would_not_validate_is_not_written(tmp_path):
    d = load_vehicle_file(pipeline_default()).model_dump(mode="json", by_alias=True, exclude_none=True)
    d["thrusters"]["water"]["K_t"]["value"][0] = 0.0          # the schema demands K_t[0] > 0
    with pytest.raises(ParameterFileError, match="K_t"):
        write_vehicle(tmp_path / "v.yaml", d)
    assert list(tmp_path.iterdir()) == []


def pipeline_default():
    from tjff_ocp.params import DEFAULT_VEHICLE
    return DEFAULT_VEHICLE


def test_estimator_bounds_keep_thrust_positive_and_plausible(P):
    from tjff_ocp.ident.fit import _bounds
    lo, hi = _bounds("Kt_water", P.thruster_water.K_t[0])
    assert lo > 0 and lo == pytest.approx(P.thruster_water.K_t[0] / (1.5 * acceptance.ESTIMATOR_FACTOR))
    assert _bounds("Kt_water")[0] > 0


def test_indefinite_damping_and_degenerate_thrust_are_rejected(P):
    model = build_model(P)
    nom = dict(zip(model.param_names, model.p_nominal))
    ok = dict(nom)
    assert acceptance.passivity_violation(ok) == 0.0
    bad = dict(nom, dC_sway_roll=0.05)        # |D24| > sqrt(D22 D44) = sqrt(0.48 * 0.0019) = 0.030
    lam = acceptance.passivity_violation(bad)
    assert lam < 0
    p = model.p_nominal.copy()
    p[model.param_names.index("dC_sway_roll")] = 0.5           # beyond sqrt(181 D22 D44) = 0.41
    p[model.param_names.index("Kt_water")] = 0.00017           # a tenth of the issue's degenerate start
    p[model.param_names.index("dL_sway")] = nom["dL_sway"] * 181
    fit = type("F", (), {"p": p})()
    why = " ".join(pipeline._base_checks(fit, model, DEFAULT_FREE))
    assert "indefinite" in why and "degenerate" in why and "dL_sway x 181" in why


def test_whiteness_test_tells_white_from_coloured():
    rng = np.random.default_rng(0)
    white = rng.standard_normal((2, 600))
    slow = white + 1.5 * np.sin(2 * np.pi * 0.4 * np.arange(600) / 25.0)
    a = acceptance.whiteness([white], 1 / 25, ("u", "v"))
    b = acceptance.whiteness([slow], 1 / 25, ("u", "v"))
    assert a["white"] and max(abs(v) for v in a["channels"].values()) < 0.05
    assert not b["white"] and b["failed"] == ["u", "v"]


def test_yaw_residual_is_wrapped(P, short):
    e = wrap_output_error(np.array([[0.1, 2 * np.pi - 0.1, -2 * np.pi + 0.05, np.pi]]), ("psi",))
    assert np.allclose(e, [[0.1, -0.1, 0.05, np.pi]])
    # the same record with its yaw turned by pi - 0.02 and wrapped: it crosses +-pi, and scores like the original
    ds = short.data
    i = ds.output_names.index("psi")
    Y = ds.outputs.copy()
    Y[i] = np.angle(np.exp(1j * (Y[i] + np.pi - 0.02)))
    assert np.ptp(Y[i]) > 6.0                                   # it does cross
    model = build_model(P)
    seg = [(0, ds.n)]
    t0, _, _ = error_table(model, ds, model.p_nominal, seg, short.sigma)
    from tjff_ocp.ident.data import Dataset
    turned = Dataset(ds.t, ds.inputs, Y, ds.output_names, ds.source)
    x0 = np.zeros(0)
    t1, _, _ = error_table(model, turned, model.p_nominal, seg, short.sigma)
    # psi RMSE stays at its noise-floor order (unwrapped it would be ~4.7 rad)
    assert t1.rmse_free[i] < 5 * t0.rmse_free[i] + 0.01 and t1.rmse_free[i] < 0.05


def test_efficiency_and_offset_defaults_are_the_nominal_model(P):
    model = build_model(P)
    rng = np.random.default_rng(3)
    x = model.state_vector(z_n=1.0) + 0.05 * rng.standard_normal(model.nx)
    u = np.r_[rng.uniform(100, 300, 4), 0.1 * rng.standard_normal(4)]
    T = np.array(model.output("thrust")(x, u)).ravel()
    Kt = P.thruster_water.K_t
    assert np.all(model.p_nominal[[model.param_names.index(f"eta_{i}") for i in range(1, 5)]] == 1.0)
    assert np.all(model.p_nominal[[model.param_names.index(f"domega_{i}") for i in range(1, 5)]] == 0.0)
    # rotor 3 at 75 %: exactly its thrust and torque scaled, the others unchanged
    p = model.p_nominal.copy()
    p[model.param_names.index("eta_3")] = 0.75
    T3 = np.array(model.output_p("thrust")(x, u, p)).ravel()
    Q0 = np.array(model.output("rotor_torque")(x, u)).ravel()
    Q3 = np.array(model.output_p("rotor_torque")(x, u, p)).ravel()
    assert np.allclose(T3, T * np.array([1, 1, 0.75, 1]), rtol=1e-14, atol=0)
    assert np.allclose(Q3, Q0 * np.array([1, 1, 0.75, 1]), rtol=1e-14, atol=0)
    # a command offset is a shifted command
    p = model.p_nominal.copy()
    p[model.param_names.index("domega_2")] = 5.0
    u2 = u.copy()
    u2[1] += 5.0
    assert np.allclose(np.array(model.f_p(x, u, p)), np.array(model.f(x, u2)), rtol=1e-13, atol=1e-13)
    assert Kt[0] > 0


def test_imu_lever_arm_adds_the_rotational_terms(P):
    m0 = build_model(P)
    r = np.array([0.05, -0.02, 0.03])
    m1 = build_model(P.replace(imu_lever_arm=r))
    x = m0.state_vector(z_n=1.0, p=0.3, q=-0.2, r=0.5)
    u = np.r_[np.full(4, 200.0), np.zeros(4)]
    f0 = np.array(m0.output("specific_force_b")(x, u)).ravel()
    f1 = np.array(m1.output("specific_force_b")(x, u)).ravel()
    w = x[9:12]
    wdot = np.array(m0.output("nu_dot")(x, u)).ravel()[3:6]
    assert np.allclose(f1 - f0, np.cross(wdot, r) + np.cross(w, np.cross(w, r)), atol=1e-12)
    assert np.allclose(np.array(build_model(P).output("specific_force_b")(x, u)).ravel(), f0)


def test_exact_rotor_lag_recovered_at_25_hz_from_100_hz_commands(P):
    """Zero-order-hold rotor commands at 100 Hz, fitted at 25 Hz: the lag keeps its timing."""
    r = record(P, duration=12.0, rate=100.0, truth=P.replace(rotor_lag=0.095), seed=3)
    ds = decimate(r.data, 4)
    assert ds.input_substeps == 4
    m = build_model(P.replace(rotor_lag=0.05))
    train, _ = split_segments(ds.n, 0.3)
    f = fit_output_error(m, ds, DEFAULT_FREE + ("tau_rotor",), m.p_nominal, train, r.sigma)
    k = f.free.index("tau_rotor")
    assert f.success
    assert f.ci_low[k] <= 0.095 <= f.ci_high[k], (f.estimate[k], f.ci_low[k], f.ci_high[k])
    assert abs(f.estimate[k] - 0.095) < 0.002
    # the model inputs stack the four native command samples of every interval
    dm = DiscreteModel(m, ds.dt, ds.output_names, (), m.p_nominal, ds.input_substeps)
    U = dm.model_inputs(ds)
    assert U.shape == (4 * m.nu, ds.n)
    assert np.array_equal(U[m.nu:m.nu + 4, 10], r.data.inputs[:4, 41])


# ---- records with effects in forms of their own (slow) ------------------------------------------
def _identify_60s(P, wrench=None, seed=11, **kw):
    r = record(P, duration=60.0, rate=100.0, wrench=wrench, seed=seed, **kw)
    ds = decimate(r.data, 4)
    # a generous budget: these tests judge the verdict; the time is measured in benchmarks/bench_ident.py
    return identify(ds, P, IdentOptions(time_budget=900.0), sigma=r.sigma)


def _honest(res, right: tuple[str, ...], words: tuple[str, ...] = ()):
    """The verdict names the right effect (a library name in ``right``, or a discovered term whose
    words name its physics), or is honestly unexplained; never a confident wrong name."""
    names = [a["name"] for a in res.accepted]
    print(f"VERDICT {res.verdict} {names} partial {[a['name'] for a in res.partial]} ({res.wall_time:.0f} s): "
          f"{res.reason}")
    assert res.verdict in ("effect_found", "unexplained_residual", "fit_failed")
    if res.verdict == "effect_found":
        assert names and all(n in right or (n.startswith("discovered") and any(w in n for w in words))
                             for n in names), names


@pytest.mark.slow
def test_damaged_propeller(P):
    res = _identify_60s(P, weak_rotor(3, 0.75))
    _honest(res, ("rotor_efficiency",), ("rotor 3",))
    if res.verdict == "effect_found" and res.accepted[0]["name"] == "rotor_efficiency":
        a = res.accepted[0]["parameters"]
        eta = {p["name"]: p["estimate"] for p in a}
        assert eta["eta_3"] < min(eta["eta_1"], eta["eta_2"], eta["eta_4"]) - 0.1


@pytest.mark.slow
def test_payload_below_cg(P):
    # the truth is a weight without inertia: a downward force at a point under the CG. Less buoyancy acting
    # at a lower centre of buoyancy (buoyancy + cb_height) describes that wrench exactly, as does a payload
    _honest(_identify_60s(P, payload(0.15, 0.03)), ("payload", "cg_height", "buoyancy", "cb_height"))


@pytest.mark.slow
def test_tether(P):
    # out of the library: any library name would be a confident wrong explanation
    res = _identify_60s(P, tether())
    _honest(res, (), ("x_n", "spring", "tether"))


@pytest.mark.slow
def test_fast_tilt_commands_no_false_alarm(P):
    res = _identify_60s(P, None, tilt_hold=0.005, tilt_amp=0.08)
    assert res.verdict == "no_effect_needed", res.reason


def test_base_checks_of_a_discovered_model_are_relative_to_the_nominal_vehicle(P):
    """A discovered term's model is built at the fitted values of the fit it extends (a runaway base fit:
    damping x30 on the blind damaged-propeller record), so its own nominal values are not the user's. Its
    final fit back at the true nominal damping is a physical vehicle (the blind case was refused with
    'dL_surge x 0.0461'), and a final fit that stays at the runaway damping is not (it passed as x1)."""
    from types import SimpleNamespace

    from tjff_ocp.model import params_from_vector

    m0 = pipeline._model(P)
    names = list(m0.param_names)
    p_run = m0.p_nominal.copy()
    for n in ("dL_surge", "dL_sway", "dL_heave"):
        p_run[names.index(n)] *= 30.0
    m_run = pipeline._model(params_from_vector(P, p_run, m0.param_names))
    back = SimpleNamespace(p=m0.p_nominal.copy())      # the final fit at the nominal values
    stays = SimpleNamespace(p=p_run.copy())            # the final fit at the runaway values
    free = list(DEFAULT_FREE)
    # relative to the model's own (runaway) values: the wrong way round, both
    assert any("dL_surge x 0.0333" in r for r in pipeline._base_checks(back, m_run, free))
    assert pipeline._base_checks(stays, m_run, free) == []
    # relative to the nominal vehicle
    assert pipeline._base_checks(back, m_run, free, P) == []
    bad = pipeline._base_checks(stays, m_run, free, P)
    assert len(bad) == 1 and "dL_surge x 30" in bad[0] and "dL_heave x 30" in bad[0]


def test_slow_share_labels_a_slowly_coloured_residual():
    """The label of a residual that fails the whiteness test: the share of its variance slower than the test's
    1 s of lags is about dt / 1 s for white noise, most of it for a slow drift, and low for a fast colour."""
    rng = np.random.default_rng(1)
    n, dt = 450, 1 / 25
    white = rng.standard_normal(n)
    drift = 0.3 * white + np.cumsum(rng.standard_normal(n)) * 0.3            # a random walk: slow
    fast = white + 1.5 * np.sin(2 * np.pi * 3.0 * np.arange(n) * dt)          # coloured at 3 Hz: not slow
    sh = acceptance.slow_share([np.vstack([white, drift, fast])], dt, ("a", "b", "c"))
    assert sh["a"] < 0.06 and sh["b"] > 0.5 and sh["c"] < 0.06, sh
    wt = acceptance.whiteness([np.vstack([white, drift, fast])], dt, ("a", "b", "c"))
    assert wt["failed"] == ["b", "c"]
