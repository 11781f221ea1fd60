"""The elastic diagnosis names the limit that makes a maneuver impossible, and the value it needs
(issue 14, item 3). Thresholds are known analytically: rest-to-rest over a distance d with
|u| <= a takes at least T* = 2 sqrt(d / a); in a fixed time T it needs a >= 4 d / T^2."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tjff_ocp.ocp import Duration, OcpProblem, Radau, solve
from tjff_ocp.ocp.diagnose import elastic_diagnosis


def _move(t_max: float | None = None, fixed: float | None = None, a: float = 1.0, d: float = 1.0) -> OcpProblem:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], u)])
    ocp = OcpProblem()
    dur = Duration(fixed=fixed) if fixed is not None else Duration(min=0.1, max=t_max, guess=1.0)
    ph = ocp.add_phase("move", f, ["pos", "vel"], ["acc"], duration=dur)
    ph.bound_input("acc", -a, a)
    ph.initial(pos=0, vel=0)
    ph.final(pos=d, vel=0)
    ocp.minimize_time()
    return ocp


def _feasible(ocp: OcpProblem, N: int = 5) -> bool:
    sol = solve(ocp, Radau(N=N), verbose=False, refine=False)
    return sol.ipopt_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def test_short_duration_names_duration_max_at_the_minimum_time():
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5)
    assert d["status"] == "diagnosed"
    assert [x["key"] for x in d["limits"]] == ["duration.max"]
    lim = d["limits"][0]
    assert lim["current"] == 1.5
    assert lim["required"] == pytest.approx(2.0, rel=0.02)  # T* = 2 sqrt(d / a) = 2 s
    assert "duration.max of phase move must be at least 2.0" in d["text"]
    # the diagnosis checks its own answer: the original problem solves with the limit moved 2 % further
    assert d["verification"]["solves"] and "checked:" in d["text"]
    assert d["stages"][-1]["stage"] == "elastic" and d["stages"][-1]["ipopt_status"] == "Solve_Succeeded"
    # the bound it names is sufficient (feasible a little above) and necessary (not a little below)
    assert _feasible(_move(t_max=lim["required"] * 1.02))
    assert not _feasible(_move(t_max=lim["required"] * 0.95))


def test_fixed_time_names_the_input_bound_found_by_bisection():
    # the fixed duration is the user's too; keep it hard so the input bound is the only way out
    d = elastic_diagnosis(_move(fixed=1.5), intervals=6, kinds=("input", "state", "final"))  # switch on a mesh point
    assert d["status"] == "diagnosed"
    keys = [x["key"] for x in d["limits"]]
    assert keys[0].startswith("input.acc."), keys
    need = max(abs(x["required"]) for x in d["limits"] if x["key"].startswith("input.acc"))
    assert need == pytest.approx(4.0 / 1.5**2, rel=0.03)  # a* = 4 d / T^2 = 1.778
    lo, hi = 1.0, 3.0  # independent check: bisection of feasibility on the same mesh
    for _ in range(7):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _feasible(_move(fixed=1.5, a=mid), N=6) else (mid, hi)
    assert need == pytest.approx(hi, rel=0.03)


def test_solve_with_diagnose_reports_the_verdict_in_the_summary():
    sol = solve(_move(t_max=1.5), Radau(N=5), verbose=False, refine=False, diagnose=True)
    assert not sol.success and sol.status == "infeasible"
    s = sol.summary()
    assert s["diagnosis"]["status"] == "diagnosed"
    assert s["diagnosis"]["limits"][0]["key"] == "duration.max"
    assert "must be at least" in sol.message


def test_feasible_problem_needs_no_limit():
    d = elastic_diagnosis(_move(t_max=3.0), intervals=5)
    assert d["status"] == "no_limit" and d["limits"] == []
    assert np.isfinite(d["time_s"])


def test_a_limit_kept_hard_is_not_named_and_the_fallback_frees_every_limit():
    # with the input bound hard, the duration is the only way out; with both hard, the first
    # attempt cannot explain it and the fallback (every limit, the end targets too) does
    only_duration = elastic_diagnosis(_move(t_max=1.5), intervals=5, hard=lambda lim: lim.kind == "input")
    assert [x["key"] for x in only_duration["limits"]] == ["duration.max"]
    both = elastic_diagnosis(_move(t_max=1.5), intervals=5, kinds=("input", "duration"),
                             hard=lambda lim: True)
    assert both.get("fallback") and both["status"] == "diagnosed", both["text"]
    assert len(both["stages"]) >= 2
