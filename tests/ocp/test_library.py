"""The library of solved neighbours (tjff_ocp.ocp.library): keys, features, nearest-neighbour choice,
the shipped library's honesty (no shipped spec in it), the start from a neighbour, the fallback to
the cold path, and the switch that restores the cold path exactly."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.model import build_model
from tjff_ocp.ocp import Radau, HermiteSimpson, solve
from tjff_ocp.ocp import library as L
from tjff_ocp.ocp.maneuver import build_problem
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.params import load_vehicle

from tests.ocp.conftest import min_time_double_integrator

ROOT = Path(__file__).resolve().parents[2]
PROBLEMS = ROOT / "problems"
SHIPPED = ("water_exit", "dive", "surface_dive", "underwater_transit")


@pytest.fixture(scope="module")
def vehicle():
    params = load_vehicle(PROBLEMS / "vehicles" / "tjff.yaml")
    return params, build_model(params)


def _built(name, vehicle, overrides=()):
    params, model = vehicle
    spec, _ = load_maneuver(PROBLEMS / f"{name}.yaml", list(overrides))
    return spec, build_problem(spec, model, params)


def _kw(spec):
    t = spec.transcription
    return dict(verbose=False, ipopt_options=dict(spec.solver.ipopt), resim_tol=t.resim_tol, refine=t.refine,
                max_refinements=t.max_refinements, presolve=t.presolve_intervals)


# ------------------------------------------------------------------------------------------------
# keys, features, nearest neighbour (constructed entries)
# ------------------------------------------------------------------------------------------------
def test_features_and_structure_key():
    a, b = min_time_double_integrator(1.0), min_time_double_integrator(1.5)
    names_a, fa = L.features(a)
    names_b, fb = L.features(b)
    assert names_a == names_b
    i = names_a.index("move.pos.end.min")
    assert fa[i] == 1.0 and fb[i] == 1.5 and np.sum(fa != fb) == 2  # end.min and end.max of pos
    assert "move.duration.max" in names_a and "mayer.time[move]" in names_a
    m = Radau(10, 3)
    assert L.structure_key(a, m) == L.structure_key(b, m)  # a changed value keeps the structure
    assert L.structure_key(a, Radau(10, 2)) != L.structure_key(a, m)  # another degree
    assert L.structure_key(a, HermiteSimpson(10)) != L.structure_key(a, m)
    c = min_time_double_integrator(1.0)
    c.phases[0].final(vel=(-np.inf, np.inf))  # a bound dropped: other feature names, other key
    assert L.structure_key(c, m) != L.structure_key(a, m)


def _entry(name, key, names, f, J=1.0):
    return L.Entry(name=name, key=key, feature_names=list(names), features=np.asarray(f, float), objective=J)


def test_nearest_neighbour_normalized_per_feature():
    problem = min_time_double_integrator(1.0)
    m = Radau(10, 3)
    names, f = L.features(problem)
    key = L.structure_key(problem, m, names)
    i_end = names.index("move.pos.end.min")
    j_end = names.index("move.pos.end.max")
    i_T = names.index("move.duration.max")

    def feat(end, tmax):
        g = f.copy()
        g[i_end] = g[j_end] = end
        g[i_T] = tmax
        return g

    # the end position varies by ~0.07 across the library, the duration bound by ~8.5: normalized,
    # and a limit weighted LIMIT_WEIGHT against a start or end value
    lib = L.Library([_entry("near_end", key, names, feat(1.15, 10.0)),
                     _entry("near_tmax", key, names, feat(1.3, 15.0)),
                     _entry("far", key, names, feat(1.3, 30.0)),
                     _entry("other", "another-structure", names, feat(1.0, 10.0))])
    s = lib.scales(key)
    assert s[i_end] == pytest.approx(np.std([1.15, 1.3, 1.3]))
    assert s[i_T] == pytest.approx(np.std([10.0, 15.0, 30.0]))
    assert s[names.index("move.vel.end.min")] == 1.0  # not varied: the SI yardstick
    w = L.feature_weights(names)
    assert w[i_end] == 1.0 and w[i_T] == L.LIMIT_WEIGHT
    e, d, why = lib.nearest(problem, m)
    assert e.name == "near_end" and why == ""
    d_all = {x.name: dd for dd, x in lib.distances(key, f)}
    assert set(d_all) == {"near_end", "near_tmax", "far"}  # the other structure is never a candidate
    assert d == pytest.approx(d_all["near_end"])
    assert d_all["near_end"] == pytest.approx(np.sqrt(2) * 0.15 / s[i_end], rel=1e-9)  # end.min and end.max
    lw = L.LIMIT_WEIGHT / s[i_T]
    assert d_all["far"] ** 2 - d_all["near_tmax"] ** 2 == pytest.approx((lw * 20) ** 2 - (lw * 5) ** 2, rel=1e-9)
    # no entry of this structure: none, with the reason
    e, d, why = L.Library([lib.entries[-1]]).nearest(problem, m)
    assert e is None and d == np.inf and "no entry with this problem's structure" in why


def test_save_load_roundtrip(tmp_path):
    problem = min_time_double_integrator(1.0)
    m = Radau(6, 3)
    sol = solve(problem, m, verbose=False, refine=False)
    assert sol.success
    from tjff_ocp.ocp.transcription import transcribe

    tr = transcribe(problem, m)
    e = L.entry_from_solution("di", problem, m, sol, tr, {"seed": 1}, coarse_intervals=3)
    assert e.coarse and e.meta["coarse"]["intervals"] == 3
    L.Library([e], {"seed": 1}).save(tmp_path, "fam")
    back = L.Library.load(tmp_path)
    assert len(back) == 1 and back.provenance["fam"]["seed"] == 1
    b = back.entries[0].load()
    assert b.key == e.key and np.allclose(b.features, e.features)
    assert np.allclose(b.nodes[0][1], e.nodes[0][1], rtol=1e-6, atol=1e-6)  # float32 storage
    assert b.nodes[0][0] == pytest.approx(2.0, rel=1e-6) and b.coarse["fractions"][0].size == 3


# ------------------------------------------------------------------------------------------------
# the shipped library
# ------------------------------------------------------------------------------------------------
def test_shipped_library_is_honest(vehicle):
    """It loads, says how it was built (a seed the sweep tests do not use), and no entry is a
    shipped maneuver: every entry lies at least MIN_SHIPPED_DISTANCE from its shipped file and its
    objective differs from the shipped optimum by at least 0.5 %."""
    lib = L.default_library()
    assert len(lib) >= 40
    assert sum(f.stat().st_size for f in L.LIBRARY_DIR.glob("*.npz")) < 5e6
    for fam in SHIPPED:
        prov = lib.provenance[fam]
        assert prov["seed"] not in (14, 15) and len(prov["commit"]) == 40 and prov["date"].startswith("2026")
        spec, built = _built(fam, vehicle)
        names, f = L.features(built.problem)
        key = L.structure_key(built.problem, built.method, names)
        d = lib.distances(key, f)
        assert len(d) >= 10, fam
        assert d[0][0] >= L.MIN_SHIPPED_DISTANCE, (fam, d[0][1].name, d[0][0])
        for _, e in d:
            assert not np.allclose(e.features, f)
            assert abs(e.objective / prov["shipped_objective"] - 1) >= L.MIN_SHIPPED_OBJECTIVE_GAP, e.name
            assert e.meta["family"] == fam and e.meta["seed"] == prov["seed"]


# ------------------------------------------------------------------------------------------------
# solves from the library, the fallback, the switch
# ------------------------------------------------------------------------------------------------
def test_fallback_to_cold_when_no_entry_matches():
    problem = min_time_double_integrator(1.0)
    m = Radau(8, 3)
    sol, rec = L.solve_with_library(problem, m, L.Library(), verbose=False, refine=False)
    cold = solve(problem, m, verbose=False, refine=False)
    assert rec["source"] == "cold" and rec["library"]["used"] is False
    assert sol.success and sol.iterations == cold.iterations and sol.objective == pytest.approx(2.0, rel=1e-6)


def test_fallback_to_cold_when_the_library_solve_fails(monkeypatch):
    """A neighbour whose start cannot converge within the allowed iterations: the cold path runs,
    and the record says why."""
    m = Radau(8, 3)
    src = min_time_double_integrator(3.0)
    s0 = solve(src, m, verbose=False, refine=False)
    from tjff_ocp.ocp.transcription import transcribe

    e = L.entry_from_solution("di3", src, m, s0, transcribe(src, m))
    problem = min_time_double_integrator(1.0)
    monkeypatch.setattr(L, "MAX_ITER", 1)
    sol, rec = L.solve_with_library(problem, m, L.Library([e]), max_distance=1e9, verbose=False, refine=False)
    cold = solve(problem, m, verbose=False, refine=False)
    assert rec["source"] == "cold" and rec["library"]["used"] and "ended" in rec["library"]["fallback"]
    assert rec["library"]["entry"] == "di3" and rec["library"]["iterations"] <= 1
    assert sol.success and sol.iterations == cold.iterations and sol.objective == pytest.approx(cold.objective)
    # with the iterations it needs, the same neighbour solves it (fewer iterations than cold)
    monkeypatch.setattr(L, "MAX_ITER", 150)
    sol2, rec2 = L.solve_with_library(problem, m, L.Library([e]), max_distance=1e9, verbose=False, refine=False)
    assert rec2["source"] == "library" and sol2.objective == pytest.approx(2.0, rel=1e-6)


@pytest.fixture(scope="module")
def transit_cold(vehicle):
    """The shipped transit solved cold, as the CLI solves it without the library."""
    spec, built = _built("underwater_transit", vehicle)
    return spec, built, solve(built.problem, built.method, **_kw(spec))


def test_library_solve_of_the_transit_reaches_the_cold_optimum(transit_cold):
    """The shipped transit from its nearest neighbour in the shipped library: the cold optimum, in
    fewer IPOPT iterations than the cold solve (numbers: BENCHMARKS.md, planner speed, library:
    66 cold, 29 from the library, J equal to 1e-8). The pre-solve starts from the 2
    nearest entries (``candidates=2``, ``solver.guess_library_candidates``; the default is 1); the
    other candidate's coarse iterations (14) are counted in the total."""
    spec, built, cold = transit_cold
    sol, rec = L.solve_with_library(built.problem, built.method, candidates=2, **_kw(spec))
    assert cold.success and sol.success, sol.message
    assert rec["source"] == "library" and rec["distance"] >= L.MIN_SHIPPED_DISTANCE
    assert abs(sol.objective / cold.objective - 1) < 1e-6, (sol.objective, cold.objective)
    cands = rec["candidates"]
    assert len(cands) == 2 and all(c["converged"] for c in cands)
    chosen = next(c for c in cands if c["entry"] == rec["entry"])
    assert chosen["objective"] == min(c["objective"] for c in cands)
    other = sum(c["iterations"] for c in cands if c is not chosen)
    assert sol.iterations - other <= 0.6 * cold.iterations, (sol.iterations, other, cold.iterations)
    assert sol.iterations <= 0.7 * cold.iterations, (sol.iterations, cold.iterations)
    assert rec["mode"] == "presolve" and rec["presolve"]["iterations"] < cold.history[0]["presolve"]["iterations"]


def test_cli_switch_false_is_the_cold_path(tmp_path, capsys, transit_cold):
    """``--set solver.guess_library=false``: the cold solve exactly (same iterations and objective as
    ``solve`` without the library); the default run says which entry it started from."""
    from tjff_ocp.ocp import cli

    spec, built, cold = transit_cold
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    runs = {}
    for tag, extra in (("off", ["--set", "solver.guess_library=false"]), ("on", [])):
        out = tmp_path / tag
        args = parser.parse_args(["solve", str(PROBLEMS / "underwater_transit.yaml"), "--out", str(out), "--quiet",
                                  "--set", "outputs.plots=false", *extra])
        assert args.func(args) == 0, capsys.readouterr().err
        runs[tag] = json.loads((out / "summary.json").read_text())
    off, on = runs["off"], runs["on"]
    assert off["guess"] == {"source": "cold"}
    assert off["ipopt_iterations"] == cold.iterations and off["objective"] == pytest.approx(cold.objective, rel=1e-12)
    assert on["guess"]["source"] == "library" and on["guess"]["entry"].startswith("underwater_transit[")
    assert on["ipopt_iterations"] < off["ipopt_iterations"]


def test_library_solve_of_the_water_exit_reaches_the_cold_optimum(vehicle):
    """The shipped water exit (the main job) from its nearest neighbour: water_exit[14], built by
    continuation from the shipped cold optimum (``build --continuation``). It reaches the cold
    optimum's J (to 1e-9; numbers: BENCHMARKS.md, main job, round 6: 31 against 68 iterations), and
    the trajectory is the cold one or its twin under the vehicle's 180-degree symmetry about the
    body z axis (rotors 1 <-> 2 and 3 <-> 4, x, y, roll, pitch and their rates negated)."""
    spec, built = _built("water_exit", vehicle)
    assert spec.solver.guess_library  # the shipped file starts from the library
    cold = solve(built.problem, built.method, guess=spec.solver.guess, **_kw(spec))
    sol, rec = L.solve_with_library(built.problem, built.method, guess=spec.solver.guess, **_kw(spec))
    assert cold.success and sol.success, sol.message
    assert rec["source"] == "library" and rec["entry"] == "water_exit[14]" and rec["mode"] == "presolve"
    assert rec["distance"] >= L.MIN_SHIPPED_DISTANCE
    assert abs(sol.objective / cold.objective - 1) < 1e-9, (sol.objective, cold.objective)
    assert L.CANDIDATES == 1 and "candidates" not in rec  # the default: the nearest entry alone
    assert sol.iterations <= 0.6 * cold.iterations, (sol.iterations, cold.iterations)
    names = list(cold.phases[0].state_names) + list(cold.phases[0].input_names)
    twin_sign = {n: -1.0 for n in ("x_n", "y_n", "phi", "theta", "u", "v", "p", "q")}
    twin_of = {"beta_1": "beta_2", "beta_2": "beta_1", "beta_3": "beta_4", "beta_4": "beta_3",
               "omega_1": "omega_2", "omega_2": "omega_1", "omega_3": "omega_4", "omega_4": "omega_3",
               "beta_dot_1": "beta_dot_2", "beta_dot_2": "beta_dot_1", "beta_dot_3": "beta_dot_4",
               "beta_dot_4": "beta_dot_3"}
    _, a, _ = cold.sample(None, grid="uniform", refine=4)
    _, b, _ = sol.sample(None, grid="uniform", refine=4)
    scale = np.maximum(np.abs(a).max(axis=1), 1e-6)
    same = np.max(np.abs(a - b).max(axis=1) / scale)
    twin = np.array([b[names.index(twin_of.get(n, n))] * twin_sign.get(n, 1.0) for n in names])
    mirrored = np.max(np.abs(a - twin).max(axis=1) / scale)
    assert min(same, mirrored) < 1e-5, (same, mirrored)


def test_a_refused_library_solve_stands_when_the_cold_one_is_worse(monkeypatch):
    """A library solve refused for its objective (here every one: ``MAX_WORSE`` below -1) is solved
    cold too, and the lower objective stands: the library's when the cold solve ends higher (faked
    by adding 1 to the cold objective) or fails; the cold one otherwise."""
    import importlib

    from tjff_ocp.ocp.transcription import transcribe

    S = importlib.import_module("tjff_ocp.ocp.solve")  # the module (``tjff_ocp.ocp.solve`` is also the function)

    m = Radau(8, 3)
    src = min_time_double_integrator(1.2)
    e = L.entry_from_solution("di12", src, m, solve(src, m, verbose=False, refine=False), transcribe(src, m))
    problem = min_time_double_integrator(1.0)
    real = S.solve
    monkeypatch.setattr(L, "MAX_WORSE", -2.0)

    def cold_worse(*a, **kw):
        sol = real(*a, **kw)
        if kw.get("warm_start") is None and kw.get("presolved") is None:
            sol.objective += 1.0
        return sol

    monkeypatch.setattr(S, "solve", cold_worse)
    sol, rec = L.solve_with_library(problem, m, L.Library([e]), max_distance=1e9, verbose=False, refine=False)
    assert rec["source"] == "library" and "above the neighbour's" in rec["checked"]
    assert sol.success and sol.objective == pytest.approx(2.0, rel=1e-6)
    assert rec["cold"]["status"] == "solved" and rec["cold"]["objective"] == pytest.approx(3.0, rel=1e-6)

    def cold_fails(*a, **kw):
        sol = real(*a, **kw)
        if kw.get("warm_start") is None and kw.get("presolved") is None:
            sol.status = "failed"
        return sol

    monkeypatch.setattr(S, "solve", cold_fails)
    sol, rec = L.solve_with_library(problem, m, L.Library([e]), max_distance=1e9, verbose=False, refine=False)
    assert rec["source"] == "library" and rec["cold"]["status"] == "failed" and sol.success

    monkeypatch.setattr(S, "solve", real)  # equal objectives: the cold solve stands, as before
    sol, rec = L.solve_with_library(problem, m, L.Library([e]), max_distance=1e9, verbose=False, refine=False)
    assert rec["source"] == "cold" and "above the neighbour's" in rec["library"]["fallback"]
    assert sol.success and sol.objective == pytest.approx(2.0, rel=1e-6)


# ------------------------------------------------------------------------------------------------
# the relaxed library (library.relax): neighbours share the lowest minimum any of them found
# ------------------------------------------------------------------------------------------------
def _sweep_variant(seed, family, index):
    """The overrides of one variant of the planner sweep (benchmarks/bench_planner_sweep.py)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_planner_sweep", ROOT / "benchmarks" / "bench_planner_sweep.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.variants(seed, index + 1, (family,))[index]["overrides"]


def test_shipped_library_is_relaxed():
    """Every family's file says how it was relaxed, every replacement lowered its entry's objective
    by at least RELAX_TOL (and kept its problem: the entry's overrides and features are its own),
    and no relaxed entry comes within MIN_SHIPPED_OBJECTIVE_GAP of the shipped optimum."""
    lib = L.default_library()
    replaced = 0
    for fam in ("dive", "surface_dive", "underwater_transit", "water_exit"):
        prov = lib.provenance[fam]
        rel = prov["relaxation"]
        assert rel["neighbours"] >= 3 and rel["tol"] == L.RELAX_TOL and rel["passes"] >= 1
        for c in rel["changes"]:
            if c["kept"]:
                assert c["objective"][1] < c["objective"][0] * (1 - L.RELAX_TOL), c
        es = {e.name: e for e in lib.entries if e.meta["family"] == fam}
        for name in {c["entry"] for c in rel["changes"] if c["kept"]}:
            e = es[name]
            replaced += 1
            assert e.meta["relaxed_from"] and e.objective < e.meta["objective_before"] * (1 - L.RELAX_TOL)
            assert abs(e.objective / prov["shipped_objective"] - 1) >= L.MIN_SHIPPED_OBJECTIVE_GAP
        assert all(name not in es or "relaxed_from" not in es[name].meta for name in rel.get("frozen", []))
    assert replaced >= 20


def test_relaxed_library_leads_a_far_surface_dive_to_the_cold_minimum(vehicle):
    """Seed 16's surface dive [11] of the planner sweep: before the relaxation each of its 4 nearest
    entries led to a minimum 12.8-16 % above the cold one (J 2.2290; BENCHMARKS.md, planner robustness,
    s14-sweep7 and s14-lib8); from the relaxed library the nearest entry alone reaches it (to 1 %)."""
    spec, built = _built("surface_dive", vehicle, _sweep_variant(16, "surface_dive", 11))
    sol, rec = L.solve_with_library(built.problem, built.method, guess=spec.solver.guess, **_kw(spec))
    assert sol.success and rec["source"] == "library" and "candidates" not in rec, rec
    assert sol.objective < 2.2290405 * 1.01, (sol.objective, rec["entry"])


def test_relax_leaves_a_relaxed_entry_as_it_is(tmp_path):
    """``library.relax`` on the shipped transit entry underwater_transit[13] and its two nearest
    neighbours: the pre-solves from those neighbours reach no lower minimum than the one it stores
    (the shipped file was relaxed to a fixed point: its last pass replaced nothing), so it is not
    replaced, and the file written keeps its problem and minimum."""
    lib = L.default_library()
    fam = "underwater_transit"
    centre = next(e for e in lib.entries if e.name == "underwater_transit[13]")
    near = [e for _, e in lib.distances(centre.key, centre.features)[:3]]
    assert near[0] is centre
    L.Library([e.load() for e in near], dict(lib.provenance[fam])).save(tmp_path / "in", fam)
    report = L.relax(tmp_path / "in", tmp_path / "out", (fam,), neighbours=2, passes=1, root=ROOT, with_shipped=False)
    assert centre.name not in report[fam]["replaced"]
    back = {e.name: e for e in L.Library.load(tmp_path / "out").entries}
    assert back[centre.name].objective == centre.objective and np.allclose(back[centre.name].features, centre.features)
    rows = L.Library.load(tmp_path / "out").provenance[fam]["relaxation"]["changes"]
    assert all(r["entry"] != centre.name or not r["kept"] for r in rows)
