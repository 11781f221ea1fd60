"""The corpus of impossible maneuvers (issue 14, item 3): benchmarks/bench_infeasible.py.

Fast: the cases the file alone contradicts are refused by the pre-solve checks with the expected
key; the elastic re-solve only moves limits the file writes (and durations). Slow: every truly
infeasible case ends exit 1 with summary.json, its diagnosis names the expected key and direction
and its own coarse-mesh check solved; for the cases of ``VALUE_CASES`` the named value is also right
at the shipped mesh: with the limit just beyond it the maneuver solves, half-way from its current
value it does not.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# loaded by path: ``benchmarks`` is also the name of the tests/benchmarks package
_spec = importlib.util.spec_from_file_location("bench_infeasible", ROOT / "benchmarks" / "bench_infeasible.py")
_bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_bench)
CASES, check_values, judge, run_solve = _bench.CASES, _bench.check_values, _bench.judge, _bench.run_solve

SPEC_CASES = [n for n, c in CASES.items() if c["kind"] == "spec"]
ELASTIC_CASES = [n for n, c in CASES.items() if c["kind"] == "elastic"]
#: cases whose named values are also checked at the shipped mesh (BENCHMARKS.md, --check-values).
#: Not the dive with tilt rate 1 deg/s: its values (1.85 / 1.73 deg/s) hold on the diagnosis' coarse
#: mesh (asserted), but with them moved 3 % further the cold solve at the shipped N = 15 did not
#: converge in 1500 iterations (measured 17 Dec, BENCHMARKS.md): not established there.
VALUE_CASES = ["transit_duration_0.6", "water_exit_submerged_0.1s", "water_exit_altitude_5_in_0.8s"]


def _load(case: dict):
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    path = ROOT / "problems" / f"{case['spec']}.yaml"
    spec, vehicle = load_maneuver(path, case["sets"])
    return path, spec, load_vehicle(vehicle)


@pytest.mark.parametrize("name", SPEC_CASES)
def test_spec_cases_are_refused_before_solving(name):
    from tjff_ocp.errors import SpecError
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines

    case = CASES[name]
    path, spec, params = _load(case)
    with pytest.raises(SpecError) as exc:
        check_maneuver(spec, params, path, load_lines(path))
    assert f": {case['key']}: " in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("name", ELASTIC_CASES)
def test_elastic_cases_pass_the_pre_solve_checks(name):
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines

    path, spec, params = _load(CASES[name])
    check_maneuver(spec, params, path, load_lines(path))  # not contradicted by the file: a solve decides


def test_elastic_limits_are_the_ones_the_file_writes():
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.diagnose import _all_limits, maneuver_user_limits
    from tjff_ocp.ocp.maneuver import build_problem

    case = CASES["dive_tilt_rate_1"]
    path, spec, params = _load(case)
    problem = build_problem(spec, build_model(params), params).problem
    hard = maneuver_user_limits(spec, params)
    soft = {(lim.phase, lim.kind, lim.group, lim.side) for k, ph in enumerate(problem.phases)
            for lim in _all_limits(ph, k) if not hard(lim)}
    # written in the file (or by --set): tilt rates, roll and pitch limits, the entry's altitude cap, durations
    assert (0, "input", "beta_dot", "upper") in soft and (2, "input", "beta_dot", "lower") in soft
    assert (0, "state", "phi", "upper") in soft and (1, "state", "theta", "lower") in soft
    assert (1, "state", "z_n", "lower") in soft  # entry: altitude.max 0.15 m
    assert (2, "duration", "duration", "upper") in soft
    # the vehicle's: the gears' rotor-speed ranges, the tilt range, the hull-submerged depth of the water phase
    assert not any(g == "omega" for _, kind, g, _ in soft)
    assert not any(g == "beta" for _, kind, g, _ in soft)
    assert (2, "state", "z_n", "lower") not in soft


@pytest.mark.slow
@pytest.mark.parametrize("name", ELASTIC_CASES)
def test_infeasible_case_names_the_right_limit_and_value(name, tmp_path):
    case = CASES[name]
    r = run_solve(case["spec"], case["sets"], tmp_path / "out")
    assert r["exit"] == 1 and r["summary"] is not None, r["stderr"][-500:]
    v = judge(case, r)
    assert v["right"], v["verdict"]
    assert v["verification"]["solves"], v["verification"]  # the diagnosis' own coarse-mesh check
    for x in v["named"]:
        assert x["required"] > x["current"]  # "at least": the bound must grow


@pytest.mark.slow
@pytest.mark.parametrize("name", VALUE_CASES)
def test_named_value_is_right_at_the_shipped_mesh(name, tmp_path):
    # just beyond the named value the maneuver solves; half-way from the current value it does not
    case = CASES[name]
    v = judge(case, run_solve(case["spec"], case["sets"], tmp_path / "out"))
    assert v["right"], v["verdict"]
    values = check_values(case, v["named"], tmp_path)
    assert values["above"]["converged"], values
    assert not values["below"]["converged"], values
