"""Trim: residuals, the analytic symmetric underwater hover, air hover, floating, and no-trim errors."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.control.trim import TRIM_RESIDUAL_TOL, TrimCondition, find_trim, symmetric_water_tilt
from tjff_ocp.errors import TrimError


def test_water_hover_is_the_symmetric_minimum_power_trim(model, params, water_trim):
    tr = water_trim
    assert tr.max_residual < 1e-12
    # rotors at the water gear's minimum speed (least power), tilts (b, b, -b, -b)
    np.testing.assert_allclose(tr.u[:4], params.thruster_water.omega_min, atol=1e-7)
    np.testing.assert_allclose(tr.u[4:], 0.0, atol=1e-12)
    b = np.arccos(-(params.buoyancy_full - params.weight) / (4 * 9.0e-3 * 10.0**2))
    assert np.rad2deg(b) == pytest.approx(95.733, abs=1e-3)
    assert symmetric_water_tilt(model) == pytest.approx(b, rel=1e-12)
    beta = [tr.state(f"beta_{i}") for i in range(1, 5)]
    np.testing.assert_allclose(beta, [b, b, -b, -b], atol=1e-6)
    # net vertical thrust equals the net buoyancy
    T = np.array(model.output("thrust")(tr.x, tr.u)).ravel()
    assert np.sum(-T * np.cos(beta)) == pytest.approx(params.buoyancy_full - params.weight, rel=1e-8)
    assert tr.power == pytest.approx(4 * 1.4e-4 * 10.0**3, rel=1e-9)


def test_water_hover_with_free_attitude_stays_level(model):
    tr = find_trim(model, TrimCondition("hover_water", z_n=2.0, level=False))
    assert tr.max_residual < TRIM_RESIDUAL_TOL
    assert abs(tr.state("phi")) < 1e-6 and abs(tr.state("theta")) < 1e-6


def test_given_tilts_are_held(model):
    b = symmetric_water_tilt(model, omega=20.0)
    tr = find_trim(model, TrimCondition("hover_water", z_n=1.0, tilts=(b, b, -b, -b)))
    assert tr.max_residual < TRIM_RESIDUAL_TOL
    np.testing.assert_allclose(tr.u[:4], 20.0, rtol=1e-6)


def test_air_hover(params, air_trim):
    tr = air_trim
    assert tr.max_residual < 1e-10
    B_air = params.rho_air * params.g * params.volume
    w = np.sqrt((params.weight - B_air) / (4 * params.thruster_air.K_t[0]))
    np.testing.assert_allclose(tr.u[:4], w, rtol=1e-8)
    assert 590 < w < 610
    np.testing.assert_allclose([tr.state(f"beta_{i}") for i in range(1, 5)], 0.0, atol=1e-6)


def test_float_is_buoyancy_equals_weight_with_rotors_off(model, params):
    tr = find_trim(model, TrimCondition("float"))
    assert tr.max_residual < TRIM_RESIDUAL_TOL
    np.testing.assert_allclose(tr.u, 0.0)
    B = float(model.output("buoyancy")(tr.x, tr.u))
    assert B == pytest.approx(params.weight, rel=1e-9)
    z = tr.state("z_n")
    assert 0.0 < z < params.hull_height / 2     # mostly submerged: B/W = 1.02


def test_no_trim_when_tilts_cannot_hold_net_buoyancy(model):
    with pytest.raises(TrimError) as exc:
        find_trim(model, TrimCondition("hover_water", z_n=1.0, tilts=(0.0, 0.0, 0.0, 0.0)))
    msg = str(exc.value)
    assert "heave acceleration" in msg and "could not be driven to zero" in msg
    assert "B - W = +0.360 N" in msg and "at the given tilts [0.0, 0.0, 0.0, 0.0] deg" in msg
    assert "\n" not in msg


def test_no_trim_when_rotor_range_too_small(model):
    with pytest.raises(TrimError, match=r"no hover_air trim: the heave acceleration .* omega in \[150, 400\] rad/s"):
        find_trim(model, TrimCondition("hover_air", z_n=-2.0, omega_range=(150.0, 400.0)))


def test_hover_water_needs_submerged_hull(model):
    with pytest.raises(TrimError, match="fully submerged"):
        find_trim(model, TrimCondition("hover_water", z_n=0.02))
