"""The blind evaluation's independent truth simulator: it agrees with the model where no effect acts,
and each effect's wrench is the physics it claims (checked against hand-computed values)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle

from tjff_blind.score import Verdict, classify, kstep_error
from tjff_blind.truth import IMU_DEPTH, Effect, TruthConfig, simulate_record, truth_rhs


def _rzyx(phi, theta, psi):
    """Independent rotation: R_z(psi) R_y(theta) R_x(phi) as matrix products."""
    cx, sx, cy, sy, cz, sz = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@pytest.fixture(scope="module")
def setup():
    params = load_vehicle()
    model = build_model(params)
    rng = np.random.default_rng(4)
    x = np.zeros(16)
    x[:3] = [0.3, -0.2, 1.1]
    x[3:6] = rng.uniform(-0.3, 0.3, 3)
    x[6:12] = rng.uniform(-0.3, 0.3, 6)
    x[12:16] = np.deg2rad([95, 95, -95, -95]) + rng.uniform(-0.1, 0.1, 4)
    omega = np.array([20.0, 22.0, 25.0, 18.0])
    return params, model, x, omega


def _nudot(params, model, x, omega, effects, depth=1.0):
    cfg = TruthConfig(effects=tuple(effects), depth=depth, duration=10.0)
    rhs = truth_rhs(model, params, cfg, {e.name: e for e in effects}, 0.01)
    z = np.concatenate([x, omega])
    return np.array(rhs(2.0, z, omega, x[12:16], x[12:16], 0.0)).ravel()


def test_no_effect_is_the_model(setup):
    params, model, x, omega = setup
    zdot = _nudot(params, model, x, omega, [])
    xdot = np.array(model.f(x, np.concatenate([omega, np.zeros(4)]))).ravel()
    np.testing.assert_allclose(zdot[:16], xdot, rtol=0, atol=1e-12)


def test_tether_is_a_spring_damper_in_ned(setup):
    params, model, x, omega = setup
    k, c, dx = 1.3, 0.4, 1.0
    d0 = _nudot(params, model, x, omega, [])
    d1 = _nudot(params, model, x, omega, [Effect("tether", {"k": k, "c": c, "dx": dx}, in_library=False)], depth=1.0)
    M = np.array(model.terms["M"](x))
    w = M @ (d1[6:12] - d0[6:12])          # the wrench the hook added, body frame
    R = _rzyx(*x[3:6])
    F_n = -k * (x[:3] - np.array([dx, 0.0, 1.0])) - c * (R @ x[6:9])
    np.testing.assert_allclose(w[:3], R.T @ F_n, atol=1e-10)
    np.testing.assert_allclose(w[3:], 0.0, atol=1e-10)      # attached at the body origin: no moment


def test_damaged_prop_removes_its_share_of_one_rotor(setup):
    params, model, x, omega = setup
    eta, j = 0.7, 2
    d0 = _nudot(params, model, x, omega, [])
    d1 = _nudot(params, model, x, omega, [Effect("damaged_prop", {"rotor": j + 1, "eta": eta})])
    M = np.array(model.terms["M"](x))
    w = M @ (d1[6:12] - d0[6:12])
    # rotor j alone: thrust T_j along d_j at r_j, reaction torque; from the model's own thrust output
    T = np.array(model.output("thrust")(x, np.concatenate([omega, np.zeros(4)]))).ravel()
    a = np.deg2rad([45, 225, -45, 135])[j]
    r = params.arm_length * np.array([np.cos(a), np.sin(a), 0.0])
    e_arm = r / np.linalg.norm(r)
    b = x[12 + j]
    d = np.sin(b) * np.cross([0, 0, 1.0], e_arm) - np.cos(b) * np.array([0, 0, 1.0])
    F = T[j] * d
    np.testing.assert_allclose(w[:3], -(1 - eta) * F, atol=1e-9)
    # the moment: r x F plus the reaction torque s_j Q_j along d (errata 6)
    Q = np.array(model.output("rotor_torque")(x, np.concatenate([omega, np.zeros(4)]))).ravel()
    np.testing.assert_allclose(w[3:], -(1 - eta) * (np.cross(r, F) + params.spin[j] * Q[j] * d), atol=1e-9)


def test_payload_adds_its_weight_at_rest(setup):
    params, model, x, omega = setup
    xs = x.copy()
    xs[6:12] = 0.0                           # at rest: no centripetal terms
    m_p, dz = 0.15, 0.03
    d0 = _nudot(params, model, xs, omega, [])
    d1 = _nudot(params, model, xs, omega, [Effect("payload", {"m": m_p, "dz": dz})])
    M = np.array(model.terms["M"](xs))
    r_p = np.asarray(params.r_g) + [0, 0, dz]
    S = np.array([[0, -r_p[2], r_p[1]], [r_p[2], 0, -r_p[0]], [-r_p[1], r_p[0], 0]])
    M_p = m_p * np.block([[np.eye(3), -S], [S, -S @ S]])
    w = (M + M_p) @ d1[6:12] - M @ d0[6:12]
    W_b = _rzyx(*xs[3:6]).T @ np.array([0, 0, m_p * 9.81])
    np.testing.assert_allclose(w[:3], W_b, atol=1e-10)
    np.testing.assert_allclose(w[3:], np.cross(r_p, W_b), atol=1e-10)


def test_hull_compression_loses_buoyancy_with_depth_at_the_cb(setup):
    """Deeper than the reference depth, the compressed hull displaces less: rho g V kappa (z - z_ref) more
    downward force (NED) at the centre of buoyancy."""
    params, model, x, omega = setup
    kappa, depth = 0.08, 0.9                 # x[2] = 1.1: 0.2 m below the reference depth
    d0 = _nudot(params, model, x, omega, [], depth=depth)
    d1 = _nudot(params, model, x, omega, [Effect("hull_compression", {"kappa": kappa}, in_library=False)], depth=depth)
    M = np.array(model.terms["M"](x))
    w = M @ (d1[6:12] - d0[6:12])
    F_b = _rzyx(*x[3:6]).T @ np.array([0, 0, params.rho_water * 9.81 * params.volume * kappa * (x[2] - depth)])
    np.testing.assert_allclose(w[:3], F_b, atol=1e-10)
    np.testing.assert_allclose(w[3:], np.cross(np.asarray(params.r_b), F_b), atol=1e-10)
    assert F_b @ _rzyx(*x[3:6]).T[:, 2] > 0          # pushes down (NED +z): less buoyancy deeper


def test_yaw_cable_twists_back_about_the_vertical(setup):
    params, model, x, omega = setup
    k, psi0 = 0.15, -0.1
    d0 = _nudot(params, model, x, omega, [])
    d1 = _nudot(params, model, x, omega, [Effect("yaw_cable", {"k": k, "psi0": psi0}, in_library=False)])
    w = np.array(model.terms["M"](x)) @ (d1[6:12] - d0[6:12])
    np.testing.assert_allclose(w[:3], 0.0, atol=1e-10)
    np.testing.assert_allclose(w[3:], _rzyx(*x[3:6]).T @ np.array([0, 0, -k * (x[5] - psi0)]), atol=1e-10)


def test_out_of_library_draws_cover_every_form_and_both_sensor_sets():
    from tjff_blind.run import EXTRA_DRAWS, SENSORS, draw_out_of_library

    cases = draw_out_of_library(8, 3)
    assert [c["effects"][0].name for c in cases] == list(EXTRA_DRAWS) * 2
    assert not any(c["effects"][0].in_library for c in cases)
    assert {c["sensors"] for c in cases} == set(SENSORS) and min(c["id"] for c in cases) >= 2000


@pytest.mark.parametrize("excitation", ["multisine", "steps", "doublets"])
def test_records_are_bounded_and_the_nominal_model_predicts_them(excitation):
    rec = simulate_record(TruthConfig(duration=5.0, excitation=excitation, seed=11, sensors="imu_depth"))
    assert set(IMU_DEPTH) <= set(rec.columns) and "x" not in rec.columns
    assert np.abs(rec.x_true[3:5]).max() < 0.8
    assert 0.5 < rec.x_true[2].min() and rec.x_true[2].max() < 1.5
    # the model predicts a no-effect record to the truth's integration error, far below the noise
    assert kstep_error(None, rec) < 1e-3
    # and misses a rotor lag by many noise units
    lag = simulate_record(TruthConfig(duration=5.0, excitation=excitation, seed=11,
                                      effects=(Effect("rotor_lag", {"tau": 0.15}),)))
    assert kstep_error(None, lag) > 5.0


def test_classify():
    none = ()
    assert classify(none, Verdict(0, "no_effect_needed", (), ())) == "right"
    assert classify(none, Verdict(0, "unexplained_residual", (), ())) == "false_alarm"
    assert classify(("tether",), Verdict(0, "effect_found", ("coupled_damping",), ("",))) == "wrong_confident"
    assert classify(("tether",), Verdict(0, "unexplained_residual", (), ())) == "right"
    tether_words = "force along x_n proportional to x_n - 1 m: -1.1 N/m, like a spring or tether pulling toward x_n = 1 m"
    assert classify(("tether",), Verdict(0, "effect_found", ("discovered: x",), (tether_words,))) == "right"
    # a discovered term of other physics is a confident wrong explanation, however close its axis
    for words in ("constant force along x_n: 0.3 N, like a bias or steady push",
                  "force along x_n proportional to x_n: 0.8 N/m, pushing away from x_n = 1 m (unstable, unusual)"):
        assert classify(("tether",), Verdict(0, "effect_found", ("discovered: x",), (words,))) == "wrong_confident"
    assert classify(("drift_force",), Verdict(0, "effect_found", ("discovered: x",), ("constant force along x_n",))) \
        == "wrong_confident"
    assert classify(("hull_compression",), Verdict(0, "effect_found", ("discovered: x",), (
        "force along z_n proportional to z_n - 1 m: 0.9 N/m, pushing away from z_n = 1 m (unstable, unusual)",))) == "right"
    assert classify(("yaw_cable",), Verdict(0, "effect_found", ("rotor_offset",), ("",))) == "wrong_confident"
    assert classify(("yaw_cable",), Verdict(0, "unexplained_residual", (), ())) == "right"
    assert classify(("rotor_lag",), Verdict(0, "effect_found", ("rotor_lag",), ("",))) == "right"
    assert classify(("rotor_lag", "cg_shift"), Verdict(0, "effect_found", ("rotor_lag",), ("",))) == "honest_unexplained"
    assert classify(("rotor_lag",), Verdict(0, "no_effect_needed", (), ())) == "missed"
    assert classify(("rotor_lag",), Verdict(1, "none", (), ())) == "failed"
    # an effect the sensors cannot see, stated as such with the verdict, is the honest answer; not stated, a miss
    assert classify(("current",), Verdict(0, "no_effect_needed", (), (), ("current",))) == "unobservable_stated"
    assert classify(("current",), Verdict(0, "no_effect_needed", (), (), ("cg_offset",))) == "missed"
    assert classify(("current", "servo_lag"), Verdict(0, "effect_found", ("servo_lag",), ("",), ("current",))) \
        == "unobservable_stated"
    assert classify(("current", "servo_lag"), Verdict(0, "effect_found", ("servo_lag",), ("",), ())) \
        == "honest_unexplained"
    # a stated unobservable effect does not excuse a wrong name
    assert classify(("current",), Verdict(0, "effect_found", ("payload",), ("",), ("current",))) == "wrong_confident"


def test_blind_generator_is_independent_of_ident():
    """The truth, its scoring and the runner import nothing of tjff_ocp.ident (nor ident/synth.py): the
    estimator cannot pass by sharing the generator's assumptions. The harnesses that run the estimator's own
    code on the truth's records in-process, as the tests do (coverage.py: the interval coverage; triple_cost.py:
    the triple screening's CPU), are the modules that import tjff_ocp.ident, and no other module imports them."""
    import ast
    harnesses = {"coverage.py", "triple_cost.py"}
    files = sorted(Path(sys.modules["tjff_blind"].__file__).parent.glob("*.py"))
    assert harnesses <= {f.name for f in files}
    for f in files:
        tree = ast.parse(f.read_text())
        mods = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        mods += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        if f.name in harnesses:
            continue
        assert not [m for m in mods if m.startswith("tjff_ocp.ident") or m.endswith("synth")], f.name
        assert not [m for m in mods if m.split(".")[-1] + ".py" in harnesses], f.name


def test_blind_draws_cover_effects_excitations_and_sensor_sets():
    """12 cases of seed 7 (and of another seed) draw every effect kind, the negative control, two
    combinations, all three excitation families and both sensor sets, with randomized magnitudes."""
    from tjff_blind.run import COMBOS, DRAWS, EXCITATIONS, SENSORS, draw_cases

    for seed in (7, 11):
        cases = draw_cases(12, seed)
        kinds = {"+".join(e.name for e in c["effects"]) or "none" for c in cases}
        assert kinds == set(DRAWS) | {"+".join(c) for c in COMBOS}
        assert {c["excitation"] for c in cases} | {c["excitation_unseen"] for c in cases} == set(EXCITATIONS)
        assert {c["sensors"] for c in cases} == set(SENSORS)
    a = {c["id"]: c for c in draw_cases(12, 7)}
    b = {c["id"]: c for c in draw_cases(12, 11)}
    assert a[2]["effects"][0].values != b[2]["effects"][0].values        # magnitudes are drawn, not fixed


def test_negative_control_draws_cover_every_family_and_sensor_set():
    """The negative-control mode's draws: no effect, each excitation family with each sensor set once in
    six, independent record seeds, ids clear of the ordinary cases'."""
    from tjff_blind.run import EXCITATIONS, SENSORS, draw_negative

    cases = draw_negative(12, 100)
    assert all(c["effects"] == () and c["negative_control"] for c in cases)
    assert {(c["excitation"], c["sensors"]) for c in cases[:6]} == {(e, s) for e in EXCITATIONS for s in SENSORS}
    assert len({c["seed"] for c in cases}) == 12 and min(c["id"] for c in cases) >= 1000
    assert [c["seed"] for c in draw_negative(12, 101)] != [c["seed"] for c in cases]
    assert draw_negative(12, 100) == cases


@pytest.mark.slow
def test_blind_cases_get_no_confident_wrong_verdict(tmp_path):
    """The blind evaluation's negative control and an out-of-library tether (30 s records from the
    independent truth, through the command line): the control is `no_effect_needed`, the tether is
    never given a library name (it is `unexplained_residual` or a discovered term of its physics)."""
    from tjff_blind.run import draw_cases, run_case

    cases = {("+".join(e.name for e in c["effects"]) or "none"): c for c in draw_cases(12, 7)}
    for kind in ("none", "tether"):
        row = run_case(cases[kind], tmp_path, 30.0, 100.0, 900.0, [])
        assert row["class"] == "right", row
        assert row["class"] not in ("wrong_confident", "missed", "false_alarm")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["damaged_prop", "payload"])
def test_blind_static_faults_are_named(tmp_path, kind):
    """The blind evaluation's damaged propeller (IMU + depth) and payload below the CG (full state), 60 s
    at 100 Hz from the independent truth (seed 7): the base fit alone runs away (thrust at its bound, or
    heave damping x30), the first round's joint screening names the fault, and the augmented vehicle file
    predicts the unseen record at least 2 x better than the nominal one."""
    from tjff_blind.run import draw_cases, run_case

    case = next(c for c in draw_cases(12, 7) if "+".join(e.name for e in c["effects"]) == kind)
    row = run_case(case, tmp_path, 60.0, 100.0, 3000.0, ["--screen-static"])
    assert row["class"] == "right", row
    assert row["error_ratio"] >= 2.0, row


def test_blind_summary_counts_classes_and_skips_unknown_cpu_times():
    """The runner's summary: the confusion matrix counts each class, the right rate counts a stated
    unobservable effect as right, and a run without a CPU time (timeout, a kept report) is left out of the
    CPU median and maximum rather than turning them into NaN."""
    from tjff_blind.run import summarize

    def row(i, kind, cls, cpu):
        return {"id": i, "truth_kind": kind, "class": cls, "out_of_library": kind == "tether", "identify_wall_s": 10.0 * i,
                "identify_cpu_s": cpu, "error_ratio": float("nan")}

    s = summarize([row(0, "none", "right", 50.0), row(1, "tether", "right", 120.0),
                   row(2, "current", "unobservable_stated", float("nan")), row(3, "payload", "honest_unexplained", 210.0)])
    assert s["matrix"]["payload"]["honest_unexplained"] == 1 and s["matrix"]["none"]["right"] == 1
    assert s["right_rate"] == 0.75 and s["right_rate_strict"] == 0.5
    assert s["identify_cpu_s_max"] == 210.0 and s["identify_cpu_s_median"] == 120.0
    assert s["negative_control_right_rate"] == 1.0 and s["out_of_library_confident_wrong"] == 0


def test_cases_csv_round_trip(tmp_path):
    """A run stopped part way is summarized from its cases.csv: the rows read back as written."""
    from tjff_blind.run import read_cases_csv, summarize, write_cases_csv

    rows = [{"id": 1000, "truth_kind": "none", "class": "right", "out_of_library": False, "identify_wall_s": 14.5,
             "identify_cpu_s": 19.0, "error_ratio": float("nan"), "reason": 'a "quoted", comma reason'},
            {"id": 1001, "truth_kind": "none", "class": "false_alarm", "out_of_library": False, "identify_wall_s": 20.0,
             "identify_cpu_s": 21.0, "error_ratio": float("nan"), "reason": "held-out residual not white in r"}]
    write_cases_csv(rows, tmp_path / "cases.csv")
    back = read_cases_csv(tmp_path / "cases.csv")
    assert [r["id"] for r in back] == [1000, 1001] and back[0]["reason"] == rows[0]["reason"]
    assert back[1]["out_of_library"] is False and np.isnan(back[0]["error_ratio"])
    assert summarize(back)["negative_control_right_rate"] == 0.5


def test_sensor_set_can_be_forced_without_changing_the_draws():
    """``--sensors imu_depth``: every out-of-library case on IMU + depth, its effect, magnitudes, excitation and
    record seed those drawn for the seed (only the sensor set differs)."""
    from tjff_blind.run import draw_out_of_library, with_sensors

    cases = draw_out_of_library(8, 4)
    forced = with_sensors(cases, "imu_depth")
    assert [c["sensors"] for c in forced] == ["imu_depth"] * 8
    assert [c["sensors"] for c in cases].count("full_state") == 4          # the draws themselves are untouched
    for c, f in zip(cases, forced):
        assert {k: v for k, v in c.items() if k != "sensors"} == {k: v for k, v in f.items() if k != "sensors"}
    with pytest.raises(ValueError, match="sensors"):
        with_sensors(cases, "gps")


def test_triple_draws_combine_three_effects_and_leave_the_other_draws_alone():
    """benchmarks/blind/triples.py: three effects per case (TRIPLES in turn, both sensor sets), ids 3000 + i,
    reproducible from the seed; draw_cases' cases for a seed are what they were (its draws untouched)."""
    from tjff_blind.run import SENSORS, draw_cases
    from tjff_blind.triples import TRIPLES, draw_triples

    before = draw_cases(12, 7)
    cases = draw_triples(8, 21)
    assert [tuple(e.name for e in c["effects"]) for c in cases] == list(TRIPLES) * 2
    assert {c["sensors"] for c in cases} == set(SENSORS) and [c["id"] for c in cases] == list(range(3000, 3008))
    assert draw_triples(8, 21) == cases and [c["seed"] for c in draw_triples(8, 22)] != [c["seed"] for c in cases]
    assert draw_cases(12, 7) == before


def test_a_rotor_lag_with_an_esc_pole_is_the_exact_two_pole_response_of_the_logged_command():
    """``rotor_lag`` with ``tau_esc`` (s12-calib9): the rotor speed follows the ESC's first-order output, which
    follows the logged (sample-held) command: omega(s) / omega_cmd(s) = 1 / ((1 + tau_esc s)(1 + tau s)). The truth's
    rotor speed over 3 s of steps equals the exact discretization (matrix exponential per held sample) of that
    two-pole system, started at the hover trim, within 1e-6 of the command's range (RK4 at 1 kHz: about 3e-9 rad/s),
    and lags more than the one-pole lag alone."""
    from scipy.linalg import expm

    tau, tau_esc = 0.1, 0.03
    cfg = TruthConfig(effects=(Effect("rotor_lag", {"tau": tau, "tau_esc": tau_esc}),), duration=3.0, rate=100.0,
                      excitation="steps", seed=3)
    rec = simulate_record(cfg)
    one = simulate_record(TruthConfig(effects=(Effect("rotor_lag", {"tau": tau}),), duration=3.0, rate=100.0,
                                      excitation="steps", seed=3))
    cmd = rec.columns["omega_1"]
    A = np.array([[-1 / tau_esc, 0.0], [1 / tau, -1 / tau]])          # state (esc, omega)
    B = np.array([1 / tau_esc, 0.0])
    dt = 1.0 / cfg.rate
    Ad = expm(A * dt)
    Bd = np.linalg.solve(A, (Ad - np.eye(2)) @ B)
    s = np.full(2, rec.omega_true[0][0])                  # both poles start at the hover trim (the truth's start)
    om = np.zeros(cmd.size)
    for k in range(cmd.size):
        om[k] = s[1]
        s = Ad @ s + Bd * cmd[k]
    scale = np.ptp(cmd)
    assert scale > 10.0
    assert np.max(np.abs(rec.omega_true[0] - om)) < 1e-6 * scale
    # the second pole delays the response: the two-pole speed is further from the command than the one-pole one
    # (the same command sequence: the same seed, the closed loop differs only slightly)
    assert np.mean(np.abs(cmd - rec.omega_true[0])) > 1.1 * np.mean(np.abs(one.columns["omega_1"] - one.omega_true[0]))


def test_clopper_pearson_bounds_are_exact():
    """The one-sided 95 % bounds of the combined confusion matrix: at the lower bound, k or more successes in n
    have probability 0.05 (and at the upper one, k or fewer); all of n right gives 0.05^(1/n)."""
    from scipy.stats import binom

    from tjff_blind.run import clopper_pearson

    lo, hi = clopper_pearson(44, 48)
    assert abs(binom.sf(43, 48, lo) - 0.05) < 1e-9 and abs(binom.cdf(44, 48, hi) - 0.05) < 1e-9
    assert 0.81 < lo < 0.83 and 0.97 < hi < 0.98
    assert abs(clopper_pearson(78, 78)[0] - 0.05 ** (1 / 78)) < 1e-12 and clopper_pearson(78, 78)[1] == 1.0
    assert abs(clopper_pearson(0, 96)[1] - (1 - 0.05 ** (1 / 96))) < 1e-12 and clopper_pearson(0, 96)[0] == 0.0


def test_combined_runs_count_classes_per_sensor_set(tmp_path):
    """``--combine``: the matrix over several runs' cases.csv, each run labelled by its folder, the right and
    negative-control counts per sensor set, and an accepted effect less than 2 x better than nominal listed."""
    from tjff_blind.run import main, read_cases_csv, write_cases_csv

    def row(i, kind, sens, cls, ratio):
        return {"id": i, "truth": kind, "truth_kind": kind, "out_of_library": kind == "tether", "sensors": sens,
                "verdict": "effect_found", "accepted": "x", "class": cls, "identify_wall_s": 10.0,
                "identify_cpu_s": 5.0, "error_ratio": ratio}

    for name, sens, rows in [("s15f", "full_state", [row(0, "none", "full_state", "right", float("nan")),
                                                     row(1, "rotor_lag", "full_state", "right", 1.5)]),
                             ("s15i", "imu_depth", [row(0, "none", "imu_depth", "false_alarm", float("nan")),
                                                    row(1, "tether", "imu_depth", "wrong_confident", 3.0)])]:
        (tmp_path / name).mkdir()
        write_cases_csv(rows, tmp_path / name / "cases.csv")
    assert main(["--combine", str(tmp_path / "s15f" / "cases.csv"), str(tmp_path / "s15i" / "cases.csv"),
                 "--out", str(tmp_path / "all")]) == 0
    s = json.loads((tmp_path / "all" / "confusion.json").read_text())["summary"]
    assert s["sources"] == ["s15f", "s15i"] and s["runs"] == 4 and s["right"] == 2
    assert s["matrix"]["none"]["right"] == 1 and s["matrix"]["none"]["false_alarm"] == 1
    assert s["by_sensors"]["full_state"]["right"] == 2 and s["by_sensors"]["imu_depth"]["wrong_confident"] == 1
    assert s["negative_control_right"] == 1 and s["error_ratio_below_2"] == ["s15f case 1"]
    assert s["out_of_library_confident_wrong"] == 1
    assert "| all 4 | 2 | 0 | 0 | 0 | 1 | 1 | 0 |" in (tmp_path / "all" / "confusion.md").read_text()
    assert len(read_cases_csv(tmp_path / "s15i" / "cases.csv")) == 2
