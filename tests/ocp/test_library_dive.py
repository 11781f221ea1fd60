"""The shipped dive's cold solve as ``tjff-ocp solve`` runs it: from its nearest library entry, the
pre-solve converged to :data:`tjff_ocp.ocp.library.START_IPOPT` (issue 14, item 4; BENCHMARKS.md,
planner speed, cold solves round 9)."""
from __future__ import annotations

from pathlib import Path

import pytest

from tjff_ocp.model import build_model
from tjff_ocp.ocp import library as L
from tjff_ocp.ocp.maneuver import build_problem
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.params import load_vehicle

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
#: the shipped dive's optimum (cold path and library path, 21/15/38; BENCHMARKS.md)
DIVE_J = 2.1799442429


def _dive():
    params = load_vehicle(PROBLEMS / "vehicles" / "tjff.yaml")
    spec, _ = load_maneuver(PROBLEMS / "dive.yaml", [])
    built = build_problem(spec, build_model(params), params)
    t = spec.transcription
    kw = dict(verbose=False, guess=spec.solver.guess, ipopt_options=dict(spec.solver.ipopt), resim_tol=t.resim_tol,
              refine=t.refine, max_refinements=t.max_refinements, presolve=t.presolve_intervals)
    return built, kw


def test_shipped_dive_from_the_library_with_the_tighter_pre_solve(monkeypatch):
    """From dive[11] the pre-solve converged to 3e-6 takes 32 iterations and the first mesh 15 (47 in
    all, measured), the same optimum and mesh as the cold path, no refinement round; stopped at the
    pre-solve's own 1e-5 (``START_IPOPT`` empty, the start before round 9) the same neighbour's
    coarse point leaves the first mesh 22 iterations (27 + 22 = 49), the same J."""
    built, kw = _dive()
    assert L.START_IPOPT == {"tol": 3e-6}
    sol, rec = L.solve_with_library(built.problem, built.method, **kw)
    assert sol.status == "solved" and sol.resim_error <= 1e-3, sol.message
    assert rec["source"] == "library" and rec["entry"] == "dive[11]" and rec["mode"] == "presolve", rec
    assert sol.refinements == 0 and len(sol.history) == 1, sol.history
    assert [p.N for p in sol.phases] == [21, 15, 38]
    pre, first = sol.history[0]["presolve"]["iterations"], sol.history[0]["iterations"]
    assert pre <= 36 and first <= 17 and sol.iterations <= 50, (pre, first)
    assert sol.objective == pytest.approx(DIVE_J, rel=1e-6)

    monkeypatch.setattr(L, "START_IPOPT", {})
    loose, rec0 = L.solve_with_library(built.problem, built.method, **kw)
    assert loose.status == "solved" and rec0["entry"] == "dive[11]"
    assert [p.N for p in loose.phases] == [21, 15, 38]
    assert loose.history[0]["presolve"]["iterations"] < pre  # the looser pre-solve stops earlier ...
    assert loose.history[0]["iterations"] >= first + 4       # ... at a worse start for the first mesh
    assert loose.objective == pytest.approx(sol.objective, rel=1e-8)
