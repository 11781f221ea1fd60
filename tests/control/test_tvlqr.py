"""Time-varying LQR: Riccati limit and tracking a planned underwater maneuver under model mismatch."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.control.lqr import weights
from tjff_ocp.control.tvlqr import Reference, smooth_move_reference, tracking_law, tvlqr
from tjff_ocp.model import build_model
from tjff_ocp.simulate import simulate

#: TVLQR must keep the worst position error this many times below open-loop replay of the plan.
FACTOR = 5.0


def test_riccati_converges_to_the_lqr_gain_on_a_long_horizon(model, water_trim, water_design):
    """On a constant reference (the trim) the finite-horizon gain far from T equals the LQR gain."""
    _, des, _, _ = water_design
    t = np.linspace(0.0, 12.0, 61)
    ref = Reference(t, np.repeat(water_trim.x[:, None], t.size, 1), np.repeat(water_trim.u[:, None], t.size, 1))
    g = tvlqr(model, ref, des.Q, des.R, Qf=des.Q)           # terminal weight Q, not the LQR cost-to-go
    np.testing.assert_allclose(g.K[:, :, 0], des.K, rtol=1e-4, atol=1e-5 * np.abs(des.K).max())
    np.testing.assert_allclose(g.P[:, :, -1], des.Q, atol=1e-12)
    # near the end the gain differs (the horizon is felt)
    assert np.abs(g.K[:, :, -1] - des.K).max() > 0.1 * np.abs(des.K).max()
    # P stays symmetric positive semi-definite
    P0 = g.P[:, :, 0]
    np.testing.assert_allclose(P0, P0.T, atol=1e-9 * np.abs(P0).max())
    assert np.linalg.eigvalsh(P0).min() > -1e-9 * np.abs(P0).max()


@pytest.fixture(scope="module")
def maneuver(model, water_trim, water_design):
    """A planned underwater maneuver: 1 m forward, 0.5 m deeper, 30 deg of yaw in 6 s (then 3 s hold)."""
    _, des, _, (lo, hi) = water_design
    ref = smooth_move_reference(model, water_trim.x, water_trim.u, des.K,
                                {"x_n": 1.0, "z_n": 0.5, "psi": np.deg2rad(30)}, 6.0, lo, hi, n_points=181)
    Q, R = weights(model, omega_range=water_trim.omega_range)
    return ref, tvlqr(model, ref, Q, R), (lo, hi)


def _max_position_error(res, ref):
    return float(np.max(np.linalg.norm(res.x[0:3] - ref.x[0:3], axis=0)))


def test_reference_is_dynamically_consistent(model, maneuver):
    ref, _, _ = maneuver
    replay = simulate(model, ref.x[:, 0], ref.u, ref.t, interp="linear", rtol=1e-8, atol=1e-10)
    assert replay.success
    assert _max_position_error(replay, ref) < 2e-3
    assert ref.x[0, -1] == pytest.approx(1.0, abs=0.02) and ref.x[2, -1] == pytest.approx(1.5, abs=0.02)


@pytest.mark.parametrize("sign", [+1, -1], ids=["plus20", "minus20"])
def test_tvlqr_beats_open_loop_replay_under_mismatch(params, maneuver, sign):
    """+-20 % damping and added mass, +-1 % displaced volume (+-0.16 N buoyancy, 45 % of the net)."""
    ref, gains, (lo, hi) = maneuver
    k = 1 + 0.2 * sign
    true = build_model(params.replace(damping_linear=params.damping_linear * k,
                                      damping_quadratic=params.damping_quadratic * k,
                                      added_mass=params.added_mass * k, volume=params.volume * (1 + 0.01 * sign)))
    open_loop = simulate(true, ref.x[:, 0], ref.u, ref.t, interp="linear", rtol=1e-7, atol=1e-9)
    law = tracking_law(ref, gains, lo, hi)
    closed = simulate(true, ref.x[:, 0], law, ref.t, rtol=1e-7, atol=1e-9)
    assert open_loop.success and closed.success
    e_ol, e_cl = _max_position_error(open_loop, ref), _max_position_error(closed, ref)
    # measured: open loop 0.5-0.8 m, TVLQR 0.03-0.07 m
    assert e_ol > 0.3
    assert e_cl < 0.1
    assert e_ol / e_cl > FACTOR
    # bounded: the error at the end is no larger than along the way, attitude error stays small
    err_end = np.linalg.norm(closed.x[0:3, -1] - ref.x[0:3, -1])
    assert err_end <= e_cl
    assert np.max(np.abs(closed.x[3:6] - ref.x[3:6])) < np.deg2rad(10)
    assert np.all(closed.u >= lo[:, None] - 1e-12) and np.all(closed.u <= hi[:, None] + 1e-12)
