"""The solve before a maneuver's diagnosis under the verdict's wall-time target (issue 14, item 3).

A real maneuver, the underwater transit with at most 0.6 s for 3 m (its threshold: 1.75-1.80 s), solved as
``tjff-ocp solve`` solves it, with the verdict's wall points (``diagnose.FIRST_SOLVE_WALL``) already
passed: the first solve stops after its minimum of iterations, is ``failed`` (never ``infeasible``:
the clock is no evidence), and the diagnosis still names ``duration.max`` at the threshold that a
separate bisection of feasibility (cold solves of the file with ``duration.max`` set) finds. Slow:
~10 cold solves of the transit.
"""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from tjff_ocp.ocp import solve
from tjff_ocp.ocp.diagnose import maneuver_diagnosis_options

ROOT = Path(__file__).resolve().parents[2]


def _transit(max_s: float):
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    spec, vehicle = load_maneuver(ROOT / "problems" / "underwater_transit.yaml",
                                  [f"phases.transit.duration={{min: 0.5, max: {max_s:g}}}", "solver.guess_library=false"])
    params = load_vehicle(vehicle)
    return spec, params, build_problem(spec, build_model(params), params)


def _solve(spec, built, max_iter: int | None = None, **kw):
    t = spec.transcription
    opts = dict(spec.solver.ipopt, **({} if max_iter is None else {"max_iter": max_iter}))
    return solve(built.problem, built.method, guess=spec.solver.guess, ipopt_options=opts,
                 resim_tol=t.resim_tol, refine=t.refine, max_refinements=t.max_refinements,
                 presolve=t.presolve_intervals, verbose=False, **kw)


@pytest.mark.slow
def test_a_transit_stopped_by_the_clock_names_duration_max_at_the_bisected_threshold(monkeypatch):
    monkeypatch.setenv("TJFF_OCP_DIAGNOSIS_WALL_S", "off")  # the diagnosis' own stages: the CPU budgets alone
    spec, params, built = _transit(0.6)
    opts = maneuver_diagnosis_options(spec, params)
    now = time.perf_counter()
    opts.update(first_solve_wall=(now - 1.0, now - 1.0), command_start=now - 20.0)  # both wall points passed
    sol = _solve(spec, built, diagnose=opts)
    assert sol.status == "failed" and not sol.success
    assert "stopped at the verdict's wall-time deadline" in sol.ipopt_status
    d = sol.diagnosis
    assert d["first_solve"]["wall_stopped"] and d["first_solve"]["iterations"] == 20  # the pre-solve's minimum
    assert d["first_solve"]["least_infeasibility"] > 1e-3
    assert d["text"].startswith("NOT shown infeasible: the solve of the file as written was stopped")
    assert "infeasible as written" not in d["text"]
    assert d["status"] == "diagnosed"
    named = {x["key"]: x for x in d["limits"]}
    assert list(named) == ["phases.transit.duration.max"], d["text"]
    stated = named["phases.transit.duration.max"]["required"]
    # independent: bisection of feasibility (IPOPT converges at the file's mesh, cold, no diagnosis)
    lo, hi = 1.6, 2.4
    for _ in range(4):
        mid = 0.5 * (lo + hi)
        ok = _solve(*_transit(mid)[::2], max_iter=500).ipopt_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        lo, hi = (lo, mid) if ok else (mid, hi)
    # the threshold lies in [lo, hi] (0.05 s wide: 1.75-1.80 s, measured 18 Dec); the stated value is sufficient
    # and within 10 % of it (1.95 s: the elastic re-solve's local optimum on its coarse mesh, not the least value)
    assert lo <= stated <= hi * 1.10, (lo, hi, stated)

