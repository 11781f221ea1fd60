"""Path constraints at every node (the phase start included), the between-node excess report, and
controls in trajectory.csv inside their bounds (issue 14, item 2)."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tjff_ocp.ocp import Duration, HermiteSimpson, OcpProblem, Radau, solve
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


@pytest.mark.parametrize("method", [Radau(N=5, degree=3), HermiteSimpson(N=6)], ids=["radau3", "hs"])
def test_control_polynomials_stay_inside_their_bounds_between_nodes(tmp_path, method):
    """Bang-bang minimum time: the node values alone would let the control polynomial overshoot
    at the switch (the Radau quadratic through nodes at 1, 1, -1 peaks at 1.1); the Bernstein rows
    keep it inside everywhere, so re-simulating with or without clipping is the same, and the
    summary's between-node report agrees with dense sampling."""
    from tjff_ocp.ocp.output import trajectory_columns
    from tjff_ocp.ocp.verify import resimulate_phase

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], u)])
    ocp = OcpProblem()
    ph = ocp.add_phase("move", f, ["pos", "vel"], ["acc"], duration=Duration(min=0.1, max=10, guess=1.0))
    ph.bound_input("acc", -1, 1)
    ph.initial(pos=0, vel=0)
    ph.final(pos=1, vel=0)
    ocp.minimize_time()
    sol = solve(ocp, method, verbose=False, refine=False)
    assert sol.status == "solved", sol.message
    rep = sol.summary()["max_excess_between_nodes"]["move"]
    ps = sol.phases[0]
    t, itv = ps.grid("uniform", refine=50)
    a = ps.control(t, interval=itv)[0]
    dense = max(float(np.max(a - 1.0)), float(np.max(-1.0 - a)), 0.0)
    assert dense < 1e-7, dense
    assert rep["input.acc"]["max_excess"] < 1e-7
    assert bound_excess(ps, ocp.phases[0], samples=20) == rep
    # the node values of a switching interval are not all at a bound: the hull, not the nodes, holds it
    assert np.any(np.abs(ps.u[0]) < 1 - 1e-3)
    clipped = resimulate_phase(ps, ocp.phases[0].f)["error"]
    ps.u_lb, ps.u_ub = np.array([-np.inf]), np.array([np.inf])
    free = resimulate_phase(ps, ocp.phases[0].f)["error"]
    assert abs(clipped - free) < 1e-7  # IPOPT relaxes bounds by ~1e-8: nothing left to clip
    acc = np.asarray(trajectory_columns(sol, samples_per_interval=20)["acc"][1])
    assert acc.max() <= 1.0 + 1e-7 and acc.min() >= -1.0 - 1e-7


def test_interior_control_nodes_are_bounded_by_the_hull_rows():
    from tjff_ocp.ocp import transcribe

    ocp = _start_on_path_problem()
    tr = transcribe(ocp, Radau(N=4, degree=3))
    lbx, ubx, lbg, ubg = tr.bounds()
    lay = tr.layouts[0]
    col = lay.idx_U[0]
    # per interval the LGR nodes at 0.155 and 0.645 carry no box bound, the node at 1 does
    blk = col.reshape(4, 3)
    assert np.all(np.isinf(lbx[blk[:, :2]])) and np.allclose(lbx[blk[:, 2]] * tr.w_scale[blk[:, 2]], -1.0)
    rows = [r for r, n in enumerate(tr.rows.name) if n == "control_hull_bound"]
    # b0 and b1 of intervals 1..3, b1 of interval 0 (its b0 is the start control's row)
    assert len(rows) == 3 * 2 + 1
    assert np.allclose(lbg[rows] * tr.g_scale[rows], -1.0) and np.allclose(ubg[rows] * tr.g_scale[rows], 1.0)


def _speed_limited(vmax: float = 0.6) -> OcpProblem:
    """Rest to rest over 1 m in minimum time, |u| <= 1 and the state bound |vel| <= vmax: the speed
    rides its bound (T* = 1/vmax + vmax); where the arc begins inside an interval, the cubic
    through bounded nodes overshoots between them (by 0.011-0.024 m/s on N = 5 or 8 without the
    state hull rows)."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    ocp = OcpProblem()
    ph = ocp.add_phase("move", ca.Function("f", [x, u], [ca.vertcat(x[1], u)]), ["pos", "vel"], ["acc"],
                       duration=Duration(min=0.1, max=10.0, guess=1.0))
    ph.bound_input("acc", -1, 1)
    ph.bound_state("vel", -vmax, vmax)
    ph.initial(pos=0, vel=0)
    ph.final(pos=1, vel=0)
    ocp.minimize_time()
    return ocp


@pytest.mark.parametrize("N", [5, 8])
def test_state_polynomials_stay_inside_their_bounds_between_nodes(N):
    from tjff_ocp.ocp import clear_cache, transcribe

    clear_cache()
    method = Radau(N=N, degree=3)
    sol = solve(_speed_limited(), method, verbose=False, refine=False)
    assert sol.status == "solved", sol.message
    ex = bound_excess(sol.phases[0], _speed_limited().phases[0], samples=200)
    assert ex["state.vel"]["max_excess"] <= 1e-7, ex["state.vel"]
    assert 1 / 0.6 + 0.6 <= sol.objective <= 1 / 0.6 + 0.6 + 0.03  # above T* (a tighter NLP), close to it
    # the rows: the two Bernstein coefficients of the bounded state only, per interval; its interior
    # collocation nodes carry no box bound (they are convex combinations of the coefficients)
    tr = transcribe(_speed_limited(), method)
    lbx, ubx, lbg, ubg = tr.bounds()
    rows = [r for r, n in enumerate(tr.rows.name) if n == "state_hull_bound"]
    assert len(rows) == 2 * N and {tr.rows.label[r] for r in rows} == {"vel"}
    assert np.allclose(lbg[rows] * tr.g_scale[rows], -0.6) and np.allclose(ubg[rows] * tr.g_scale[rows], 0.6)
    vel = tr.layouts[0].idx_X[1].reshape(-1)
    inner = vel[[i * 3 + j for i in range(N) for j in (1, 2)]]
    mesh = vel[3:-1:3]  # the mesh points between the intervals (the ends carry vel = 0)
    assert np.all(np.isinf(lbx[inner])) and np.allclose(lbx[mesh] * tr.w_scale[mesh], -0.6)


@pytest.mark.parametrize("layout", ["stagewise", "condensed"])
def test_fatrop_layouts_carry_the_state_hull_rows(layout):
    """Both FATROP layouts solve the same NLP as the engine with a bounded state (same objective)."""
    from tjff_ocp.ocp import clear_cache
    from tjff_ocp.ocp.stagewise import clear_stagewise_cache, transcribe_stagewise

    clear_cache()
    clear_stagewise_cache()
    method = Radau(N=8, degree=3)
    ip = solve(_speed_limited(), method, verbose=False, refine=False)
    fa = solve(_speed_limited(), method, verbose=False, refine=False, solver="fatrop",
               fatrop_options={"layout": layout})
    assert fa.ipopt_status == "FATROP_Solve_Succeeded", fa.message
    assert abs(fa.objective - ip.objective) <= 1e-6 * ip.objective  # without the rows: 2.26685 vs 2.27252
    ex = bound_excess(fa.phases[0], _speed_limited().phases[0], samples=200)
    assert ex["state.vel"]["max_excess"] <= 1e-7
    tr = transcribe_stagewise(_speed_limited(), method, condensed=layout == "condensed")
    assert sum(n == "state_hull_bound" for n in tr.rows.name) == 2 * 8
