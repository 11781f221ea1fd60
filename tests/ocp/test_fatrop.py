"""``solver="fatrop"``: the stage-wise layout (tjff_ocp.ocp.stagewise) solved by FATROP reaches the
same optimum as IPOPT on the engine's own layout; what it cannot lay out is refused in one line; a
failed FATROP solve never reports success. Timings are benchmarks (benchmarks/bench_fatrop.py)."""
from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from tjff_ocp.errors import SpecError
from tjff_ocp.ocp import HermiteSimpson, Radau, clear_cache, solve
from tjff_ocp.ocp.guess import interpolated_guess
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.ocp.stagewise import StagewiseTranscription, StagewiseUnsupported


PROBLEMS = Path(__file__).resolve().parents[2] / "problems"


@pytest.fixture(scope="module")
def vehicle():
    from tjff_ocp.model import build_model
    from tjff_ocp.params import load_vehicle

    params = load_vehicle(PROBLEMS / "vehicles" / "tjff.yaml")
    return build_model(params), params


def _both(make, method, **kw):
    clear_cache()
    ip = solve(make(), method, refine=False, verbose=False, **kw)
    fa = solve(make(), method, refine=False, verbose=False, solver="fatrop", **kw)
    return ip, fa


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b)


def test_known_optima_same_objective_as_ipopt(min_time_problem, lq) -> None:
    # minimum time, rest to rest over 1 m with |u| <= 1: T* = 2
    ip, fa = _both(min_time_problem, Radau(N=10, degree=3))
    assert ip.success and fa.success, (ip.message, fa.message)
    assert fa.ipopt_status == "FATROP_Solve_Succeeded"
    assert _rel(fa.objective, ip.objective) <= 1e-6
    assert abs(fa.objective - 2.0) <= 1e-6
    assert abs(fa.phases[0].duration - 2.0) <= 1e-6
    assert fa.history[0]["solver"] == "fatrop"
    # scalar LQ, fixed duration, free end: J* = P(0) x0^2 (Riccati closed form)
    ip, fa = _both(lq.problem, Radau(N=10, degree=3))
    assert ip.success and fa.success
    assert _rel(fa.objective, ip.objective) <= 1e-6
    assert _rel(fa.objective, lq.J_star) <= 1e-6
    np.testing.assert_allclose(fa.phases[0].x[0], lq.x_star(fa.phases[0].t_x), atol=1e-5)


def test_two_phases_switch_is_a_stage(two_phase) -> None:
    """A phase switch is the gap from one phase's last stage into the next phase's first stage."""
    two_phase_problem, TWO_PHASE_T, _ = two_phase
    ip, fa = _both(two_phase_problem, Radau(N=10, degree=3))
    # both converge; the bang-bang second phase re-simulates at 8e-3 on 10 intervals (no refinement)
    assert ip.ipopt_status == "Solve_Succeeded" and fa.ipopt_status == "FATROP_Solve_Succeeded"
    assert fa.status == ip.status and abs(fa.resim_error - ip.resim_error) <= 1e-4
    assert _rel(fa.objective, ip.objective) <= 1e-6
    assert abs(fa.objective - TWO_PHASE_T) <= 1e-3  # bang-bang switch off the mesh
    a, b = fa.phases
    assert abs(a.x[0, -1] - 1.0) <= 1e-7 and abs(b.x[0, 0] - 1.0) <= 1e-7  # linked through the gap
    assert abs(b.x[1, 0] - a.x[1, -1]) <= 1e-7
    assert abs(b.x[0, -1] - 2.0) <= 1e-7 and abs(b.x[1, -1]) <= 1e-7


def test_unlinked_start_state_is_a_switch_control(two_phase) -> None:
    """Only ``pos`` linked: the second phase may start at any speed (a control of the switch
    stage); IPOPT on the engine layout solves the same NLP."""

    def make():
        ocp = two_phase[0]()
        ocp.link(0, 1, ["pos"])
        ocp.phases[1].initial(vel=(0.0, 0.5))
        return ocp

    ip, fa = _both(make, Radau(N=8, degree=3))
    assert ip.ipopt_status == "Solve_Succeeded" and fa.ipopt_status == "FATROP_Solve_Succeeded"
    assert _rel(fa.objective, ip.objective) <= 1e-6
    assert fa.phases[1].x[1, 0] <= 0.5 + 1e-7


def test_stage_structure_is_what_fatrop_detects(two_phase) -> None:
    """Per stage: state [x, T, u_prev], control [d collocation states, d controls] (+ the next
    duration at the switch), stage rows; FATROP's structure detection finds exactly this."""
    clear_cache()
    tr = StagewiseTranscription(two_phase[0](), Radau(N=4, degree=3))
    dims = tr.stage_dims()
    assert dims["nx"] == [4] * 9
    assert dims["nu"] == [9, 9, 9, 10, 9, 9, 9, 9, 0]
    s = tr.solver({"print_level": 0, "max_iter": 1})
    lbx, ubx, lbg, ubg = tr.bounds()
    x0 = np.clip(tr.pack(interpolated_guess(tr)), lbx, ubx)
    s(x0=x0, p=tr.parameters(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    st = s.stats()
    assert list(st["nx"]) == dims["nx"] and list(st["nu"]) == dims["nu"] and list(st["ng"]) == dims["ng"]
    # pack/unpack round trip on the engine's node layout
    guess = interpolated_guess(tr)
    for (T, X, U), (T2, X2, U2) in zip(guess, tr.unpack(tr.pack(guess))):
        assert T2 == pytest.approx(T)
        np.testing.assert_allclose(X2, X)
        np.testing.assert_allclose(U2, U)


def test_small_vehicle_problem_same_objective(vehicle) -> None:
    """The underwater transit (16 states, 8 inputs) shortened to 0.5 m in a fixed 3 s, 5 intervals."""
    from tjff_ocp.ocp.maneuver import build_problem

    model, params = vehicle
    spec, _ = load_maneuver(PROBLEMS / "underwater_transit.yaml",
                            ["transcription.intervals=5", "phases.transit.duration=3.0", "phases.transit.end.x=0.5"])
    # with the controls bounded between the nodes (Bernstein rows) FATROP reaches IPOPT's J to 1e-8
    # but stops at its default tol 1e-8 with return flag 1; at 1e-7 it converges
    ip, fa = _both(lambda: build_problem(spec, model, params).problem, Radau(N=5, degree=3),
                   fatrop_options={"tol": 1e-7})
    assert ip.ipopt_status == "Solve_Succeeded" and fa.ipopt_status == "FATROP_Solve_Succeeded"
    assert _rel(fa.objective, ip.objective) <= 1e-6
    assert abs(fa.resim_error - ip.resim_error) <= 1e-3 * max(ip.resim_error, 1e-3)
    assert fa.max_violation <= 1e-6
    # same status logic as IPOPT: converged but not within the re-simulation tolerance at 5 intervals
    assert fa.status == ip.status == "inaccurate" and not fa.success
    assert "FATROP converged" in fa.message


def test_failed_fatrop_solve_reports_failure(min_time_problem) -> None:
    sol = solve(min_time_problem(), Radau(N=10, degree=3), refine=False, verbose=False,
                solver="fatrop", fatrop_options={"max_iter": 3})
    assert not sol.success and sol.status == "failed"
    assert sol.ipopt_status == "FATROP_Maximum_Iterations_Exceeded"
    assert sol.message.startswith("not solved: FATROP stopped with FATROP_Maximum_Iterations_Exceeded")
    assert sol.violations and sol.max_violation > 1e-6
    assert "worst violated" in sol.message and sol.violations[0]["phase"] == "move"
    assert sol.summary()["success"] is False


def test_infeasible_request_is_not_reported_solved(min_time_problem) -> None:
    """2 s are needed to move 1 m at |u| <= 1; at most 1 s is allowed."""
    sol = solve(min_time_problem(t_max=1.0), Radau(N=6, degree=3), refine=False, verbose=False,
                solver="fatrop", fatrop_options={"max_iter": 60})
    assert not sol.success and sol.status in ("failed", "infeasible")
    assert sol.violations


def _one_line(exc: BaseException) -> str:
    msg = str(exc)
    assert "\n" not in msg and "Traceback" not in msg
    return msg


def test_what_fatrop_cannot_lay_out_is_refused_in_one_line(min_time_problem, two_phase) -> None:
    with pytest.raises(StagewiseUnsupported) as e:
        solve(min_time_problem(), HermiteSimpson(N=5), verbose=False, solver="fatrop")
    assert "needs Radau collocation" in _one_line(e.value)
    ocp = two_phase[0]()
    xa, ua, xb, ub = ca.SX.sym("xa", 2), ca.SX.sym("ua"), ca.SX.sym("xb", 2), ca.SX.sym("ub")
    ev = ca.Function("ev", [xa, ua, xb, ub], [xb[1] - xa[1]])
    ocp.add_event_constraint("start_speed_link", ev, [(0, "start"), (1, "end")], lb=0, ub=0)
    with pytest.raises(StagewiseUnsupported) as e:
        solve(ocp, Radau(N=4), verbose=False, solver="fatrop")
    assert "couples points" in _one_line(e.value) and "use solver: ipopt" in str(e.value)
    with pytest.raises(StagewiseUnsupported) as e:
        solve(min_time_problem(), Radau(N=4), verbose=False, solver="fatrop",
              fatrop_options={"no_such_option": 1.0})
    assert "no_such_option" in _one_line(e.value)
    with pytest.raises(StagewiseUnsupported) as e:
        solve(min_time_problem(), Radau(N=4), verbose=False, solver="snopt")
    assert "unknown solver 'snopt'" in _one_line(e.value)


def test_yaml_solver_key(tmp_path) -> None:
    spec, _ = load_maneuver(PROBLEMS / "underwater_transit.yaml", ["solver.name=fatrop"])
    assert spec.solver.name == "fatrop"
    spec, _ = load_maneuver(PROBLEMS / "underwater_transit.yaml")
    assert spec.solver.name == "ipopt"  # the default
    src = (PROBLEMS / "underwater_transit.yaml").read_text()
    src = "".join(ln for ln in src.splitlines(True) if "guess_tilt_offset_deg" not in ln)  # the solver block replaced below
    (tmp_path / "vehicles").mkdir()
    (tmp_path / "vehicles" / "tjff.yaml").write_text((PROBLEMS / "vehicles" / "tjff.yaml").read_text())
    p = tmp_path / "m.yaml"
    p.write_text(src.replace("solver:\n  ipopt: {max_iter: 1500}", "solver: fatrop"))
    assert load_maneuver(p)[0].solver.name == "fatrop"  # shorthand
    p.write_text(src.replace("  method: radau", "  method: hermite_simpson")
                 .replace("solver:\n  ipopt: {max_iter: 1500}", "solver:\n  name: fatrop"))
    with pytest.raises(SpecError) as e:
        load_maneuver(p)
    msg = _one_line(e.value)
    assert "m.yaml" in msg and "solver: fatrop needs transcription.method: radau" in msg
    p.write_text(src.replace("solver:\n  ipopt: {max_iter: 1500}", "solver:\n  name: fatrop\n  fatropp: {}"))
    with pytest.raises(SpecError) as e:
        load_maneuver(p)
    assert "solver.fatropp" in _one_line(e.value)
    p.write_text(src.replace("solver:\n  ipopt: {max_iter: 1500}", "solver:\n  name: knitro"))
    with pytest.raises(SpecError) as e:
        load_maneuver(p)
    assert "solver.name" in _one_line(e.value)


def test_cli_solver_flag_writes_the_same_outputs(tmp_path, capsys) -> None:
    """``tjff-ocp solve --solver fatrop``: FATROP's log, the usual result files, the solver in the
    summary, and exit code 1 for a converged solve that does not re-simulate within tolerance."""
    import argparse
    import json

    from tjff_ocp.ocp import cli, load_solution

    out = tmp_path / "ut"
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["solve", str(PROBLEMS / "underwater_transit.yaml"), "--out", str(out), "--solver", "fatrop",
                              "--set", "transcription.intervals=5", "--set", "phases.transit.duration=3.0",
                              "--set", "phases.transit.end.x=0.5", "--set", "transcription.refine=false",
                              "--set", "outputs.plots=false", "--set", "solver.fatrop.tol=1e-7"])  # see above
    assert args.func(args) == 1
    captured = capsys.readouterr()
    assert "solver fatrop" in captured.err and "solve with FATROP on mesh 1" in captured.err
    assert "Fatrop" not in captured.out + captured.err  # the compact view, not FATROP's raw log ...
    log = (out / "solver.log").read_text()
    assert "This program contains Fatrop" in log and "iter    objective" in log  # ... which is in the log file
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "inaccurate" and summary["success"] is False
    assert summary["ipopt_status"] == "FATROP_Solve_Succeeded" and summary["solver"] == "fatrop"
    assert summary["history"][0]["solver"] == "fatrop"
    sol = load_solution(out / "solution.npz")
    assert sol.objective == pytest.approx(summary["objective"]) and (out / "trajectory.csv").stat().st_size > 1000
