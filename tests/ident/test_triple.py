"""The triple screening's gate and its third items (tjff_ocp/ident/triple.py); fast, no fits."""
from __future__ import annotations

import pytest

from tjff_ocp.ident import acceptance
from tjff_ocp.ident.pipeline import IdentOptions, _pair_valid
from tjff_ocp.ident.triple import NEAR_FACTOR, TRIPLE_MAX, near_plausible, third_items, triple_gate

OPEN = dict(enabled=True, gain_ok=True, finite_ok=True, folds_failed=False, near=True, passive=True, n_third=2,
            time_left=True)


def test_gate_opens_only_for_a_close_pair():
    assert triple_gate(**OPEN)
    # every condition closes it on its own
    for key, bad in [("enabled", False), ("gain_ok", False), ("finite_ok", False), ("folds_failed", True),
                     ("near", False), ("passive", False), ("n_third", 0), ("time_left", False)]:
        assert not triple_gate(**dict(OPEN, **{key: bad})), key


def test_triple_screening_is_on_by_default():
    assert IdentOptions().triple_screen is True
    assert IdentOptions(triple_screen=False).triple_screen is False


def test_near_plausible_uses_the_range_times_the_factor():
    nom = {"dL_heave": 0.4, "dL_yaw": 0.02, "Kt_water": 1e-5}
    f = acceptance.plausible_factor("dL_heave")
    assert f == pytest.approx(3.0)
    names = ["dL_heave", "dL_yaw", "Kt_water"]
    # seed 21 case 3000's pair: heave x3.58, yaw x0.27 (outside x3, inside x9)
    assert near_plausible(names, [0.4 * 3.58, 0.02 * 0.27, 1e-5], nom)
    # at the edge of f * NEAR_FACTOR, and just beyond it, either way
    assert near_plausible(names, [0.4 * f * NEAR_FACTOR * 0.999, 0.02, 1e-5], nom)
    assert not near_plausible(names, [0.4 * f * NEAR_FACTOR * 1.001, 0.02, 1e-5], nom)
    # a damping below its range is not limited (the converged fit's interval decides); a thrust coefficient is
    ft = acceptance.plausible_factor("Kt_water")
    assert near_plausible(names, [0.4 * 0.075, 0.02 * 0.05, 1e-5], nom)
    assert near_plausible(names, [0.4, 0.02, 1e-5 / (ft * NEAR_FACTOR) * 1.01], nom)
    assert not near_plausible(names, [0.4, 0.02, 1e-5 / (ft * NEAR_FACTOR) * 0.99], nom)
    # a base fit run away x30 (the heave damping absorbing a missing effect) is not close
    assert not near_plausible(names, [0.4 * 30, 0.02, 1e-5], nom)
    # a negative or non-finite value is never close
    assert not near_plausible(names, [-0.1, 0.02, 1e-5], nom)
    assert not near_plausible(names, [float("nan"), 0.02, 1e-5], nom)


def test_third_items_pool_then_current_then_one_form_per_actuator():
    got = third_items(("current", "cg_offset"), [("current",), ("cg_offset",)],
                      [("rotor_offset",), ("cg_offset",), ("current",)],
                      ["rotor_offset", "servo_lag", "servo_rate_limit", "rotor_lag", "current", "payload"], _pair_valid)
    # the pair's own items are not added again; the two servo forms share one slot (the better-ranked one)
    assert got == [("rotor_offset",), ("servo_lag",), ("rotor_lag",)]
    # a pair with a servo form gets no second servo form; current comes before the lags
    got = third_items(("servo_rate_limit", "payload", "cg_height"), [("servo_rate_limit",), ("payload", "cg_height")],
                      [("servo_rate_limit",), ("rotor_offset",), ("payload", "cg_height")],
                      ["servo_lag", "servo_rate_limit", "rotor_lag", "current", "buoyancy"], _pair_valid)
    assert got == [("rotor_offset",), ("current",), ("rotor_lag",)]
    # a rival of a member (buoyancy for a payload) is not a third item
    got = third_items(("payload", "cg_height", "rotor_lag"), [("payload", "cg_height"), ("rotor_lag",)],
                      [("buoyancy",), ("cg_offset",)], ["buoyancy", "rotor_lag"], _pair_valid)
    assert got == [("cg_offset",)]
    # at most TRIPLE_MAX
    got = third_items(("payload",), [("payload",)], [("cg_offset",), ("rotor_offset",), ("rotor_efficiency",),
                                                     ("coupled_damping",), ("inflow_loss",)],
                      ["current", "rotor_lag", "servo_lag"], _pair_valid)
    assert len(got) == TRIPLE_MAX and got[0] == ("cg_offset",)


def test_pair_helps_by_held_out_gain_or_a_halved_training_cost():
    from tjff_ocp.ident.triple import TRAIN_FRACTION, pair_helps

    # held-out cost down by more than min_gain
    assert pair_helps(90.0, 100.0, 9e6, 1e7, 0.05)
    assert not pair_helps(96.0, 100.0, 9e6, 1e7, 0.05)
    # seed 21 case 3000: the held-out free run worse than the run-away base fit's, the training cost 9x lower
    assert pair_helps(76845.04, 19452.12, 2295547.8, 20588595.8, 0.05)
    assert pair_helps(1e5, 1.0, TRAIN_FRACTION * 1e7, 1e7, 0.05)
    assert not pair_helps(1e5, 1.0, TRAIN_FRACTION * 1e7 * 1.01, 1e7, 0.05)
    # non-finite: never
    assert not pair_helps(float("nan"), 100.0, 1.0, 1e7, 0.05)
    assert not pair_helps(1.0, 100.0, float("inf"), 1e7, 0.05)
