"""The corpus of impossible maneuvers (issue 14, item 3): benchmarks/bench_infeasible.py.

Fast: the cases the file alone contradicts (fixed and randomized, seed 14) are refused by the
pre-solve checks with the expected key; the elastic re-solve only moves limits the file writes
(and durations); the named change is checked at the user's mesh, and a value that check did not
confirm is stated as a lower bound (on a double integrator with a known optimum). Slow: every truly
infeasible case ends exit 1 with summary.json, its diagnosis names an expected key and direction,
and its text claims exactly what its check at the file's mesh established (solved for
``CONFIRMED_CASES``); for the cases of ``VALUE_CASES`` the named value is also right for cold solves
of the changed file: with the limit just beyond it the maneuver solves, half-way from its current
value it does not. The wider randomized set (seed 15, ``WIDE_CASES``): its file-contradicted cases
are refused before solving, the others pass the pre-solve checks (fast); slow: each gets the right
verdict (a diagnosis naming an expected key, or, for a variant that may be feasible after all, a
solved trajectory), and ``WIDE_VALUE_CASES`` have their named values checked by cold solves. The
borderline set (``BORDERLINE``, limits just below and above the named thresholds): every case
passes the pre-solve checks, and the two transit cases get a right verdict end to end (fast).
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
RANDOM_SPEC = [n for n, c in _bench.RANDOM_CASES.items() if c["kind"] == "spec"]
RANDOM_ELASTIC = [n for n, c in _bench.RANDOM_CASES.items() if c["kind"] == "elastic"]
WIDE_SPEC = [n for n, c in _bench.WIDE_CASES.items() if c["kind"] == "spec"]
WIDE_ELASTIC = [n for n, c in _bench.WIDE_CASES.items() if c["kind"] == "elastic"]
#: cases whose named values are also checked by cold solves of the changed file (BENCHMARKS.md,
#: --check-values). Not the dive with tilt rate 1 deg/s: its value solves at the shipped mesh from
#: the elastic trajectory only after 1079 iterations (228 s CPU), cold not in 1500 (17 Dec).
VALUE_CASES = ["transit_duration_0.6", "water_exit_submerged_0.1s", "water_exit_altitude_5_in_0.8s"]
#: wide (seed 15) cases whose named values are checked the same way (BENCHMARKS.md, --wide --check-values)
WIDE_VALUE_CASES = [n for n in _bench.WIDE_CASES if n.startswith(("w15_transit_duration", "w15_transit_offset",
                                                                    "w15_surface_dive_submerged"))]


@pytest.fixture(autouse=True)
def _no_wall_deadline(monkeypatch):
    """These tests judge the verdicts, not the time: the runs have no wall deadline (the CPU budgets
    alone, load-independent), so that a shared machine does not cut their stages. The wall deadline
    itself is tested in tests/ocp/test_diagnose.py and measured in benchmarks/bench_infeasible.py."""
    monkeypatch.setenv("TJFF_OCP_DIAGNOSIS_WALL_S", "off")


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


#: cases whose named change the check at the file's own mesh finds feasible (IPOPT converges there)
#: within the diagnosis' CPU budget, and of those the ones it also finds solved (re-simulation within
#: tolerance; BENCHMARKS.md: how far the check gets in the budget depends a little on the machine's
#: load, so only the cheapest is asserted); the others (the dive's tilt rate) get a verdict that says
#: what was and was not confirmed
CONFIRMED_CASES = ["transit_duration_0.6", "water_exit_submerged_0.1s"] + \
    [n for n in RANDOM_ELASTIC if n.startswith(("rand_exit_offset", "rand_transit"))]
SOLVED_CASES = ["transit_duration_0.6"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ELASTIC_CASES + RANDOM_ELASTIC)
def test_infeasible_case_names_the_right_limit_and_value(name, tmp_path):
    case = {**CASES, **_bench.RANDOM_CASES}[name]
    r = run_solve(case["spec"], case["sets"], tmp_path / "out")
    assert r["exit"] == 1 and r["summary"] is not None, r["stderr"][-500:]
    v = judge(case, r)
    assert v["right"], v["verdict"]
    ver = v["verification"]
    assert ver["mesh"] == "shipped"  # checked at the mesh the file solves on
    for x in v["limits"]:  # the verdict claims exactly what the check established
        assert x["verified"] == ver["solves"] and x["feasible_at_file_mesh"] == (ver["solves"] or ver["converges"])
    if ver["solves"]:
        assert "checked: with these values the maneuver solves" in v["verdict"]
    elif ver["converges"]:
        assert "checked: with these values IPOPT converges" in v["verdict"] and "inaccurate" in v["verdict"]
    else:
        assert "NOT confirmed" in v["verdict"] and "must be at least" in v["verdict"]
    if name in CONFIRMED_CASES:
        assert ver["solves"] or ver["converges"], ver
    if name in SOLVED_CASES:
        assert ver["solves"], ver
    for x in v["named"]:
        if "at least" in x["text"]:
            assert x["required"] > x["current"]  # the bound must grow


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



@pytest.mark.slow
@pytest.mark.parametrize("name", WIDE_ELASTIC)
def test_wide_variant_gets_the_right_verdict(name, tmp_path):
    # seed 15: a diagnosis naming an expected limit and direction (exit 1, summary.json written),
    # or, for a variant the vehicle may fly after all, a solved trajectory
    case = _bench.WIDE_CASES[name]
    r = run_solve(case["spec"], case["sets"], tmp_path / "out")
    assert r["summary"] is not None, r["stderr"][-500:]
    v = judge(case, r)
    assert v["right"], v["verdict"]
    if v.get("solved"):
        assert r["exit"] == 0 and case.get("or_solved")
        return
    assert r["exit"] == 1
    ver = v["verification"]
    for x in v["limits"]:  # the verdict claims exactly what its check established
        assert x["verified"] == ver["solves"]
    for x in v["named"]:
        if "at least" in x["text"]:
            assert x["required"] > x["current"]
    if name in WIDE_VALUE_CASES:  # just beyond the named value it solves; half-way it does not
        values = check_values(case, v["named"], tmp_path)
        assert values["above"]["converged"], values
        assert not values["below"]["converged"], values


def test_random_variants_are_fixed_by_the_seed():
    # the randomized corpus is reproducible (seed 14) and holds both kinds
    assert list(_bench.random_cases()) == list(_bench.RANDOM_CASES)
    assert list(_bench.random_cases(15)) != list(_bench.RANDOM_CASES)
    assert len(RANDOM_SPEC) >= 2 and len(RANDOM_ELASTIC) >= 2
    # the wider set (seed 15): all four maneuvers, both kinds, every family
    assert list(_bench.random_cases_wide()) == list(_bench.WIDE_CASES) and len(_bench.WIDE_CASES) == 15
    assert list(_bench.random_cases_wide(16)) != list(_bench.WIDE_CASES)
    assert {c["spec"] for c in _bench.WIDE_CASES.values()} == {"dive", "water_exit", "surface_dive",
                                                                 "underwater_transit"}
    assert len(WIDE_SPEC) >= 3 and len(WIDE_ELASTIC) >= 6
    sets = " ".join(s for c in _bench.WIDE_CASES.values() for s in c["sets"])
    for family in ("tilt_rate_max_deg_s", "tilt_max_deg", "duration", "omega_max", "depth.max", "altitude", "end.x"):
        assert family in sets, family


def test_a_variant_that_solves_counts_only_when_it_solved():
    # "random infeasible" variants the vehicle may fly after all: right when solved, not when failed
    case = {"kind": "elastic", "keys": ["duration.max"], "phase": None, "or_solved": True}
    solved = {"exit": 0, "stderr": "", "summary": {"status": "solved", "message": "solved"}}
    assert judge(case, solved)["right"]
    assert not judge(case, {**solved, "summary": {"status": "inaccurate"}})["right"]
    assert not judge(case, {"exit": 1, "stderr": "", "summary": {"status": "failed"}})["right"]
    assert not judge({**case, "or_solved": False}, solved)["right"]


#: The generated variants, seed 14 (RANDOM_CASES) and the wider seed-15 set (WIDE_CASES): (table, name).
_SPEC_VARIANTS = [("random", n) for n in RANDOM_SPEC] + [("wide", n) for n in WIDE_SPEC]
_ELASTIC_VARIANTS = [("random", n) for n in RANDOM_ELASTIC] + [("wide", n) for n in WIDE_ELASTIC]


def _variant(table: str, name: str) -> dict:
    return (_bench.RANDOM_CASES if table == "random" else _bench.WIDE_CASES)[name]


@pytest.mark.parametrize("table,name", _SPEC_VARIANTS)
def test_spec_variants_are_refused_before_solving(table, name):
    from tjff_ocp.errors import SpecError
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines

    case = _variant(table, name)
    path, spec, params = _load(case)
    with pytest.raises(SpecError) as exc:
        check_maneuver(spec, params, path, load_lines(path))
    assert f": {case['key']}: " in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("table,name", _ELASTIC_VARIANTS)
def test_elastic_variants_pass_the_pre_solve_checks(table, name):
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines

    path, spec, params = _load(_variant(table, name))
    check_maneuver(spec, params, path, load_lines(path))


def _move(t_max: float):
    """Rest to rest over 1 m with |acc| <= 1: at least 2 s (T* = 2 sqrt(d / a))."""
    import casadi as ca

    from tjff_ocp.ocp import Duration, OcpProblem

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    ocp = OcpProblem()
    ph = ocp.add_phase("move", ca.Function("f", [x, u], [ca.vertcat(x[1], u)]), ["pos", "vel"], ["acc"],
                       duration=Duration(min=0.1, max=t_max, guess=1.0))
    ph.bound_input("acc", -1.0, 1.0)
    ph.initial(pos=0, vel=0)
    ph.final(pos=1.0, vel=0)
    ocp.minimize_time()
    return ocp


def test_named_change_is_checked_at_the_mesh_the_user_solves():
    from tjff_ocp.ocp import Radau
    from tjff_ocp.ocp.diagnose import elastic_diagnosis

    at = {"method": Radau(N=12), "meshes": None, "refine": True, "max_refinements": 2, "resim_tol": 1e-3}
    d = elastic_diagnosis(_move(1.5), intervals=5, verify_at=at, verify_margins=(0.02, 0.5))
    ver = d["verification"]
    assert d["status"] == "diagnosed" and ver["mesh"] == "shipped" and ver["solves"], ver
    assert ver["tried"][0]["intervals_per_phase"][0] >= 12 and ver["tried"][0]["status"] == "solved"
    lim = d["limits"][0]
    assert lim["verified"] and lim["required"] == pytest.approx(1.5 + 1.02 * (lim["estimate"] - 1.5))
    assert lim["estimate"] == pytest.approx(2.0, rel=0.02)
    assert "checked: with these values the maneuver solves at the mesh of the file" in d["text"]


def test_an_unconfirmed_value_is_stated_as_a_lower_bound():
    # no CPU left for the check at the user's mesh: the verdict must not claim the value suffices
    from tjff_ocp.ocp import Radau
    from tjff_ocp.ocp.diagnose import elastic_diagnosis

    at = {"method": Radau(N=12), "meshes": None, "refine": True, "max_refinements": 2, "resim_tol": 1e-3}
    d = elastic_diagnosis(_move(1.5), intervals=5, verify_at=at, verify_margins=(0.02,), verify_budget_s=1e-6)
    ver = d["verification"]
    assert not ver["solves"] and ver["out_of_time"], ver
    assert not d["limits"][0]["verified"] and d["limits"][0]["required"] == pytest.approx(d["limits"][0]["estimate"])
    assert "lower bounds, NOT confirmed to suffice" in d["text"] and "checked:" not in d["text"]
    assert ver["coarse"]["solves"]  # it still says what it knows: the coarse mesh solves
    assert "it solves on the coarse mesh of the diagnosis" in d["text"]


def test_elastic_input_map_moves_the_bounds_of_the_polynomial_coefficients():
    # the NLP bounds the mapped input's nodes and Bernstein coefficients by [lb, ub]; the map is
    # affine with the elastic sides moved by their slacks (a hard side stays), and its inverse undoes it
    import numpy as np

    from tjff_ocp.ocp.diagnose import _map_inputs

    inf = float("inf")
    umap = [(-1.0, 2.0, 0, 1), (0.0, 5.0, None, 1), (-3.0, 3.0, 0, None), (1.0, 4.0, None, None), (-inf, 2.0, None, 1)]
    s = [0.5, 1.5]
    lo = _map_inputs(umap, [-1.0, 0.0, -3.0, 1.0, -7.0], s)
    hi = _map_inputs(umap, [2.0, 5.0, 3.0, 4.0, 2.0], s)
    assert np.allclose(lo, [-1.5, 0.0, -3.5, 1.0, -5.5]) and np.allclose(hi, [3.5, 6.5, 3.0, 4.0, 3.5])
    v = [0.3, 2.0, -1.0, 2.5, -4.0]
    assert np.allclose(_map_inputs(umap, _map_inputs(umap, v, s), s, inverse=True), v)


def test_a_check_that_converges_inaccurately_keeps_its_margin_unless_told_to_pass_on():
    # a tolerance no mesh reaches: the first margin converges without re-simulating within it after
    # its capped refinements, so the larger margin is tried with the file's refinements; the verdict
    # says feasible (IPOPT converges) but not confirmed to re-simulate within tolerance
    from tjff_ocp.ocp import Radau
    from tjff_ocp.ocp.diagnose import elastic_diagnosis

    at = {"method": Radau(N=6), "meshes": None, "refine": True, "max_refinements": 1, "resim_tol": 1e-14}
    d = elastic_diagnosis(_move(1.5), intervals=5, verify_at=at, verify_margins=(0.02, 0.5),
                          verify_first_refinements=0)
    ver = d["verification"]
    assert not ver["solves"] and ver["converges"] and ver["converges_margin"] == 0.02, ver
    assert [t["margin"] for t in ver["tried"]] == [0.02, 0.5]
    assert [t["max_refinements"] for t in ver["tried"]] == [0, 1]
    assert [len(t["meshes"]) for t in ver["tried"]] == [1, 2]
    assert all(t["converges"] and t["status"] == "inaccurate" for t in ver["tried"])
    lim = d["limits"][0]
    assert not lim["verified"] and lim["feasible_at_file_mesh"]
    assert lim["required"] == pytest.approx(1.5 + 1.02 * (lim["estimate"] - 1.5))  # the value IPOPT converged with
    assert "IPOPT converges at the mesh of the file" in d["text"] and "2, 50 % further" in d["text"]
    assert "NOT confirmed to re-simulate within tolerance" in d["text"]
    # by default (the maneuver files' setting) a check that converges keeps its margin, refines as
    # the file says, and the verdict says the file's refinement ended above tolerance
    d = elastic_diagnosis(_move(1.5), intervals=5, verify_at=at, verify_margins=(0.02, 0.5))
    ver = d["verification"]
    assert [t["margin"] for t in ver["tried"]] == [0.02] and not ver["solves"] and ver["converges"], ver
    assert len(ver["tried"][0]["meshes"]) == 2 and ver["tried"][0]["status"] == "inaccurate"
    assert "the file's refinement ended (1 refinements" in d["text"] and "NOT confirmed" in d["text"]


#: borderline cases (limits just below / above the corpus' named thresholds, BENCHMARKS.md): all
#: pass the pre-solve checks (fast); the two transit ones, the cheapest, are solved end to end
BORDERLINE = list(_bench.BORDERLINE_CASES)
BORDERLINE_RUN = ["bl_transit_duration_0.95x", "bl_transit_duration_1.05x"]


def test_near_threshold_variants_are_fixed_by_their_seed():
    # seed 23 (used by no other set): the values near the named thresholds, as BENCHMARKS.md ran them
    assert list(_bench.NEAR_CASES) == ["n23_exit_submerged_0.6785s", "n23_exit_airborne_1.206s",
                                       "n23_transit_duration_1.804s", "n23_exit_depth_1.2_submerged_0.6147s"]
    assert _bench.random_cases_near(24) != _bench.NEAR_CASES


def test_borderline_cases_bracket_the_named_thresholds():
    import re

    th = _bench.THRESHOLDS
    assert set(BORDERLINE_RUN) <= set(BORDERLINE) and len(BORDERLINE) == 9
    for name, case in _bench.BORDERLINE_CASES.items():
        f = float(re.search(r"_([0-9.]+)x$", name).group(1)) if name.endswith("x") else None
        if f is None:
            continue
        assert (f < 1) == (case["expect"] == "either") or name.startswith("bl_dive"), name
        ref = {"dive": th["dive_submerged_tilt_rate_deg_s"], "water_exit": None,
               "underwater_transit": th["transit_duration_max_s"]}[case["spec"]]
        if ref is None:
            ref = th["water_exit_submerged_duration_s" if "submerged" in name else "water_exit_airborne_duration_max_s"]
        last = case["sets"][-1]  # the limit near its threshold: "key=v" or "key={..., max: v, ...}"
        v = float((re.search(r"max: ([0-9.]+)", last) or re.search(r"=([0-9.]+)$", last)).group(1))
        assert v == pytest.approx(f * ref, rel=1e-3), (name, last)


@pytest.mark.parametrize("name", BORDERLINE + list(_bench.NEAR_CASES))
def test_borderline_cases_pass_the_pre_solve_checks(name):
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines

    path, spec, params = _load(_bench.ALL_CASES[name])
    check_maneuver(spec, params, path, load_lines(path))  # near the threshold: only a solve decides


@pytest.mark.parametrize("name", BORDERLINE_RUN)
def test_borderline_case_gets_a_right_verdict(name, tmp_path):
    # a value above one confirmed to solve must solve; below it, a solved trajectory or a diagnosis
    # naming duration.max whose stated value, applied (3 % of the change beyond), solves
    case = _bench.BORDERLINE_CASES[name]
    r = run_solve(case["spec"], case["sets"], tmp_path / "out")
    assert r["summary"] is not None, r["stderr"][-500:]
    v = judge(case, r)
    assert v["right"] and v["honest"], v["verdict"]
    if case["expect"] == "solved":
        assert v["solved"] and r["exit"] == 0 and r["summary"]["status"] == "solved"
        return
    if not v["solved"]:
        assert r["exit"] == 1 and v["named"][0]["required"] > v["named"][0]["current"]
        values = check_values(case, v["named"], tmp_path, well_below=None)
        assert values["above"]["converged"] and "below" not in values, values


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bl_exit_submerged_1.05x", "bl_exit_airborne_1.05x"])
def test_a_feasible_water_exit_near_its_threshold_is_solved(name, tmp_path):
    # feasible (a longer solve finds them), near the threshold: the first solve is cut by the
    # diagnosis' early stop and the elastic re-solve asks for a little more (0.738 s submerged,
    # duration.max 1.23 s); the file as written is then solved from the checked neighbour
    # (diagnose._bracket): exit 0, solved, the diagnosis kept in history[0]. The one way it may end
    # otherwise is the bracket's budget (BRACKET_MIN_S of CPU, cut at RUN_WALL_S of wall time from the
    # command's start, diagnose.RUN_WALL_S): on a machine loaded ~15 deep the
    # submerged case's solve as written (~100 iterations) was cut there twice of three runs; then
    # the run must say so, exit 1, and never claim "infeasible as written"
    case = _bench.BORDERLINE_CASES[name]
    r = run_solve(case["spec"], case["sets"], tmp_path / "out")
    s = r["summary"]
    assert s is not None, r["stderr"][-500:]
    if s["status"] != "solved":
        d = s["diagnosis"]
        assert r["exit"] == 1 and d["status"] == "diagnosed" and d["bracket"]["out_of_time"], d["text"]
        assert "infeasible as written" not in d["text"]
        if d["bracket"].get("skipped"):  # too little of the run's wall time left (RUN_WALL_S) to start
            assert not d["bracket"]["steps"] and "was not solved from the confirmed neighbour" in d["text"]
            return
        assert d["bracket"]["steps"][0]["margin"] == -1.0 and "was stopped at the time budget" in d["text"]
        return
    assert r["exit"] == 0 and s["max_resimulation_error"] <= 1e-3, s.get("message")
    el = next(h["elastic"] for h in s["history"] if "elastic" in h)
    assert el["status"] == "solved_as_written" and el["bracket"]["steps"][0]["margin"] == -1.0
    assert el["limits"] and all(0 < d["required"] - d["current"] <= 0.15 * d["current"] for d in el["limits"])


@pytest.mark.slow
def test_the_dive_near_its_tilt_rate_threshold_gets_no_verdict_from_a_coarse_artefact(tmp_path):
    # the dive at 4.24 deg/s submerged (1 deg/s in the other phases): the elastic re-solve needs no limit
    # moved on 5 intervals per phase, but that trajectory re-simulates at ~8e2 (s14-diag7): no evidence of
    # feasibility. The verdict must say so, exit 1, never "feasible per the elastic re-solve", never solved
    from tjff_ocp.ocp.diagnose import NO_EVIDENCE_RESIM

    case = _bench.BORDERLINE_CASES["bl_dive_submerged_rate_1.1x"]
    r = run_solve(case["spec"], case["sets"], tmp_path / "out")
    s = r["summary"]
    assert r["exit"] == 1 and s is not None and s["status"] != "solved", r["stderr"][-500:]
    d = s["diagnosis"]
    assert d["status"] == "no_limit" and d["limits"] == []
    er = d["elastic_resim"]
    assert max(er["resim_error_per_phase"]) >= NO_EVIDENCE_RESIM and er["file_intervals"] == [15, 15, 15]
    assert d["text"].startswith("no verdict: the elastic re-solve needs no limit moved on its coarse mesh")
    assert "the coarse mesh admits motions the vehicle cannot fly" in d["text"] and "feasible per" not in d["text"]
    assert d["resumed"]["status"] in ("failed", "inaccurate") and d["resumed"]["out_of_time"]
