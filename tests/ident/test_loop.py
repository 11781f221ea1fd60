"""The closed loop on synthetic data carrying an undeclared effect (truth forms differ from the library)."""
import numpy as np
import pytest

from tjff_ocp.ident.pipeline import IdentOptions, identify
from tjff_ocp.ident.synth import DEFAULT_VALUES, SynthConfig, synthesize
from tjff_ocp.params import load_vehicle


def run(effect, sensors="full_state", seed=1, duration=16.0):
    cfg = SynthConfig(duration=duration, rate=25, effects=({effect: DEFAULT_VALUES[effect]} if effect else {}),
                      sensors=sensors, profile="near_surface" if effect == "surface_loss" else "deep", seed=seed)
    r = synthesize(cfg)
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    res = identify(r.data, load_vehicle(), IdentOptions(), sigma=sig)
    return r, res


def test_negative_control_accepts_nothing():
    r, res = run(None)
    assert res.verdict == "no_effect_needed"
    assert res.accepted == []
    # the nominal model is at the noise floor on held-out data
    assert np.all(res.after.rmse_k / res.after.noise < 1.5)


def _check_effect(effect, sensors, ci_tol=0.0):
    r, res = run(effect, sensors)
    assert res.verdict == "effect_found", res.log
    assert res.accepted[0]["name"] == effect
    truth = r.truth[effect]
    for p in res.accepted[0]["parameters"]:
        if p["name"] in truth:
            lo, hi = p["ci95"]
            v = truth[p["name"]]
            assert lo - ci_tol <= v <= hi + ci_tol, (p, v)
    k_after = res.after.rmse_k / res.after.noise
    k_before = res.before.rmse_k / res.before.noise
    assert np.max(k_after) < 2.5 and np.max(k_after) < np.max(k_before)
    return r, res


def test_current_full_state():
    _check_effect("current", "full_state", ci_tol=0.006)


def test_buoyancy_imu_depth():
    _check_effect("buoyancy", "imu_depth", ci_tol=2e-6)


@pytest.mark.slow
@pytest.mark.parametrize("effect", ["rotor_lag", "servo_lag", "cg_offset", "coupled_damping", "inflow_loss", "surface_loss"])
@pytest.mark.parametrize("sensors", ["full_state", "imu_depth"])
def test_every_library_effect(effect, sensors):
    _check_effect(effect, sensors)


@pytest.mark.slow
def test_unexplained_residual_gives_signature():
    r, res = run("wave")
    assert res.verdict == "unexplained_residual"
    assert "heave" in res.unexplained["dofs"]
