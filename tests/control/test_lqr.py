"""LQR: Bryson weights, closed-loop eigenvalues, nonlinear closed loop with saturation, tolerance search."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.control.closed_loop import converged, perturbation_tolerance, simulate_closed_loop
from tjff_ocp.control.linearize import linearize
from tjff_ocp.control.lqr import bryson, default_max_deviation, design_lqr, weights
from tjff_ocp.control.trim import TrimCondition, find_trim
from tjff_ocp.errors import SolveError


def deg(x: float) -> float:
    return float(np.deg2rad(x))


#: The perturbation of problems/hover_*.yaml: roll 15 deg, pitch -10 deg, 0.3 m deeper, 0.3 m north, yaw 20 deg.
PERTURBATION = {"phi": deg(15), "theta": deg(-10), "z_n": 0.3, "x_n": 0.3, "psi": deg(20)}


def _vec(model, values):
    d = np.zeros(model.nx)
    for k, v in values.items():
        d[model.index(k)] = v
    return d


def test_bryson_rule(model):
    Q = bryson(("a", "b"), {"a": 0.5, "b": 2.0})
    np.testing.assert_allclose(Q, np.diag([4.0, 0.25]))
    Q, R = weights(model, {"phi": deg(5)}, {"omega_1": 10.0}, Q_diag={"z_n": 7.0})
    assert Q[model.index("phi"), model.index("phi")] == pytest.approx(1 / deg(5) ** 2)
    assert Q[model.index("theta"), model.index("theta")] == pytest.approx(1 / deg(10) ** 2)   # default
    assert Q[model.index("z_n"), model.index("z_n")] == 7.0
    assert R[0, 0] == pytest.approx(0.01)
    assert R[4, 4] == pytest.approx(1 / model.params.tilt_rate_max ** 2)


@pytest.mark.parametrize("design_name", ["water_design", "air_design"])
def test_closed_loop_eigenvalues_in_open_left_half_plane(request, design_name):
    sys, des, _, _ = request.getfixturevalue(design_name)
    E = des.closed_loop_eigenvalues
    assert E.size == 16
    assert np.max(E.real) < -1.0                     # slowest closed-loop time constant < 1 s
    A_cl = np.asarray(sys.A) - np.asarray(sys.B) @ des.K
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A_cl)), np.sort_complex(E), rtol=1e-6, atol=1e-8)
    # the open loop had 8 eigenvalues at zero (and two unstable pairs in air): LQR moved them all
    assert np.sum(np.abs(des.open_loop_eigenvalues) < 1e-6) == 8


def test_lqr_at_float_with_rotors_off_says_not_stabilizable(model):
    tr = find_trim(model, TrimCondition("float"))
    sys = linearize(model, tr)
    with pytest.raises(SolveError, match=r"not stabilizable .*north position integrator"):
        design_lqr(sys, *weights(model))


def test_lqr_rejects_bad_weights(water_design, model):
    sys = water_design[0]
    Q, R = weights(model)
    with pytest.raises(ValueError, match="Q is not positive semi-definite"):
        design_lqr(sys, -Q, R)
    with pytest.raises(ValueError, match="R is not positive definite"):
        design_lqr(sys, Q, 0 * R)


@pytest.mark.parametrize("trim_name,design_name", [("water_trim", "water_design"), ("air_trim", "air_design")])
def test_nonlinear_closed_loop_returns_to_trim_with_saturation(request, model, trim_name, design_name):
    tr = request.getfixturevalue(trim_name)
    _, des, law, (lo, hi) = request.getfixturevalue(design_name)
    x0 = tr.x + _vec(model, PERTURBATION)
    res = simulate_closed_loop(model, law, x0, 15.0)
    dev = np.array([default_max_deviation(model)[n] for n in model.state_names])
    assert res.success
    assert converged(res, tr.x, dev, 0.01)          # every state within 1 % of its Bryson deviation
    assert np.max(np.abs(res.x[:, -1] - tr.x)) < 1e-3
    # saturation was applied (u within bounds) and was active at some point
    assert np.all(res.u >= lo[:, None] - 1e-12) and np.all(res.u <= hi[:, None] + 1e-12)
    assert law.n_saturated > 0
    # the unsaturated linear law would have asked for more than the actuators give
    raw = np.array([law.unsaturated(0.0, x0)])
    assert np.any(raw < lo - 1e-9) or np.any(raw > hi + 1e-9)


def test_tolerated_perturbation_search_underwater(model, water_trim, water_design):
    _, des, law, _ = water_design
    d = _vec(model, PERTURBATION)
    dev = np.array([default_max_deviation(model)[n] for n in model.state_names])
    tol = perturbation_tolerance(model, law, water_trim.x, d, dev, 10.0, settle_fraction=0.05,
                                 max_scale=6.0, iterations=2)
    # measured: converges at 4.75 x (71 deg roll, 1.4 m deeper), fails at 6 x (90 deg roll, -60 deg pitch)
    assert tol.scale == 4.75 and tol.failed_scale == 6.0
    assert [s for s, _ in tol.runs] == [6.0, 1.0, 3.5, 4.75]
    runs = dict(tol.runs)
    assert runs[tol.scale] is True and runs[tol.failed_scale] is False
    assert np.rad2deg(tol.perturbation[model.index("phi")]) >= 45.0
