"""Combined effects and effect naming on records of the blind evaluation's independent truth (all ``slow``).

The records come from ``benchmarks/blind/truth.py`` (its own RK4, rate-limited servo, effect forms), 60 s at
100 Hz, with seeds that the blind benchmark (seed 7) does not draw. Forward selection ranks and refits every
remaining candidate on top of the accepted ones; an effect whose refit leaves the base parameters implausible
(because the other effect is still missing) is accepted tentatively and confirmed or rolled back; backward
elimination drops an effect the later ones make unnecessary. The controls: no effect stays
``no_effect_needed``, a single effect picks up no spurious second one.
"""
from __future__ import annotations

import numpy as np
import pytest

from blind_records import Effect, identify_truth, truth_record
from tjff_ocp.params import load_vehicle

pytestmark = pytest.mark.slow
P = load_vehicle()


def _est(res) -> dict[str, tuple[float, tuple[float, float]]]:
    return {p["name"]: (p["estimate"], tuple(p["ci95"])) for a in res.accepted for p in a["parameters"]}


def _within(est, truth, rel, name):
    """The estimate is within its 95 % interval of the truth or within ``rel`` of it."""
    v, (lo, hi) = est[name]
    assert lo <= truth <= hi or abs(v - truth) <= rel * abs(truth), (name, v, lo, hi, truth)


@pytest.mark.parametrize("sensors,excitation,seed,tau,dx,dy", [
    ("imu_depth", "steps", 34, 0.12, 3.0e-3, -2.5e-3),
    ("full_state", "multisine", 35, 0.09, -2.5e-3, 3.0e-3),
])
def test_rotor_lag_and_cg_shift_are_both_named(sensors, excitation, seed, tau, dx, dy):
    rec = truth_record([Effect("rotor_lag", {"tau": tau}), Effect("cg_shift", {"dx": dx, "dy": dy})], sensors,
                       excitation, seed)
    res = identify_truth(rec)
    names = sorted(a["name"] for a in res.accepted)
    assert res.verdict == "effect_found" and names == ["cg_offset", "rotor_lag"], (res.verdict, names, res.reason)
    est = _est(res)
    _within(est, tau, 0.03, "tau_rotor")
    _within(est, P.r_g[0] + dx, 0.15, "x_G")
    _within(est, P.r_g[1] + dy, 0.15, "y_G")
    assert not any("tentative" in a for a in res.accepted)


def _explained_by(res) -> list[dict]:
    """The effects the final model holds: accepted, or (``unexplained_residual``) the ones accepted on the way and
    labelled the best partial explanation (refused refits carry no ``parameters``)."""
    return [a for a in (res.accepted if res.verdict == "effect_found" else res.partial) if "parameters" in a]


def test_current_and_servo_lag_are_fitted_as_a_pair():
    """A water current with a rate-limited servo lag (full state, random steps): each single refit of round 1 fails
    a cross-validation fold while the other effect is missing (heave and yaw damping x30 in the base fit), so
    forward selection cannot start; the pair screening fits ``servo_rate_limit + current`` jointly from nominal (on
    another record one single refit may pass tentatively and the other effect follow in round 2: the same names). The
    truth's current varies by +-20 % over 45 s, which the constant current cannot follow, so the verdict is
    ``effect_found`` with both, or ``unexplained_residual`` with exactly the pair as the labelled best partial
    explanation (seed 8 case 11 of the blind benchmark: the latter); never another name."""
    V, chi, tau = 0.09, 1.3, 0.065
    rec = truth_record([Effect("current", {"V": V, "chi": chi}), Effect("servo_lag", {"tau": tau})], "full_state",
                       "steps", 39)
    res = identify_truth(rec)
    assert res.verdict in ("effect_found", "unexplained_residual"), (res.verdict, res.reason)
    pair = _explained_by(res)
    assert sorted(a["name"] for a in pair) == ["current", "servo_rate_limit"], ([a["name"] for a in pair], res.reason)
    if res.verdict == "effect_found":
        assert sorted(a["name"] for a in res.accepted) == ["current", "servo_rate_limit"]
    else:
        assert res.accepted == [] and "not white" in res.reason
    est = {p["name"]: (p["estimate"], tuple(p["ci95"])) for a in pair for p in a["parameters"]}
    _within(est, tau, 0.1, "tau_servo")
    _within(est, 0.5, 0.1, "k_servo")                       # the truth's servo: rate limit 2 rad/s
    # the record's mean current (the truth's varies by +-20 %)
    for name, truth in (("vc_n", V * np.cos(chi)), ("vc_e", V * np.sin(chi))):
        v, (lo, hi) = est[name]
        assert lo <= truth <= hi or abs(v - truth) <= 0.2 * V, (name, v, lo, hi, truth)


def test_servo_lag_and_payload_are_fitted_as_a_pair():
    """The truth's servo is rate limited (2 rad/s) and the payload hangs 3 cm below the CG (full state, doublets).
    The base fit runs away (thrust x0.07, heave damping x30) and is stopped; no screened static set leaves the base
    parameters plausible while the servo is missing, and the best-ranked refit (rotor_offset) does not converge. The
    pair screening pairs the best screened set (payload + cg_height) with the actuator lags (the ranking at thrust
    x0.07 cannot see them): ``payload + cg_height + servo_rate_limit`` is the only pair with physical base parameters
    (measured: held-out cost 25214 -> 12.7, every fold). Before the pair screening: ``unexplained_residual``."""
    rec = truth_record([Effect("servo_lag", {"tau": 0.07}), Effect("payload", {"m": 0.15, "dz": 0.03})],
                       "full_state", "doublets", 36)
    res = identify_truth(rec)
    names = sorted(a["name"] for a in res.accepted)
    assert res.verdict == "effect_found" and names == ["cg_height", "payload", "servo_rate_limit"], (
        res.verdict, names, res.reason)
    assert all("fitted_jointly_with" in a for a in res.accepted)
    est = _est(res)
    _within(est, P.mass + 0.15, 0.01, "m")
    # the CG of vehicle and payload together: 0.15 kg 3 cm below the vehicle's CG
    _within(est, (P.mass * P.r_g[2] + 0.15 * (P.r_g[2] + 0.03)) / (P.mass + 0.15), 0.05, "z_G")
    _within(est, 0.07, 0.03, "tau_servo")
    _within(est, 0.5, 0.03, "k_servo")


def test_buoyancy_is_named_buoyancy_or_stated_indistinguishable():
    """A volume change (no mass) on IMU + depth data: named ``buoyancy``, or reported as the collinear pair
    "payload or buoyancy: not distinguishable on this record"; never a unique ``payload``."""
    rec = truth_record([Effect("buoyancy", {"dV": -2.5e-5})], "imu_depth", "multisine", 31)
    res = identify_truth(rec)
    assert res.verdict == "effect_found", (res.verdict, res.reason)
    names = [a["name"] for a in res.accepted]
    uniq = [a["name"] for a in res.accepted if a["attribution"] == "unique"]
    assert "payload" not in uniq, names
    if "buoyancy" in uniq:
        assert names == ["buoyancy"]
        _within(_est(res), P.volume - 2.5e-5, 0.15, "V")
    else:
        a = res.accepted[0]
        assert {a["name"], a["ambiguous_with"]} == {"payload", "buoyancy"}
        assert "not distinguishable on this record" in res.collinear[0]["note"]


def test_no_effect_stays_no_effect_needed():
    rec = truth_record([], "imu_depth", "steps", 37)
    res = identify_truth(rec)
    assert res.verdict == "no_effect_needed" and res.accepted == [], (res.verdict, res.reason)


def test_a_single_rotor_lag_picks_up_no_second_effect():
    rec = truth_record([Effect("rotor_lag", {"tau": 0.1})], "imu_depth", "multisine", 38)
    res = identify_truth(rec)
    assert res.verdict == "effect_found" and [a["name"] for a in res.accepted] == ["rotor_lag"], (
        res.verdict, [a["name"] for a in res.accepted], res.reason)
    _within(_est(res), 0.1, 0.03, "tau_rotor")
    assert np.isfinite(res.after.rmse_k).all()


def _record_mean(V: float, duration: float = 60.0) -> float:
    """The record's mean speed of the truth's current V (1 + 0.2 sin(2 pi t / 45 s)) over [0, duration]."""
    w = 2 * np.pi / 45.0
    return V * (1.0 + 0.2 * (1.0 - np.cos(w * duration)) / (w * duration))


def test_a_varying_current_is_named_current_with_its_mean():
    """The truth's current varies by +-20 % over 45 s (full state, doublets). The constant current explains the
    record to the noise floor but leaves a slow residual; the varying-current test (``ident/varying.py``) finds that
    a slowly varying current explains it and an equally flexible slowly varying NED force does not, and the held-out
    residual with it removed is white: ``current`` is named, its estimate the record's mean."""
    V, chi = 0.12, 0.7
    rec = truth_record([Effect("current", {"V": V, "chi": chi})], "full_state", "doublets", 43)
    res = identify_truth(rec)
    assert res.verdict == "effect_found" and [a["name"] for a in res.accepted] == ["current"], (res.verdict, res.reason)
    est = _est(res)
    Vm = _record_mean(V)
    for name, truth in (("vc_n", Vm * np.cos(chi)), ("vc_e", Vm * np.sin(chi))):
        v, (lo, hi) = est[name]
        assert abs(v - truth) <= 0.1 * V, (name, v, truth)
    vary = res.accepted[0]["varying_during_record"]
    assert 0.5 * 0.2 * V <= vary["amplitude_m_s"] <= 1.5 * 0.2 * V, vary["amplitude_m_s"]
    assert res.checks["varying_current"]["varying_current"]


def test_a_drift_force_is_not_named_current():
    """A paying-out cable (a horizontal force rising to 0.5 N along a fixed NED direction, out of the library; full
    state, random steps): whatever the loop accepts on the way, ``current`` is never the named explanation."""
    rec = truth_record([Effect("drift_force", {"F1": 0.5, "dir": 0.7}, in_library=False)], "full_state", "steps", 44)
    res = identify_truth(rec)
    assert "current" not in [a["name"] for a in res.accepted], (res.verdict, res.reason)
    assert not res.checks.get("varying_current", {}).get("varying_current", False)


def test_current_is_paired_when_the_run_away_damping_hides_it():
    """A current of 0.13 m/s (+-20 % over 45 s) with a rate-limited servo lag of 0.11 s (full state, random steps:
    the form of blind seed 12 case 11, another seed). On seed 12 case 11 the base fit's damping ran away (x30) to
    absorb both, no single refit passed every fold, and the current's linearized held-out gain at that fit was
    negative (ranked sixth, out of the pair pool): ``unexplained_residual`` before ``pipeline._current_pairs``; and a
    pair with the varying current leaves the held-out residual above the floor, which only the varying-current test
    (``pipeline._pair_current_varies``) can clear. Here both must be named, with the servo's lag within 5 % and the
    record's mean current."""
    V, chi, tau = 0.13, -1.3, 0.11
    rec = truth_record([Effect("current", {"V": V, "chi": chi}), Effect("servo_lag", {"tau": tau})], "full_state",
                       "steps", 48)
    res = identify_truth(rec)
    names = sorted(a["name"] for a in res.accepted)
    assert res.verdict == "effect_found", (res.verdict, res.reason)
    assert names in (["current", "servo_rate_limit"], ["current", "servo_lag"]), names
    est = _est(res)
    _within(est, tau, 0.05, "tau_servo")
    Vm = _record_mean(V)
    for name, truth in (("vc_n", Vm * np.cos(chi)), ("vc_e", Vm * np.sin(chi))):
        v, (lo, hi) = est[name]
        assert lo <= truth <= hi or abs(v - truth) <= 0.1 * V, (name, v, lo, hi, truth)


def test_buoyancy_lost_with_depth_is_found_by_the_depth_probe():
    """A hull that loses buoyancy with depth (kappa 0.07 /m: rho g V kappa = 1.14 N/m; out of the library) on IMU +
    depth data, the depth held by the autopilot within a few cm: every 0.5 s prediction is at the noise floor, so
    the library loop alone says ``no_effect_needed`` (blind out-of-library seed 5 case 2002 did). The depth's free run
    is off its floor, so the depth probe fits a force along z_n proportional to the depth and judges it by 3 s
    predictions on every fold: ``effect_found`` with the discovered term, pushing away from the anchor, within 10 %."""
    kappa = 0.07
    rec = truth_record([Effect("hull_compression", {"kappa": kappa}, in_library=False)], "imu_depth", "doublets", 47)
    res = identify_truth(rec)
    assert res.verdict == "effect_found", (res.verdict, res.reason, res.checks.get("depth_probe"))
    (a,) = res.accepted
    assert a["name"].startswith("discovered: force along z_n proportional to z_n") and "pushing away from z_n" in a["name"]
    k = next(p for p in a["parameters"] if p["name"].startswith("gen_") and not p["name"].endswith("_x0"))
    truth = P.rho_water * 9.81 * P.volume * kappa
    assert abs(k["estimate"] - truth) <= 0.1 * truth, (k, truth)
    assert k["ci95"][0] < k["estimate"] < k["ci95"][1]
