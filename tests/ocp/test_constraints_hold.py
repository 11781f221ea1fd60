"""Path constraints at every node (the phase start included), the between-node excess report, and
controls in trajectory.csv inside their bounds (issue 14, item 2)."""
from __future__ import annotations

import casadi as ca
import numpy as np

from tjff_ocp.ocp import Duration, OcpProblem, Radau, solve
from tjff_ocp.ocp.verify import bound_excess


def _start_on_path_problem(with_path: bool = True) -> OcpProblem:
    """x'' = u, |u| <= 1, rest at the start, the start position free in [-1, 1]; minimize the start
    position subject to the path constraint pos >= 0.2. The optimum starts exactly on the path
    bound (pos(0) = 0.2); a transcription that checks the path only at the collocation points lets
    pos(0) sink below 0.2 by about half the first collocation step squared."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], u)])
    ocp = OcpProblem()
    ph = ocp.add_phase("move", f, ["pos", "vel"], ["acc"], duration=Duration(fixed=1.0))
    ph.bound_input("acc", -1, 1)
    ph.initial(pos=(-1.0, 1.0), vel=0.0)
    if with_path:
        ph.add_path_constraint("above", ca.Function("g", [x, u], [x[0]]), lb=0.2, labels=["pos"])
    ph.add_lagrange("effort", ca.Function("L", [x, u], [1e-3 * u**2]))
    ocp.add_mayer("start_pos", ca.Function("m", [x, u], [x[0]]), [("move", "start")], weight=1.0)
    return ocp


def test_path_constraint_holds_at_the_phase_start():
    sol = solve(_start_on_path_problem(), Radau(N=4, degree=3), verbose=False, refine=False)
    assert sol.status == "solved", sol.message
    pos0 = sol.phases[0].x[0, 0]
    assert pos0 >= 0.2 - 1e-7, pos0  # without the start row it is 0.2 - 0.5 (0.155 h)^2 ~ 0.19924
    assert pos0 <= 0.2 + 1e-5, pos0  # and the optimum sits on the bound
    # every state node respects the path bound
    assert np.min(sol.phases[0].x[0]) >= 0.2 - 1e-7


def test_between_node_excess_matches_dense_sampling_and_csv_controls_are_clipped(tmp_path):
    from tjff_ocp.ocp.output import trajectory_columns

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], u)])
    ocp = OcpProblem()
    ph = ocp.add_phase("move", f, ["pos", "vel"], ["acc"], duration=Duration(min=0.1, max=10, guess=1.0))
    ph.bound_input("acc", -1, 1)
    ph.initial(pos=0, vel=0)
    ph.final(pos=1, vel=0)
    ocp.minimize_time()  # bang-bang: the quadratic control polynomial overshoots at the switch
    sol = solve(ocp, Radau(N=5, degree=3), verbose=False, refine=False)
    assert sol.status in ("solved", "inaccurate")
    rep = sol.summary()["max_excess_between_nodes"]["move"]
    assert set(rep) >= {"input.acc"}
    ps = sol.phases[0]
    t, itv = ps.grid("uniform", refine=20)
    a = ps.control(t, interval=itv)[0]
    dense = max(float(np.max(a - 1.0)), float(np.max(-1.0 - a)), 0.0)
    assert abs(rep["input.acc"]["max_excess"] - dense) < 1e-12
    assert dense > 1e-3  # the polynomial does leave the bound between nodes here
    cols = trajectory_columns(sol, samples_per_interval=20)
    acc = np.asarray(cols["acc"][1])
    assert acc.max() <= 1.0 and acc.min() >= -1.0
    assert bound_excess(ps, ocp.phases[0], samples=20) == rep
