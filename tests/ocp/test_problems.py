"""Every shipped maneuver solves from a cold start, satisfies its bounds and boundary conditions at
every collocation point, crosses the surface where it should and re-simulates within tolerance."""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.model import build_model
from tjff_ocp.ocp import cli, load_solution, solve
from tjff_ocp.ocp.maneuver import build_problem
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.params import load_vehicle
from tjff_ocp.results import read_csv

ROOT = Path(__file__).resolve().parents[2]
PROBLEMS = ROOT / "problems"
TOL = 1e-6  # bound tolerance (IPOPT constr_viol_tol is 1e-4 on scaled rows; bounds are kept by IPOPT)


@pytest.fixture(scope="module")
def vehicle():
    params = load_vehicle(PROBLEMS / "vehicles" / "tjff.yaml")
    return params, build_model(params)


def _solve(name: str, vehicle, overrides=()):
    params, model = vehicle
    spec, _ = load_maneuver(PROBLEMS / f"{name}.yaml", list(overrides))
    built = build_problem(spec, model, params)
    t = spec.transcription
    sol = solve(built.problem, built.method, verbose=False, ipopt_options=dict(spec.solver.ipopt),
                resim_tol=t.resim_tol, refine=t.refine, max_refinements=t.max_refinements,
                presolve=t.presolve_intervals)  # as the CLI solves it
    return spec, built, sol


@pytest.fixture(scope="module")
def solved(vehicle):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = _solve(name, vehicle)
        return cache[name]

    return get


def _check_bounds_and_bcs(built, sol, model):
    for ph, ps in zip(built.problem.phases, sol.phases):
        # IPOPT may relax bounds by 1e-8 relative (bound_relax_factor): compare on the nominal scale
        tx, tu = (TOL * ps.x_scale)[:, None], (TOL * ps.u_scale)[:, None]
        assert np.all(ps.x >= ph.x_lb[:, None] - tx) and np.all(ps.x <= ph.x_ub[:, None] + tx), ph.name
        assert np.all(ps.u >= ph.u_lb[:, None] - tu) and np.all(ps.u <= ph.u_ub[:, None] + tu), ph.name
        # boundary values: fixed ones hold, ranges are respected
        assert np.all(ps.x[:, 0] >= ph.x0_lb - tx[:, 0]) and np.all(ps.x[:, 0] <= ph.x0_ub + tx[:, 0]), ph.name
        assert np.all(ps.x[:, -1] >= ph.xf_lb - tx[:, 0]) and np.all(ps.x[:, -1] <= ph.xf_ub + tx[:, 0]), ph.name
        # path constraints at the control nodes (states from the collocation polynomial)
        t_u, itv = ps.grid("u")
        for c in ph.path:
            _, v = ps.sample(c.fun, grid=t_u)
            assert np.all(v >= c.lb[:, None] - 1e-5) and np.all(v <= c.ub[:, None] + 1e-5), (ph.name, c.name)
        for c in ph.boundary:
            x, u = (ps.x[:, 0], ps.control(ps.t0)[:, 0]) if c.where == "start" else (ps.x[:, -1], ps.u[:, -1])
            v = np.array(c.fun(x, u)).ravel()
            assert np.all(v >= c.lb - 1e-5) and np.all(v <= c.ub + 1e-5), (ph.name, c.name, v)
        assert ph.duration.bounds[0] - TOL <= ps.duration <= ph.duration.bounds[1] + TOL
    for a, b in zip(sol.phases[:-1], sol.phases[1:]):
        assert np.allclose(a.x[:, -1], b.x[:, 0], atol=1e-8), "states continuous across phases"


def _medium_checks(sol, model, params):
    medium = model.output("rotor_medium")
    for ps in sol.phases:
        _, rm = ps.sample(medium, grid="u")
        if ps.name in ("submerged", "transit"):
            assert np.all(rm > 1 - 1e-6), ps.name        # every rotor in water: water gear is valid
            assert np.all(ps.x_named("z_n") >= params.hull_height / 2 - TOL)
        if ps.name == "airborne":
            assert np.all(rm < 1e-6), ps.name            # every rotor in air: air gear is valid


# The default suite solves the README's main job (shared with the CLI test below); the other three
# cold solves took 256-299 s each of a 54 min suite on the loaded 2-core machine: slow (issue 14).
_SLOW = pytest.mark.slow


@pytest.mark.parametrize("name", ["water_exit", pytest.param("dive", marks=_SLOW),
                                  pytest.param("surface_dive", marks=_SLOW),
                                  pytest.param("underwater_transit", marks=_SLOW)])
def test_shipped_problem_solves(name, solved, vehicle):
    params, model = vehicle
    spec, built, sol = solved(name)
    assert sol.success, sol.report()
    assert sol.resim_error <= spec.transcription.resim_tol
    assert all(p.resim_error <= spec.transcription.resim_tol for p in sol.phases)
    _check_bounds_and_bcs(built, sol, model)
    _medium_checks(sol, model, params)
    for ps in sol.phases:
        assert np.all(np.abs(ps.x_named("theta")) < math.radians(89))
        assert np.all(np.abs(ps.u[4:8]) <= params.tilt_rate_max * (1 + TOL))


# Cold solves as the CLI runs them (issue 14, item 4; BENCHMARKS.md, planner speed, s14-iter and
# s14-cold4): (pre-solve iterations max, first-mesh iterations max, objective). The first mesh is the
# file's or the one the pre-solve's re-simulation predicts (presolve.predicted_meshes): no refinement
# round. Measured (s14-cold4, the first mesh's start pushed 1e-3 into its bounds; the files' tilt
# guesses without offset): dive 110 + 15, surface dive 124 + 14, transit 54 + 12, water exit 56 + 12.
_COLD = {"water_exit": (65, 20, 1.999723544), "dive": (118, 18, 2.179944243),
         "surface_dive": (132, 18, 1.200448902), "underwater_transit": (60, 15, 2.338336628)}


@pytest.mark.parametrize("name", ["water_exit", pytest.param("dive", marks=_SLOW),
                                  pytest.param("surface_dive", marks=_SLOW),
                                  pytest.param("underwater_transit", marks=_SLOW)])
def test_shipped_problem_cold_iterations(name, solved):
    """The pre-solve and one first mesh, without a refinement round, to the recorded objective; the
    water exit's pre-solve stops at the mirror-symmetric saddle, finds its negative curvature and
    leaves it for a minimum (at the second check IPOPT's own last factorizations had the right
    inertia without a Hessian shift, so no eigenvalue solve was needed)."""
    spec, built, sol = solved(name)
    pre_max, fine_max, J = _COLD[name]
    pre = sol.history[0]["presolve"]
    assert sol.success and len(sol.history) == 1, sol.history
    assert pre["iterations"] <= pre_max and sol.history[0]["iterations"] <= fine_max, sol.history
    assert sol.objective == pytest.approx(J, rel=1e-4)
    if name == "water_exit":
        checks = pre["saddle_checks"]
        assert min(checks[0]["eigenvalues"]) < -1e-4 and checks[0]["objective"] > sol.objective + 0.03
        assert len(checks) == 2 and "skipped" in checks[-1] and "eigenvalues" not in checks[-1], checks
    # the fine mesh's IPOPT ended without a Hessian shift (no saddle of its barrier problem)
    assert sol.history[-1]["inertia_correct"] is True


def test_water_exit_crosses_the_surface(solved, vehicle):
    params, model = vehicle
    _, _, sol = solved("water_exit")
    sub, breach, air = sol.phases
    z_b = breach.state(np.linspace(breach.t0, breach.t_end, 200))[2]
    assert sub.x_named("z_n")[0] == pytest.approx(1.0) and air.x_named("z_n")[-1] == pytest.approx(-1.0)
    assert z_b[0] > 0 > z_b[-1]                     # the breach phase contains the crossing
    _, sigma, _ = sol.sample(model.output("submerged_fraction"), grid="x")
    assert sigma.max() == pytest.approx(1.0) and sigma.min() == pytest.approx(0.0, abs=1e-9)
    # the breach is a rising one: vertical speed at the end of the submerged phase
    vz = float(model.f(sub.x[:, -1], sub.u[:, -1])[2])
    assert vz <= -0.8 + 1e-6
    # the air phase ends in an air hover: thrust ~ weight
    thrust = np.array(model.output("thrust")(air.x[:, -1], air.u[:, -1])).ravel()
    assert thrust.sum() == pytest.approx(params.weight, rel=0.05)


@_SLOW
def test_dive_and_surface_dive_go_under(solved, vehicle):
    params, model = vehicle
    _, _, dive = solved("dive")
    assert dive.phases[0].x_named("z_n")[0] == pytest.approx(-1.0)
    assert dive.phases[-1].x_named("z_n")[-1] == pytest.approx(1.0)
    entry = dive.phase("entry")
    z = entry.state(np.linspace(entry.t0, entry.t_end, 200))[2]
    assert z[0] < 0 < z[-1]
    _, _, sd = solved("surface_dive")
    assert sd.phases[0].x_named("z_n")[0] == pytest.approx(0.036)
    assert sd.phases[-1].x_named("z_n")[-1] == pytest.approx(1.0)
    # under water, hover needs tilted units: net buoyancy is held by a thrust component pointing down
    last = sd.phases[-1]
    tz = np.array(model.output("tau_p")(last.x[:, -1], last.u[:, -1])).ravel()[2]
    assert tz == pytest.approx(params.buoyancy_full - params.weight, rel=0.02)


@_SLOW
def test_underwater_transit_respects_tilt_limits(solved):
    _, _, sol = solved("underwater_transit")
    ps = sol.phases[0]
    beta = ps.x[12:16]
    assert np.all(np.abs(beta) <= math.radians(120) * (1 + TOL))
    assert ps.x_named("x_n")[-1] == pytest.approx(3.0)


def test_cli_solve_writes_results(tmp_path, capsys, solved):
    # warm-started from the cold solve of the fixture (the cold path of the CLI is exercised by the
    # infeasible case below): same optimum in a few iterations, and every result file
    _, _, cold = solved("water_exit")
    start = cold.save(tmp_path / "cold.npz")
    out = tmp_path / "we"
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["solve", str(PROBLEMS / "water_exit.yaml"), "--out", str(out),
                              "--warm-start", str(start)])
    assert args.func(args) == 0, capsys.readouterr().err
    # the compact progress view on stderr, IPOPT's raw log in DIR/solver.log only
    captured = capsys.readouterr()
    assert "This is Ipopt" not in captured.out + captured.err and "iter    objective" not in captured.err
    assert "solve with IPOPT on mesh 1: " in captured.err and "(warm start)" in captured.err
    assert " it    0  J " in captured.err and "inf_pr" in captured.err
    log = (out / "solver.log").read_text()
    assert "This is Ipopt" in log and "iter    objective    inf_pr" in log and "EXIT: Optimal Solution Found" in log
    summary = json.loads((out / "summary.json").read_text())
    for key in ("status", "objective", "phase_durations_s", "final_time_s", "ipopt_iterations", "build_time_s",
                "solve_time_s", "max_resimulation_error", "max_constraint_violation"):
        assert key in summary
    assert summary["status"] == "solved" and summary["max_resimulation_error"] <= 1e-3
    assert summary["ipopt_iterations"] <= 10 and summary["mesh_refinements"] == 0  # its own mesh is reused
    assert summary["objective"] == pytest.approx(cold.objective, rel=1e-6)
    cols, units = read_csv(out / "trajectory.csv")
    assert units["time"] == "s" and units["z_n"] == "m" and units["omega_1"] == "rad/s" and units["beta_1"] == "rad"
    assert set(cols["phase"]) == {"submerged", "breach", "airborne"}
    assert np.all(np.diff(cols["time"]) >= 0)
    sol = load_solution(out / "solution.npz")
    assert sol.success and sol.final_time == pytest.approx(summary["final_time_s"])
    for png in ("states.png", "tilt_angles.png", "rotor_speeds.png", "side_view.png", "crossing.png"):
        assert (out / png).stat().st_size > 10_000
    assert start.read_bytes() == (tmp_path / "cold.npz").read_bytes()  # the user's file is untouched


def _warm_re_solve(solved, vehicle, override, **kw):  # type: ignore[no-untyped-def]
    """The water exit re-solved from its cold optimum after one ``--set`` override; must be solved."""
    _, _, cold = solved("water_exit")
    params, model = vehicle
    spec, _ = load_maneuver(PROBLEMS / "water_exit.yaml", [override])
    built = build_problem(spec, model, params)
    sol = solve(built.problem, built.method, warm_start=cold, verbose=False, ipopt_options=dict(spec.solver.ipopt),
                **kw)
    assert sol.status == "solved", sol.message
    return cold, params, sol


@pytest.fixture(scope="module")
def warm_solved(solved, vehicle):
    """``get(override, predictor=False)``: :func:`_warm_re_solve`, each once per module."""
    cache = {}

    def get(override, predictor=False):
        if (override, predictor) not in cache:
            cache[override, predictor] = _warm_re_solve(solved, vehicle, override, warm_predictor=predictor)
        return cache[override, predictor]

    return get


def test_warm_re_solve_after_a_small_change(solved, vehicle):
    """Warm start (primal and dual values, its own mesh) after raising the end altitude by 0.1 m:
    at most 10 IPOPT iterations and no refinement (issue 14: 10 + 10 with a refinement, when the
    clipped control overshoot made the first warm solve re-simulate at 1.08e-3)."""
    cold, params, sol = _warm_re_solve(solved, vehicle, "phases.airborne.end.altitude=1.1")
    assert sol.refinements == 0 and sol.iterations <= 10, sol.history
    assert [p.N for p in sol.phases] == [p.N for p in cold.phases]
    z_end = sol.phases[-1].x_named("z_n")[-1]
    assert z_end == pytest.approx(params.z_surface - 1.1, abs=1e-6)


def test_warm_re_solve_after_a_deeper_start(warm_solved):
    """Warm start after starting 0.1 m deeper: solved on its own mesh without a refinement. Not yet
    within the issue's 10 iterations (21 measured): the new optimum changes the activity of 36
    bounds (rotor-speed and pitch hull rows of the submerged phase and the breach; the end-altitude
    change: 2), and the interior-point warm start takes short steps through each change (tried:
    warm_start_bound_push 1e-4..1e-2, mu_init 1e-9..1e-3, other mu oracles: 13-41)."""
    cold, params, sol = warm_solved("phases.submerged.start.depth=1.1")
    assert sol.refinements == 0 and sol.iterations <= 25, sol.history
    assert sol.phases[0].x_named("z_n")[0] == pytest.approx(params.z_surface + 1.1, abs=1e-9)


def test_warm_predictor_after_a_deeper_start(warm_solved):
    """The same re-solve started from the tangential predictor (``warm_predictor=True``): at most
    10 IPOPT iterations (the stretch: 17), no refinement, the start depth exact, and the same
    optimum as the stretched warm start's (measured 1e-11 relative). The predictor's linear solves
    are counted apart: history's ``predictor``."""
    cold, params, sol = warm_solved("phases.submerged.start.depth=1.1", predictor=True)
    assert sol.refinements == 0 and sol.iterations <= 10, sol.history
    pred = sol.history[0]["predictor"]
    assert 1 <= pred["sweeps"] <= 8
    assert sol.phases[0].x_named("z_n")[0] == pytest.approx(params.z_surface + 1.1, abs=1e-9)
    _, _, plain = warm_solved("phases.submerged.start.depth=1.1")
    assert sol.objective == pytest.approx(plain.objective, rel=1e-6)
    assert sol.iterations < plain.iterations


def test_infeasible_maneuver_reports_and_exits_nonzero(tmp_path, capsys):
    # 3 m in at most 0.6 s under water is beyond the water gear
    out = tmp_path / "inf"
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["solve", str(PROBLEMS / "underwater_transit.yaml"), "--out", str(out), "--quiet",
                              "--set", "phases.transit.duration={min: 0.5, max: 0.6}",
                              "--set", "solver.ipopt.max_iter=150"])
    code = args.func(args)
    err = capsys.readouterr().err
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] in ("infeasible", "failed") and not summary["success"]
    assert summary["worst_violations"] and summary["worst_violations"][0]["phase"] == "transit"
    assert "not solved" in err and "phase 'transit'" in err
    assert load_solution(out / "solution.npz").status == summary["status"]  # the best iterate is saved
    # the elastic re-solve names the user's limits that must move (issue 14): the duration cap
    diag = summary["diagnosis"]
    assert diag["status"] == "diagnosed", diag["text"]
    keys = {d["key"]: d for d in diag["limits"]}
    assert "phases.transit.duration.max" in keys, diag["text"]
    assert keys["phases.transit.duration.max"]["required"] > 0.6
    assert "must be at least" in err


def test_min_energy_term_integrates_model_power(vehicle):
    """The min_energy objective is the Radau quadrature of the model output 'power' [W] over time."""
    import casadi as ca

    from tjff_ocp.ocp import transcribe
    from tjff_ocp.ocp.guess import interpolated_guess
    from tjff_ocp.ocp.solve import _phase_solutions

    params, model = vehicle
    spec, _ = load_maneuver(PROBLEMS / "water_exit.yaml",
                            ["objective.min_time=0", "objective.control_effort=0", "objective.control_rate=0",
                             "objective.min_energy=1"])
    built = build_problem(spec, model, params)
    tr = transcribe(built.problem, built.method, cache=False)
    w0 = tr.pack(interpolated_guess(tr))
    J = float(ca.Function("J", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["f"]])(w0, tr.parameters()))
    energy = 0.0
    for ps in _phase_solutions(tr, w0):
        t = np.linspace(ps.t0, ps.t_end, 4001)
        _, pw = ps.sample(model.output("power"), grid=t)
        energy += np.trapezoid(pw[0], t)
    assert energy > 10.0  # the air phase alone needs ~150 W
    assert J == pytest.approx(energy, rel=2e-3)
