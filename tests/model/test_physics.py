"""Physics invariants: energy, buoyancy, floating equilibrium, restoring, Jacobians."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

from tjff_ocp.model import build_model
from tjff_ocp.simulate import simulate


def kinetic_energy(model, x):
    M = np.array(model.terms["M"](x))
    nu = x[6:12]
    return 0.5 * nu @ M @ nu


@pytest.fixture(scope="module")
def conservative_model(params):
    """Damping off, W = B, CG = CB: no thrust (rotors off) leaves only inertial terms."""
    V_neutral = params.mass / params.rho_water
    p = params.replace(damping_linear=np.zeros(6), damping_quadratic=np.zeros(6),
                       r_g=np.zeros(3), volume=V_neutral)
    return build_model(p)


def test_kinetic_energy_conserved_without_damping_thrust_restoring(conservative_model):
    m = conservative_model
    x0 = m.state_vector(z_n=5.0, u=0.4, v=-0.3, w=0.2, p=1.0, q=-0.7, r=0.5)
    t = np.linspace(0, 5, 51)
    res = simulate(m, x0, np.zeros((8, t.size)), t, rtol=1e-11, atol=1e-13)
    assert res.success
    E = np.array([kinetic_energy(m, res.x[:, i]) for i in range(t.size)])
    assert E[0] > 0.1
    # the motion is non-trivial (coupled tumbling) yet T is constant
    assert np.ptp(res["p"]) > 0.1
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-8


def test_kinetic_energy_decreases_with_damping(params):
    p = params.replace(r_g=np.zeros(3), volume=params.mass / params.rho_water)
    m = build_model(p)
    x0 = m.state_vector(z_n=5.0, u=0.4, v=-0.3, w=0.2, p=1.0, q=-0.7, r=0.5)
    t = np.linspace(0, 3, 61)
    res = simulate(m, x0, np.zeros((8, t.size)), t)
    E = np.array([kinetic_energy(m, res.x[:, i]) for i in range(t.size)])
    assert np.all(np.diff(E) < 0)
    assert E[-1] < 0.2 * E[0]


def test_at_rest_under_water_accelerates_by_net_buoyancy(model, params):
    x = model.state_vector(z_n=2.0)
    xdot = np.array(model.f(x, np.zeros(8))).ravel()
    W, B = params.weight, params.buoyancy_full
    expected = (W - B) / (params.mass + params.added_mass[2, 2])
    assert expected < 0  # it floats: accelerates upward (-z)
    assert xdot[8] == pytest.approx(expected, rel=1e-10)
    np.testing.assert_allclose(xdot[[6, 7, 9, 10, 11]], 0, atol=1e-12)


def test_in_air_at_rest_falls_at_g_minus_air_buoyancy(model, params):
    x = model.state_vector(z_n=-3.0)
    xdot = np.array(model.f(x, np.zeros(8))).ravel()
    k = params.rho_air / params.rho_water
    B = params.rho_air * params.g * params.volume
    expected = (params.weight - B) / (params.mass + k * params.added_mass[2, 2])
    assert xdot[8] == pytest.approx(expected, rel=1e-10)
    assert xdot[8] == pytest.approx(params.g, rel=3e-3)


def test_floating_equilibrium_where_buoyancy_equals_weight(model, params):
    buoy = model.output("buoyancy")
    z_eq = brentq(lambda z: float(buoy(model.state_vector(z_n=z), np.zeros(8))) - params.weight, -0.2, 0.2)
    x = model.state_vector(z_n=z_eq)
    xdot = np.array(model.f(x, np.zeros(8))).ravel()
    assert abs(xdot[8]) < 1e-10
    assert 0 < z_eq < params.hull_height / 2  # mostly submerged, top above water
    # stable: pushed deeper it rises, lifted it sinks
    assert float(model.f(model.state_vector(z_n=z_eq + 0.01), np.zeros(8))[8]) < 0
    assert float(model.f(model.state_vector(z_n=z_eq - 0.01), np.zeros(8))[8]) > 0
    # and the free-floating simulation settles there
    t = np.linspace(0, 40, 201)
    res = simulate(model, model.state_vector(z_n=0.5), np.zeros((8, t.size)), t)
    assert res["z_n"][-1] == pytest.approx(z_eq, abs=3e-3)


@pytest.mark.parametrize("angle", ["phi", "theta"])
def test_roll_and_pitch_restored_when_cg_below_cb(model, params, angle):
    x = model.state_vector(z_n=2.0, **{angle: 0.2})
    xdot = np.array(model.f(x, np.zeros(8))).ravel()
    i = 9 if angle == "phi" else 10
    assert xdot[i] < 0
    # restoring frequency sqrt(z_G W / (I_cg + m z_G^2 + a_ii)), about 3.3-3.6 rad/s (vehicle-facts)
    j = 0 if angle == "phi" else 1
    zg = params.r_g[2]
    w_n = np.sqrt(zg * params.weight / (params.inertia_cg[j] + params.mass * zg**2 + params.added_mass[3 + j, 3 + j]))
    t = np.linspace(0, 6, 601)
    res = simulate(model, model.state_vector(z_n=3.0, **{angle: 0.05}), np.zeros((8, t.size)), t)
    a = res[angle]
    crossings = t[1:][np.diff(np.sign(a)) != 0]
    period = 2 * np.mean(np.diff(crossings))
    assert 2 * np.pi / period == pytest.approx(w_n, rel=0.08)
    assert np.abs(a[-100:]).max() < 0.05


def test_cg_above_cb_is_unstable(params):
    m = build_model(params.replace(r_g=np.array([0, 0, -0.015])))
    x = m.state_vector(z_n=2.0, phi=0.1)
    assert float(m.f(x, np.zeros(8))[9]) > 0


@pytest.mark.parametrize("depth", [2.0, 0.03, -1.5])
def test_casadi_jacobians_equal_central_differences(model, rng, depth):
    xs, us = model.x_sym, model.u_sym
    fx = model.f(xs, us)
    JA = ca.Function("JA", [xs, us], [ca.jacobian(fx, xs), ca.jacobian(fx, us)])
    for _ in range(5):
        x = model.state_vector(z_n=depth, phi=rng.uniform(-0.4, 0.4), theta=rng.uniform(-0.4, 0.4),
                               u=rng.normal(scale=0.3), v=rng.normal(scale=0.3), w=rng.normal(scale=0.3),
                               p=rng.normal(), q=rng.normal(), r=rng.normal(),
                               beta_1=rng.uniform(-3, 3), beta_2=rng.uniform(-3, 3), beta_3=rng.uniform(-3, 3),
                               beta_4=rng.uniform(-3, 3))
        u = np.concatenate([rng.uniform(10, 40, 4), rng.normal(size=4)])
        A, B = (np.array(v) for v in JA(x, u))
        h = 1e-6
        A_fd = np.column_stack([(np.array(model.f(x + h * e, u)) - np.array(model.f(x - h * e, u))).ravel() / (2 * h)
                                for e in np.eye(model.nx)])
        B_fd = np.column_stack([(np.array(model.f(x, u + h * e)) - np.array(model.f(x, u - h * e))).ravel() / (2 * h)
                                for e in np.eye(model.nu)])
        np.testing.assert_allclose(A, A_fd, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(B, B_fd, rtol=1e-5, atol=1e-6)


def test_submerged_fraction_is_c1_through_the_surface(model, params):
    z = ca.SX.sym("z")
    x = ca.vertcat(0, 0, z, ca.SX.zeros(13))
    s = model.terms["submerged_fraction"](x)
    ds = ca.Function("ds", [z], [s, ca.jacobian(s, z)])
    h = params.hull_height
    grid = np.linspace(-h, h, 2001)
    vals = np.array([[float(v) for v in ds(zz)] for zz in grid])
    assert vals[0, 0] == 0.0 and vals[-1, 0] == 1.0
    assert np.all(np.diff(vals[:, 0]) >= -1e-12)
    # the derivative is continuous: no jumps between neighbouring samples
    assert np.max(np.abs(np.diff(vals[:, 1]))) < 0.02 * np.max(vals[:, 1])
    assert float(ds(-h / 2)[1]) == 0.0 and float(ds(h / 2)[1]) == 0.0


def test_each_rotor_takes_the_medium_at_its_own_depth(model, params):
    """Pitched nose-down at the surface: front rotors (1, 3) in water, rear rotors (2, 4) in air."""
    x = model.state_vector(z_n=0.0, theta=-np.deg2rad(30))
    med = np.array(model.output("rotor_medium")(x, np.zeros(8))).ravel()
    depth = np.array(model.output("depth_rotors")(x, np.zeros(8))).ravel()
    np.testing.assert_allclose(depth[[0, 2]], 0.19 * np.cos(np.pi / 4) * np.sin(np.deg2rad(30)), rtol=1e-9)
    np.testing.assert_allclose(med, [1, 0, 1, 0], atol=1e-12)
    T = np.array(model.output("thrust")(x, model.input_vector(30.0))).ravel()
    Kw, Ka = params.thruster_water.K_t[0], params.thruster_air.K_t[0]
    np.testing.assert_allclose(T, [Kw * 900, Ka * 900, Kw * 900, Ka * 900], rtol=1e-12)


def test_hover_in_air_is_an_equilibrium_at_the_expected_rotor_speed(model, params):
    B = params.rho_air * params.g * params.volume
    omega = np.sqrt((params.weight - B) / (4 * params.thruster_air.K_t[0]))
    assert omega == pytest.approx(600, rel=0.02)
    xdot = np.array(model.f(model.state_vector(z_n=-2.0), model.input_vector(omega))).ravel()
    np.testing.assert_allclose(xdot, 0, atol=1e-10)
