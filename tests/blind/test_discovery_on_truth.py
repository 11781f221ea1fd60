"""Discovery beyond the library (ident/discovery.py) on records of the blind evaluation's independent truth
(benchmarks/blind/truth.py: its own integration, effect forms written from their physics), full state, 40 s
at 100 Hz decimated to the fit rate (25 Hz) as ``identify`` does, regressed on the *nominal* model:

- a tether (spring-damper toward an anchor 1 m north at the hover depth) is named a spring toward x_n = 1 m
  with its stiffness, and its damper along x_n (with the hull's surge damping held at nominal);
- a slowly rising horizontal force (a time term, which a vehicle model cannot carry) is never put in the
  model, but reported in words with units as what the residual points to, with its rate of change.
"""
from __future__ import annotations


import numpy as np
import pytest

from tjff_ocp.ident.data import dataset_from_columns, dataset_noise_floor, decimate
from tjff_ocp.ident.discovery import discover
from tjff_ocp.ident.pipeline import DEFAULT_FREE, split_segments
from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle

from tjff_blind.truth import Effect, TruthConfig, simulate_record


def _discover(effect: Effect, seed: int = 5):
    rec = simulate_record(TruthConfig(effects=(effect,), duration=40.0, rate=100.0, sensors="full_state",
                                      excitation="steps", seed=seed, depth=1.0))
    ds = dataset_from_columns(rec.columns, source="truth")
    sig = np.maximum(dataset_noise_floor(ds), 1e-6)
    data = decimate(ds, 4)
    m = build_model(load_vehicle())
    tr, ho = split_segments(data.n, 0.3)
    return discover(m, data, m.p_nominal, tr, ho, sig, DEFAULT_FREE)


def test_tether_from_the_independent_truth_is_a_spring_toward_its_anchor():
    res = _discover(Effect("tether", {"k": 1.2, "c": 0.5, "dx": 1.0}, in_library=False))
    assert res.status == "discovered", res.reason
    springs = {t.target: t for t in res.terms if t.feature == t.target}
    assert "x_n" in springs, res.words
    assert springs["x_n"].coefficient == pytest.approx(-1.2, rel=0.1)
    assert springs["x_n"].anchor == pytest.approx(1.0, abs=0.1)
    # nothing of other physics is claimed beside the tether's springs and damper
    assert all(t.feature in ("x_n", "y_n", "z_n", "xdot_n", "ydot_n", "zdot_n") and t.target in ("x_n", "y_n", "z_n")
               for t in res.terms), res.words
    assert "spring or tether pulling toward x_n" in res.words
    # the damper c = 0.5 N s/m along x_n and the hull's surge damping (0.2 N s/m) are collinear: the free split
    # puts it into dL_surge (x 3.2, beyond its plausible x 3); the split with the hull damping nominal fits as
    # well and is taken, the damping on the tether line
    assert [h["parameter"] for h in res.held_nominal] == ["dL_surge"]
    damper = [t for t in res.terms if (t.target, t.feature) == ("x_n", "xdot_n")]
    assert damper and -0.6 < damper[0].coefficient < -0.3, res.words
    assert "like a damper (tether drag)" in res.words


def test_drift_force_is_reported_in_words_never_put_in_the_model():
    F1, direction = 0.6, -2.77
    res = _discover(Effect("drift_force", {"F1": F1, "dir": direction}, in_library=False))
    assert res.status != "discovered" and res.terms == [] and res.accepted == [], res.words
    drift = [d for d in res.diagnostic if d["feature"] == "t"]
    assert drift and drift[0]["target"] == "surge", res.diagnostic
    # the truth's rate along north (the heading stays near 0, so x_b ~ x_n): F1 / T cos(dir)
    assert drift[0]["coefficient"] == pytest.approx(F1 / 40.0 * np.cos(direction), rel=0.15)
    assert "changing with time" in drift[0]["words"] and "N/s" in drift[0]["words"]
    assert "points to" in res.reason


def test_twisting_cable_is_a_yaw_spring_in_the_model():
    """A yaw moment -k (psi - psi0) of a twisting cable: named a yaw spring with its stiffness; the term is
    one the model carries (its moment at a heading is -k (psi - anchor) about the vertical, z_b when level)."""
    from tjff_ocp.ident.discovery import augment_with_terms

    res = _discover(Effect("yaw_cable", {"k": 0.12, "psi0": 0.2}, in_library=False))
    assert res.status == "discovered", res.reason
    yaw = [t for t in res.terms if (t.target, t.feature) == ("yaw_n", "psi")]
    assert yaw and yaw[0].coefficient == pytest.approx(-0.12, rel=0.25), res.words
    assert "twisting cable or a yaw spring turning back" in res.words and "N m/rad" in res.words
    m = build_model(augment_with_terms(load_vehicle(), yaw))
    m0 = build_model(load_vehicle())
    x = np.array(m0.state_vector(z_n=1.0), float)
    x[5] = yaw[0].anchor + 0.3
    u = np.zeros(m0.nu)
    M = np.array(m0.terms["M"](x))
    dtau = M @ (np.array(m.f(x, u)).ravel()[6:12] - np.array(m0.f(x, u)).ravel()[6:12])
    np.testing.assert_allclose(dtau, [0, 0, 0, 0, 0, yaw[0].coefficient * 0.3], atol=1e-9)
