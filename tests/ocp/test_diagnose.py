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


def test_a_no_limit_verdict_resumes_within_the_diagnosis_deadline(monkeypatch):
    # a feasible problem whose first solve fails (one IPOPT iteration): the elastic re-solve needs no
    # limit moved, and the solve resumes from its trajectory. With the diagnosis' CPU deadline passed
    # the resumed solve stops at its first iteration, and the verdict says what is known, not "solved"
    import time

    import tjff_ocp.ocp.diagnose as dg

    real = dg.elastic_diagnosis

    def past_deadline(*a, **kw):
        d = real(*a, **kw)
        d["cpu_deadline"] = time.process_time()  # no time left for the resumed solve
        return d

    monkeypatch.setattr(dg, "elastic_diagnosis", past_deadline)
    sol = solve(_move(t_max=3.0), Radau(N=12), verbose=False, refine=False, ipopt_options={"max_iter": 1},
                diagnose={"verify_cpu_deadline": time.process_time() + 600.0})
    d = sol.diagnosis
    assert not sol.success and sol.status == "failed" and d["status"] == "no_limit"
    assert d["resumed"]["out_of_time"] and d["resumed"]["iterations"] <= 1, d["resumed"]
    assert sol.history[-1]["time_budget"] and "User_Requested_Stop" in sol.history[-1]["ipopt_status"]
    assert d["text"].startswith("feasible per the elastic re-solve (every slack 0 at 5 intervals per phase")
    assert "but the solve did not converge within the budget: IPOPT stopped" in d["text"]
    assert "did not converge within the budget" in sol.summary()["diagnosis"]["text"] and d["text"] in sol.message
    # without the deadline the resumed solve runs (here it fails on its own: one iteration allowed)
    monkeypatch.setattr(dg, "elastic_diagnosis", real)
    sol = solve(_move(t_max=3.0), Radau(N=12), verbose=False, refine=False, ipopt_options={"max_iter": 1},
                diagnose=True)
    assert not sol.success and not sol.diagnosis["resumed"]["out_of_time"]
    assert "but the solve resumed from the elastic trajectory did not succeed: IPOPT stopped " \
           "(Maximum_Iterations_Exceeded)" in sol.diagnosis["text"]


def test_the_elastic_re_solve_stops_at_the_deadline_and_says_so():
    import time

    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, verify_cpu_deadline=time.process_time() - 1.0)
    assert d["status"] == "failed" and d["out_of_time"] and "time budget" in d["ipopt_status"]
    assert len(d["stages"]) == 1 and d["iterations"] <= 1  # no softened stage, no fallback after the deadline
    assert d["limits"] == []  # the slacks of an iterate that did not converge name no limit
    assert "did not finish within the diagnosis' time budget" in d["text"]
    # and the deadline does not outlive the diagnosis: a solve after it is unbounded again
    assert _feasible(_move(t_max=3.0), N=8)


def test_a_resumed_solve_that_converges_above_tolerance_is_not_called_solved():
    # the first solve stopped by the early-stop rule after one iteration, the elastic re-solve needs
    # no limit moved, the resumed solve converges but cannot reach a tolerance no mesh meets
    sol = solve(_move(t_max=3.0), Radau(N=8), verbose=False, refine=False, resim_tol=1e-14, diagnose=True,
                stall_iterations=1)
    assert sol.history[0]["ipopt_status"] == "User_Requested_Stop" and "elastic" in sol.history[0]
    assert sol.status == "inaccurate" and not sol.success
    d = sol.diagnosis
    assert d["status"] == "no_limit" and d["resumed"]["status"] == "inaccurate" and not d["resumed"]["out_of_time"]
    assert "but the solve resumed from the elastic trajectory did not succeed: IPOPT converged on 8 intervals, " \
           "but the re-simulation error" in d["text"] and "above the tolerance 1.0e-14" in d["text"]


def test_a_diagnosis_near_the_threshold_is_not_called_infeasible():
    """Limits that move by at most NEAR_THRESHOLD are hedged (the elastic slack is a local result there);
    a large move keeps "infeasible as written"; other statuses are untouched."""
    from tjff_ocp.ocp.diagnose import NEAR_THRESHOLD, _near_threshold

    text = "infeasible as written; to make it feasible: duration of phase submerged must be at least 0.738 s"
    near = [{"current": 0.664, "required": 0.738}]  # 11 %: the borderline water exit that solves as written
    far = [{"current": 0.1, "required": 0.632}, {"current": 0.664, "required": 0.738}]
    hedged = _near_threshold("diagnosed", near, text)
    assert hedged.startswith("no feasible trajectory found as written, but NOT shown infeasible")
    assert "11 %" in hedged and "infeasible as written" not in hedged and hedged.endswith("at least 0.738 s")
    assert _near_threshold("diagnosed", far, text) == text
    assert _near_threshold("diagnosed", [{"current": 1.0, "required": 1.0 + 1.01 * NEAR_THRESHOLD}], text) == text
    assert _near_threshold("no_limit", near, text) == text


#: where the checks of the tests below solve: the file's mesh of the double integrator (12 intervals,
#: the bang-bang switch at t = T / 2 on a node, so it re-simulates exactly)
_AT = {"method": Radau(N=12), "meshes": None, "refine": False}


def test_a_feasible_spec_near_its_threshold_is_solved_as_written():
    # rest to rest over 1 m with |acc| <= 1 (T* = 2 s, well within duration.max 3 s): feasible. With a
    # heavy original objective the elastic re-solve trades the input bound for time (a local optimum
    # of the relaxed problem with a positive slack, as near the water exit's thresholds): it asks for
    # |acc| <= 1.098. Near the threshold (< 15 %) the file as written is solved from the checked
    # neighbour, and the solve ends solved, not "infeasible"
    from tjff_ocp.ocp.diagnose import NEAR_THRESHOLD

    d = elastic_diagnosis(_move(t_max=3.0), intervals=6, objective_weight=2.3, verify_at=_AT)
    assert d["status"] == "solved_as_written", d["text"]
    need = max(abs(x["required"]) for x in d["limits"])
    assert 1.05 < need < 1.0 + NEAR_THRESHOLD
    first = d["bracket"]["steps"][0]
    assert first["margin"] == -1.0 and first["solves"] and first["status"] == "solved"
    assert d["as_written"].status == "solved" and d["as_written"].phases[0].duration == pytest.approx(2.0, rel=1e-4)
    assert d["text"].startswith("solved as written: near the threshold") and "infeasible" not in d["text"]
    # through solve(): the first solve fails (one iteration allowed), the diagnosis solves the file as written
    sol = solve(_move(t_max=3.0), Radau(N=12), verbose=False, refine=False, ipopt_options={"max_iter": 1},
                diagnose={"objective_weight": 2.3, "verify_at": _AT, "intervals": 6})
    assert sol.success and sol.status == "solved" and not sol.diagnosis
    assert sol.phases[0].duration == pytest.approx(2.0, rel=1e-4) and sol.resim_error < 1e-6
    assert sol.history[0]["ipopt_status"] == "Maximum_Iterations_Exceeded"
    assert sol.history[0]["elastic"]["status"] == "solved_as_written"
    assert sol.iterations == 1 + first["iterations"]
    # a larger move (19 %, beyond NEAR_THRESHOLD) is not bracketed: the verdict stays "infeasible as written"
    far = elastic_diagnosis(_move(t_max=3.0), intervals=6, objective_weight=2.6, verify_at=_AT)
    assert far["status"] == "diagnosed" and "bracket" not in far and far["text"].startswith("infeasible as written")


def test_the_bisection_brackets_the_threshold():
    # duration.max 1.9 s < T* = 2 s: infeasible, 5 % from the threshold. The file as written does not
    # solve from the checked neighbour, and the bisection of the move between 1.9 s and the checked
    # value narrows the bracket around T*: the largest value that did not solve is below 2 s, and the
    # stated (least solved) value is at or above it
    d = elastic_diagnosis(_move(t_max=1.9), intervals=6, verify_at=_AT)
    assert d["status"] == "diagnosed"
    br = d["bracket"]
    assert br["steps"][0]["margin"] == -1.0 and not br["steps"][0]["solves"]
    assert len(br["steps"]) >= 3 and br["lower_margin"] > -1.0
    below, stated = br["below"][0]["value"], d["limits"][0]["required"]
    assert 1.9 < below < 2.0 - 1e-4 and 2.0 - 1e-6 <= stated < 2.0 + 0.01
    assert stated - below < 0.25 * (stated - 1.9)  # the bracket is a fraction of the move
    assert _feasible(_move(t_max=stated), N=12) and not _feasible(_move(t_max=below), N=12)
    assert f"the threshold lies between duration.max = {below:.4g} (did not solve)" in d["text"]
    assert d["text"].startswith("no feasible trajectory found as written, but NOT shown infeasible")


def test_the_bracket_ends_at_the_run_s_wall_deadline(monkeypatch):
    # the feasible double integrator near its threshold, which without a deadline is solved as
    # written (test above). A wall deadline with less than BRACKET_SKIP_S left: the bracket does not
    # start, and the verdict is the hedged one (never "infeasible as written", never solved)
    import time

    from tjff_ocp.ocp import diagnose
    from tjff_ocp.ocp.transcription import _IterationRecorder

    d = elastic_diagnosis(_move(t_max=3.0), intervals=6, objective_weight=2.3, verify_at=_AT,
                          wall_deadline=time.perf_counter() + 0.5 * diagnose.BRACKET_SKIP_S)
    br = d["bracket"]
    assert d["status"] == "diagnosed" and "as_written" not in d
    assert br["skipped"] and br["out_of_time"] and br["steps"] == [] and br["iterations"] == 0
    assert br["wall_left_s"] < diagnose.BRACKET_SKIP_S and br["lower_margin"] == -1.0
    assert d["limits"][0]["verified"] and 1.05 < max(abs(x["required"]) for x in d["limits"]) < 1.15
    assert d["text"].startswith("no feasible trajectory found as written, but NOT shown infeasible")
    assert "infeasible as written" not in d["text"] and "was not solved from the confirmed neighbour" in d["text"]
    # a deadline that passes once the bracket has started (here: already passed when the bracket
    # starts, the skip rule off; the relaxed solve and the check before it have the time they need):
    # the solve as written is stopped at its first iteration, the verdict says so, hedged
    monkeypatch.setattr(diagnose, "BRACKET_SKIP_S", -1e9)
    real_bracket = diagnose._bracket

    def passed_at_the_bracket(*a):
        return real_bracket(*a[:7], time.perf_counter() - 1.0)

    monkeypatch.setattr(diagnose, "_bracket", passed_at_the_bracket)
    cut = elastic_diagnosis(_move(t_max=3.0), intervals=6, objective_weight=2.3, verify_at=_AT,
                            wall_deadline=time.perf_counter() + 600.0)
    first = cut["bracket"]["steps"]
    assert cut["status"] == "diagnosed" and "as_written" not in cut and len(first) == 1
    assert not first[0]["solves"] and "User_Requested_Stop" in first[0]["ipopt_status"]
    assert first[0]["margin"] == -1.0 and first[0]["iterations"] <= 1 and cut["bracket"]["out_of_time"]
    assert cut["text"].startswith("no feasible trajectory found as written, but NOT shown infeasible")
    assert "was stopped at the time budget after" in cut["text"] and "infeasible as written" not in cut["text"]
    # through solve(): the run fails with the hedged verdict, and the wall deadline does not outlive it
    sol = solve(_move(t_max=3.0), Radau(N=12), verbose=False, refine=False, ipopt_options={"max_iter": 1},
                diagnose={"objective_weight": 2.3, "verify_at": _AT, "intervals": 6,
                          "wall_deadline": time.perf_counter() + 600.0})
    assert not sol.success and sol.diagnosis["status"] == "diagnosed" and sol.diagnosis["bracket"]["out_of_time"]
    assert _IterationRecorder.wall_deadline is None and _IterationRecorder.deadline is None


def test_the_stated_limits_are_the_checked_values():
    # the limits in the result are the values the text states (the check's margin applied), with the
    # elastic estimate beside them
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, verify_at=_AT)
    lim = d["limits"][0]
    assert d["status"] == "diagnosed" and "bracket" not in d  # a 33 % move: not near the threshold
    assert lim["verified"] and lim["required"] > lim["estimate"] and f"at least {lim['required']:.4g}" in d["text"]


def test_every_stage_of_the_diagnosis_ends_at_the_wall_deadline(monkeypatch):
    """The run's hard wall deadline (``wall_deadline``; ``diagnose.RUN_WALL_S`` after the command's
    start for ``tjff-ocp solve``) cuts each stage, and each cut stage ends hedged: no verdict from a cut
    relaxed solve, lower bounds NOT confirmed from a cut check, no "solved" from a cut resumed solve."""
    import time

    from tjff_ocp.ocp import diagnose
    from tjff_ocp.ocp.transcription import _IterationRecorder

    # the relaxed solve: the deadline passed before it, whatever its elastic_min_s of CPU
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, elastic_min_s=600.0, wall_deadline=time.perf_counter() - 1.0)
    assert d["status"] == "failed" and d["out_of_time"] and d["wall_cut"] == ["elastic"], d
    assert d["limits"] == [] and d["iterations"] == 0 and d["stages"] == [] and d["wall_left_s"] < 0.0
    assert "did not finish within the diagnosis' time budget (stopped at the run's wall-time deadline)" in d["text"]
    assert "infeasible as written" not in d["text"] and "none that the maneuver is infeasible" in d["text"]
    # the check at the file's mesh (and the coarse check after it): the deadline passes once the relaxed
    # solve has ended (duration.max 1.5 s < T* = 2 s: a 33 % move, no bracket)
    real_verify = diagnose._verify

    def passed_at_the_check(*a, **kw):
        return real_verify(*a, **{**kw, "wall_deadline": time.perf_counter() - 1.0})

    monkeypatch.setattr(diagnose, "_verify", passed_at_the_check)
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, verify_at=_AT, wall_deadline=time.perf_counter() + 600.0)
    ver = d["verification"]
    assert d["status"] == "diagnosed" and [x["key"] for x in d["limits"]] == ["duration.max"]
    assert d["limits"][0]["required"] == pytest.approx(2.0, rel=0.02)  # the elastic estimate, stated as a bound
    assert not ver["solves"] and ver["out_of_time"] and ver["tried"] == [] and ver["wall_cut"] == ["check", "coarse"]
    assert d["wall_cut"] == ["check", "coarse"] and not d["limits"][0]["verified"]
    assert ver["coarse"]["ipopt_status"] == "not run (time budget)" and ver["coarse"]["iterations"] == 0
    assert "at least these changes are needed (lower bounds, NOT confirmed to suffice)" in d["text"]
    assert "the check was stopped at the run's wall-time deadline before it confirmed a value" in d["text"]
    assert "did not finish within its budget either" in d["text"] and "checked:" not in d["text"]
    monkeypatch.setattr(diagnose, "_verify", real_verify)
    # the solve resumed after a no_limit verdict (a feasible problem whose first solve is cut at one
    # iteration): the deadline passes once the relaxed solve has ended
    real = diagnose.elastic_diagnosis

    def passed_after_the_relaxed_solve(*a, **kw):
        out = real(*a, **kw)
        out["wall_deadline"] = time.perf_counter() - 1.0
        return out

    monkeypatch.setattr(diagnose, "elastic_diagnosis", passed_after_the_relaxed_solve)
    sol = solve(_move(t_max=3.0), Radau(N=12), verbose=False, refine=False, ipopt_options={"max_iter": 1},
                diagnose={"wall_deadline": time.perf_counter() + 600.0})
    d = sol.diagnosis
    assert not sol.success and sol.status == "failed" and d["status"] == "no_limit"
    assert d["resumed"]["out_of_time"] and d["resumed"]["iterations"] <= 1 and d["wall_cut"] == ["resumed"]
    assert sol.history[-1]["time_budget"] and "User_Requested_Stop" in sol.history[-1]["ipopt_status"]
    assert "but the solve did not converge within the budget" in d["text"] and d["text"] in sol.message
    # the deadlines do not outlive the diagnosis
    assert _IterationRecorder.wall_deadline is None and _IterationRecorder.deadline is None


def test_a_tiny_run_wall_deadline_ends_tjff_ocp_solve_hedged_with_summary(monkeypatch, tmp_path, capsys):
    """``tjff-ocp solve`` on an impossible maneuver (3 m in at most 0.6 s under water) with the run's
    wall-time target forced to 0 (``TJFF_OCP_DIAGNOSIS_WALL_S=0``): the diagnosis has no wall time left, and the run still ends
    with exit 1, ``summary.json`` written, and a verdict that claims nothing it did not establish."""
    import argparse
    import json
    from pathlib import Path

    from tjff_ocp.ocp import cli, diagnose

    monkeypatch.setenv(diagnose.WALL_ENV, "0")  # the run's wall-time target: 0 s from the command's start
    out = tmp_path / "inf"
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    problems = Path(__file__).resolve().parents[2] / "problems"
    args = parser.parse_args(["solve", str(problems / "underwater_transit.yaml"), "--out", str(out), "--quiet",
                              "--set", "phases.transit.duration={min: 0.5, max: 0.6}",
                              "--set", "solver.ipopt.max_iter=150", "--set", "outputs.plots=false"])
    code = args.func(args)
    err = capsys.readouterr().err
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] in ("infeasible", "failed") and not summary["success"]
    d = summary["diagnosis"]
    assert d["status"] == "failed" and d["out_of_time"] and d["wall_cut"] == ["elastic"] and d["limits"] == []
    assert d["wall_left_s"] < 0.0 and d["iterations"] == 0
    assert "stopped at the run's wall-time deadline" in d["text"] and "infeasible as written" not in d["text"]
    assert "must be at least" not in err and "no verdict on which limit to move" in err
    # the solve before the diagnosis ended at the verdict's wall points too (after 20 iterations of the library's
    # pre-solve, the cold pre-solve and the first mesh at once), and is not called infeasible for it
    assert summary["status"] == "failed" and d["first_solve"]["wall_stopped"]
    assert d["text"].startswith("NOT shown infeasible: the solve of the file as written was stopped")


def test_the_command_s_start_is_the_process_s_only_in_a_fresh_process():
    """The diagnosis' wall deadline counts from the command's start: the process's start for a fresh
    ``python3 -m tjff_ocp.cli`` (start-up and imports count), the command's entry inside a long-lived
    process (this test run), whose start may be long past."""
    import time

    from tjff_ocp.clock import FRESH_S, command_start, process_start

    assert command_start(process_start() + 0.5 * FRESH_S) == process_start()
    late = process_start() + 2.0 * FRESH_S
    assert command_start(late) == late
    now = time.perf_counter()
    assert command_start(now) == (process_start() if now - process_start() <= FRESH_S else now)


def test_a_no_limit_verdict_says_how_well_its_coarse_trajectory_re_simulates(monkeypatch):
    """After a ``no_limit`` verdict the elastic trajectory is re-simulated (``elastic_resim``) and the
    verdict grades what it shows: a motion the vehicle can fly (within tolerance), feasibility on the
    coarse mesh only (above it), or no evidence at all (at NO_EVIDENCE_RESIM or more: the coarse mesh
    admits a motion the vehicle cannot fly, as for the dive near its tilt-rate threshold, 8e2)."""
    import copy
    import time

    import tjff_ocp.ocp.diagnose as dg

    at = {**_AT, "resim_tol": 1e-3}
    real = dg.elastic_diagnosis
    seen: dict = {}

    def past_deadline(*a, **kw):
        d = real(*a, **kw)
        d["cpu_deadline"] = time.process_time()  # the resumed solve stops at once: resumed_outcome runs
        seen["d"] = copy.deepcopy({k: v for k, v in d.items() if k != "solution"})
        return d

    monkeypatch.setattr(dg, "elastic_diagnosis", past_deadline)
    sol = solve(_move(t_max=3.0), Radau(N=12), verbose=False, refine=False, ipopt_options={"max_iter": 1},
                diagnose={"verify_at": at, "intervals": 5})
    d = sol.diagnosis
    er = d["elastic_resim"]
    assert d["status"] == "no_limit" and er["file_intervals"] == [12] and er["resim_tol"] == 1e-3
    errs = er["resim_error_per_phase"]
    assert len(errs) == 1 and 0.0 < errs[0] < dg.NO_EVIDENCE_RESIM  # a bang-bang on 5 intervals: close, not exact
    assert er["predicted_intervals"][0] >= 12
    graded = ("within the tolerance 1.0e-03: it can be flown" if errs[0] <= 1e-3 else
              "above the tolerance 1.0e-03)")
    assert d["text"].startswith("feasible per the elastic re-solve") and graded in d["text"], d["text"]
    assert f"re-simulates at {errs[0]:.1e}" in d["text"] and "no verdict" not in d["text"]
    # the same verdict with a coarse trajectory that re-simulates at 8e2: no evidence either way
    bad = copy.deepcopy(seen["d"])
    bad["elastic_resim"].update(resim_error_per_phase=[822.0], predicted_intervals=[60])
    dg.resumed_outcome(bad, sol, sol.history[1:])
    assert bad["text"].startswith("no verdict: the elastic re-solve needs no limit moved on its coarse mesh "
                                  "(every slack 0 at 5 intervals per phase"), bad["text"]
    assert "re-simulates at 8.2e+02 (tolerance 1.0e-03): the coarse mesh admits motions the vehicle cannot fly" \
        in bad["text"] and "feasible per" not in bad["text"]
    assert "a first mesh of about 60 intervals, phases.<name>.intervals, is predicted" in bad["text"]
    assert bad["resumed"]["out_of_time"] and "did not converge within the budget" in bad["text"]


def test_the_wall_deadline_keeps_the_run_s_tail_clear_at_the_load_it_has_seen():
    """``wall_tail``: the deadline moves earlier by the CPU seconds that follow the diagnosis times the
    load the run has seen (wall over CPU seconds since its solve started), so that on a shared machine
    the outputs written after it still end by the run's target."""
    import time

    from tjff_ocp.ocp import diagnose

    now, cpu = time.perf_counter(), time.process_time()
    # 10 s of wall time for 2.5 s of CPU since the solve started: a load factor of 4
    tail = {"end": now + 60.0, "t": now - 10.0, "cpu": cpu - 2.5, "tail_cpu_s": 1.5}
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, wall_deadline=now + 600.0, wall_tail=tail)
    assert d["status"] == "diagnosed" and d["wall_cut"] == []
    assert d["wall_reserve_s"] == pytest.approx(4.0 * 1.5, rel=0.05)
    assert d["wall_deadline"] == pytest.approx(now + 60.0 - d["wall_reserve_s"], abs=1e-9)
    # a quiet machine (CPU as fast as the wall clock): the reserve is the tail itself, and an earlier
    # wall_deadline stands
    tail = {"end": now + 60.0, "t": now - 10.0, "cpu": cpu - 10.0, "tail_cpu_s": 1.5}
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, wall_deadline=now + 30.0, wall_tail=tail)
    assert 1.5 <= d["wall_reserve_s"] < 1.5 * 1.2 and d["wall_deadline"] == now + 30.0
    # the maneuver options give the tail: the run's target (TARGET_WALL_S from the command's start)
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle
    from pathlib import Path

    spec, vp = load_maneuver(Path(__file__).resolve().parents[2] / "problems" / "dive.yaml", [])
    opts = diagnose.maneuver_diagnosis_options(spec, load_vehicle(vp), started=now - 1.0)
    assert opts["wall_deadline"] == now - 1.0 + diagnose.RUN_WALL_S
    assert opts["wall_tail"]["end"] == now - 1.0 + diagnose.TARGET_WALL_S
    assert opts["wall_tail"]["tail_cpu_s"] == diagnose.TAIL_CPU_S


def test_the_run_s_wall_target_is_read_from_the_environment(monkeypatch):
    """``TJFF_OCP_DIAGNOSIS_WALL_S``: seconds (the deadline 2 s before), ``off`` (none: the CPU budgets
    alone), anything else a one-line usage error."""
    from pathlib import Path

    from tjff_ocp.errors import UsageError
    from tjff_ocp.ocp import diagnose
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    spec, vp = load_maneuver(Path(__file__).resolve().parents[2] / "problems" / "dive.yaml", [])
    params = load_vehicle(vp)
    monkeypatch.delenv(diagnose.WALL_ENV, raising=False)
    assert diagnose.run_wall_target() == diagnose.TARGET_WALL_S == 30.0
    monkeypatch.setenv(diagnose.WALL_ENV, "12.5")
    opts = diagnose.maneuver_diagnosis_options(spec, params, started=100.0)
    assert opts["wall_tail"]["end"] == 112.5 and opts["wall_deadline"] == 100.0 + 12.5 - 2.0
    monkeypatch.setenv(diagnose.WALL_ENV, "off")
    opts = diagnose.maneuver_diagnosis_options(spec, params, started=100.0)
    assert opts["wall_deadline"] is None and opts["wall_tail"] is None
    for bad in ("-1", "nan", "soon"):
        monkeypatch.setenv(diagnose.WALL_ENV, bad)
        with pytest.raises(UsageError, match="TJFF_OCP_DIAGNOSIS_WALL_S: expected a number of seconds >= 0 or 'off'"):
            diagnose.run_wall_target()


def _walls(passed: bool = True) -> dict:
    """The wall points of a maneuver's diagnosis (``maneuver_diagnosis_options``' ``first_solve_wall``) both
    passed 1 s ago (a command that started 20 s ago), or both an hour ahead."""
    import time

    now = time.perf_counter()
    w = now - 1.0 if passed else now + 3600.0
    return {"first_solve_wall": (w, w), "command_start": now - 20.0}


def test_a_solve_stopped_by_the_clock_is_diagnosed_but_not_called_infeasible(monkeypatch):
    """The solve before the diagnosis ends at the verdict's wall points (issue 14, item 3: the whole command
    under the deadline): with them passed the first solve (pre-solve or not) stops after its minimum of
    iterations (5 here: IPOPT finds this small problem infeasible itself after 16), far from feasibility; that
    is ``failed``, not ``infeasible``, and the verdict says the maneuver was not shown infeasible; the elastic
    re-solve still names the limit, at the threshold a feasibility bisection finds."""
    from tjff_ocp.ocp.transcription import _IterationRecorder

    assert _IterationRecorder.stall_wall_min_iter == 20
    monkeypatch.setattr(_IterationRecorder, "stall_wall_min_iter", 5)

    lo, hi = 1.5, 3.0  # independent: bisection of feasibility of duration.max on the diagnosis' coarse mesh
    for _ in range(7):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _feasible(_move(t_max=mid), N=5) else (mid, hi)
    assert hi == pytest.approx(2.0, rel=0.02)  # T* = 2 sqrt(d / a)
    for presolve, N in ((None, 5), (4, 10)):
        sol = solve(_move(t_max=1.5), Radau(N=N), verbose=False, refine=False, diagnose=_walls(), presolve=presolve)
        assert sol.status == "failed" and not sol.success
        assert "stopped at the verdict's wall-time deadline" in sol.ipopt_status
        if presolve:  # the pre-solve was stopped (5 iterations), and the first mesh at once
            assert sol.history[0]["presolve"]["wall_stalled"] and sol.history[0]["presolve"]["iterations"] == 5
            assert sol.history[0]["iterations"] == 0
        else:
            assert sol.history[0]["iterations"] == 5
        d = sol.diagnosis
        assert d["first_solve"]["wall_stopped"] and d["first_solve"]["least_infeasibility"] > 1e-3
        assert d["first_solve"]["iterations"] == 5  # every solve's before the diagnosis (the pre-solve's here)
        assert d["first_solve"]["elapsed_s"] == pytest.approx(20.0, abs=5.0)
        assert d["status"] == "diagnosed" and [x["key"] for x in d["limits"]] == ["duration.max"]
        assert d["limits"][0]["required"] == pytest.approx(hi, rel=0.03)
        assert d["text"].startswith("NOT shown infeasible: the solve of the file as written was stopped")
        assert "infeasible as written" not in d["text"] and "duration.max of phase move must be at least 2.0" in d["text"]
        assert _IterationRecorder.stall_wall is None and not _IterationRecorder.wall_stop_seen  # restored after it
    # before the wall points, nothing changes: IPOPT itself finds it infeasible
    sol = solve(_move(t_max=1.5), Radau(N=5), verbose=False, refine=False, diagnose=_walls(passed=False))
    assert sol.status == "infeasible" and "first_solve" not in sol.diagnosis
    assert sol.diagnosis["text"].startswith("infeasible as written")


def test_a_feasible_solve_is_not_stopped_by_the_clock(monkeypatch):
    """A feasible maneuver whose iterates are feasible (to 1e-6) is never stopped by the verdict's wall points,
    however far past them (checked from its 3rd iteration on): a slow feasible solve never becomes 'infeasible'
    or 'failed' for the clock."""
    from tjff_ocp.ocp.transcription import _IterationRecorder

    monkeypatch.setattr(_IterationRecorder, "stall_wall_min_iter", 2)
    for presolve, N in ((None, 5), (4, 10)):
        sol = solve(_move(t_max=3.0), Radau(N=N), verbose=False, refine=False, diagnose=_walls(), presolve=presolve)
        assert sol.status == "solved" and not sol.diagnosis, sol.message
        assert sol.final_time == pytest.approx(2.0, rel=0.02)


def test_a_converged_pre_solve_exempts_the_first_mesh_from_the_clock(monkeypatch):
    """A pre-solve that converged has shown the maneuver feasible, so the verdict's wall points no longer
    stop the first mesh (``solve.WALL_EXEMPT_INF``): on a loaded machine the sweep's cold dives and water
    exits were stopped 13-20 iterations into the first mesh, started from the mapped pre-solve optimum
    (infeasible on the fine mesh by its defects), and ended ``failed`` (BENCHMARKS.md, s14-sweep9). Here
    no minimum of iterations: without the exemption the first mesh stops at its start."""
    import sys

    from tjff_ocp.ocp.transcription import _IterationRecorder

    S = sys.modules["tjff_ocp.ocp.solve"]
    assert S.WALL_EXEMPT_INF == 1e-4
    coarse = S.presolve_coarse

    def presolve_then_no_minimum(*args, **kwargs):  # the pre-solve gets its iterations, the first mesh none
        monkeypatch.setattr(_IterationRecorder, "stall_wall_min_iter", 1000)
        out = coarse(*args, **kwargs)
        monkeypatch.setattr(_IterationRecorder, "stall_wall_min_iter", 0)
        assert out[1] is not None  # converged (not stopped by the clock)
        return out

    monkeypatch.setattr(S, "presolve_coarse", presolve_then_no_minimum)

    def swing() -> OcpProblem:  # nonlinear (a pendulum pushed over): the coarse optimum is off the fine defects
        x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
        ocp = OcpProblem()
        ph = ocp.add_phase("move", ca.Function("f", [x, u], [ca.vertcat(x[1], u - ca.sin(x[0]))]), ["pos", "vel"],
                           ["acc"], duration=Duration(min=0.1, max=6.0, guess=2.0))
        ph.bound_input("acc", -1.0, 1.0)
        ph.initial(pos=0, vel=0)
        ph.final(pos=2.0, vel=0)
        ocp.minimize_time()
        return ocp

    sol = solve(swing(), Radau(N=12), verbose=False, refine=False, diagnose=_walls(), presolve=4)
    assert sol.status == "solved" and not sol.diagnosis, sol.message
    assert sol.history[0]["iterations"] > 0
    T = sol.final_time
    monkeypatch.setattr(S, "WALL_EXEMPT_INF", -1.0)  # the rule switched off: the clock stops the first mesh
    sol = solve(swing(), Radau(N=12), verbose=False, refine=False, diagnose=_walls(), presolve=4)
    # stopped at its start, and only the elastic re-solve's "no limit" resumed it (on the sweep's variants the
    # diagnosis itself then ran out of time: ``failed``)
    assert sol.history[0]["ipopt_status"] == "User_Requested_Stop" and sol.history[0]["iterations"] == 0
    assert sol.history[0]["elastic"]["status"] == "no_limit" and 1.0 < T < 6.0


def test_past_the_third_wall_point_the_clock_needs_no_minimum_of_iterations(monkeypatch):
    """Each solve before the diagnosis gets ``stall_wall_min_iter`` iterations before the clock stops it, but
    not past the third wall point (0.6 of the target): on a loaded machine 20 pre-solve iterations took until
    30.8 s. Here the minimum is 1000 (never reached): with the third point ahead the first solve ends as IPOPT
    ends it (infeasible), with it passed the clock stops it after its first iteration."""
    import time

    from tjff_ocp.ocp.diagnose import FIRST_SOLVE_WALL
    from tjff_ocp.ocp.transcription import _IterationRecorder

    assert len(FIRST_SOLVE_WALL) == 3 and FIRST_SOLVE_WALL[2] == FIRST_SOLVE_WALL[1]
    monkeypatch.setattr(_IterationRecorder, "stall_wall_min_iter", 1000)
    now = time.perf_counter()
    ahead = {"first_solve_wall": (now - 1.0, now - 1.0, now + 3600.0), "command_start": now - 20.0}
    sol = solve(_move(t_max=1.5), Radau(N=5), verbose=False, refine=False, diagnose=ahead)
    assert sol.status == "infeasible" and "first_solve" not in sol.diagnosis
    passed = {"first_solve_wall": (now - 1.0, now - 1.0, now - 1.0), "command_start": now - 20.0}
    sol = solve(_move(t_max=1.5), Radau(N=5), verbose=False, refine=False, diagnose=passed)
    assert sol.status == "failed" and sol.diagnosis["first_solve"]["iterations"] == 0
    assert sol.diagnosis["status"] == "diagnosed" and sol.diagnosis["limits"][0]["key"] == "duration.max"


def test_a_cut_diagnosis_says_what_it_did_not_check_and_how_much_cpu_the_run_had(monkeypatch):
    """On a loaded machine the run's deadline cuts a stage (s14-diag9): the verdict stays hedged, and its
    text names what was NOT checked (``not_checked``) and the CPU the run had in its wall time
    (``cpu_share``: wall over CPU seconds since the solve started, the load the run saw)."""
    import time

    from tjff_ocp.ocp import diagnose

    # the relaxed solve: no wall time left; the run had 2 s of CPU in its last 10 s of wall time
    tail = {"end": time.perf_counter() + 600.0, "t": time.perf_counter() - 10.0, "cpu": time.process_time() - 2.0,
            "tail_cpu_s": 1.2}
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, wall_deadline=time.perf_counter() - 1.0, wall_tail=tail)
    assert d["status"] == "failed" and d["limits"] == [] and len(d["not_checked"]) == 1
    assert d["not_checked"][0].startswith("which limits must move, and whether the maneuver is infeasible at all")
    assert "did not start" in d["not_checked"][0]
    share = d["cpu_share"]
    assert share["wall_s"] >= 10.0 and 2.0 <= share["cpu_s"] < 5.0
    assert share["load"] == pytest.approx(share["wall_s"] / share["cpu_s"]) and 2.0 < share["load"] < 6.0  # 10 s / 2 s, plus the call itself
    assert f"this run had {share['cpu_s']:.1f} s of CPU in the {share['wall_s']:.1f} s" in d["text"]
    assert "NOT checked for lack of time: which limits must move" in d["text"] and "shared about" in d["text"]
    assert "infeasible as written" not in d["text"] and "must be at least" not in d["text"]
    # stopped mid-solve by its CPU deadline: the unconverged slacks are stated as candidates, not as a verdict
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, verify_cpu_deadline=time.process_time() - 1.0)
    assert d["limits"] == [] and d["not_checked"][0].startswith("which limits must move") and d["out_of_time"]
    if d.get("slacks_at_stop"):  # an iterate that violates the relaxed problem itself: its slacks mean little
        said = "so even these mean little" in d["not_checked"][0]
        assert said == (d["violation_at_stop"] > diagnose.VIOLATION_AT_STOP_TOL), d["not_checked"]
    # a second call replaces the sentence, it does not repeat it
    text = d["text"]
    diagnose.hedge_text(d)
    assert d["text"] == text and d["text"].count("NOT checked for lack of time") == 1
    # the check at the file's mesh cut (duration.max 1.5 s < T* = 2 s): the value is a lower bound, and the
    # sentence says that neither the file's mesh nor the coarse mesh confirmed it
    real_verify = diagnose._verify

    def passed_at_the_check(*a, **kw):
        return real_verify(*a, **{**kw, "wall_deadline": time.perf_counter() - 1.0})

    monkeypatch.setattr(diagnose, "_verify", passed_at_the_check)
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, verify_at=_AT, wall_deadline=time.perf_counter() + 600.0)
    assert d["status"] == "diagnosed" and d["limits"][0]["required"] == pytest.approx(2.0, rel=0.02)
    assert d["not_checked"] == ["that the stated values suffice: the re-solve with them moved at the file's mesh "
                                "did not start", "the same on the coarse mesh of the diagnosis"]
    assert "lower bounds, NOT confirmed to suffice" in d["text"]
    monkeypatch.setattr(diagnose, "_verify", real_verify)
    # nothing cut: nothing said
    d = elastic_diagnosis(_move(t_max=1.5), intervals=5, verify_at=_AT, wall_deadline=time.perf_counter() + 600.0)
    assert d["verification"]["solves"] and "not_checked" not in d and "NOT checked" not in d["text"]


def test_the_continuation_from_a_tightened_start_names_the_limit_a_no_evidence_verdict_hid():
    """After a ``no_limit`` verdict whose coarse trajectory is no motion of the vehicle (s14-diag9, the dive
    near its tilt-rate threshold), :func:`diagnose._from_below` holds the symmetric input limits that
    trajectory rides at 0.3 x, solves the relaxed problem, then solves it as written from there. Here the
    rest-to-rest move in at most 1.5 s (T* = 2 s at |acc| <= 1) stands in for it, started from the bang-bang
    trajectory of the feasible move in 3 s (which rides |acc| = 1): the continuation names duration.max at
    T* within 3 %, checked, and leaves the problem's bounds as they were."""
    from tjff_ocp.ocp import diagnose

    feasible = elastic_diagnosis(_move(t_max=3.0), intervals=5, verify=False)
    assert feasible["status"] == "no_limit"
    problem = _move(t_max=1.5)
    limits = diagnose._limits(problem.phases[0], 0, None, ("input", "state", "duration"))
    ridden = diagnose._ridden(problem, feasible["solution"], limits)
    assert [(lim.group, lim.side) for lim in ridden] == [("acc", "lower"), ("acc", "upper")]
    out = {"status": "no_limit", "solution": feasible["solution"], "stages": feasible["stages"],
           "iterations": feasible["iterations"], "elastic_resim": {"resim_error_per_phase": [1e2]}}
    kw = dict(method=None, intervals=5, guess=None, refs=None, kinds=("input", "state", "duration"),
              target_weight=10.0, namer=None, max_iter=500, objective_weight=1e-3, threshold=1e-4,
              ipopt_options=None, soften_first="auto", verify=True, verify_margin=0.02, verify_margins=None,
              verify_at=None, verify_budget_s=None, verify_cpu_deadline=None, verify_first_refinements=None,
              hard=None, fallback=False, bracket=False, wall_deadline=None, resume_predicted=False, from_below=False)
    d = diagnose._from_below(problem, out, limits, kw)
    assert d is not None and d["status"] == "diagnosed", out.get("from_below")
    assert [x["key"] for x in d["limits"]] == ["duration.max"]
    assert d["limits"][0]["required"] == pytest.approx(2.0, rel=0.03)  # T* = 2 sqrt(d / a)
    assert d["verification"]["solves"] and "found by continuation" in d["text"]
    fb = d["from_below"]
    assert fb["tightened"]["status"] == "diagnosed" and fb["fraction"] == 0.3 and fb["status"].endswith("diagnosed")
    # the tightened solve needed more: |acc| <= 0.3 takes T >= 2 sqrt(1 / 0.3) = 3.65 s (or acc >= 4 / 1.5^2)
    assert any(x["required"] > 2.5 or x["key"].startswith("input.acc") for x in fb["tightened"]["limits"])
    assert [s["stage"] for s in d["stages"]][:2] == ["elastic", "tightened elastic"]
    ph = problem.phases[0]
    assert ph.u_lb[0] == -1.0 and ph.u_ub[0] == 1.0  # restored
    # without a ridden limit nothing runs
    import copy

    calm = copy.deepcopy(feasible["solution"])
    calm.phases[0].u = 0.5 * np.asarray(calm.phases[0].u)  # |acc| <= 0.5: rides nothing
    out2 = dict(out, solution=calm)
    assert diagnose._from_below(problem, out2, limits, kw) is None and out2["from_below"]["status"].startswith("not run")


def test_after_a_solve_stopped_by_the_clock_the_cold_path_skips_its_pre_solve(monkeypatch):
    """Once a solve under the verdict's wall points was stopped by the clock (the library's pre-solve from a
    neighbour), the cold path's pre-solve would stop at its first iteration after its build (s14-diag9: on a
    machine loaded ~19 deep the cold pre-solve's build and stopped solve took 2.9 s, the first mesh's 11 s, and
    the run ended at 39.3 s): it is skipped, the first mesh stops at once, and the diagnosis runs."""
    from tjff_ocp.ocp.diagnose import first_solve_wall
    from tjff_ocp.ocp.transcription import _IterationRecorder

    walls = _walls()
    with first_solve_wall(walls):
        _IterationRecorder.wall_stop_seen = True  # as the library's pre-solve leaves it
        sol = solve(_move(t_max=1.5), Radau(N=10), verbose=False, refine=False, diagnose=walls, presolve=4)
    assert "presolve" not in sol.history[0] and len(sol.history) == 1 and sol.history[0]["iterations"] == 0
    assert sol.status == "failed" and "stopped at the verdict's wall-time deadline" in sol.ipopt_status
    d = sol.diagnosis
    assert d["first_solve"]["wall_stopped"] and d["status"] == "diagnosed"
    assert [x["key"] for x in d["limits"]] == ["duration.max"] and d["limits"][0]["required"] == pytest.approx(2.0, rel=0.03)
    assert _IterationRecorder.stall_wall is None and not _IterationRecorder.wall_stop_seen  # restored after it
    # without a stop before, the pre-solve runs (and is stopped by the clock itself, after its minimum)
    monkeypatch.setattr(_IterationRecorder, "stall_wall_min_iter", 5)
    sol = solve(_move(t_max=1.5), Radau(N=10), verbose=False, refine=False, diagnose=_walls(), presolve=4)
    assert sol.history[0]["presolve"]["wall_stalled"] and sol.history[0]["presolve"]["iterations"] == 5
