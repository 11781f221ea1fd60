"""Structural properties of the Fossen terms (errata 1-3, 5)."""
from __future__ import annotations

import numpy as np
import pytest


def random_state(model, rng, depth):
    x = np.zeros(model.nx)
    x[0:3] = rng.normal(size=3)
    x[2] = depth
    x[3:6] = rng.uniform(-0.6, 0.6, 3)
    x[6:9] = rng.normal(scale=0.8, size=3)
    x[9:12] = rng.normal(scale=1.5, size=3)
    x[12:16] = rng.uniform(-np.pi, np.pi, 4)
    return x


@pytest.mark.parametrize("depth", [2.0, 0.0, -1.0])
def test_mass_matrix_symmetric_positive_definite(model, rng, depth):
    for _ in range(20):
        M = np.array(model.terms["M"](random_state(model, rng, depth)))
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(M).min() > 1e-3


def test_rigid_body_mass_matrix_entries(model, params):
    """M_RB(1,5) = M_RB(5,1) = m z_G, M_RB(2,4) = M_RB(4,2) = -m z_G (errata 2), air => M_A ~ 0."""
    x = model.state_vector(z_n=-5.0)
    M = np.array(model.terms["M"](x))
    m, zg = params.mass, params.r_g[2]
    scale = params.rho_air / params.rho_water
    MA = params.added_mass * scale
    assert M[0, 4] == pytest.approx(m * zg + MA[0, 4], rel=1e-12)
    assert M[4, 0] == pytest.approx(m * zg + MA[4, 0], rel=1e-12)
    assert M[1, 3] == pytest.approx(-m * zg + MA[1, 3], rel=1e-12)
    # parallel axes: I_xx about the origin gains m z_G^2
    assert M[3, 3] == pytest.approx(params.inertia_cg[0] + m * zg**2 + MA[3, 3], rel=1e-12)


@pytest.mark.parametrize("term", ["C_RB", "C_A"])
@pytest.mark.parametrize("depth", [2.0, 0.02, -1.0])
def test_coriolis_skew_symmetric_and_workless(model, rng, term, depth):
    for _ in range(20):
        x = random_state(model, rng, depth)
        C = np.array(model.terms[term](x))
        nu = x[6:12]
        np.testing.assert_allclose(C + C.T, 0.0, atol=1e-12)
        assert abs(nu @ C @ nu) < 1e-12
        assert np.all(np.diag(C) == 0.0)


def test_munk_moment_present(model, params):
    """C_A contains the Munk yaw moment (a22 - a11) u v (errata 5)."""
    u, v = 0.5, 0.3
    x = model.state_vector(z_n=2.0, u=u, v=v)
    Ca_nu = np.array(model.terms["C_A"](x)) @ x[6:12]
    a11, a22 = params.added_mass[0, 0], params.added_mass[1, 1]
    # C_A nu sits on the left-hand side: the yaw entry is -(a11 u v) + a22 v u ... = (a22 - a11) u v
    assert Ca_nu[5] == pytest.approx((a22 - a11) * u * v, rel=1e-9)


def test_damping_positive_semidefinite_and_dissipative(model, rng):
    for _ in range(30):
        x = random_state(model, rng, rng.choice([2.0, 0.01, -1.0]))
        Dm = np.array(model.terms["D"](x))
        np.testing.assert_allclose(Dm, Dm.T, atol=1e-14)
        assert np.linalg.eigvalsh(Dm).min() >= 0.0
        nu = x[6:12]
        assert nu @ Dm @ nu > 0.0


def test_damping_matches_cfd_fit_at_depth(model, params):
    """At depth the damping force of a pure surge equals the fitted d_L u + d_Q u|u|."""
    u = 1.25
    x = model.state_vector(z_n=3.0, u=u)
    F = np.array(model.terms["D"](x)) @ x[6:12]
    assert F[0] == pytest.approx(params.damping_linear[0] * u + params.damping_quadratic[0] * u * u, rel=1e-12)
    # and it is close to the CFD value of Table 3 (13.445 N at 1.25 m/s)
    assert F[0] == pytest.approx(13.445, rel=0.02)


def test_parametric_model_equals_nominal(model, rng):
    for _ in range(10):
        x = random_state(model, rng, rng.choice([2.0, 0.0, -1.0]))
        u = np.concatenate([rng.uniform(0, 50, 4), rng.normal(size=4)])
        np.testing.assert_allclose(np.array(model.f_p(x, u, model.p_nominal)), np.array(model.f(x, u)), rtol=1e-10, atol=1e-12)
