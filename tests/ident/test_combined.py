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


def test_servo_lag_and_payload_give_no_confident_wrong_name():
    """The truth's servo is rate limited (2 rad/s) and the payload hangs 3 cm below the CG. Not found on this
    record (measured on this branch): the base fit runs away (thrust x0.07, heave damping x30), no screened static
    set leaves the base parameters plausible with the servo still missing, and the best-ranked refit
    (rotor_offset) does not converge, which ends the loop. What must hold: the verdict is honest, either both
    effects named by their physics or ``unexplained_residual`` with nothing accepted, never another name."""
    rec = truth_record([Effect("servo_lag", {"tau": 0.07}), Effect("payload", {"m": 0.15, "dz": 0.03})],
                       "full_state", "doublets", 36)
    res = identify_truth(rec)
    names = {a["name"] for a in res.accepted}
    if res.verdict == "effect_found":
        assert names & {"servo_lag", "servo_rate_limit"} and "payload" in names and names <= {
            "servo_lag", "servo_rate_limit", "payload", "cg_height"}, names
        est = _est(res)
        _within(est, P.mass + 0.15, 0.1, "m")
        _within(est, 0.07, 0.1, "tau_servo")
    else:
        assert res.verdict == "unexplained_residual" and names == set(), (res.verdict, names)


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
