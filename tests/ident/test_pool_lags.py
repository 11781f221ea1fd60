"""The actuator lags in the pair pool behind a run-away damping (pipeline._blind_lags) and the plausible box of the
boxed pair screens (triple.plausible_box); fast, no fits."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from tjff_ocp.ident import acceptance
from tjff_ocp.ident.fit import _bounds
from tjff_ocp.ident.pipeline import IdentOptions, _blind_lags, _damping_up
from tjff_ocp.ident.triple import plausible_box

NAMES = ["Kt_water", "Kq_water", "dL_surge", "dL_sway", "dL_heave", "dL_yaw"]
NOMINAL = np.array([0.0095, 0.00016, 0.25, 0.4, 0.39, 0.02])


def _base(ratios):
    model0 = SimpleNamespace(param_names=list(NAMES), p_nominal=NOMINAL.copy())
    fit0 = SimpleNamespace(p=NOMINAL * np.asarray(ratios, float))
    return model0, fit0


def _scores(*names, unidentifiable=()):
    return [SimpleNamespace(name=n, identifiable=n not in unidentifiable) for n in names]


OPTS = IdentOptions(free=tuple(NAMES))
RANKED = _scores("current", "rotor_lag", "servo_lag", "servo_rate_limit", "cg_offset", "payload")


def test_no_lag_added_while_the_damping_stays_in_range_or_runs_away_downward():
    model0, fit0 = _base([1, 1, 2.9, 0.5, 1, 1])
    assert _damping_up(fit0, model0, OPTS) == []
    assert _blind_lags(RANKED, [("current",)], fit0, model0, OPTS) == []
    # below its range (x0.0333: a DOF the record hardly excites) is not the damping that absorbs a lag
    model0, fit0 = _base([1, 1, 1 / 30, 1 / 30, 1, 1])
    assert _blind_lags(RANKED, [("current",)], fit0, model0, OPTS) == []
    # a thrust coefficient out of range alone does not add them here (the pool's thrust rule does that)
    model0, fit0 = _base([0.3, 1, 1, 1, 1, 1])
    assert _blind_lags(RANKED, [("current",)], fit0, model0, OPTS) == []


def test_every_form_of_each_actuator_is_added_behind_a_damping_run_away_upward():
    # blind seed 13 case 11 (full state): heave x13.9, yaw x9.94; the pool without either lag
    model0, fit0 = _base([1, 1, 1 / 30, 1, 13.9, 9.94])
    assert _damping_up(fit0, model0, OPTS) == ["dL_heave", "dL_yaw"]
    pool = [("rotor_efficiency",), ("current",), ("rotor_offset",), ("payload", "cg_height")]
    assert _blind_lags(RANKED, pool, fit0, model0, OPTS) == ["rotor_lag", "servo_lag", "servo_rate_limit"]
    # just above the range counts
    f = acceptance.plausible_factor("dL_surge")
    model0, fit0 = _base([1, 1, f * 1.01, 1, 1, 1])
    assert _blind_lags(RANKED, pool, fit0, model0, OPTS) == ["rotor_lag", "servo_lag", "servo_rate_limit"]


def test_an_actuator_already_in_the_pool_or_unidentifiable_gets_none():
    model0, fit0 = _base([1, 1, 30, 30, 30, 30])
    # a servo form in the pool (either one) fills the servo's slot
    assert _blind_lags(RANKED, [("servo_rate_limit",), ("current",)], fit0, model0, OPTS) == ["rotor_lag"]
    assert _blind_lags(RANKED, [("rotor_lag",), ("servo_lag",)], fit0, model0, OPTS) == []
    # a lag the sensors cannot see is not added
    scores = _scores("rotor_lag", "servo_lag", "servo_rate_limit", unidentifiable=("servo_lag",))
    assert _blind_lags(scores, [("current",)], fit0, model0, OPTS) == ["rotor_lag", "servo_rate_limit"]
    # not scored at all (skipped by the ranking): not added
    assert _blind_lags(_scores("current", "cg_offset"), [("current",)], fit0, model0, OPTS) == []


def test_plausible_box_is_the_range_upward_and_the_estimator_bound_below_for_damping():
    model = SimpleNamespace(param_names=NAMES + ["x_G"], p_nominal=np.r_[NOMINAL, 0.0])
    box = plausible_box(NAMES + ["x_G"], model)
    assert set(box) == set(NAMES)           # an effect's own parameter (nominal 0, no range) is not boxed
    for n, v0 in zip(NAMES, NOMINAL):
        f = acceptance.plausible_factor(n)
        lo, hi = box[n]
        assert hi == pytest.approx(v0 * f)
        if n.startswith("dL_"):
            assert lo == pytest.approx(_bounds(n, v0)[0])
            assert lo == pytest.approx(v0 / (f * acceptance.ESTIMATOR_FACTOR))
        else:
            assert lo == pytest.approx(v0 / f)
    # a fit in the box passes the base parameters' upper range: x3 damping, x1.5 thrust at most
    assert box["dL_heave"][1] / 0.39 == pytest.approx(3.0)
    assert box["Kt_water"][0] / 0.0095 == pytest.approx(1 / 1.5)
