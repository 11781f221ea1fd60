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


@pytest.mark.slow
def test_a_no_evidence_no_limit_verdict_is_refined_on_a_finer_mesh():
    """The dive at 0.9 x its submerged tilt-rate threshold (3.469 deg/s, 1 deg/s in the other phases): on 5
    intervals per phase the relaxed problem needs no limit moved, but its trajectory re-simulates at ~4.5e2 (a
    coarse-mesh artefact, no evidence); ``refine_no_evidence=10`` solves it again on 10 intervals per phase from
    there, which names the submerged tilt rate (3.68 deg/s measured, 18 Dec), between the written value and the
    3.85 deg/s the corpus' dive is told (and IPOPT converges with at the file's mesh). Off in a maneuver's
    options (it does not end within the run's CPU budget there). ~25 s of CPU."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.diagnose import NO_EVIDENCE_INTERVALS, NO_EVIDENCE_RESIM, elastic_diagnosis
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    spec, vehicle = load_maneuver(ROOT / "problems" / "dive.yaml",
                                  ["phases.airborne.tilt_rate_max_deg_s=1", "phases.entry.tilt_rate_max_deg_s=1",
                                   "phases.submerged.tilt_rate_max_deg_s=3.469"])
    params = load_vehicle(vehicle)
    built = build_problem(spec, build_model(params), params)
    opts = maneuver_diagnosis_options(spec, params)
    for k in ("first_solve_wall", "command_start", "verify_cpu_deadline", "wall_deadline", "wall_tail"):
        opts.pop(k)
    assert "refine_no_evidence" not in opts  # off by default
    d = elastic_diagnosis(built.problem, **{**opts, "verify": False, "refine_no_evidence": NO_EVIDENCE_INTERVALS})
    coarse = d["no_evidence_coarse"]
    assert coarse["intervals_per_phase"] == 5 and max(coarse["elastic_resim"]["resim_error_per_phase"]) >= NO_EVIDENCE_RESIM
    assert d["status"] == "diagnosed" and d["intervals_per_phase"] == NO_EVIDENCE_INTERVALS
    named = [x for x in d["limits"] if x["yaml_key"] == "tilt_rate_max_deg_s"]
    assert [x["phase"] for x in named] == ["submerged"], d["text"]
    assert 3.55 <= named[0]["required"] <= 3.85
    assert d["text"].startswith("on 10 intervals per phase (on 5 the elastic re-solve needed no limit moved")
