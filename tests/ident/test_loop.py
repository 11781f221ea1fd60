"""The closed loop on synthetic data carrying an undeclared effect (truth forms differ from the library).

Default run (CI): a negative control, a horizontal current on IMU + depth data (structurally
unidentifiable there: refused, nothing else named), a refit that fails (verdict
``unexplained_residual``, never another name), buoyancy on IMU + depth, a collinear pair (CG height vs
CB height). The current on full-state data runs end to end in tests/ident/test_cli.py. The
per-effect cases on both sensor sets are ``slow``.
"""
import numpy as np
import pytest

from tjff_ocp.ident import pipeline
from tjff_ocp.ident.pipeline import IdentOptions, identify
from tjff_ocp.ident.synth import _SERVO_RATE_MAX, DEFAULT_VALUES, SynthConfig, pseudo_true, synthesize
from tjff_ocp.params import load_vehicle

#: Record length [s] and sample rate [Hz] of the default (CI) cases.
FAST = {"duration": 12.0, "rate": 20.0}
#: Record of the slow per-effect cases.
FULL = {"duration": 16.0, "rate": 25.0}


def run(effect, sensors="full_state", seed=1, rec=FAST, options=IdentOptions(), profile=None, values=None):
    cfg = SynthConfig(duration=rec["duration"], rate=rec["rate"],
                      effects=({effect: values or DEFAULT_VALUES[effect]} if effect else {}), sensors=sensors,
                      profile=profile or ("near_surface" if effect == "surface_loss" else "deep"), seed=seed)
    r = synthesize(cfg)
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    res = identify(r.data, load_vehicle(), options, sigma=sig)
    return r, res


def test_negative_control_accepts_nothing():
    r, res = run(None, options=IdentOptions(max_effects=1))
    assert res.verdict == "no_effect_needed", res.log
    assert res.accepted == [] and res.collinear == []
    # the nominal model is at the noise floor on held-out data
    assert np.all(res.after.rmse_k / res.after.noise < 1.5)
    assert np.all(res.after.rmse_free / res.after.noise < 1.5)


def test_current_on_imu_depth_is_refused_not_misnamed():
    """A horizontal current acts only through the velocity relative to the water; without body
    velocities or horizontal position a shift of the (unmeasured) initial velocity absorbs it exactly."""
    r, res = run("current", "imu_depth", rec={"duration": 10.0, "rate": 20.0}, options=IdentOptions(max_effects=1))
    first = {s["name"]: s for s in res.ranking[0]}
    assert {"vc_n", "vc_e"} <= set(first["current"]["unidentifiable_params"])
    assert first["current"]["relative_sensitivity"][0] < 1e-3 and first["current"]["relative_sensitivity"][1] < 1e-3
    # nothing else gets the name of the current
    assert all(a["name"] == "current" and [p["name"] for p in a["parameters"]] == ["vc_d"] for a in res.accepted)
    assert res.verdict in ("unexplained_residual", "no_effect_needed", "effect_found")
    if res.verdict == "unexplained_residual":
        assert res.unexplained["dofs"]


def test_failed_refit_gives_unexplained_not_another_name(monkeypatch):
    """If the best-ranked candidate cannot be fitted, the loop does not fall back to the next one."""
    real = pipeline.fit_output_error

    def failing(model, data, free, p0, segments, sigma, **kw):
        res = real(model, data, free, p0, segments, sigma, **{**kw, "max_iter": 1 if kw.get("label", "").startswith(
            "fit[+") else kw.get("max_iter", 60)})
        if kw.get("label", "").startswith("fit[+"):
            res.success, res.status = False, "Maximum_Iterations_Exceeded"
        return res

    monkeypatch.setattr(pipeline, "fit_output_error", failing)
    # discovery beyond the library off: this is about the library's own fallback (tests/ident/test_discovery.py)
    r, res = run("current", "full_state", options=IdentOptions(max_effects=1, discover=False))
    assert res.ranking[0][0]["name"] == "current"
    assert res.verdict == "unexplained_residual" and res.accepted == []
    assert res.unexplained["failed_refit"]["name"] == "current"
    assert {"surge", "sway"} & set(res.unexplained["dofs"])
    assert res.unexplained["channels"][0]["correlated_with"]


def _named_truth(r, res, effect, truth=None):
    """The reference values for the effect named first: the synthetic servo is rate limited
    (synth._SERVO_RATE_MAX), so ``servo_rate_limit`` is its right name too, judged against the injected time
    constant and the true limit (``servo_lag`` against the first-order equivalent)."""
    name = res.accepted[0]["name"] if res.accepted else None
    if effect == "servo_lag" and name == "servo_rate_limit":
        return {"tau_servo": r.truth[effect]["injected_tau"], "k_servo": 1.0 / _SERVO_RATE_MAX}
    assert name == effect, res.log
    return r.truth[effect] if truth is None else truth


def _check_effect(r, res, effect, ci_rel=0.0, factor=2.5, ci_abs=0.0, truth=None):
    """Named first, CI covers the truth (or its library equivalent, or ``truth`` if given) within
    ``ci_rel`` of it (plus ``ci_abs``), held-out k-step error at most ``factor`` times the noise floor
    and lower than before."""
    assert res.verdict == "effect_found", res.log
    truth = _named_truth(r, res, effect, truth)
    for p in res.accepted[0]["parameters"]:
        if p["name"] in truth:
            lo, hi = p["ci95"]
            v = truth[p["name"]]
            tol = ci_rel * abs(v) + ci_abs
            assert lo - tol <= v <= hi + tol, (p, v)
    k_after = res.after.rmse_k / res.after.noise
    k_before = res.before.rmse_k / res.before.noise
    assert np.max(k_after) < factor and np.max(k_after) < np.max(k_before)


def _summary(effect, sensors, r, res, label=None):
    """One line of the per-effect table (shown by ``pytest -rA``)."""
    f = lambda tab, kind: float(np.max(getattr(tab, f"rmse_{kind}") / tab.noise))
    est = "; ".join(f"{a['name']}: " + ", ".join(f"{p['name']} {p['estimate']:.5g} [{p['ci95'][0]:.5g}, {p['ci95'][1]:.5g}]"
                                               for p in a["parameters"]) for a in res.accepted)
    print(f"TABLE {label or effect} {sensors}: {res.verdict}; {est or '-'}; truth {r.truth.get(effect)}; "
          f"unexplained {res.unexplained.get('dofs')}; k-step {f(res.before, 'k'):.3g} -> {f(res.after, 'k'):.3g}; "
          f"free {f(res.before, 'free'):.3g} -> {f(res.after, 'free'):.3g}")
    # which candidates each round refitted (the ranking's top_k) and what it accepted
    print(f"REFITS {label or effect} {sensors}: " + " | ".join(
        m.split("trace:", 1)[1].strip() for m in res.log
        if "refit +" in m or "nominal base parameters" in m or "trace: accepted" in m))


def test_buoyancy_imu_depth():
    r, res = run("buoyancy", "imu_depth", rec=FULL, options=IdentOptions(max_effects=1))
    _check_effect(r, res, "buoyancy", ci_rel=0.05)


def test_a_physically_negligible_refit_is_not_accepted():
    """The relevance rule: the buoyancy record again, with the size an accepted estimate must reach
    raised to 20 x the library's 5 mL (the injected 40 mL is 8 x). The refit still lowers the
    held-out error, but it is reported as negligible, never accepted as an effect."""
    r, res = run("buoyancy", "imu_depth", rec=FULL, options=IdentOptions(max_effects=1, min_relevance=20.0))
    assert res.accepted == [], res.log
    neg = [x for x in res.refused if x["reason"].startswith("physically negligible")]
    assert [x["name"] for x in neg][:1] == ["buoyancy"], res.refused
    assert neg[0]["estimate"]["V"] == pytest.approx(load_vehicle().volume + DEFAULT_VALUES["buoyancy"][0], rel=2e-3)
    assert res.verdict == "unexplained_residual"


def test_surface_loss_reach_is_profiled_in_the_ranking_and_tabulated_in_the_refit():
    """The reach of the surface loss is undefined at zero loss: the ranking profiles it over its grid
    (p-value corrected for the grid), the refit holds it at each grid value, then fits the depth
    profile as a table started on the best held profile; the node values come out near their
    equation-error equivalents."""
    r, res = run("surface_loss", options=IdentOptions(max_effects=1, candidates=("surface_loss", "buoyancy",
                                                                                 "rotor_lag")))
    assert res.verdict == "effect_found" and res.accepted[0]["name"] == "surface_loss", res.log
    s = next(x for x in res.ranking[0] if x["name"] == "surface_loss")
    assert s["params"] == ["c_surface"] and set(s["shape"]) == {"L_surface"}
    assert len(s["shape_profile_train_gain"]) == 6 and s["p_value"] < 1e-2
    assert any("L_surface held at" in m and "; best " in m for m in res.log)
    assert any("tabulated refit from the held profile" in m for m in res.log)
    est = {p["name"]: p["estimate"] for p in res.accepted[0]["parameters"]}
    eq = r.truth["surface_loss"]
    assert sorted(est) == [f"cs_{k}" for k in range(5)]
    for k in range(5):
        assert est[f"cs_{k}"] == pytest.approx(eq[f"cs_{k}"], rel=0.05, abs=0.005)
    k_after, k_before = res.after.rmse_k / res.after.noise, res.before.rmse_k / res.before.noise
    assert np.max(k_after) < 0.2 * np.max(k_before)


def test_collinear_pair_is_reported_not_guessed():
    """On quasi-static data (slow excitation) a buoyancy excess and a missing mass enter the ranking's
    linearization only as B - W: the buoyancy and payload candidates are nearly the same direction. Both are
    refitted; the loop names one of them only if the other's held-out cost is higher by min_gain on the split
    and on every cross-validation fold (here the volume: the truth), otherwise it reports the pair. Never a
    unique payload for a buoyancy error."""
    cfg = SynthConfig(duration=16, rate=20, effects={"buoyancy": DEFAULT_VALUES["buoyancy"]}, seed=1,
                      rotor_bandwidth=0.4, tilt_bandwidth=0.3)
    r = synthesize(cfg)
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    res = identify(r.data, load_vehicle(), IdentOptions(max_effects=1), sigma=sig)
    a = res.accepted[0]
    assert res.verdict == "effect_found" and a["name"] in ("buoyancy", "payload"), res.log
    pairs = [set(c["candidates"]) for c in res.collinear]
    if a["attribution"] == "ambiguous":
        assert {"buoyancy", "payload"} in pairs and a["ambiguous_with"] in ("buoyancy", "payload")
        assert "V" in a["identified_combination"] and "m" in a["identified_combination"]
        c = res.collinear[0]
        assert c["canonical_correlation"] > 0.95 and "not distinguishable on this record" in c["note"]
    else:
        assert a["name"] == "buoyancy" and pairs == [], res.log
        won = a["named_over_rival"]
        assert won["rival"] == "payload" and won["heldout_cost"][1] > 1.05 * won["heldout_cost"][0]
        mine, theirs = (np.array(f) for f in won["fold_costs"])
        assert mine.size == 3 and np.all(theirs > 1.05 * mine)
        V = next(p for p in a["parameters"] if p["name"] == "V")
        assert V["estimate"] == pytest.approx(r.truth["buoyancy"]["V"], rel=5e-3)


@pytest.mark.slow
def test_cg_height_and_cb_height_are_told_apart_on_dynamic_data():
    """The CG height also enters the rigid-body inertia (M_RB, C_RB): with dynamic excitation the
    data separate it from the CB height, so it is named (not reported as a collinear pair)."""
    r, res = run("cg_height", "full_state", rec=FULL, options=IdentOptions(max_effects=1))
    _summary("cg_height", "full_state", r, res)
    _check_effect(r, res, "cg_height", ci_rel=0.02)
    assert res.accepted[0]["attribution"] == "unique" and res.collinear == []


# ---- per effect, both sensor sets (slow) ------------------------------------------------------
#: (effect, sensors) -> (CI tolerance relative to the reference value, k-step factor bound, absolute CI
#: tolerance, reference). The reference is ``truth`` (``r.truth``: the true value, or for the lags the
#: first-order equivalent of the true actuator) or ``pseudo_true`` (the truth is speed-dependent and has
#: no single library value: what the estimator converges to on the noise-free record of the same
#: excitation, :func:`tjff_ocp.ident.synth.pseudo_true`; it must also lie within PSEUDO_TRUE_REL of the
#: equation-error equivalent ``r.truth``, so that the named parameter is the physical quantity).
#: Effects not listed must end honestly (the right name first, or unexplained_residual with a
#: signature), never with a wrong name.
TRACEABLE = {
    # the true vertical current is a +-5 mm/s oscillation: its constant equivalent is defined to ~3 mm/s
    ("current", "full_state"): (0.05, 2.5, 0.003),
    ("buoyancy", "full_state"): (0.05, 2.5),
    ("buoyancy", "imu_depth"): (0.05, 2.5),
    # two-pole rotor (3.6 ms ESC pole): the yaw channel resolves what a first-order lag leaves
    ("rotor_lag", "full_state"): (0.01, 4.0),
    ("rotor_lag", "imu_depth"): (0.01, 4.0),
    ("servo_lag", "full_state"): (0.05, 4.0),      # vs the first-order equivalent of the rate-limited servo
    ("servo_lag", "imu_depth"): (0.05, 4.0),
    ("cg_offset", "full_state"): (0.02, 2.5),      # the moved battery also changes the inertia (not in the library)
    ("cg_offset", "imu_depth"): (0.02, 2.5),
    ("coupled_damping", "full_state"): (0.02, 3.0, 0.0, "pseudo_true"),
    ("coupled_damping", "imu_depth"): (0.02, 3.0, 0.0, "pseudo_true"),
    # blade-element momentum truth (a square-root open-water curve, not a polynomial) against the
    # library's curve to second order in J: no single true c2, so the pseudo-true value
    ("inflow_loss", "full_state"): (0.02, 3.0, 0.0, "pseudo_true"),
    ("inflow_loss", "imu_depth"): (0.02, 3.0, 0.0, "pseudo_true"),
    # quadratic ramp truth against the tabulated depth profile (nodes every 0.1 m): no single true
    # node value, so the pseudo-true one; 0.005 absolute for the nodes beyond the ramp's reach
    ("surface_loss", "full_state"): (0.02, 3.0, 0.005, "pseudo_true"),
    ("surface_loss", "imu_depth"): (0.02, 3.0, 0.005, "pseudo_true"),
}
#: Largest relative distance of a pseudo-true value from the equation-error equivalent.
PSEUDO_TRUE_REL = 0.15
#: Not traced to the floor but named first (the library form is too simple for the realistic truth:
#: the depth profile of the surface loss); the residual left must be reported, with its signature.
#: Values: the largest k-step factor after, relative to the exact model's on the same excitation and
#: depth profile (:func:`exact_model_floor`).
NAMED_FIRST: dict = {}

#: The record's truth has a form the library's candidate does not have, and what the candidate
#: cannot take stays above the verdict's noise floor even at the true base parameters and the
#: effect's reference value (docs/notes/s12-lib7.md): the rotor's 3.6 ms second (ESC) pole leaves
#: the yaw rate at 3.2-3.3 x noise, not white; the blade-element inflow curve 2.0 x with the yaw
#: rate not white; the quadratic depth ramp 2.1 x. Here the honest outcome is accepted in place of
#: ``effect_found``: ``unexplained_residual`` with yaw in its signature, never a wrong name, and a
#: best partial explanation, if any, that names this effect with its reference inside its interval.
FORM_LIMITED = {("rotor_lag", "full_state"), ("rotor_lag", "imu_depth"), ("inflow_loss", "full_state"),
                ("inflow_loss", "imu_depth"), ("surface_loss", "full_state")}

_FLOOR: dict = {}


def _check_honest_partial(r, res, effect, sensors, ci_rel, ci_abs, truth=None):
    """The honest outcome of a form-limited record (:data:`FORM_LIMITED`): unexplained, nothing
    accepted, yaw in the signature; where the effect was fitted as a best partial explanation, its
    estimates are the reference's (within the interval where one is given, else ``ci_rel`` of it,
    at least 2 %, plus ``ci_abs``)."""
    assert res.verdict == "unexplained_residual", res.log
    assert not res.accepted, res.log
    assert res.unexplained["dofs"] and res.unexplained["channels"], res.unexplained
    assert "yaw" in res.unexplained["dofs"], res.unexplained
    ref = r.truth[effect] if truth is None else truth
    mine = [e for e in res.partial if e["name"] == effect]
    print(f"TABLE {effect}: partial explanations {[e['name'] for e in res.partial]}")
    if (effect, sensors) != ("inflow_loss", "imu_depth"):   # there the base fit's heave damping takes it
        assert mine, res.partial
    for entry in mine:
        ci = {p["name"]: p["ci95"] for p in entry.get("fitted_parameters", [])}
        for n, est in entry.get("estimate", {}).items():
            if n not in ref:
                continue
            v = ref[n]
            tol = max(ci_rel, 0.02) * abs(v) + ci_abs
            if n in ci:
                assert ci[n][0] - tol <= v <= ci[n][1] + tol, (n, ci[n], v)
            else:
                assert abs(est - v) <= tol, (n, est, v)


def exact_model_floor(profile, sensors):
    """Largest held-out k-step factor (RMSE / noise) of the *exact* model on this profile: the same
    excitation and seed with no effect injected (truth = model), base parameters fitted. Near and
    through the surface it is above 1: the thrust of a rotor depends on its depth through its medium,
    so the error of the smoothed start depth grows over the 0.5 s prediction."""
    if (profile, sensors) not in _FLOOR:
        _, res0 = run(None, sensors, rec=FULL, profile=profile, options=IdentOptions(max_effects=0))
        _FLOOR[(profile, sensors)] = float(np.max(res0.before.rmse_k / res0.before.noise))
    return _FLOOR[(profile, sensors)]
EFFECT_CASES = [(e, s) for e in ("current", "buoyancy", "rotor_lag", "servo_lag", "cg_offset", "coupled_damping",
                                 "inflow_loss", "surface_loss") for s in ("full_state", "imu_depth")]


@pytest.mark.slow
@pytest.mark.parametrize("effect,sensors", EFFECT_CASES)
def test_every_library_effect(effect, sensors):
    r, res = run(effect, sensors, rec=FULL)
    _summary(effect, sensors, r, res)
    if (effect, sensors) in TRACEABLE:
        ci_rel, factor, ci_abs, ref = (TRACEABLE[(effect, sensors)] + (0.0, "truth"))[:4]
        truth = None
        if ref == "pseudo_true":
            truth = pseudo_true(r, effect)
            print(f"TABLE {effect} {sensors}: pseudo-true {truth}")
            for n, v in truth.items():
                eq = r.truth[effect][n]
                assert abs(v - eq) <= PSEUDO_TRUE_REL * abs(eq) + ci_abs, (n, v, eq)
        if (effect, sensors) in FORM_LIMITED and res.verdict != "effect_found":
            _check_honest_partial(r, res, effect, sensors, ci_rel, ci_abs, truth)
            return
        _check_effect(r, res, effect, ci_rel, factor, ci_abs, truth=truth)
        if effect == "surface_loss":
            floor = exact_model_floor("near_surface", sensors)
            print(f"TABLE {effect} {sensors}: exact-model floor {floor:.3g}, k-step after / floor "
                  f"{np.max(res.after.rmse_k / res.after.noise) / floor:.3g}")
    elif (effect, sensors) in NAMED_FIRST:
        assert res.verdict == "effect_found" and res.accepted[0]["name"] == effect, res.log
        truth = pseudo_true(r, effect)
        print(f"TABLE {effect} {sensors}: pseudo-true {truth}")
        _check_pseudo_true(res, r, effect, truth, ci_rel=0.01)
        k_after, k_before = res.after.rmse_k / res.after.noise, res.before.rmse_k / res.before.noise
        assert np.max(k_after) < 0.5 * np.max(k_before)
        floor = exact_model_floor("near_surface", sensors)
        print(f"TABLE {effect} {sensors}: exact-model floor {floor:.3g}, k-step after / floor "
              f"{np.max(k_after) / floor:.3g}")
        assert np.max(k_after) < NAMED_FIRST[(effect, sensors)] * floor
        assert "note" in res.unexplained and res.unexplained["dofs"] and res.unexplained["channels"]
    else:
        # honest: either the right name, or unexplained/no effect, never a wrong name first
        names = [a["name"] for a in res.accepted]
        assert not names or names[0] == effect or (effect, names[0]) == ("servo_lag", "servo_rate_limit"), res.log
        if res.verdict == "unexplained_residual":
            assert res.unexplained["dofs"] and res.unexplained["channels"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 3])
@pytest.mark.parametrize("effect,sensors", list(TRACEABLE))
def test_traceable_effects_on_other_seeds(effect, sensors, seed):
    """Other excitation phases and noise: the effect is named first and its CIs cover the same
    reference with the same tolerances; the k-step error at least halves, to below 5 x noise (the
    per-effect bounds of seed 1 are met in 25 of these 30 cases: the rotor lag ends at 3.8-4.3 x, the
    inflow loss at 3.9-4.1 x on seed 2; docs/notes/identification-history.md, "Per-effect results")."""
    ci_rel, factor, ci_abs, ref = (TRACEABLE[(effect, sensors)] + (0.0, "truth"))[:4]
    r, res = run(effect, sensors, seed=seed, rec=FULL)
    _summary(effect, f"{sensors}, seed {seed}", r, res)
    assert res.verdict == "effect_found", res.log
    truth = _named_truth(r, res, effect, pseudo_true(r, effect) if ref == "pseudo_true" else None)
    for p in res.accepted[0]["parameters"]:
        if p["name"] in truth:
            v = truth[p["name"]]
            tol = ci_rel * abs(v) + ci_abs
            assert p["ci95"][0] - tol <= v <= p["ci95"][1] + tol, (p, v)
    k_after, k_before = np.max(res.after.rmse_k / res.after.noise), np.max(res.before.rmse_k / res.before.noise)
    print(f"SEEDS {effect} {sensors} seed {seed}: k-step {k_before:.3g} -> {k_after:.3g} (seed-1 bound {factor})")
    assert k_after < 0.5 * k_before and k_after < 5.0


@pytest.mark.slow
def test_rotor_lag_with_a_slow_second_pole_is_named_but_leaves_a_reported_residual():
    """A 36 ms second pole (0.3 of 0.12 s) is not what a motor + ESC do, but it shows the limit: the
    first-order lag is still named first, and what it cannot take (yaw) is reported, not hidden."""
    r, res = run("rotor_lag", rec=FULL, values=(0.12, 0.3))
    _summary("rotor_lag", "full_state", r, res, label="rotor_lag(f=0.3)")
    assert res.verdict in ("effect_found", "unexplained_residual"), res.log
    if res.accepted:
        assert res.accepted[0]["name"] == "rotor_lag", res.log
    k_after = res.after.rmse_k / res.after.noise
    assert np.max(k_after) > 4.0          # the residual is real ...
    assert "note" in res.unexplained and res.unexplained["dofs"]   # ... and reported
    assert "yaw" in res.unexplained["dofs"]


def _named_value(entry: dict, name: str) -> float:
    """A parameter's estimate in an accepted effect or a best partial explanation (either layout)."""
    for p in entry.get("parameters", []):
        if p["name"] == name:
            return p["estimate"]
    return entry["estimate"][name]


@pytest.mark.slow
def test_rotor_lag_behind_a_staged_base_fit_is_judged_from_nominal():
    """The rotor-lag record on full state: the equation-error start looks like a damaged propeller (Kt x0.53), the
    staged base fit stops with thrust x0.25 and torque x0.05, and the ranking there puts no lag first (its best,
    cb_height, does not converge). The pair screening fits rotor_lag with the rotor efficiencies jointly with the
    base parameters from nominal; the efficiencies come out negligible, and rotor_lag alone is then judged by the
    pair's rules instead of being dropped unjudged. Its estimate is the first-order equivalent of the true
    two-pole rotor within 1 %; the first-order form leaves the yaw rate above the noise floor (about 3.3 x noise,
    even at the true value with the nominal base parameters: docs/notes/s12-lib7.md), so the verdict is
    ``effect_found`` only if that residual is gone, else ``unexplained_residual`` with rotor_lag as the labelled
    best partial explanation and yaw in the signature. Never another name."""
    r, res = run("rotor_lag", "full_state", rec=FULL)
    _summary("rotor_lag", "full_state", r, res, label="rotor_lag(staged base)")
    assert [a["name"] for a in res.accepted] in ([], ["rotor_lag"]), res.log
    named = res.accepted if res.verdict == "effect_found" else [p for p in res.partial if p["name"] == "rotor_lag"]
    assert res.verdict in ("effect_found", "unexplained_residual") and named, res.log
    assert _named_value(named[0], "tau_rotor") == pytest.approx(r.truth["rotor_lag"]["tau_rotor"], rel=0.01)
    if res.verdict == "unexplained_residual":
        assert "yaw" in res.unexplained["dofs"]
        assert all(p["label"].startswith("best partial explanation") for p in res.partial)


@pytest.mark.slow
def test_unexplained_residual_gives_signature():
    r, res = run("wave", rec=FULL)
    assert res.verdict == "unexplained_residual", res.log
    assert "heave" in res.unexplained["dofs"]


@pytest.mark.slow
@pytest.mark.parametrize("sensors", ["full_state", "imu_depth"])
def test_surface_loss_through_the_surface(sensors):
    """Rotors leaving and re-entering the water (``through_surface``): the loss is named first, the
    CIs of its magnitude and reach cover their pseudo-true values, nothing else is accepted, and the
    held-out k-step error falls by more than 5 x, to within 1.5 x the exact model's own floor on
    this profile (:func:`exact_model_floor`) and below 3 x noise."""
    r, res = run("surface_loss", sensors, rec=FULL, profile="through_surface")
    _summary("surface_loss", f"{sensors}, through_surface", r, res, label="surface_loss(through_surface)")
    assert res.verdict == "effect_found" and [a["name"] for a in res.accepted] == ["surface_loss"], res.log
    truth = pseudo_true(r, "surface_loss")
    print(f"TABLE surface_loss(through_surface) {sensors}: pseudo-true {truth}")
    _check_pseudo_true(res, r, "surface_loss", truth, ci_rel=0.02, ci_abs=0.005)
    k_after, k_before = res.after.rmse_k / res.after.noise, res.before.rmse_k / res.before.noise
    assert np.max(k_after) < 0.2 * np.max(k_before)
    floor = exact_model_floor("through_surface", sensors)
    print(f"TABLE surface_loss(through_surface) {sensors}: exact-model floor {floor:.3g}, k-step after / floor "
          f"{np.max(k_after) / floor:.3g}")
    assert np.max(k_after) < 1.5 * floor and np.max(k_after) < 3.0
    assert "note" in res.unexplained and res.unexplained["dofs"] and res.unexplained["channels"]


def _check_pseudo_true(res, r, effect, truth, ci_rel, ci_abs=0.0):
    """Every parameter's CI covers its pseudo-true value (within ``ci_rel`` of it plus ``ci_abs``),
    and the pseudo-true value lies within PSEUDO_TRUE_REL of the equation-error equivalent (plus
    ``ci_abs``)."""
    for p in res.accepted[0]["parameters"]:
        v = truth[p["name"]]
        tol = ci_rel * abs(v) + ci_abs
        assert p["ci95"][0] - tol <= v <= p["ci95"][1] + tol, (p, v)
        eq = r.truth[effect][p["name"]]
        assert abs(v - eq) <= PSEUDO_TRUE_REL * abs(eq) + ci_abs, (p["name"], v, eq)


def test_a_negligible_shape_candidate_is_not_profiled():
    """In deep water the surface loss is nil: with a negligible one-step estimate the refit holds the
    reach at the ranking's value and stops after that one fit (no grid of held fits, no singular free
    fit of the reach); with a large one-step estimate the grid is fitted and the reach stays fixed
    because the magnitude is negligible at every reach."""
    r = synthesize(SynthConfig(duration=FAST["duration"], rate=FAST["rate"], seed=1))
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    params = load_vehicle()
    model = pipeline._model(params)
    train, _ = pipeline.split_segments(r.data.n, 0.3)
    base = pipeline.fit_output_error(model, r.data, pipeline.DEFAULT_FREE, model.p_nominal, train, sig)
    eff = [("surface_loss", ("c_surface", "L_surface"))]
    for linear_size, n_fits_line in ((0.1, "not profiled"), (np.inf, "held at")):
        log = []
        m, f = pipeline._refit_profiled(params, eff, pipeline.DEFAULT_FREE, base.p, model, r.data, train, sig, False,
                                        "fit[+surface_loss]", log, False, {"L_surface": 0.27, "c_surface": 0.01},
                                        linear_size=linear_size)
        assert any(n_fits_line in line for line in log), log
        assert "L_surface" not in f.free and f.success
        assert abs(f.estimate[f.free.index("c_surface")]) < 0.02          # below its relevance scale
