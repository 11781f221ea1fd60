"""The re-simulation check: Adams-Moulton first, BDF where Adams fails, the same error measure."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tjff_ocp.ocp import Duration, OcpProblem, Radau, solve
from tjff_ocp.ocp.verify import resimulate_phase


def test_adams_and_bdf_report_the_same_error(lq):
    """Both schemes at tolerance 1e-10 give the same global and local errors to far below any
    tolerance a user sets (1e-3 by default), and agree with a tight BDF reference."""
    prob = lq.problem()
    sol = solve(prob, Radau(N=6, degree=3), verbose=False, refine=False)
    ph, f = sol.phases[0], prob.phases[0].f
    adams = resimulate_phase(ph, f, scheme="adams")
    bdf = resimulate_phase(ph, f, scheme="bdf")
    ref = resimulate_phase(ph, f, tol=1e-13, scheme="bdf")
    assert 1e-7 < ref["error"] < 1e-2  # a coarse mesh: a real, measurable collocation error
    # measured: Adams within 1.5e-10 of the reference (x 7e-9), BDF within 1.6e-9 (x 4e-8)
    for r in (adams, bdf):
        assert abs(r["error"] - ref["error"]) < 5e-9
        np.testing.assert_allclose(r["interval_errors"], ref["interval_errors"], rtol=0, atol=5e-9)
        np.testing.assert_allclose(r["x_sim"], ref["x_sim"], rtol=0, atol=1e-7)
    default = resimulate_phase(ph, f)
    assert default["error"] == adams["error"]  # Adams succeeded: no BDF run


def stiff_problem() -> OcpProblem:
    """x' = -k (x - u), k = 1e6: a first-order lag far faster than the 1 s horizon (stiff)."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    ocp = OcpProblem()
    ph = ocp.add_phase("lag", ca.Function("f", [x, u], [-1e6 * (x - u)]), ["x"], ["u"], duration=Duration(fixed=1.0))
    ph.bound_input("u", -2, 2)
    ph.initial(x=0.0)
    ph.final(x=1.0)
    ph.add_lagrange("effort", ca.Function("L", [x, u], [u**2]))
    return ocp


def test_stiff_dynamics_fall_back_to_bdf():
    prob = stiff_problem()
    sol = solve(prob, Radau(N=4, degree=3), verbose=False, refine=False)
    ph, f = sol.phases[0], prob.phases[0].f
    adams = resimulate_phase(ph, f, scheme="adams")
    assert not np.isfinite(adams["error"])  # functional iteration cannot follow k = 1e6 in its step budget
    bdf = resimulate_phase(ph, f, scheme="bdf")
    assert np.isfinite(bdf["error"]) and np.all(np.isfinite(bdf["interval_errors"]))
    default = resimulate_phase(ph, f)
    assert default["error"] == bdf["error"]
    np.testing.assert_array_equal(default["interval_errors"], bdf["interval_errors"])
