"""Candidate handling in the loop: the start of a candidate that replaces base parameters, the physical
checks of per-rotor efficiencies, the effects a sensor set cannot see, and the first-round screening set."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.ident import acceptance, pipeline
from tjff_ocp.ident.candidates import LIBRARY, REPLACES, candidate
from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle


@pytest.fixture(scope="module")
def model():
    return build_model(load_vehicle())


def test_replaced_thrust_coefficient_moves_into_the_efficiencies(model):
    """A degenerate Kt_water of the current fit (x 0.3) is not frozen into the rotor_efficiency model:
    Kt_water goes back to nominal and every eta starts at 0.3 (the same thrust), inside its bounds."""
    names = model.param_names
    p = model.p_nominal.copy()
    i_kt, i_kq = names.index("Kt_water"), names.index("Kq_water")
    p[i_kt] *= 0.3
    p[i_kq] *= 0.5
    etas = candidate("rotor_efficiency").params
    out = pipeline.replaced_start(model, p, [("rotor_efficiency", etas)])
    assert out[i_kt] == model.p_nominal[i_kt] and out[i_kq] == model.p_nominal[i_kq]
    np.testing.assert_allclose([out[names.index(n)] for n in etas], 0.3, rtol=1e-12)
    # a factor beyond the efficiencies' bounds (0.05, 1.5) is clipped to them
    p[i_kt] = model.p_nominal[i_kt] * 0.01
    out = pipeline.replaced_start(model, p, [("rotor_efficiency", etas)])
    np.testing.assert_allclose([out[names.index(n)] for n in etas], 0.05)
    # candidates that replace nothing leave the start alone
    same = pipeline.replaced_start(model, p, [("payload", ("m",))])
    np.testing.assert_array_equal(same, p)
    assert REPLACES["rotor_efficiency"] == ("Kt_water", "Kq_water")


def test_efficiency_checks():
    """One damaged rotor (0.7) is physical; all four at 0.5 (thrust x0.5 beyond the x1.5 range of K_t) or
    one at 0.1 (below 0.2 of nominal) is not; the nominal (all 1) has nothing to check."""
    assert acceptance.efficiency_violation({"eta_1": 1.0, "eta_2": 0.7, "eta_3": 1.0, "eta_4": 1.0}) == []
    assert acceptance.efficiency_violation({f"eta_{i}": 1.0 for i in range(1, 5)}) == []
    why = acceptance.efficiency_violation({f"eta_{i}": 0.5 for i in range(1, 5)})
    assert len(why) == 1 and "mean rotor efficiency 0.5" in why[0]
    why = acceptance.efficiency_violation({"eta_1": 1.0, "eta_2": 0.1, "eta_3": 1.0, "eta_4": 1.0})
    assert len(why) == 1 and "eta_2 0.1" in why[0]


def test_base_checks_see_the_efficiencies(model):
    """_base_checks judges the efficiencies too (the thrust coefficient is nominal while they are free)."""
    p = model.p_nominal.copy()
    for i in range(1, 5):
        p[model.param_names.index(f"eta_{i}")] = 0.06
    fit = type("F", (), {"p": p})()
    why = " ".join(pipeline._base_checks(fit, model, pipeline.DEFAULT_FREE))
    assert "mean rotor efficiency 0.06" in why and "degenerate rotor efficiency" in why


def test_not_observable_lists_what_the_sensors_cannot_see():
    """From the first round's identifiability: a fully unidentifiable candidate with all its parameters,
    a partly identifiable one with the parameters it lacks; identifiable ones not at all."""
    ranking = [[{"name": "current", "identifiable": True, "unidentifiable_params": ["vc_n", "vc_e"]},
                {"name": "cg_offset", "identifiable": False, "unidentifiable_params": []},
                {"name": "rotor_lag", "identifiable": True, "unidentifiable_params": []}],
               [{"name": "servo_lag", "identifiable": False, "unidentifiable_params": []}]]
    out = pipeline.not_observable(ranking, "imu_depth")
    assert [o["name"] for o in out] == ["current", "cg_offset"]
    assert out[0]["params"] == ["vc_n", "vc_e"] and out[1]["params"] == ["x_G", "y_G"]
    assert all(o["sensor_set"] == "imu_depth" for o in out)
    assert pipeline.not_observable([], "full_state") == []


def test_screening_set_is_static_library_candidates():
    """The first-round screening fits candidates of the library that change the static balance (a fault
    or a mass property), never the lags or the current (which the base parameters cannot mimic)."""
    names = {c.name for c in LIBRARY}
    screened = {n for combo in pipeline.SCREEN_JOINT for n in combo}
    assert screened <= names
    assert ("rotor_efficiency",) in pipeline.SCREEN_JOINT
    assert ("payload", "cg_height") in pipeline.SCREEN_JOINT       # a payload is a mass and a lower CG
    assert not any(candidate(n).structural for n in screened)
    assert "current" not in screened


def test_servo_rate_limit_is_a_smooth_saturation_of_the_servo_lag():
    """The servo's rate: exactly the first-order lag without a limit; with a limit 1/k it is the lag for
    small errors and saturates at +-1/k for large ones (within 1 %), smooth in k (sensitivities exist)."""
    import casadi as ca

    from tjff_ocp.model.vehicle import servo_rate
    err = np.array([1e-3, 0.05, 0.2, 1.0, -1.0])
    tau, r_max = 0.1, 2.0
    lag = err / tau
    np.testing.assert_array_equal(np.array(ca.DM(servo_rate(ca.DM(err), tau, None))).ravel(), lag)
    lim = np.array(ca.DM(servo_rate(ca.DM(err), tau, 1.0 / r_max))).ravel()
    assert lim[0] == pytest.approx(lag[0], rel=1e-12)                        # small error: the lag
    assert abs(lim[3]) == pytest.approx(r_max, rel=0.01) and lim[4] == -lim[3]   # large: the limit
    assert np.all(np.abs(lim) <= np.minimum(np.abs(lag), r_max) + 1e-12)
    k = ca.SX.sym("k")
    dk = ca.Function("d", [k], [ca.jacobian(servo_rate(ca.DM(0.2), tau, k), k)])
    assert float(dk(0.5)) < 0                                                  # a tighter limit, a slower servo
    # the knee: where the first-order rate equals the limit, 2^(-1/32) = 0.979 of it (a 16th power gave 0.958 and
    # left a multisine record's pitch and yaw residual coloured at the true values: blind seed 14 case 5)
    corner = float(ca.DM(servo_rate(ca.DM(r_max * tau), tau, 1.0 / r_max)))
    assert corner == pytest.approx(r_max * 2 ** (-1 / 32), rel=1e-12) and corner > 0.975 * r_max


def test_servo_rate_limit_candidate_augments_and_writes_the_vehicle_file(model, tmp_path):
    """The candidate switches on the servo lag with a rate limit (k_servo = 1 / limit, from 3.3 rad/s); the
    augmented model's tilt rate saturates; the written vehicle file carries the limit in rad/s and loads."""
    from tjff_ocp.ident.candidates import augment_params
    from tjff_ocp.ident.report import augmented_vehicle_dict, write_vehicle
    from tjff_ocp.params import load_vehicle as load
    c = candidate("servo_rate_limit")
    assert c.structural == "servo" and c.params == ("tau_servo", "k_servo") and c.judged == ("k_servo",)
    aug = augment_params(load_vehicle(), ["servo_rate_limit"])
    assert aug.servo_lag == pytest.approx(0.05) and aug.servo_rate_limit == pytest.approx(1 / 0.3)
    m = build_model(aug)
    assert m.param_names[-2:] == ("tau_servo", "k_servo")
    x = np.zeros(len(m.state_names))
    x[12:16] = 1.6
    x[16:20] = 1.6 + np.array([0.001, 0.1, 1.0, -1.0])
    beta_dot = np.array(m.f(x, np.r_[np.full(4, 30.0), np.zeros(4)])).ravel()[12:16]
    assert beta_dot[0] == pytest.approx(0.001 / 0.05, rel=1e-6)
    np.testing.assert_allclose(np.abs(beta_dot[2:]), 1 / 0.3, rtol=0.01)
    d = augmented_vehicle_dict(None, aug, {"tau_servo": (0.11, 0.10, 0.12), "k_servo": (0.5, 0.45, 0.55)}, "rec.csv")
    assert d["actuators"]["servo_rate_limit"]["value"] == pytest.approx(2.0)
    assert d["actuators"]["servo_rate_limit"]["unit"] == "rad/s"
    path = write_vehicle(tmp_path / "v.yaml", d)
    back = load(path)
    assert back.servo_rate_limit == pytest.approx(2.0) and back.servo_lag == pytest.approx(0.11)


def test_a_rate_limit_without_a_servo_lag_is_refused(tmp_path):
    """servo_rate_limit limits the servo lag's rate: a vehicle file with the limit and no lag is an error."""
    import yaml

    from tjff_ocp.errors import ParameterFileError
    from tjff_ocp.params import DEFAULT_VEHICLE
    from tjff_ocp.params import load_vehicle as load
    d = yaml.safe_load(open(DEFAULT_VEHICLE))
    d["actuators"]["servo_rate_limit"] = {"value": 2.0, "unit": "rad/s", "source": "assumed"}
    d["actuators"].pop("servo_lag", None)
    p = tmp_path / "v.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ParameterFileError, match="servo_rate_limit"):
        load(p)


def test_rival_and_nested_candidates():
    """A payload and a buoyancy error are rivals (the same static imbalance, different physics) both ways; the
    servo lag is the rate-limited servo without its limit (its parameters a subset), the simpler form."""
    from tjff_ocp.ident.candidates import RIVALS, SIMPLER, simpler_form
    for a, bs in RIVALS.items():
        assert all(a in RIVALS[b] for b in bs)
    assert RIVALS["payload"] == ("buoyancy",)
    for complex_, simple in SIMPLER.items():
        assert set(candidate(simple).params) < set(candidate(complex_).params)
        assert candidate(simple).structural == candidate(complex_).structural
    assert simpler_form("servo_rate_limit") == "servo_lag" and simpler_form("payload") == ""


def test_buoyancy_and_payload_are_the_same_static_force_but_not_the_same_dynamics():
    """A volume change dV (no mass) and a mass dm = rho dV give the same net force at rest, but the mass also
    enters M_RB: the heave acceleration for the same thrust differs by dm / (m + m_A, heave) (what lets the data
    name one of them)."""
    p = load_vehicle()
    dV = -2.5e-5
    dm = -p.rho_water * dV                                # 25 g: the same weight excess
    mb, mp = build_model(p.replace(volume=p.volume + dV)), build_model(p.replace(mass=p.mass + dm))
    x = np.zeros(16)
    x[2] = 1.0                                            # 1 m deep, level, at rest, tilts 0 (thrust up)
    rest = np.zeros(8)
    nb, npay = (np.array(m.f(x, rest)).ravel()[6:12] for m in (mb, mp))
    m_heave = p.mass + float(np.asarray(p.added_mass, float)[2, 2])      # rigid-body and added mass in heave
    assert nb[2] == pytest.approx(npay[2], rel=2 * dm / m_heave) and abs(nb[2]) > 0.01
    u = np.r_[np.full(4, 400.0), np.zeros(4)]
    db = np.array(mb.f(x, u)).ravel()[8] - nb[2]          # the thrust's part of the heave acceleration
    dp = np.array(mp.f(x, u)).ravel()[8] - npay[2]
    assert abs(db) > 0.5                                  # a real thrust
    # heavier: a slower response, by the ratio of the heave masses (within 10 % of the difference)
    assert db / dp - 1.0 == pytest.approx(dm / m_heave, rel=0.1)


def test_the_simpler_nested_form_is_judged_first_when_it_explains_as_well():
    """``pipeline._prefer_simpler``: the servo lag goes before the rate-limited servo when its held-out cost is
    within min_gain, or the rate limit does not pay the BIC's log(n) per extra parameter; not otherwise."""
    from types import SimpleNamespace as NS

    def trial(name, ho, train, k):
        return (ho, NS(name=name), None, NS(free=["a"] * k, cost=train, n_res=10000), None, None, None, 5.0)

    opts = pipeline.IdentOptions()
    log: list[str] = []
    # the limit lowers the held-out cost 2 % and the training cost by 3 (log(10000) = 9.2 per parameter): servo lag
    t = [trial("servo_rate_limit", 10.0, 1000.0, 2), trial("servo_lag", 10.2, 1003.0, 1)]
    assert [x[1].name for x in pipeline._prefer_simpler(t, opts, log, False)] == ["servo_lag", "servo_rate_limit"]
    # held-out 40 % lower and training cost lower by 500: the rate limit is named
    t = [trial("servo_rate_limit", 10.0, 1000.0, 2), trial("servo_lag", 14.0, 1500.0, 1)]
    assert [x[1].name for x in pipeline._prefer_simpler(t, opts, log, False)] == ["servo_rate_limit", "servo_lag"]
    # an order the simpler form already leads is kept; other candidates are not moved
    t = [trial("servo_lag", 9.0, 990.0, 1), trial("rotor_lag", 9.5, 995.0, 1), trial("servo_rate_limit", 10.0, 1000.0, 2)]
    assert [x[1].name for x in pipeline._prefer_simpler(t, opts, log, False)] == ["servo_lag", "rotor_lag",
                                                                                   "servo_rate_limit"]


def test_pair_screen_pool_and_valid_pairs():
    """The pair screening's pool (pipeline._pair_pool): the best-ranked eligible candidates, PAIR_POOL distinct
    slots (both servo forms in one), and the screened static set of lowest training cost; a pair never joins two
    forms of one actuator, a candidate and its nested form, or two rivals (pipeline._pair_valid)."""
    class S:
        def __init__(self, name):
            self.name = name
    elig = [S(n) for n in ("servo_rate_limit", "servo_lag", "current", "rotor_offset", "buoyancy")]
    state = {"screen_tries": [(("rotor_efficiency",), 9e6), (("payload", "cg_height"), 4e6), (("cg_offset",), 1e7)]}
    pool = pipeline._pair_pool(elig, state)
    assert pool == [("servo_rate_limit",), ("servo_lag",), ("current",), ("rotor_offset",), ("payload", "cg_height")]
    assert pipeline._pair_pool(elig, {})[-1] == ("rotor_offset",)
    assert not pipeline._pair_valid(("servo_rate_limit",), ("servo_lag",))
    assert not pipeline._pair_valid(("payload", "cg_height"), ("buoyancy",))
    assert not pipeline._pair_valid(("payload", "cg_height"), ("cg_height",))
    assert pipeline._pair_valid(("servo_rate_limit",), ("current",))
    assert pipeline._pair_valid(("payload", "cg_height"), ("servo_rate_limit",))
    assert pipeline._pair_valid(("rotor_lag",), ("servo_lag",))


def test_current_joins_the_pair_pool_when_the_damping_ran_away():
    """``current`` acts through the damping of the velocity relative to the water: at a base fit whose linear
    damping ran away upward its linearized held-out gain says nothing, so it is paired with every pool item
    (pipeline._current_pairs); not when the damping is plausible or ran away downward, not when it is not eligible
    (not observable, not significant), not twice when the ranking already put it in the pool."""
    from types import SimpleNamespace as NS

    names = ["Kt_water", "Kq_water", "dL_surge", "dL_sway", "dL_heave", "dL_yaw"]
    nom = np.array([1e-5, 2e-7, 0.5, 0.6, 0.4, 0.02])
    model0 = NS(param_names=names, p_nominal=nom)
    opts = pipeline.IdentOptions(free=tuple(names))
    elig = [NS(name=n) for n in ("servo_lag", "servo_rate_limit", "rotor_offset", "cg_height", "current")]
    items = [("servo_lag",), ("servo_rate_limit",), ("rotor_offset",), ("cg_height",), ("payload", "cg_height")]
    ran_up = NS(p=nom * np.array([1.0, 1.0, 8.4, 30.0, 30.0, 30.0]))
    got = pipeline._current_pairs(elig, items, ran_up, model0, opts)
    assert got == [(("current",), it) for it in items]
    # plausible damping (x2.9 is inside x3), or damping that shrank (x0.033): the ranking's order stands
    assert pipeline._current_pairs(elig, items, NS(p=nom * np.array([1.0, 1.0, 2.9, 2.9, 2.9, 2.9])), model0, opts) == []
    assert pipeline._current_pairs(elig, items, NS(p=nom * np.array([1.0, 1.0, 0.033, 1, 1, 1])), model0, opts) == []
    # a thrust that ran away alone does not bring it in (the actuator lags are paired then, _screen_pairs)
    assert pipeline._current_pairs(elig, items, NS(p=nom * np.array([0.07, 1.0, 1, 1, 1, 1])), model0, opts) == []
    # not eligible (IMU + depth: not observable), or already in the pool
    assert pipeline._current_pairs(elig[:-1], items, ran_up, model0, opts) == []
    assert pipeline._current_pairs(elig, items + [("current",)], ran_up, model0, opts) == []


def test_a_failed_refit_heading_for_a_negligible_effect():
    """pipeline._failed_negligible: a best-ranked refit that did not converge with its candidate's parameters within
    their relevance scale of the null value (a 3.7 ms servo lag; 10 ms is the scale) is no sign of a missing effect;
    one beyond it (a 50 ms lag, a 2 mm CG shift), or one whose estimate is missing or not finite, is."""
    from types import SimpleNamespace as NS

    model = NS(param_names=["x_G", "y_G"], p_nominal=np.array([0.0, 0.0]))
    opts = pipeline.IdentOptions()
    assert pipeline._failed_negligible({"name": "servo_lag", "estimate": {"tau_servo": 0.0037}}, model, opts)
    assert not pipeline._failed_negligible({"name": "servo_lag", "estimate": {"tau_servo": 0.05}}, model, opts)
    assert not pipeline._failed_negligible({"name": "servo_lag", "estimate": {"tau_servo": float("nan")}}, model, opts)
    assert not pipeline._failed_negligible({"name": "servo_lag", "estimate": {}}, model, opts)
    assert pipeline._failed_negligible({"name": "cg_offset", "estimate": {"x_G": 1e-4, "y_G": -2e-4}}, model, opts)
    assert not pipeline._failed_negligible({"name": "cg_offset", "estimate": {"x_G": 2e-3, "y_G": 0.0}}, model, opts)
