"""The condensed stage layout for FATROP (``fatrop_options={"layout": "condensed"}``,
:class:`tjff_ocp.ocp.stagewise.CondensedTranscription`): the collocation states are eliminated
inside each stage by Newton's method, the stage carries only ``[x, T, u_prev]`` and the control
nodes, and the optimum is the engine's optimum on the same mesh. Also: both stage-wise layouts
carry the path constraints at a phase's first node, as the engine does. Timings are benchmarks
(``benchmarks/bench_fatrop.py``)."""
from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from tjff_ocp.ocp import Radau, clear_cache, solve, transcribe
from tjff_ocp.ocp.guess import interpolated_guess
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.ocp.stagewise import CondensedTranscription, StagewiseUnsupported, clear_stagewise_cache

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
CONDENSED = {"layout": "condensed"}


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def _pair(make, method, **kw):
    clear_cache()
    clear_stagewise_cache()
    ip = solve(make(), method, refine=False, verbose=False, **kw)
    cd = solve(make(), method, refine=False, verbose=False, solver="fatrop", fatrop_options=dict(CONDENSED), **kw)
    return ip, cd


def test_condensed_known_optima_equal_ipopt(min_time_problem, lq, two_phase) -> None:
    # minimum time over 1 m with |u| <= 1: T* = 2
    ip, cd = _pair(min_time_problem, Radau(N=10, degree=3))
    assert ip.success and cd.success, (ip.message, cd.message)
    assert cd.ipopt_status == "FATROP_Solve_Succeeded"
    assert _rel(cd.objective, ip.objective) <= 1e-6 and abs(cd.objective - 2.0) <= 1e-6
    assert abs(cd.resim_error - ip.resim_error) <= 1e-6
    # scalar LQ: J* = P(0) x0^2 (Riccati closed form); the states come from the Newton roots
    ip, cd = _pair(lq.problem, Radau(N=10, degree=3))
    assert ip.success and cd.success
    assert _rel(cd.objective, ip.objective) <= 1e-8 and _rel(cd.objective, lq.J_star) <= 1e-6
    np.testing.assert_allclose(cd.phases[0].x, ip.phases[0].x, atol=1e-8)
    np.testing.assert_allclose(cd.phases[0].x[0], lq.x_star(cd.phases[0].t_x), atol=1e-5)
    # two phases: the switch is the gap from the first phase's end stage
    make, T_star, _ = two_phase
    ip, cd = _pair(make, Radau(N=10, degree=3))
    assert ip.ipopt_status == "Solve_Succeeded" and cd.ipopt_status == "FATROP_Solve_Succeeded"
    assert _rel(cd.objective, ip.objective) <= 1e-6 and abs(cd.objective - T_star) <= 1e-3
    assert cd.status == ip.status  # the bang-bang phase re-simulates at 8e-3 on 10 intervals
    a, b = cd.phases
    assert abs(a.x[0, -1] - 1.0) <= 1e-7 and abs(b.x[0, 0] - 1.0) <= 1e-7
    assert abs(b.x[1, 0] - a.x[1, -1]) <= 1e-7


def test_condensed_effort_and_smoothness_terms_equal_the_engine() -> None:
    """Minimum time with control effort and the control-smoothness term (which couples the last
    control node of an interval with the next interval's first, through ``u_prev``): a unique
    optimum, the same on the condensed layout as on the engine's."""
    from tjff_ocp.ocp import Duration, OcpProblem

    def make():
        x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
        ocp = OcpProblem()
        ph = ocp.add_phase("move", ca.Function("f", [x, u], [ca.vertcat(x[1], u)]), ["pos", "vel"], ["acc"],
                           duration=Duration(min=0.1, max=10, guess=1.0))
        ph.bound_input("acc", -1, 1)
        ph.initial(pos=0, vel=0)
        ph.final(pos=1, vel=0)
        ph.add_lagrange("effort", ca.Function("L", [x, u], [0.1 * u**2]))
        ph.add_control_smoothness(0.01)
        ocp.minimize_time()
        return ocp

    ip, cd = _pair(make, Radau(N=10, degree=3))
    assert ip.ipopt_status == "Solve_Succeeded" and cd.ipopt_status == "FATROP_Solve_Succeeded"
    assert _rel(cd.objective, ip.objective) <= 1e-7
    np.testing.assert_allclose(cd.phases[0].u, ip.phases[0].u, atol=1e-5)
    assert abs(cd.phases[0].duration - ip.phases[0].duration) <= 1e-6


def test_condensed_stage_is_state_and_control_nodes_only(two_phase) -> None:
    """Per stage: state [x, T, u_prev] (2 + 1 + 1), control the d = 3 control nodes; an end stage
    per phase (the switch carries the next duration); FATROP detects exactly this, and the node
    values unpacked from the stage variables satisfy the engine's collocation equations."""
    clear_stagewise_cache()
    method = Radau(N=4, degree=3)
    cd = CondensedTranscription(two_phase[0](), method)
    dims = cd.stage_dims()
    assert dims["nx"] == [4] * 10
    assert dims["nu"] == [3, 3, 3, 3, 1, 3, 3, 3, 3, 0]
    assert cd.n_w == 10 * 4 + 8 * 3 + 1  # no collocation-state variables
    s = cd.solver({"print_level": 0, "max_iter": 1})
    lbx, ubx, lbg, ubg = cd.bounds()
    x0 = np.clip(cd.pack(interpolated_guess(cd)), lbx, ubx)
    s(x0=x0, p=cd.parameters(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    st = s.stats()
    assert list(st["nx"]) == dims["nx"] and list(st["nu"]) == dims["nu"] and list(st["ng"]) == dims["ng"]
    # at FATROP's optimum, the node values unpacked from the stage variables (collocation states:
    # the Newton roots) satisfy the engine's collocation equations and constraints
    s = cd.solver({"print_level": 0})
    res = s(x0=x0, p=cd.parameters(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    assert s.stats()["success"]
    tr = transcribe(two_phase[0](), method, cache=False)
    w = tr.pack(cd.unpack(np.array(res["x"]).ravel()))
    g = np.array(ca.Function("g", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["g"]])(w, tr.parameters())).ravel()
    defects = np.array([nm.startswith("defect.") for nm in tr.rows.name])
    assert defects.sum() == 2 * 4 * 3 * 2 and np.max(np.abs(g[defects])) <= 1e-7  # FATROP tol 1e-8 on the gaps
    lbx_e, ubx_e, lbg_e, ubg_e = tr.bounds()
    assert np.all(g >= lbg_e - 1e-7) and np.all(g <= ubg_e + 1e-7)
    assert np.all(w >= lbx_e - 1e-8) and np.all(w <= ubx_e + 1e-8)


def _start_limited(layout: str | None):
    """Minimum time over 1 m with |u| <= 1 and the path constraint u - 4 pos <= 0.5: it binds at
    the start (pos = 0, so u(0) <= 0.5) and nowhere else once pos > 1/8."""
    from tjff_ocp.ocp import Duration, OcpProblem

    def make():
        x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
        ocp = OcpProblem()
        ph = ocp.add_phase("move", ca.Function("f", [x, u], [ca.vertcat(x[1], u)]), ["pos", "vel"], ["acc"],
                           duration=Duration(min=0.1, max=10.0, guess=2.0))
        ph.bound_input("acc", -1, 1)
        ph.initial(pos=0, vel=0)
        ph.final(pos=1, vel=0)
        ph.add_path_constraint("start_limit", ca.Function("c", [x, u], [u - 4 * x[0]]), ub=0.5)
        ocp.minimize_time()
        return ocp

    return make


@pytest.mark.parametrize("layout", ["stagewise", "condensed"])
def test_path_constraints_hold_at_the_phase_start(layout: str) -> None:
    make = _start_limited(layout)
    clear_cache()
    clear_stagewise_cache()
    method = Radau(N=8, degree=3)
    ip = solve(make(), method, refine=False, verbose=False)
    fa = solve(make(), method, refine=False, verbose=False, solver="fatrop", fatrop_options={"layout": layout})
    assert ip.ipopt_status == "Solve_Succeeded" and fa.ipopt_status == "FATROP_Solve_Succeeded"
    assert _rel(fa.objective, ip.objective) <= 1e-6
    ph = fa.phases[0]
    u0 = float(ph.control(np.array([ph.t0]), interval=np.array([0]))[0, 0])  # the start control
    assert u0 - 4 * ph.x[0, 0] <= 0.5 + 1e-7
    assert abs(u0 - 0.5) <= 1e-5  # it binds there: without the row, u(0) would be 1
    from tjff_ocp.ocp.stagewise import transcribe_stagewise

    tr = transcribe_stagewise(make(), method, condensed=layout == "condensed")
    start_rows = [k for k, (nm, tau) in enumerate(zip(tr.rows.name, tr.rows.tau)) if nm == "path.start_limit" and tau == 0.0]
    assert len(start_rows) == 1


def test_layout_option_is_checked(min_time_problem) -> None:
    with pytest.raises(StagewiseUnsupported) as e:
        solve(min_time_problem(), Radau(N=4), verbose=False, solver="fatrop", fatrop_options={"layout": "dense"})
    assert "layout must be one of stagewise, condensed" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.slow  # ~7-10 s; the stage-wise layout's vehicle test (test_fatrop.py) runs by default
def test_condensed_vehicle_same_objective_as_ipopt() -> None:
    """The underwater transit (16 states, 8 inputs) shortened to 0.5 m in a fixed 3 s, 5 intervals:
    a stage of 25 states and 24 controls, the same optimum as IPOPT on the engine's layout."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.params import load_vehicle

    params = load_vehicle(PROBLEMS / "vehicles" / "tjff.yaml")
    model = build_model(params)
    spec, _ = load_maneuver(PROBLEMS / "underwater_transit.yaml",
                            ["transcription.intervals=5", "phases.transit.duration=3.0", "phases.transit.end.x=0.5"])
    ip, cd = _pair(lambda: build_problem(spec, model, params).problem, Radau(N=5, degree=3))
    assert ip.ipopt_status == "Solve_Succeeded" and cd.ipopt_status == "FATROP_Solve_Succeeded"
    assert _rel(cd.objective, ip.objective) <= 1e-6
    assert abs(cd.resim_error - ip.resim_error) <= 1e-3 * max(ip.resim_error, 1e-3)
    assert cd.max_violation <= 1e-6 and cd.status == ip.status


def test_layout_from_the_maneuver_file() -> None:
    spec, _ = load_maneuver(PROBLEMS / "underwater_transit.yaml",
                            ["solver.name=fatrop", "solver.fatrop.layout=condensed", "solver.fatrop.max_iter=50"])
    assert spec.solver.fatrop == {"max_iter": 50, "layout": "condensed"}
    from tjff_ocp.errors import SpecError

    with pytest.raises(SpecError) as e:
        load_maneuver(PROBLEMS / "underwater_transit.yaml", ["solver.name=fatrop", "solver.fatrop.layout=dense"])
    assert "solver.fatrop" in str(e.value) and "stagewise or condensed" in str(e.value) and "\n" not in str(e.value)


def test_unsolvable_collocation_equations_give_nan_not_a_false_point() -> None:
    """x' = x^2 over one interval of 1 s: from x0 = 0.1 the Radau equations have a root (Newton
    finds it; the engine's defects vanish there); from x0 = 10 the solution blows up at t = 0.1 s
    and the equations have no real root: the stage function returns NaN (the solver must shorten
    its step), never values off the collocation polynomial."""
    from tjff_ocp.ocp import Duration, OcpProblem

    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    ocp = OcpProblem()
    ph = ocp.add_phase("blow", ca.Function("f", [x, u], [x**2 + u]), ["x"], ["u"], duration=Duration(fixed=1.0))
    ph.add_lagrange("effort", ca.Function("L", [x, u], [u**2]))
    method = Radau(N=1, degree=3)
    cd = CondensedTranscription(ocp, method)
    cb = cd._callbacks[0]
    tr = transcribe(ocp, method, cache=False)
    ge = ca.Function("ge", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["g"]])
    defects = np.array([nm.startswith("defect.") for nm in tr.rows.name])
    q = ca.DM([[1.0], [0.0]])
    for x0, solvable in ((0.1, True), (10.0, False)):
        z = ca.DM([x0, 0.0, 0.0, 0.0, 1.0, 0.0])  # [x_0, U (3), T (scaled), u_prev]
        phi = np.array(cb(z, q)).ravel()
        if solvable:
            assert np.all(np.isfinite(phi))
            X = np.array([[x0, *phi[:3]]])  # node 0 and the three Radau roots
            we = tr.pack([(1.0, X, np.zeros((1, 3)))])
            assert np.max(np.abs(np.array(ge(we, tr.parameters())).ravel()[defects])) <= 1e-9
            assert phi[2] > x0  # x grows
        else:
            assert np.all(np.isnan(phi))
