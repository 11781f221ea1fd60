"""The generic collocation engine on problems with known analytic optima."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tjff_ocp.ocp import Duration, HermiteSimpson, OcpProblem, Radau, load_solution, solve, transcribe

QUIET = {"print_level": 0}


def test_min_time_double_integrator(method_name, methods, min_time_problem):
    sol = solve(min_time_problem(), methods[method_name](20), verbose=False)
    assert sol.success, sol.report()
    ph = sol.phases[0]
    if method_name.startswith("hs"):
        # Hermite-Simpson shares the control node at a mesh point, and the control polynomials are
        # bounded between the nodes too, so the switch at t = 1 cannot jump: one interval of
        # partial thrust costs h^2 / 6 (1.67e-3 at h = 0.1); Radau switches at the mesh point exactly
        assert 0.0 <= ph.duration - 2.0 < 0.2 * 0.1**2
    else:
        assert abs(ph.duration - 2.0) < 1e-6
    # bang-bang: full acceleration in the first half, full braking in the second (away from the switch)
    t = ph.t_u
    u = ph.u[0]
    assert np.all(u[t < 0.9] > 1 - 1e-6) and np.all(u[t > 1.1] < -1 + 1e-6)
    assert np.all(np.abs(u) <= 1 + 1e-7)
    assert ph.x[0, -1] == pytest.approx(1.0, abs=1e-9) and ph.x[1, -1] == pytest.approx(0.0, abs=1e-9)


# J error tolerances at N = 16 (measured: HS 1.1e-6, Radau-2 2e-4, Radau-3 5e-8)
LQ_TOL = {"hs": 5e-6, "hs_compressed": 5e-6, "radau2": 1e-3, "radau3": 5e-7}


def test_lq_matches_riccati(method_name, methods, lq):
    sol = solve(lq.problem(), methods[method_name](16), verbose=False, ipopt_options={"tol": 1e-12})
    assert sol.success, sol.report()
    assert abs(sol.objective - lq.J_star) < LQ_TOL[method_name]
    ph = sol.phases[0]
    t = np.linspace(0, lq.T, 41)
    # the optimal control is the Riccati feedback u = -(b/r) P x
    x_ref = lq.x_star(t)
    assert np.max(np.abs(ph.state(t)[0] - x_ref)) < 50 * LQ_TOL[method_name]
    u_ref = -lq.b / lq.r * lq.P(t) * x_ref
    assert np.max(np.abs(ph.control(t)[0] - u_ref)) < 1e-2


# expected convergence order of the state at the mesh points, and the assertion margin
ORDER = {"hs": 4, "hs_compressed": 4, "radau2": 3, "radau3": 5}


def test_convergence_order(method_name, methods, lq):
    Ns = [4, 8, 16] if method_name == "radau3" else [8, 16, 32]
    errs = []
    for N in Ns:
        sol = solve(lq.problem(), methods[method_name](N), verbose=False, refine=False,
                    ipopt_options={"tol": 1e-14})
        ph = sol.phases[0]
        tm = ph.t_mesh
        errs.append(np.max(np.abs(ph.state(tm)[0] - lq.x_star(tm))))
    errs = np.array(errs)
    orders = np.log2(errs[:-1] / errs[1:])
    assert orders[-1] > ORDER[method_name] - 0.5, f"observed orders {orders}, errors {errs}"
    assert np.all(np.diff(errs) < 0)


def test_two_phase_free_switching_time(method_name, methods, two_phase):
    make, T_star, t_switch = two_phase
    sol = solve(make(), methods[method_name](20), verbose=False)
    assert sol.success, sol.report()
    a, b = sol.phases
    assert abs(a.duration - t_switch) < 1e-6
    assert abs(sol.final_time - T_star) < 5e-4
    # linkage: continuous states; the event (pos = 1) holds at the switch
    assert np.allclose(a.x[:, -1], b.x[:, 0], atol=1e-9)
    assert a.x[0, -1] == pytest.approx(1.0, abs=1e-9)
    assert a.x[1, -1] == pytest.approx(np.sqrt(2.0), abs=1e-5)
    assert b.t0 == pytest.approx(a.duration)
    assert np.all(np.abs(b.u) <= 2 + 1e-7) and np.max(b.u) > 2 - 1e-6


def test_linkage_offset_and_no_link():
    f_x, f_u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.Function("f", [f_x, f_u], [ca.vertcat(f_x[1], f_u)])
    ocp = OcpProblem()
    p1 = ocp.add_phase("a", f, ["pos", "vel"], ["acc"], duration=Duration(fixed=1.0))
    p1.initial(pos=0, vel=0)
    p1.add_lagrange("effort", ca.Function("L", [f_x, f_u], [f_u**2]))
    p2 = ocp.add_phase("b", f, ["pos", "vel"], ["acc"], duration=Duration(fixed=1.0), link=None)
    ocp.link("a", "b", ["pos"], offset=0.5)  # a jump of +0.5 in pos, velocity free to jump
    p2.final(pos=2.0, vel=0.0)
    p2.add_lagrange("effort", ca.Function("L", [f_x, f_u], [f_u**2]))
    sol = solve(ocp, Radau(10, 3), verbose=False)
    assert sol.success, sol.report()
    a, b = sol.phases
    assert b.x[0, 0] - a.x[0, -1] == pytest.approx(0.5, abs=1e-8)


def test_sample_interpolation_save_load(tmp_path, min_time_problem, lq):
    sol = solve(lq.problem(), HermiteSimpson(8), verbose=False, ipopt_options={"tol": 1e-12})
    ph = sol.phases[0]
    # interpolation reproduces the node values
    assert np.allclose(ph.state(ph.t_x), ph.x, atol=1e-12)
    t_u, itv = ph.grid("u")
    assert np.allclose(ph.control(t_u, interval=itv), ph.u, atol=1e-12)
    # sample a model quantity given as a casadi Function, refined
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    power = ca.Function("p", [x, u], [ca.vertcat(x * u, x**2)])
    t, v = ph.sample(power, grid="x", refine=5)
    assert v.shape == (2, 8 * 5 + 1) and t.size == 41
    assert np.allclose(v[1], ph.state(t)[0] ** 2)
    # save / load roundtrip gives the same interpolants
    path = sol.save(tmp_path / "lq.npz")
    back = load_solution(path)
    tt = np.linspace(0, 2, 33)
    assert np.allclose(back.phases[0].state(tt), ph.state(tt), atol=1e-14)
    assert np.allclose(back.phases[0].control(tt), ph.control(tt), atol=1e-14)
    assert back.status == sol.status and back.objective == pytest.approx(sol.objective)


def test_warm_start_primal_dual(tmp_path, min_time_problem):
    ocp = min_time_problem()
    m = Radau(12, 3)
    cold = solve(ocp, m, verbose=False)
    path = cold.save(tmp_path / "cold.npz")
    warm = solve(ocp, m, verbose=False, warm_start=path)
    assert warm.success
    assert warm.iterations <= 5 < cold.iterations
    assert warm.objective == pytest.approx(cold.objective, rel=1e-8)
    # a small change of a bound: the cached NLP is reused and the warm start stays short
    ocp.phases[0].bound_input("acc", -0.9, 0.9)
    tr = transcribe(ocp, m)
    n_solvers = len(tr._solvers)
    warm2 = solve(ocp, m, verbose=False, warm_start=cold)
    # structural, not a wall-clock check: solve reuses the cached transcription of the changed problem
    # (its graph is not rebuilt) and adds one IPOPT instance (the warm-start options) to it
    assert warm2.success and transcribe(ocp, m) is tr and len(tr._solvers) == n_solvers + 1
    assert warm2.objective == pytest.approx(2 / np.sqrt(0.9), abs=1e-6)
    assert warm2.iterations < cold.iterations


def test_node_value_guess(min_time_problem):
    """A guess given as node values (T, X, U) per phase: the converged point restarts at the
    optimum in a few iterations; a wrong shape is one line naming the phase and shapes."""
    ocp = min_time_problem()
    m = Radau(12, 3)
    cold = solve(ocp, m, verbose=False)
    nodes = transcribe(ocp, m).unpack(np.asarray(cold.nlp["w"], float))
    again = solve(ocp, m, guess=nodes, verbose=False, refine=False)
    assert again.success and again.iterations <= 10 < cold.iterations
    assert again.objective == pytest.approx(cold.objective, rel=1e-8)
    T, X, U = nodes[0]
    with pytest.raises(ValueError, match=r"phase 0: X \(\d+, 36\)"):
        solve(ocp, m, guess=[(T, X[:, :-1], U)], verbose=False)


def test_simulated_guess(lq):
    sol = solve(lq.problem(), Radau(10, 3), guess="simulate", verbose=False)
    assert sol.success and abs(sol.objective - lq.J_star) < 1e-5


def test_infeasible_is_reported(min_time_problem):
    # rest-to-rest over 1 m needs T >= 2 s; allow at most 1.5 s
    sol = solve(min_time_problem(t_max=1.5), Radau(10, 3), verbose=False)
    assert not sol.success
    assert sol.status in ("infeasible", "failed")
    assert sol.violations, sol.report()
    worst = sol.violations[0]
    assert worst["phase"] == "move" and worst["violation"] > 1e-3
    assert "phase 'move'" in sol.report() and "not solved" in sol.message
    assert sol.nlp["w"].size > 0  # the best iterate is kept


def test_inaccurate_until_refined(lq):
    ocp = lq.problem()
    coarse = solve(ocp, HermiteSimpson(3), verbose=False, refine=False, resim_tol=1e-6)
    assert coarse.status == "inaccurate" and not coarse.success
    assert "re-simulates" in coarse.message
    fine = solve(ocp, HermiteSimpson(3), verbose=False, refine=True, resim_tol=1e-6, max_refinements=6)
    assert fine.success, fine.report()
    assert fine.phases[0].N > 3 and fine.resim_error <= 1e-6 and fine.refinements >= 1


def test_transcription_cache_and_row_names(lq):
    ocp = lq.problem()
    tr1 = transcribe(ocp, Radau(7, 2))
    tr2 = transcribe(ocp, Radau(7, 2))
    assert tr1 is tr2 and tr2.graph_time == 0.0
    assert len(tr1.rows.name) == tr1.n_g
    assert all(n.startswith(("defect.collocation", "start_control_bound", "control_hull_bound")) for n in tr1.rows.name)
    assert sum(n.startswith("defect") for n in tr1.rows.name) == 7 * 2


@pytest.mark.parametrize("kwargs, msg", [({"min": 0.0, "max": 1.0}, "strictly positive"),
                                         ({"min": None, "max": 1.0}, "strictly positive"),
                                         ({"min": 2.0, "max": 1.0}, "above max"),
                                         ({"fixed": -1.0}, "> 0")])
def test_duration_validation(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        Duration(**kwargs)


def test_bound_validation(min_time_problem):
    ph = min_time_problem().phases[0]
    with pytest.raises(ValueError, match="above upper"):
        ph.bound_input("acc", 2, 1)
    with pytest.raises(KeyError, match="unknown state"):
        ph.bound_state("nope", 0, 1)
