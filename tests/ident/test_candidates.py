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
