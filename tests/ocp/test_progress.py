"""The progress view of a solve: IPOPT's iteration lines parsed into one compact line, the full log
in a file, the raw log only when asked for."""
from __future__ import annotations

import io
import re

from tjff_ocp.ocp import Radau, solve
from tjff_ocp.ocp.progress import Progress, parse_iteration


def test_parse_iteration_lines():
    it = parse_iteration("  12  2.0031234e+00 4.56e-03 7.80e+01  -2.5 1.23e+00   1.4 5.00e-01 2.50e-01h  3")
    assert it is not None
    assert (it.iteration, it.objective, it.inf_pr, it.inf_du, it.lg_mu) == (12, 2.0031234, 4.56e-3, 78.0, -2.5)
    assert it.regularized and not it.restoration
    r = parse_iteration("  40r 1.0000000e+00 3.21e+00 9.99e+02   0.5 0.00e+00    -  0.00e+00 1.00e+00R  1")
    assert r is not None and r.restoration and r.iteration == 40 and not r.regularized
    for other in ("iter    objective    inf_pr   inf_du lg(mu)  ||d||  lg(rg) alpha_du alpha_pr  ls",
                  "Number of Iterations....: 85", "EXIT: Optimal Solution Found.", ""):
        assert parse_iteration(other) is None


def test_solve_writes_log_file_and_compact_view(tmp_path, min_time_problem):
    log = tmp_path / "out" / "solver.log"
    view = io.StringIO()
    p = Progress(stream=view, log_path=log, tty=False, interval_s=0.0)
    sol = solve(min_time_problem(), Radau(12, 3), progress=p, refine=False)
    p.close()
    assert sol.success
    text = log.read_text()
    # the log file holds IPOPT's whole output: banner, the iteration table (one line per iterate), exit
    assert "This is Ipopt" in text and "iter    objective    inf_pr" in text and "EXIT: Optimal Solution Found" in text
    # the options in effect, as IPOPT read them: the MUMPS workspace default reached it and was used
    assert re.search(r"^\s*mumps_mem_percent = 20\s+yes$", text, re.M), text[:2000]
    assert re.search(r"^\s*linear_solver = mumps\s+yes$", text, re.M)
    n_lines = sum(parse_iteration(ln) is not None for ln in text.splitlines())
    assert n_lines == sol.iterations + 1  # iterates 0..n
    shown = view.getvalue()
    assert "This is Ipopt" not in shown and "iter    objective" not in shown  # not the raw log
    compact = [ln for ln in shown.splitlines() if " it " in ln]
    assert len(compact) == sol.iterations + 1 and all("inf_pr" in ln and "J " in ln for ln in compact)
    assert f"it {sol.iterations:4d}" in compact[-1]
    assert "solve with IPOPT on mesh 1: 12 intervals" in shown
    assert f"{sol.iterations} iterations" in shown and "re-simulation error" in shown
    n_reg = sum(bool(it and it.regularized) for it in map(parse_iteration, text.splitlines()))
    assert f"inertia corrected in {n_reg} of {sol.iterations + 1}" in shown


def test_periodic_lines_off_a_terminal_and_in_place_on_one(min_time_problem):
    # off a terminal: at most one iteration line per interval_s (plus the final one of each solve)
    view = io.StringIO()
    p = Progress(stream=view, tty=False, interval_s=1e6)
    sol = solve(min_time_problem(), Radau(12, 3), progress=p, refine=False)
    lines = [ln for ln in view.getvalue().splitlines() if " it " in ln]
    assert sol.success and len(lines) == 2 and f"it {sol.iterations:4d}" in lines[-1]
    # on a terminal: one line rewritten in place (carriage returns), ended by a newline
    tty = io.StringIO()
    p = Progress(stream=tty, tty=True)
    sol = solve(min_time_problem(), Radau(12, 3), progress=p, refine=False)
    out = tty.getvalue()
    assert out.count("\r") == sol.iterations + 1 and "\n[tjff-ocp" in out


def test_raw_log_on_request(min_time_problem):
    view = io.StringIO()
    p = Progress(stream=view, raw=True)
    assert solve(min_time_problem(), Radau(12, 3), progress=p, refine=False).success
    assert "iter    objective    inf_pr" in view.getvalue() and " it " not in view.getvalue()


def test_quiet_still_logs(tmp_path, min_time_problem):
    view = io.StringIO()
    p = Progress(stream=view, log_path=tmp_path / "solver.log", compact=False)
    # a user's MUMPS options override the defaults and reach IPOPT
    sol = solve(min_time_problem(), Radau(12, 3), progress=p, refine=False,
                ipopt_options={"mumps_pivot_order": 4, "mumps_mem_percent": 40})
    p.close()
    assert sol.success and view.getvalue() == ""
    text = (tmp_path / "solver.log").read_text()
    assert "EXIT: Optimal Solution Found" in text
    assert re.search(r"^\s*mumps_pivot_order = 4\s+yes$", text, re.M)
    assert re.search(r"^\s*mumps_mem_percent = 40\s+yes$", text, re.M)

