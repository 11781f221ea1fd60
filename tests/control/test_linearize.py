"""Exact linearization (vs finite differences), named StateSpace, modes and PBH controllability."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.control.linearize import is_stabilizable, linearize, modal_analysis
from tjff_ocp.control.trim import TrimCondition, find_trim


def _central_differences(model, x, u, h=1e-6):
    A = np.zeros((model.nx, model.nx))
    B = np.zeros((model.nx, model.nu))
    f = lambda x_, u_: np.array(model.f(x_, u_)).ravel()
    for i in range(model.nx):
        e = np.zeros(model.nx)
        e[i] = h * max(1.0, abs(x[i]))
        A[:, i] = (f(x + e, u) - f(x - e, u)) / (2 * e[i])
    for j in range(model.nu):
        e = np.zeros(model.nu)
        e[j] = h * max(1.0, abs(u[j]))
        B[:, j] = (f(x, u + e) - f(x, u - e)) / (2 * e[j])
    return A, B


@pytest.mark.parametrize("trim_name", ["water_trim", "air_trim"])
def test_jacobians_equal_central_differences(request, model, trim_name):
    tr = request.getfixturevalue(trim_name)
    sys = linearize(model, tr)
    A_fd, B_fd = _central_differences(model, tr.x, tr.u)
    np.testing.assert_allclose(sys.A, A_fd, atol=1e-6 * max(1.0, np.abs(A_fd).max()), rtol=1e-5)
    np.testing.assert_allclose(sys.B, B_fd, atol=1e-6 * max(1.0, np.abs(B_fd).max()), rtol=1e-5)
    assert np.abs(sys.A).max() > 1.0 and np.abs(sys.B).max() > 1e-3   # not trivially zero


def test_jacobians_off_trim_too(model, water_trim):
    rng = np.random.default_rng(4)
    x = water_trim.x + rng.normal(0, 0.1, model.nx)
    u = water_trim.u + np.r_[rng.normal(0, 3, 4), rng.normal(0, 0.5, 4)]
    sys = linearize(model, x, u)
    A_fd, B_fd = _central_differences(model, x, u)
    np.testing.assert_allclose(sys.A, A_fd, atol=1e-6 * np.abs(A_fd).max(), rtol=1e-5)
    np.testing.assert_allclose(sys.B, B_fd, atol=1e-6 * np.abs(B_fd).max(), rtol=1e-5)


def test_statespace_has_named_signals(model, water_trim):
    sys = linearize(model, water_trim)
    assert list(sys.state_labels) == list(model.state_names)
    assert list(sys.input_labels) == list(model.input_names)
    assert sys.nstates == 16 and sys.ninputs == 8


def test_underwater_modes_have_their_physical_meaning(model, params, water_design):
    sys = water_design[0]
    modes = modal_analysis(sys)
    assert len(modes) == 14           # 8 zeros, 4 real, 2 complex pairs listed once = 16 eigenvalues
    assert sum(2 if m.eigenvalue.imag else 1 for m in modes) == 16
    integ = [m for m in modes if m.kind == "integrator"]
    assert len(integ) == 8
    text = " ".join(m.meaning for m in integ)
    for name in ("x_n", "y_n", "z_n", "psi", "beta_1", "beta_2", "beta_3", "beta_4"):
        assert name in text
    osc = {m.dofs[0]: m for m in modes if m.kind == "oscillation"}
    assert set(osc) == {"roll", "pitch"}
    # roll/pitch restoring: omega_n^2 ~ W z_G / (I + m z_G^2 + added inertia), about 3.3-3.7 rad/s
    for dof, I_a in (("roll", params.added_mass[3, 3]), ("pitch", params.added_mass[4, 4])):
        I = params.inertia_cg[0] + params.mass * params.r_g[2] ** 2 + I_a
        w_est = np.sqrt(params.weight * params.r_g[2] / I)
        assert osc[dof].frequency == pytest.approx(w_est, rel=0.15)
        assert 3.0 < osc[dof].frequency < 4.0
        assert 0 < osc[dof].damping_ratio < 0.1
    real = [m for m in modes if m.kind == "real"]
    assert {m.dofs[0] for m in real} == {"surge", "sway", "heave", "yaw"}
    assert all(m.eigenvalue.real < 0 and m.time_constant > 1.0 for m in real)
    assert all(m.controllable for m in modes) and is_stabilizable(modes)


def test_floating_with_rotors_off_is_not_stabilizable(model):
    tr = find_trim(model, TrimCondition("float"))
    modes = modal_analysis(linearize(model, tr))
    bad = [m for m in modes if not m.stabilizable]
    assert sorted(m.dofs[0] for m in bad) == ["east position", "north position", "yaw"]
    assert not is_stabilizable(modes)
    # heave now has a restoring stiffness (the waterline) and oscillates
    heave = [m for m in modes if m.kind == "oscillation" and m.dofs[0] == "heave"]
    assert len(heave) == 1 and heave[0].frequency > 3.0 and not heave[0].controllable


def test_actuator_lags_add_first_order_modes(params):
    from tjff_ocp.control.lqr import design_lqr, weights
    from tjff_ocp.model import build_model
    m = build_model(params.replace(rotor_lag=0.05, servo_lag=0.1))
    tr = find_trim(m, TrimCondition("hover_water", z_n=1.0))
    assert m.nx == 24 and tr.max_residual < 1e-10
    np.testing.assert_allclose([tr.state(f"omega_{i}") for i in range(1, 5)], tr.u[:4], atol=1e-9)
    sys = linearize(m, tr)
    modes = modal_analysis(sys)
    lags = sorted(m.eigenvalue.real for m in modes if m.kind == "real" and m.eigenvalue.real < -5)
    np.testing.assert_allclose(lags, [-20.0] * 4 + [-10.0] * 4, rtol=1e-6)   # -1/tau_rotor, -1/tau_servo
    assert sum(m.kind == "integrator" for m in modes) == 8
    des = design_lqr(sys, *weights(m, omega_range=tr.omega_range))
    assert des.closed_loop_eigenvalues.real.max() < 0
