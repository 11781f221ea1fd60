"""Side-by-side benchmark: tjff-ocp against rockit and a hand-written CasADi Opti formulation on the
same problems (issue 6).

For each problem (the shipped water exit and dive), the three formulations are built from the same
parsed :class:`tjff_ocp.ocp.OcpProblem` (same model dynamics ``phase.f``, Radau collocation of the
same degree and N, bounds, objective, scaling and initial guess) and solved with the same IPOPT
options. Reported per tool, as medians of ``--runs`` runs in this one process: build time, solve
time, IPOPT iterations, objective, max re-simulation error (our CVODES verification for all three),
NLP size, and the ratios ours/peer. The comparison of a problem is void unless the objectives agree
to 1e-6 relative and each tool's converged point is feasible in the other's NLP with the same
objective there ("same NLP", checked both ways). CPU seconds per part (``time.process_time``: build,
split for rockit into graph / transcription / guess handover / nlpsol; IPOPT) are reported beside
the wall times: on a shared machine the CPU ratios are the numbers to read.

Our extras: rebuild of a problem seen before (cached symbolic build), warm re-solve after one tilt
bound changes, the growth of the cost with the mesh size (log-log slope over N), where IPOPT's time
goes, and FATROP against IPOPT per iteration.

Run (from the repository root)::

    python3 -m benchmarks.compare_peers --out benchmarks/results          # the full table
    python3 -m benchmarks.compare_peers --tiny --peers opti --out DIR     # CI size
    python3 -m benchmarks.compare_peers --only-scaling --problems water_exit --scaling 25 50 100 200 400
    python3 -m benchmarks.compare_peers --only-extras --problems water_exit underwater_transit --scaling
    python3 -m benchmarks.compare_peers --side-by-side --runs 3 --out DIR     # issue 14: ours / rockit
    python3 -m benchmarks.compare_peers --rockit-build --runs 3 --problems dive --out DIR  # rockit's build
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from statistics import median
from typing import Any, Callable

import numpy as np

from tjff_ocp.ocp import OcpProblem, Radau, clear_cache, solve, transcribe
from tjff_ocp.ocp.guess import interpolated_guess, simulated_guess
from tjff_ocp.ocp.solve import WARM_START_OPTIONS
from tjff_ocp.ocp.transcription import DEFAULT_IPOPT

from benchmarks.peers.common import NlpSize, PeerResult, resim_error
from benchmarks.peers.opti_radau import OptiRadau

__all__ = ["load_problems", "run_ours", "run_peer", "compare", "main"]

REPO = Path(__file__).resolve().parents[1]
REL_TOL = 1e-6
#: largest row or bound violation of one tool's converged point in the other tool's NLP for "same
#: NLP" (IPOPT's tol is 1e-8 on its scaled problem; a peer's rows in physical units are measured
#: relative to their bound's magnitude, see the peers' ``evaluate``)
SAME_NLP_TOL = 1e-6


# ----------------------------------------------------------------------------------------------
# problems
# ----------------------------------------------------------------------------------------------
def _double_integrator_2phase() -> OcpProblem:
    """A small problem with a unique optimum that uses every feature the peers must translate:
    two phases linked, free durations, input bounds, a state bound (active on an arc of the second
    phase), a path constraint, a boundary constraint on the control, an event, a Lagrange term,
    control smoothness and minimum time."""
    import casadi as ca

    from tjff_ocp.ocp import Duration

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], u)])
    ocp = OcpProblem()
    p1 = ocp.add_phase("slow", f, ["pos", "vel"], ["acc"], duration=Duration(min=0.1, max=10, guess=1.0))
    p1.bound_input("acc", -1, 1)
    p1.initial(pos=0, vel=0)
    p1.add_path_constraint("speed", ca.Function("s", [x, u], [x[1]]), ub=0.9)
    p1.add_boundary_constraint("u_start", "start", ca.Function("us", [x, u], [u]), lb=0.5)
    p2 = ocp.add_phase("fast", f, ["pos", "vel"], ["acc"], duration=Duration(min=0.1, max=10, guess=1.0))
    p2.bound_input("acc", -2, 2)
    p2.bound_state("vel", ub=1.1)  # active through its state_hull_bound rows (the nodes stay below 1.096)
    p2.final(pos=2, vel=0)
    xa, ua, xb, ub = ca.SX.sym("xa", 2), ca.SX.sym("ua"), ca.SX.sym("xb", 2), ca.SX.sym("ub")
    ocp.add_event_constraint("switch_at_1m", ca.Function("e", [xa, ua, xb, ub], [xa[0]]),
                             [("slow", "end"), ("fast", "start")], lb=1.0, ub=1.0)
    for ph in (p1, p2):
        ph.add_lagrange("effort", ca.Function("L", [x, u], [0.1 * u**2]))
        ph.add_control_smoothness(0.01)
    ocp.minimize_time()
    return ocp


def _builtin_problem(name: str) -> OcpProblem:
    """Stand-in vehicle problems built with the Python API (used only while the shipped YAML files
    are missing): an underwater transit and a descent, minimum time plus tilt-rate effort."""
    import casadi as ca

    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import Duration
    from tjff_ocp.params import load_vehicle

    if name == "double_integrator":
        return _double_integrator_2phase()
    p = load_vehicle()
    m = build_model(p)
    ocp = OcpProblem()
    ph = ocp.add_phase(name, m.f, m.state_names, m.input_names, Duration(min=0.5, max=20, guess=4.0),
                       state_units=m.state_units, input_units=m.input_units)
    for i in range(1, 5):
        ph.bound_input(f"omega_{i}", p.thruster_water.omega_min, p.thruster_water.omega_max)
        ph.bound_input(f"beta_dot_{i}", -p.tilt_rate_max, p.tilt_rate_max)
        ph.bound_state(f"beta_{i}", -np.pi, np.pi)
    ph.bound_state("phi", -1.0, 1.0)
    ph.bound_state("theta", -1.0, 1.0)
    ph.bound_state("z_n", 0.3, 5.0)
    rest = dict(phi=0, theta=0, psi=0, u=0, v=0, w=0, p=0, q=0, r=0)
    ph.initial(x_n=0, y_n=0, z_n=1.0, **rest)
    if name == "dive":
        ph.final(x_n=0, y_n=0, z_n=2.0, **rest)
    else:
        ph.final(x_n=1.0, y_n=0, z_n=1.0, **rest)
    ocp.minimize_time()
    x, u = ca.SX.sym("x", m.nx), ca.SX.sym("u", m.nu)
    ph.add_lagrange("tilt_rate_effort", ca.Function("L", [x, u], [1e-2 * ca.sumsqr(u[4:])]))
    return ocp


@dataclass
class Case:
    """One benchmark problem: the parsed problem, the Radau method, the guess and IPOPT options."""

    name: str
    problem: OcpProblem
    method: Radau
    source: str
    #: "interpolate" / "simulate" (the problem's own guess) or node values (T, X, U) per phase
    guess: Any = "interpolate"
    #: how the start was made (for the report)
    start: str = "the problem's own guess"
    ipopt: dict[str, Any] = field(default_factory=dict)
    #: the problem file's coarse pre-solve (``transcription.presolve_intervals``), for the shipped row
    presolve: int | None = None


def load_problems(names: list[str], N: int | None, degree: int | None) -> dict[str, Case]:
    """``name -> Case``: the shipped ``problems/<name>.yaml`` parsed by the engine, else a stand-in."""
    out = {}
    for name in names:
        path = REPO / "problems" / f"{name}.yaml"
        if path.exists():
            from tjff_ocp.model import build_model
            from tjff_ocp.ocp.maneuver import build_problem
            from tjff_ocp.ocp.spec import load_maneuver
            from tjff_ocp.params import load_vehicle

            spec, vehicle = load_maneuver(path)
            params = load_vehicle(vehicle)
            built = build_problem(spec, build_model(params), params)
            case = Case(name, built.problem, built.method, f"problems/{name}.yaml", spec.solver.guess,
                        ipopt=dict(spec.solver.ipopt), presolve=spec.transcription.presolve_intervals)
        else:
            case = Case(name, _builtin_problem(name), Radau(N=20, degree=3),
                        f"built-in stand-in (problems/{name}.yaml missing)")
        m = case.method
        case.method = Radau(N=N or m.N, degree=degree or (m.degree if isinstance(m, Radau) else 3))
        if N is not None:
            for ph in case.problem.phases:
                ph.N = None  # one uniform N per phase for all tools
        out[name] = case
    return out


# ----------------------------------------------------------------------------------------------
# one run of each tool
# ----------------------------------------------------------------------------------------------
def _ipopt_opts(case: Case) -> dict[str, Any]:
    """Our IPOPT defaults plus the problem's own options, silent: what every tool is given."""
    opts = dict(DEFAULT_IPOPT)
    opts.update(case.ipopt)
    opts["print_level"] = 0
    return opts


def _setup(case: Case, problem: OcpProblem):
    """Guess, scales and layout read from our transcription (shared by every tool)."""
    tr = transcribe(problem, case.method, cache=False)
    if isinstance(case.guess, list):
        guess = [(T, X.copy(), U.copy()) for T, X, U in case.guess]
    else:
        guess = simulated_guess(tr) if case.guess == "simulate" else interpolated_guess(tr)
    xs = [lay.x_scale for lay in tr.layouts]
    us = [lay.u_scale for lay in tr.layouts]
    Ts = [lay.T_scale for lay in tr.layouts]
    return tr, guess, xs, us, Ts


@contextlib.contextmanager
def _cpu_outside_ipopt():
    """CPU seconds our ``solve`` spends on the initial guess and on the re-simulation check (the
    peers get the guess computed outside their timing and do no check): the engine's
    ``_start_point`` and ``resimulate_phases`` timed in place for the duration of the block. The
    engine's IPOPT stats carry no ``t_proc_total`` (it does not set ``record_time``), so our solve
    CPU is the rest of ``solve`` (IPOPT plus the solution's unpacking, counted against us)."""
    import importlib

    solve_mod = importlib.import_module("tjff_ocp.ocp.solve")  # the module (the package exports the function)
    acc = {"guess": 0.0, "verification": 0.0}
    saved = {"guess": solve_mod._start_point, "verification": solve_mod.resimulate_phases}

    def timed(key: str) -> Callable[..., Any]:
        fn = saved[key]

        def wrapper(*a: Any, **k: Any) -> Any:
            c0 = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                acc[key] += time.process_time() - c0
        return wrapper

    solve_mod._start_point, solve_mod.resimulate_phases = timed("guess"), timed("verification")
    try:
        yield acc
    finally:
        solve_mod._start_point, solve_mod.resimulate_phases = saved["guess"], saved["verification"]


def run_ours(case: Case, problem: OcpProblem | None = None, method: Radau | None = None, cold: bool = True,
             **kw: Any) -> tuple[PeerResult, Any]:
    """Our engine through its public ``solve`` (no mesh refinement: the same mesh as the peers)."""
    problem = copy.deepcopy(case.problem) if problem is None else problem
    method = method or case.method
    if cold:
        clear_cache()
    opts = _ipopt_opts(case)
    opts.update(kw.pop("ipopt_options", None) or {})
    # CPU of the build: the transcription and the solver for these options, built here (what
    # ``solve`` would build first) so that ``solve`` below finds them cached
    c0, b0 = time.process_time(), time.perf_counter()
    if cold and kw.get("cache", True) and not kw.get("warm_start"):
        transcribe(problem, method).solver(opts)
    c_build, w_build = time.process_time() - c0, time.perf_counter() - b0
    t0 = time.perf_counter()
    with _cpu_outside_ipopt() as outside:
        c1 = time.process_time()
        sol = solve(problem, method, guess=case.guess, refine=False, verbose=False, ipopt_options=opts, **kw)
        c_solve = time.process_time() - c1 - outside["guess"] - outside["verification"]
    wall = time.perf_counter() - t0
    tr = transcribe(problem, method)  # cached: the transcription the solve used
    traj = [(p.duration, p.x, p.u) for p in sol.phases]
    lbx, ubx, lbg, ubg = tr.bounds()
    size = NlpSize(n_x=tr.n_w, n_g=tr.n_g, n_eq=int(np.sum(lbg == ubg)), n_fixed=int(np.sum(lbx == ubx)))
    cpu = {"build": c_build, "solve": c_solve, "guess": outside["guess"], "verification": outside["verification"]}
    res = PeerResult(tool="tjff-ocp", build_time=w_build + sol.build_time, solve_time=sol.solve_time,
                     iterations=sol.iterations, objective=sol.objective, status=sol.ipopt_status, size=size,
                     trajectory=traj, timing={"wall_with_verification": wall}, cpu=cpu)
    return res, sol


def run_peer(cls: type, case: Case) -> PeerResult:
    """Build and solve a peer formulation (guess and scales from our transcription, untimed)."""
    problem = copy.deepcopy(case.problem)
    _, guess, xs, us, Ts = _setup(case, problem)
    if cls.tool == "rockit":
        import rockit  # noqa: F401  (the module import is not part of any run's build)
    t0 = time.perf_counter()
    c0 = time.process_time()
    peer = cls(problem, case.method, guess, xs, us, Ts, ipopt_options=_ipopt_opts(case))
    build = time.perf_counter() - t0
    build_cpu = time.process_time() - c0
    res = peer.solve()
    res.build_time = res.build_time - peer.graph_time + build
    if res.cpu:  # the constructor as the harness saw it (the peer measured its graph part inside)
        res.cpu["build"] += build_cpu - res.cpu["graph"]
        res.cpu["graph"] = build_cpu
    return res


# ----------------------------------------------------------------------------------------------
# the comparison
# ----------------------------------------------------------------------------------------------
def _med(rs: list[PeerResult], attr: str) -> float:
    return float(median(getattr(r, attr) for r in rs))


def summarize(rs: list[PeerResult], problem: OcpProblem, method: Radau) -> dict[str, Any]:
    """Medians over the runs, plus the re-simulation error of the last run."""
    last = rs[-1]
    xs = [ph.x_scale() for ph in problem.phases]
    us = [ph.u_scale() for ph in problem.phases]
    cpu = {k: float(median(r.cpu.get(k, np.nan) for r in rs)) for k in last.cpu}
    if last.cpu:
        cpu["total"] = float(median(r.total_cpu for r in rs))
        cpu["solve_per_iter_ms"] = float(median(1e3 * r.cpu["solve"] / max(r.iterations, 1) for r in rs))
        cpu["per_run_total"] = [r.total_cpu for r in rs]
    return {"tool": last.tool, "runs": len(rs), "build_s": _med(rs, "build_time"), "solve_s": _med(rs, "solve_time"),
            "cpu": cpu,
            "total_s": _med(rs, "total_time"), "iterations": int(median(r.iterations for r in rs)),
            "objective": last.objective, "status": last.status, "converged": all(r.converged for r in rs),
            "resim_error": resim_error(problem, method, last.trajectory, xs, us),
            "n_x": last.size.n_x, "n_g": last.size.n_g, "n_eq": last.size.n_eq, "dof": last.size.dof,
            "timing": {k: float(median(r.timing.get(k, np.nan) for r in rs)) for k in last.timing}}


SHIPPED = "tjff-ocp (shipped pre-solve)"


def compare(case: Case, runs: int, peers: list[str], log: Callable[[str], None] = print,
            shipped: bool = False) -> dict[str, Any]:
    """Run every tool ``runs`` times on one problem; the per-tool medians and the ratios.

    ``shipped``: also run ours as the problem file ships it (its coarse pre-solve warm-starting the
    same final NLP, ``transcription.presolve_intervals``), reported as a further row against each
    peer; only from the problem's own guess (a node-value start skips the pre-solve)."""
    name, problem, method = case.name, case.problem, case.method
    tools: dict[str, list[PeerResult]] = {"tjff-ocp": []}
    shipped = bool(shipped and case.presolve and isinstance(case.guess, str))
    classes: dict[str, type] = {}
    if "opti" in peers:
        classes["casadi.Opti"] = OptiRadau
    if "rockit" in peers:
        from benchmarks.peers.rockit_radau import RockitRadau
        classes["rockit"] = RockitRadau
    for c in classes:
        tools[c] = []
    for r in range(runs):
        res, _ = run_ours(case)
        tools["tjff-ocp"].append(res)
        log(f"  [{name}] run {r + 1}/{runs} tjff-ocp: build {res.build_time:.3f} s, solve {res.solve_time:.3f} s, "
            f"{res.iterations} it, J = {res.objective:.10g} ({res.status}); CPU {res.total_cpu:.2f} s")
        if shipped:
            rs, _ = run_ours(case, presolve=case.presolve)
            rs.tool = SHIPPED
            tools.setdefault(SHIPPED, []).append(rs)
            log(f"  [{name}] run {r + 1}/{runs} {SHIPPED} ({case.presolve}): {rs.iterations} it, "
                f"J = {rs.objective:.10g} ({rs.status}); CPU {rs.total_cpu:.2f} s")
        for cname, cls in classes.items():
            pr = run_peer(cls, case)
            tools[cname].append(pr)
            log(f"  [{name}] run {r + 1}/{runs} {cname}: build {pr.build_time:.3f} s, solve {pr.solve_time:.3f} s, "
                f"{pr.iterations} it, J = {pr.objective:.10g} ({pr.status}); CPU {pr.total_cpu:.2f} s")
    out: dict[str, Any] = {"problem": name, "N": method.N, "degree": method.degree,
                           "tools": {k: summarize(v, problem, method) for k, v in tools.items()}}
    ours = out["tools"]["tjff-ocp"]
    ratios, agree = {}, {}
    for k, s in out["tools"].items():
        if k in ("tjff-ocp", SHIPPED):
            continue
        rel = abs(s["objective"] - ours["objective"]) / max(abs(ours["objective"]), 1e-12)
        agree[k] = {"rel_diff": rel, "agree": bool(rel <= REL_TOL and s["converged"] and ours["converged"])}
        ratios[k] = {f: ours[f] / s[f] if s[f] > 0 else float("nan") for f in ("build_s", "solve_s", "total_s")}
        ratios[k]["iterations"] = ours["iterations"] / s["iterations"] if s["iterations"] > 0 else float("nan")
        for f in ("build", "solve", "total", "solve_per_iter_ms"):
            if f in s["cpu"] and f in ours["cpu"]:
                ratios[k][f"cpu_{f}"] = ours["cpu"][f] / s["cpu"][f] if s["cpu"][f] > 0 else float("nan")
        if "per_run_total" in s["cpu"] and "per_run_total" in ours["cpu"]:
            ratios[k]["cpu_total_per_run"] = [a / b for a, b in zip(ours["cpu"]["per_run_total"],
                                                                    s["cpu"]["per_run_total"])]
    # the same constraints on both sides: the peer's final point, evaluated in OUR NLP (every row,
    # the phase-start path rows included, and every bound), must be feasible to IPOPT's tolerance
    # and the other way round: our final point in the peer's NLP (its own rows and objective).
    # Same NLP = each tool's solution is feasible in the other's NLP and both objectives evaluate
    # to the same value there (1e-6), whichever local minimum each tool ended in.
    for k in agree:
        peer_last, ours_last = tools[k][-1], tools["tjff-ocp"][-1]
        pv = our_violation(case, peer_last.trajectory)
        agree[k]["peer_point_violation_in_our_nlp"] = pv
        agree[k]["our_point_violation_in_our_nlp"] = our_violation(case, ours_last.trajectory)
        ev = peer_last.formulation.evaluate(ours_last.trajectory) if hasattr(peer_last.formulation, "evaluate") \
            else None
        agree[k]["our_point_in_peer_nlp"] = ev
        checks = [pv["rows"] <= SAME_NLP_TOL, pv["bounds"] <= SAME_NLP_TOL,
                  abs(pv["objective"] - peer_last.objective) <= REL_TOL * max(abs(peer_last.objective), 1e-12)]
        if ev is not None:
            checks += [ev["rows"] <= SAME_NLP_TOL,
                       abs(ev["objective"] - ours_last.objective) <= REL_TOL * max(abs(ours_last.objective), 1e-12)]
        agree[k]["same_nlp"] = bool(all(checks))
        agree[k]["same_nlp_checked_both_ways"] = ev is not None
    # a void comparison: is the peer's optimum a local optimum of our NLP (same problem, other
    # local minimum) or not (a formulation difference)? Re-solve ours from the peer's point.
    for k in agree:
        if agree[k]["agree"]:
            continue
        agree[k]["ours_from_peer_point"] = _polish(case, tools[k][-1])
        pol = agree[k]["ours_from_peer_point"]
        agree[k]["peer_point_is_our_local_optimum"] = bool(
            pol["converged"] and abs(pol["objective"] - out["tools"][k]["objective"])
            <= REL_TOL * abs(out["tools"][k]["objective"]))
    out["ratios"], out["objective_agreement"] = ratios, agree
    if shipped:  # ours as shipped against each peer (the final NLP is the one checked above)
        sh = out["tools"][SHIPPED]
        out["presolve_intervals"] = case.presolve
        out["shipped_ratios"] = {}
        for k in agree:
            s = out["tools"][k]
            rel = abs(s["objective"] - sh["objective"]) / max(abs(sh["objective"]), 1e-12)
            r = {f"cpu_{f}": sh["cpu"][f] / s["cpu"][f] for f in ("build", "solve", "total")}
            r["cpu_total_per_run"] = [a / b for a, b in zip(sh["cpu"]["per_run_total"], s["cpu"]["per_run_total"])]
            r.update({"iterations": sh["iterations"] / max(s["iterations"], 1), "rel_diff": rel,
                      "agree": bool(rel <= REL_TOL and s["converged"] and sh["converged"])})
            out["shipped_ratios"][k] = r
    out["void"] = [k for k, a in agree.items() if not a["agree"] or not a.get("same_nlp", True)]
    return out


def our_violation(case: Case, trajectory: list[tuple[float, np.ndarray, np.ndarray]]) -> dict[str, Any]:
    """Largest scaled violation of our NLP's rows and bounds at a trajectory (node values on our
    layout), with the name of the worst row: a peer that omits a constraint we impose shows here."""
    import casadi as ca

    problem = copy.deepcopy(case.problem)
    tr = transcribe(problem, case.method)
    lbx, ubx, lbg, ubg = tr.bounds()
    w = tr.pack(trajectory)
    g = np.array(ca.Function("g_eval", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["g"]])(w, tr.parameters())).ravel()
    vg = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
    vx = np.maximum(np.maximum(lbx - w, w - ubx), 0.0)
    r = int(np.argmax(vg)) if vg.size else -1
    f = float(ca.Function("f_eval", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["f"]])(w, tr.parameters()))
    return {"rows": float(np.max(vg, initial=0.0)), "bounds": float(np.max(vx, initial=0.0)), "objective": f,
            "worst_row": f"{tr.rows.name[r]}[{tr.rows.label[r]}] phase {tr.rows.phase[r]}" if r >= 0 else ""}


def _polish(case: Case, peer: PeerResult) -> dict[str, Any]:
    """Our NLP solved from a peer's solution (primal start): objective, iterations, status."""
    problem = copy.deepcopy(case.problem)
    tr = transcribe(problem, case.method)
    solver = tr.solver(_ipopt_opts(case))
    lbx, ubx, lbg, ubg = tr.bounds()
    x0 = np.clip(tr.pack(peer.trajectory), lbx, ubx)
    tr.recorder.reset(lbg, ubg, lbx, ubx)
    res = solver(x0=x0, p=tr.parameters(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    st = solver.stats()
    return {"objective": float(res["f"]), "iterations": int(st.get("iter_count", -1)),
            "status": str(st.get("return_status")),
            "converged": str(st.get("return_status")) in ("Solve_Succeeded", "Solved_To_Acceptable_Level")}


# ----------------------------------------------------------------------------------------------
# our extras
# ----------------------------------------------------------------------------------------------
def rebuild_time(case: Case, runs: int) -> dict[str, float]:
    """Build time of a problem seen before (a fresh but identical problem object; cache warm)."""
    problem, method = case.problem, case.method
    run_ours(case)  # populate the cache
    times = []
    for _ in range(runs):
        p2 = copy.deepcopy(problem)
        t0 = time.perf_counter()
        tr = transcribe(p2, method)
        tr.solver({"print_level": 0})
        times.append(time.perf_counter() - t0)
    return {"rebuild_s": float(median(times)), "runs": runs}


def _tilt_bound_change(problem: OcpProblem, sol: Any, frac: float) -> tuple[OcpProblem, str]:
    """The same problem with the first tilt angle's upper bound in the first phase moved to
    ``max - frac * range`` of its optimal trajectory (``frac < 0``: a tightening that stays
    inactive; ``frac > 0``: the bound becomes slightly active and cuts the optimum)."""
    p2 = copy.deepcopy(problem)
    ph = p2.phases[0]
    ps = sol.phases[0]
    name = next(n for n in ph.state_names if n.startswith("beta"))
    i = ph.state_index(name)
    b_max = float(np.max(ps.x[i]))
    b_min = float(np.min(ps.x[i]))
    new_ub = b_max - frac * max(b_max - b_min, 0.05)
    ph.x_ub[i] = new_ub
    kind = "inactive tightening" if frac < 0 else "slightly active"
    return p2, (f"{kind}: phase '{ph.name}': {name} <= {new_ub:.4f} rad (was {problem.phases[0].x_ub[i]:.4f}; "
                f"optimum reached {b_max:.4f})")


#: The warm-start IPOPT options of the re-solve: the engine's own (primal + dual start,
#: ``warm_start_init_point yes``, all pushes and fractions 1e-9, ``mu_init`` 1e-6, adaptive mu).
WARM_IPOPT: dict[str, Any] = dict(WARM_START_OPTIONS)


def warm_resolve(case: Case, runs: int, fracs: tuple[float, ...] = (-0.05, 0.001)) -> list[dict[str, Any]]:
    """Cold solve, then change one tilt bound and re-solve warm (cached solver, primal + dual start
    ``x0, lam_x0, lam_g0`` through the engine's ``warm_start``, :data:`WARM_IPOPT`)."""
    out = []
    problem, method = case.problem, case.method
    base, sol = run_ours(case)
    for frac in fracs:
        its, times, objs, cold_its, cold_objs = [], [], [], [], []
        desc, status = "", ""
        for _ in range(runs):
            p2, desc = _tilt_bound_change(problem, sol, frac)
            opts = _ipopt_opts(case)
            opts.update(WARM_IPOPT)
            t0 = time.perf_counter()
            s2 = solve(p2, method, refine=False, verbose=False, warm_start=sol, ipopt_options=opts)
            times.append(time.perf_counter() - t0)
            its.append(s2.iterations)
            objs.append(s2.objective)
            status = s2.ipopt_status
        cold2, _ = run_ours(case, problem=p2)
        cold_its.append(cold2.iterations)
        cold_objs.append(cold2.objective)
        ok = abs(objs[-1] - cold_objs[-1]) <= 1e-6 * max(abs(cold_objs[-1]), 1e-12)
        out.append({"change": desc, "frac": frac, "base_objective": base.objective,
                    "warm_iterations": int(median(its)), "warm_wall_s": float(median(times)),
                    "cold_iterations_changed_problem": int(median(cold_its)), "warm_status": status,
                    "warm_objective": float(objs[-1]), "cold_objective_changed_problem": float(cold_objs[-1]),
                    "matches_cold_objective": bool(ok)})
    return out


def saddle_check(name: str, N: int, amps: tuple[float, ...] = (1e-6, 1e-4, 1e-2), seed: int = 0,
                 pretilts: tuple[float, ...] = (0.0, 0.3, 0.4, 0.5, 0.6)) -> dict[str, Any]:
    """Is our converged point a minimum? Solve from the mirror-symmetric guess (pre-tilt 0), then
    re-solve our NLP from that point plus Gaussian noise of relative size ``amp`` (scaled variables,
    fixed seed): a lower objective from an arbitrarily small perturbation means a saddle. Also the
    objectives ours and Opti reach (same NLP, same guess) for several water-exit pre-tilts."""
    import tjff_ocp.ocp.maneuver as mv

    saved = mv.EXIT_PRETILT
    out: dict[str, Any] = {"problem": name, "N": N, "seed": seed, "perturbed": [], "pretilts": []}
    try:
        mv.EXIT_PRETILT = 0.0
        case = load_problems([name], N, None)[name]
        base, sol = run_ours(case)
        out["symmetric_guess"] = {"objective": base.objective, "iterations": base.iterations, "status": base.status}
        tr = transcribe(case.problem, case.method)
        solver = tr.solver(_ipopt_opts(case))
        lbx, ubx, lbg, ubg = tr.bounds()
        w = np.asarray(sol.nlp["w"], float)
        rng = np.random.default_rng(seed)
        noise = rng.standard_normal(w.size)
        for amp in amps:
            tr.recorder.reset(lbg, ubg, lbx, ubx)
            res = solver(x0=np.clip(w + amp * noise, lbx, ubx), p=tr.parameters(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            st = solver.stats()
            out["perturbed"].append({"amp": amp, "objective": float(res["f"]), "iterations": int(st["iter_count"]),
                                     "status": str(st["return_status"])})
        for e in pretilts:
            mv.EXIT_PRETILT = e
            case = load_problems([name], N, None)[name]
            r, _ = run_ours(case)
            o = run_peer(OptiRadau, case)
            out["pretilts"].append({"pretilt": e, "ours": r.objective, "ours_it": r.iterations,
                                    "opti": o.objective, "opti_it": o.iterations})
    finally:
        mv.EXIT_PRETILT = saved
    return out


def basin_start(case: Case, noise: float, seed: int = 0, base_from: str = "own") -> dict[str, Any]:
    """Replace the case's guess by a start inside one basin: our converged solution on this mesh
    (untimed) plus Gaussian noise of relative size ``noise`` on the scaled variables (fixed seed),
    clipped into the bounds. Every tool then starts from these node values. For a problem with
    several local minima within a few percent (the water exit) this is the start that makes "same
    problem, same optimum" checkable; it is not a cold solve from the problem's guess, and the table
    says so. ``base_from``: ``"own"``, our solve from the problem's own guess; ``"shipped"``, ours as
    the problem file ships it (its pre-solve; the same final NLP), which on the water exit is the
    minimum (J = 1.99084) and not the saddle the plain solve stops at (J = 2.0612), so that both tools
    start next to a minimum, not beside a saddle they may leave in different directions."""
    if base_from == "shipped" and case.presolve and isinstance(case.guess, str):
        base, sol = run_ours(case, presolve=case.presolve)
        what = f"ours as shipped (pre-solve on {case.presolve} intervals)"
    else:
        base, sol = run_ours(case)
        what, base_from = "our solution from the problem's guess", "own"
    tr = transcribe(case.problem, case.method)
    lbx, ubx, _, _ = tr.bounds()
    w = np.asarray(sol.nlp["w"], float)
    w0 = np.clip(w + noise * np.random.default_rng(seed).standard_normal(w.size), lbx, ubx)
    case.guess = tr.unpack(w0)
    case.start = (f"basin start: {what} (J = {base.objective:.10g}) plus "
                  f"Gaussian noise {noise:g} on the scaled variables (seed {seed})")
    return {"base_objective": base.objective, "base_iterations": base.iterations, "base_status": base.status,
            "noise": noise, "seed": seed, "base_from": base_from}


def mesh_scaling(case: Case, Ns: list[int], runs: int,
                 log: Callable[[str], None] = print) -> dict[str, Any]:
    """Build and solve time of ours over N; log-log slopes of total time and of time per iteration."""
    rows = []
    for N in Ns:
        rs = []
        for _ in range(runs):
            res, _ = run_ours(case, method=Radau(N=N, degree=case.method.degree))
            rs.append(res)
        row = {"N": N, "build_s": _med(rs, "build_time"), "solve_s": _med(rs, "solve_time"),
               "iterations": int(median(r.iterations for r in rs)), "converged": all(r.converged for r in rs)}
        row["total_s"] = row["build_s"] + row["solve_s"]
        row["solve_per_iter_ms"] = 1e3 * row["solve_s"] / max(row["iterations"], 1)
        rows.append(row)
        log(f"  [scaling] N = {N}: build {row['build_s']:.3f} s, solve {row['solve_s']:.3f} s, "
            f"{row['iterations']} it, {row['solve_per_iter_ms']:.2f} ms/it")
    lN = np.log([r["N"] for r in rows])
    slope = {}
    for key in ("total_s", "build_s", "solve_per_iter_ms", "solve_s"):
        slope[key] = float(np.polyfit(lN, np.log([r[key] for r in rows]), 1)[0]) if len(rows) > 1 else float("nan")
    return {"rows": rows, "loglog_slope": slope}


@contextlib.contextmanager
def _capture_fd1():
    """Capture C-level stdout (IPOPT prints there) into a string list."""
    sys.stdout.flush()
    saved = os.dup(1)
    buf: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 1)
        try:
            yield buf
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            buf.append(tmp.read().decode(errors="replace"))


def parse_ipopt_timing(text: str, label: str) -> float:
    """Wall seconds of one line of IPOPT's ``print_timing_statistics`` table (NaN if absent)."""
    m = re.search(rf"{label}\.*:\s*[0-9.]+\s*\(sys:\s*[0-9.]+\s*wall:\s*([0-9.]+)\)", text)
    return float(m.group(1)) if m else float("nan")


def time_shares(case: Case) -> dict[str, Any]:
    """Where the wall time of one cold build + solve goes (IPOPT's ``print_timing_statistics``)."""
    clear_cache()
    t0 = time.perf_counter()
    with _capture_fd1() as buf:
        opts = _ipopt_opts(case)
        opts.update({"print_timing_statistics": "yes", "print_level": 3})
        sol = solve(copy.deepcopy(case.problem), case.method, guess=case.guess, refine=False, verbose=True,
                    ipopt_options=opts)
    wall = time.perf_counter() - t0
    text = buf[0] if buf else ""

    def grab_any(label: str) -> float:
        return parse_ipopt_timing(text, label)

    lin_fact = grab_any("LinearSystemFactorization")
    lin_back = grab_any("LinearSystemBackSolve")
    lin_struct = grab_any("LinearSystemStructureConverter")
    lin_total = grab_any("PDSystemSolverTotal")
    f_eval = grab_any("Function Evaluations")
    ipopt_total = grab_any("OverallAlgorithm")
    build, solve_t = sol.build_time, sol.solve_time
    verify = wall - build - solve_t
    shares = {"wall_s": wall, "build_s": build, "ipopt_total_s": ipopt_total, "linear_solver_s": lin_total,
              "factorization_s": lin_fact, "backsolve_s": lin_back, "structure_convert_s": lin_struct,
              "function_evals_s": f_eval, "verification_s": verify, "iterations": sol.iterations}
    rest = solve_t - (lin_total if np.isfinite(lin_total) else 0) - (f_eval if np.isfinite(f_eval) else 0)
    shares["ipopt_other_and_python_s"] = rest
    for k in ("build_s", "linear_solver_s", "function_evals_s", "ipopt_other_and_python_s", "verification_s"):
        shares[k[:-2] + "_share"] = shares[k] / wall
    shares["raw_timing"] = text[text.find("Timing Statistics"):][:3000] if "Timing Statistics" in text else text[-3000:]
    return shares


def fatrop_vs_ipopt(case: Case, runs: int = 3, max_iter: int = 300) -> dict[str, Any]:
    """FATROP against IPOPT on the same stage-wise NLP of a single-phase problem
    (:class:`benchmarks.peers.stagewise_radau.StagewiseRadau`), plus our engine's IPOPT solve of the
    same problem, ``runs`` interleaved runs each: iterations, median wall time per iteration (with
    and without the function evaluations, CasADi's ``t_wall_nlp_*``), status, objective."""
    from benchmarks.peers.stagewise_radau import StagewiseRadau

    if len(case.problem.phases) != 1:
        return {"available": False, "reason": "the stage-wise layout is implemented for single-phase problems"}
    _, guess, xs, us, Ts = _setup(case, copy.deepcopy(case.problem))
    sw = StagewiseRadau(copy.deepcopy(case.problem), case.method, guess[0], xs[0], us[0], Ts[0])
    out: dict[str, Any] = {"available": True, "problem": case.name, "N": case.method.N, "runs": runs,
                           "n_w": sw.n_w, "n_g": sw.n_g, "stagewise_build_s": sw.graph_time}
    per: dict[str, list[dict[str, Any]]] = {"ipopt": [], "fatrop": [], "ours": []}
    for _ in range(runs):
        for name in ("ipopt", "fatrop"):
            try:
                r = sw.solve(name, {"max_iter": max_iter})
            except RuntimeError as exc:  # structure detection refused the layout
                out[name] = {"error": str(exc)[-400:]}
                continue
            r.pop("w")
            ev = sum(v for k, v in r["t_wall"].items() if k.startswith("t_wall_nlp_"))
            r["function_evals_s"] = ev
            r["per_iter_ms_without_evals"] = 1e3 * (r["wall_s"] - ev) / max(r["iterations"], 1)
            per[name].append(r)
        res, _ = run_ours(case)
        per["ours"].append({"iterations": res.iterations, "solve_s": res.solve_time, "objective": res.objective,
                            "per_iter_ms": 1e3 * res.solve_time / max(res.iterations, 1), "status": res.status})
    for name in ("ipopt", "fatrop"):
        if per[name]:
            r = dict(per[name][-1])
            for k in ("per_iter_ms", "per_iter_ms_without_evals", "wall_s"):
                r[k] = float(median(x[k] for x in per[name]))
            out[name] = r
    o = dict(per["ours"][-1])
    o["per_iter_ms"] = float(median(x["per_iter_ms"] for x in per["ours"]))
    out["ours_ipopt"] = o
    return out


# ----------------------------------------------------------------------------------------------
# report
# ----------------------------------------------------------------------------------------------
#: the rockit formulation choices of :func:`rockit_build_study`: (label, merged rows, guess handover, expand)
ROCKIT_VARIANTS = [
    ("previous peer: rows per bound set, guess by stage.set_initial, expand", False, "public", True),
    ("expert peer: rows merged per grid, guess on the transcribed variables, expand", True, "opti", True),
    ("expert peer without expand (MX graph)", True, "opti", False),
]


def rockit_build_study(case: Case, runs: int, iterations: int = 20) -> dict[str, Any]:
    """Where rockit's build goes for each formulation choice an expert could make, and what it does to
    the cost of an IPOPT iteration: per variant (``ROCKIT_VARIANTS``, interleaved run by run) the
    build CPU split (graph / transcription / guess handover / nlpsol) and IPOPT's CPU per iteration
    over the first ``iterations`` iterations from the problem's guess (``max_iter``; the same start
    for every variant)."""
    from benchmarks.peers.rockit_radau import RockitRadau

    out: dict[str, list[dict[str, Any]]] = {v[0]: [] for v in ROCKIT_VARIANTS}
    for r in range(runs):
        for label, merge, handover, expand in ROCKIT_VARIANTS:
            problem = copy.deepcopy(case.problem)
            _, guess, xs, us, Ts = _setup(case, problem)
            opts = _ipopt_opts(case)
            opts["max_iter"] = iterations
            c0 = time.process_time()
            peer = RockitRadau(problem, case.method, guess, xs, us, Ts, ipopt_options=opts, expand=expand,
                               merge_rows=merge, guess_handover=handover)
            graph = time.process_time() - c0
            res = peer.solve()
            cpu = dict(res.cpu)
            cpu["build"] += graph - cpu["graph"]
            cpu["graph"] = graph
            cpu["per_iter_ms"] = 1e3 * cpu["solve"] / max(res.iterations, 1)
            out[label].append({"cpu": cpu, "iterations": res.iterations, "n_g": res.size.n_g})
            print(f"  [{case.name}] run {r + 1}/{runs} rockit ({label}): build {cpu['build']:.2f} s CPU "
                  f"(transcription {cpu['transcription']:.2f}, guess {cpu['guess']:.2f}, nlpsol {cpu['nlpsol']:.2f}), "
                  f"{cpu['per_iter_ms']:.1f} ms per iteration", flush=True)
    med = {}
    for label, rs in out.items():
        med[label] = {k: float(median(x["cpu"][k] for x in rs))
                      for k in ("graph", "transcription", "guess", "nlpsol", "build", "per_iter_ms")}
        med[label]["per_run_build"] = [x["cpu"]["build"] for x in rs]
    return {"problem": case.name, "N": case.method.N, "degree": case.method.degree, "runs": runs,
            "iterations": iterations, "median": med, "runs_raw": out}


def rockit_build_markdown(res: dict[str, Any]) -> str:
    """The build study as a markdown table."""
    L = ["| problem | rockit formulation | build CPU [s]: graph / transcription / guess / nlpsol = total "
         "(per run) | IPOPT CPU per iteration [ms] |", "|---|---|---|---|"]
    for st in res["studies"]:
        for label, m in st["median"].items():
            per = ", ".join(f"{x:.2f}" for x in m["per_run_build"])
            L.append(f"| {st['problem']} | {label} | {m['graph']:.2f} / {m['transcription']:.2f} / {m['guess']:.2f} / "
                     f"{m['nlpsol']:.2f} = **{m['build']:.2f}** ({per}) | {m['per_iter_ms']:.1f} |")
    return "\n".join(L) + "\n"


def machine() -> dict[str, str]:
    """``nproc`` and ``lscpu | head`` of this machine, plus versions."""
    import casadi

    def sh(cmd: str) -> str:
        try:
            return subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    info = {"nproc": sh("nproc"), "lscpu": sh("lscpu | head"), "python": platform.python_version(),
            "casadi": casadi.__version__}
    try:
        import importlib.metadata as md
        info["rockit-meco"] = md.version("rockit-meco")
    except Exception:  # noqa: BLE001 (optional dependency)
        info["rockit-meco"] = "not installed"
    return info


def _verdict(a: dict[str, Any]) -> str:
    if a.get("same_nlp") is False:
        return "VOID: not the same NLP (a tool's point violates the other's rows or evaluates to another objective)"
    if a["agree"]:
        return "valid"
    if a.get("peer_point_is_our_local_optimum"):
        return ("VOID: objectives differ; the peer's point is also a local optimum of our NLP "
                f"(ours re-solved from it: J = {a['ours_from_peer_point']['objective']:.10g}, "
                f"{a['ours_from_peer_point']['iterations']} it): same NLP, another local minimum")
    return "VOID: objectives differ"


def markdown(results: dict[str, Any]) -> str:
    """The tables of BENCHMARKS.md from a results dict."""
    L = []
    for c in results["comparisons"]:
        start = c.get("start", Case.start)
        L.append(f"### {c['problem']} (Radau degree {c['degree']}, N = {c['N']} per phase; source: {c['source']}; "
                 f"start: {start})\n")
        L.append("| tool | build [s] | solve [s] | total [s] | IPOPT it | objective | max resim err | n_x | n_g | dof |")
        L.append("|---|---|---|---|---|---|---|---|---|---|")
        for k, s in c["tools"].items():
            L.append(f"| {k} | {s['build_s']:.3f} | {s['solve_s']:.3f} | {s['total_s']:.3f} | {s['iterations']} | "
                     f"{s['objective']:.10g} | {s['resim_error']:.2e} | {s['n_x']} | {s['n_g']} | {s['dof']} |")
        L.append("")
        L.append("| ours / peer | build | solve | total | iterations | objective rel. diff | peer's point in our NLP: "
                 "max row / bound violation | comparison |")
        L.append("|---|---|---|---|---|---|---|---|")
        for k, r in c["ratios"].items():
            a = c["objective_agreement"][k]
            v = a.get("peer_point_violation_in_our_nlp", {})
            vtxt = f"{v['rows']:.1e} / {v['bounds']:.1e}" if v else "n/a"
            L.append(f"| ours / {k} | {r['build_s']:.3f} | {r['solve_s']:.3f} | {r['total_s']:.3f} | "
                     f"{r['iterations']:.2f} | {a['rel_diff']:.1e} | {vtxt} | {_verdict(a)} |")
        L.append("")
        if any(s.get("cpu") for s in c["tools"].values()):
            L.append("CPU seconds (`time.process_time`; build = everything before IPOPT's first iteration "
                     "(for rockit: graph, transcription, handing over the guess, nlpsol "
                     "construction); solve = IPOPT's `t_proc_total` for the peers, the rest of `solve()` for "
                     "ours (IPOPT, its iteration callback and the unpacking; our guess and re-simulation check "
                     "excluded)):\n")
            L.append("| tool | build CPU [s] | of which: graph / transcription / guess / nlpsol | solve CPU [s] | "
                     "total CPU [s] | IPOPT it | CPU per iteration [ms] |")
            L.append("|---|---|---|---|---|---|---|")
            for k, s in c["tools"].items():
                cp = s.get("cpu", {})
                if not cp:
                    continue
                parts = " / ".join(f"{cp[p]:.2f}" if p in cp else "-" for p in ("graph", "transcription", "guess",
                                                                                  "nlpsol"))
                L.append(f"| {k} | {cp['build']:.2f} | {parts} | {cp['solve']:.2f} | {cp['total']:.2f} | "
                         f"{s['iterations']} | {cp['solve_per_iter_ms']:.1f} |")
            L.append("")
            L.append("| ours / peer (CPU) | build | solve | total | total per run | per iteration | "
                     "same NLP: peer's point in ours (rows / bounds, J there) ; ours in the peer's (rows, J there) |")
            L.append("|---|---|---|---|---|---|---|")
            for k, r in c["ratios"].items():
                if "cpu_total" not in r:
                    continue
                a = c["objective_agreement"][k]
                v, e = a.get("peer_point_violation_in_our_nlp", {}), a.get("our_point_in_peer_nlp")
                same = (f"{v['rows']:.1e} / {v['bounds']:.1e}, {v['objective']:.10g} ; " if v else "") + \
                    (f"{e['rows']:.1e}, {e['objective']:.10g}" if e else "n/a") + \
                    (" (same NLP)" if a.get("same_nlp") else " (NOT the same NLP)")
                per_run = ", ".join(f"{x:.2f}" for x in r.get("cpu_total_per_run", []))
                L.append(f"| ours / {k} | {r['cpu_build']:.3f} | {r['cpu_solve']:.3f} | **{r['cpu_total']:.3f}** | "
                         f"{per_run} | {r['cpu_solve_per_iter_ms']:.2f} | {same} |")
            for k, r in c.get("shipped_ratios", {}).items():
                per_run = ", ".join(f"{x:.2f}" for x in r["cpu_total_per_run"])
                L.append(f"| ours as shipped (pre-solve on {c['presolve_intervals']} intervals) / {k} | "
                         f"{r['cpu_build']:.3f} | {r['cpu_solve']:.3f} | **{r['cpu_total']:.3f}** | {per_run} | - | "
                         f"J rel. diff {r['rel_diff']:.1e} ({'same optimum' if r['agree'] else 'another optimum: VOID'}) |")
            L.append("")
    return "\n".join(L)


def extras_markdown(results: dict[str, Any]) -> str:
    """Rebuild, warm re-solve, time shares, FATROP and mesh scaling, as markdown."""
    L = []
    for name, ex in results.get("extras", {}).items():
        L.append(f"### {name}: our extras\n")
        if "rebuild" in ex:
            L.append(f"- rebuild of a problem seen before (fresh identical problem object, cache warm): "
                     f"**{ex['rebuild']['rebuild_s']:.3f} s** (median of {ex['rebuild']['runs']})")
        for w in ex.get("warm_resolve", []):
            L.append(f"- warm re-solve after one tilt bound change ({w['change']}): **{w['warm_iterations']} IPOPT "
                     f"iterations** ({w['warm_wall_s']:.2f} s incl. verification; {w['warm_status']}; "
                     f"J {w['base_objective']:.8g} -> {w['warm_objective']:.8g}; cold solve of the changed problem: "
                     f"{w['cold_iterations_changed_problem']} iterations, J = {w['cold_objective_changed_problem']:.8g})")
        if "time_shares" in ex:
            t = ex["time_shares"]
            L.append(f"- where the wall time of one cold build + solve + verification goes ({t['wall_s']:.2f} s, "
                     f"{t['iterations']} iterations): build {100 * t['build_share']:.0f} %, IPOPT linear solver "
                     f"(PDSystemSolverTotal) {100 * t['linear_solver_share']:.0f} % (factorization "
                     f"{t['factorization_s']:.2f} s, back-solves {t['backsolve_s']:.2f} s), function evaluations "
                     f"{100 * t['function_evals_share']:.0f} %, rest of IPOPT + Python "
                     f"{100 * t['ipopt_other_and_python_share']:.0f} %, re-simulation check "
                     f"{100 * t['verification_share']:.0f} %")
        if "fatrop" in ex:
            f = ex["fatrop"]
            if f.get("available"):
                L.append(f"- FATROP vs IPOPT on the same stage-wise NLP ({f['problem']}, N = {f['N']}, "
                         f"{f['n_w']} variables, {f['n_g']} rows; medians of {f['runs']} interleaved runs):")
                for k in ("ipopt", "fatrop"):
                    r = f.get(k, {})
                    if "error" in r:
                        L.append(f"  - {k}: {r['error']}")
                        continue
                    L.append(f"  - {k}: {r['iterations']} iterations, {r['per_iter_ms']:.2f} ms/iteration "
                             f"({r['per_iter_ms_without_evals']:.2f} ms/iteration without function evaluations), "
                             f"J = {r['objective']:.10g}, success {r['success']} ({r['status']})")
                o = f["ours_ipopt"]
                L.append(f"  - our engine (IPOPT, block-assembled derivatives): {o['iterations']} iterations, "
                         f"{o['per_iter_ms']:.2f} ms/iteration, J = {o['objective']:.10g}")
            else:
                L.append(f"- FATROP: {f.get('reason', '')}")
        if "mesh_scaling" in ex:
            ms = ex["mesh_scaling"]
            L.append("\n| N | build [s] | solve [s] | total [s] | iterations | solve per iteration [ms] |")
            L.append("|---|---|---|---|---|---|")
            for r in ms["rows"]:
                L.append(f"| {r['N']} | {r['build_s']:.2f} | {r['solve_s']:.2f} | {r['total_s']:.2f} | "
                         f"{r['iterations']} | {r['solve_per_iter_ms']:.1f} |")
            sl = ms["loglog_slope"]
            L.append(f"\nlog-log slopes over N: total {sl['total_s']:.2f}, build {sl['build_s']:.2f}, "
                     f"solve per iteration {sl['solve_per_iter_ms']:.2f}, solve {sl['solve_s']:.2f}")
        L.append("")
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", nargs="+", default=["water_exit", "dive"])
    ap.add_argument("--runs", type=int, default=5, help="repetitions per tool (medians are reported)")
    ap.add_argument("--N", type=int, default=None, help="intervals per phase (default: the problem's)")
    ap.add_argument("--degree", type=int, default=None, help="Radau degree (default: the problem's)")
    ap.add_argument("--peers", nargs="+", default=["rockit", "opti"], choices=["rockit", "opti"])
    ap.add_argument("--scaling", nargs="*", type=int, default=[25, 50, 100, 200, 400],
                    help="mesh sizes N for the log-log slope (empty: skip)")
    ap.add_argument("--scaling-runs", type=int, default=1)
    ap.add_argument("--no-extras", action="store_true", help="only the side-by-side table")
    ap.add_argument("--only-scaling", action="store_true", help="only the mesh-size scaling of ours")
    ap.add_argument("--rockit-bounds", choices=["variables", "rows"], default="variables",
                    help="rockit's bound rows handed to IPOPT as variable bounds (detect_simple_bounds, "
                         "as Opti and ours) or kept as constraint rows (rockit's default)")
    ap.add_argument("--only-extras", action="store_true",
                    help="only our extras (rebuild, warm re-solve, time shares, FATROP probe; no peers)")
    ap.add_argument("--extra-runs", type=int, default=3, help="repetitions for the rebuild and warm re-solve")
    ap.add_argument("--tiny", action="store_true", help="CI size: N = 4, 1 run, no extras, Opti only")
    ap.add_argument("--saddle-check", action="store_true",
                    help="only the saddle check of the water exit (compare_peers_saddle.json)")
    ap.add_argument("--basin", type=float, default=None, metavar="NOISE",
                    help="start every tool from our converged solution plus this relative noise (scaled "
                         "variables) instead of the problem's guess; results go to compare_peers_basin.json/.md")
    ap.add_argument("--basin-seed", type=int, default=0)
    ap.add_argument("--basin-from", choices=["own", "shipped"], default=None,
                    help="the common start's base point: our solve from the problem's guess (own; default "
                         "with --basin) or ours as the problem ships it, with its pre-solve (shipped; default "
                         "with --side-by-side: on the water exit the minimum, not the saddle)")
    ap.add_argument("--rockit-rows", choices=["merged", "per-set"], default="merged",
                    help="the rockit peer's rows: one subject_to per grid and stage (merged) or at most four "
                         "per bound set (per-set, the peer before 18 Dec)")
    ap.add_argument("--rockit-guess", choices=["opti", "public"], default="opti",
                    help="hand the guess to rockit's transcribed variables (opti) or through rockit's "
                         "stage.set_initial with a time expression (public, the peer before 18 Dec)")
    ap.add_argument("--ours-compiled", choices=["off", "auto"], default="off",
                    help="our compiled blocks (TJFF_OCP_COMPILE): off (default: both tools evaluate on "
                         "CasADi's SX virtual machine) or auto (ours loads compiled blocks found on disk)")
    ap.add_argument("--rockit-build", action="store_true",
                    help="only the rockit build study: the peer's build CPU (graph / transcription / guess / "
                         "nlpsol) and IPOPT CPU per iteration (20 iterations) for each formulation choice, "
                         "interleaved (compare_peers_rockit_build.{json,md})")
    ap.add_argument("--side-by-side", action="store_true",
                    help="the issue-14 comparison in one command: rockit only, dive and water exit (or "
                         "--problems), N = 15, 3 interleaved runs, no extras, each problem from its own guess "
                         "and then from the common start --basin (default 1e-3: ours as shipped plus noise); "
                         "results compare_peers_side_by_side.{json,md}")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    a = ap.parse_args(argv)
    if a.side_by_side:
        given = argv if argv is not None else sys.argv[1:]
        a.peers, a.N, a.no_extras = ["rockit"], a.N or 15, True
        if "--problems" not in given:
            a.problems = ["dive", "water_exit"]
        if "--runs" not in (argv if argv is not None else sys.argv[1:]):
            a.runs = 3
    if a.tiny:
        a.N, a.runs, a.no_extras, a.scaling = a.N or 4, 1, True, []
    a.out.mkdir(parents=True, exist_ok=True)
    if "rockit" in a.peers and not a.only_extras and not a.only_scaling:
        import benchmarks.peers.rockit_radau as rr
        rr.RockitRadau_DETECT_SIMPLE_BOUNDS = a.rockit_bounds == "variables"
        rr.RockitRadau_MERGE_ROWS = a.rockit_rows == "merged"
        rr.RockitRadau_GUESS = a.rockit_guess
    # our compiled blocks (generated C, only where an earlier TJFF_OCP_COMPILE=1 run left them on disk)
    # would evaluate our NLP 3-6 x faster than rockit's SX virtual machine: off unless asked for
    os.environ["TJFF_OCP_COMPILE"] = "0" if a.ours_compiled == "off" else "auto"
    if a.rockit_build:
        probs = load_problems(a.problems, a.N or 15, a.degree)
        res = {"machine": machine(), "command": "python3 -m benchmarks.compare_peers " +
               " ".join(argv if argv is not None else sys.argv[1:]),
               "studies": [rockit_build_study(case, a.runs) for case in probs.values()]}
        (a.out / "compare_peers_rockit_build.json").write_text(json.dumps(res, indent=1, default=float))
        md = rockit_build_markdown(res)
        (a.out / "compare_peers_rockit_build.md").write_text(md)
        print(md)
        return 0
    if a.saddle_check:
        res = {"machine": machine(), "checks": [saddle_check(n, a.N or 15) for n in a.problems]}
        (a.out / "compare_peers_saddle.json").write_text(json.dumps(res, indent=1, default=float))
        print(json.dumps(res["checks"], indent=1, default=float))
        return 0
    probs = load_problems(a.problems, a.N, a.degree)
    results: dict[str, Any] = {"machine": machine(), "command": "python3 -m benchmarks.compare_peers " +
                               " ".join(argv if argv is not None else sys.argv[1:]), "comparisons": [], "extras": {},
                               "settings": {"rockit_rows": a.rockit_rows, "rockit_guess": a.rockit_guess,
                                            "rockit_bounds": a.rockit_bounds, "ours_compiled": a.ours_compiled}}
    for name, case in probs.items():
        method = case.method
        print(f"[compare_peers] {name}: {case.source}, Radau(N={method.N}, degree={method.degree}), {a.runs} runs",
              flush=True)
        if a.only_scaling:
            results["extras"][name] = {"mesh_scaling": mesh_scaling(case, a.scaling, a.scaling_runs)}
            (a.out / "compare_peers_scaling.json").write_text(json.dumps(results, indent=1, default=float))
            continue
        if not a.only_extras:
            # --side-by-side: the problem's own guess first, then the common start in the same process
            starts = [None, a.basin if a.basin is not None else 1e-3] if a.side_by_side else [a.basin]
            base_from = a.basin_from or ("shipped" if a.side_by_side else "own")
            for noise in starts:
                if noise is not None:
                    case = copy.copy(case)
                    b = basin_start(case, noise, a.basin_seed, base_from)
                    print(f"  [{name}] {case.start}", flush=True)
                c = compare(case, a.runs, a.peers, shipped=a.side_by_side)
                c["source"], c["start"] = case.source, case.start
                if noise is not None:
                    c["basin"] = b
                results["comparisons"].append(c)
        if not a.no_extras:
            ex: dict[str, Any] = {}
            ex["rebuild"] = rebuild_time(case, a.extra_runs)
            print(f"  [{name}] rebuild (cache warm): {ex['rebuild']['rebuild_s']:.3f} s", flush=True)
            ex["warm_resolve"] = warm_resolve(case, a.extra_runs)
            for w in ex["warm_resolve"]:
                print(f"  [{name}] warm re-solve: {w['warm_iterations']} it ({w['change']})", flush=True)
            ex["time_shares"] = time_shares(case)
            if len(case.problem.phases) == 1:
                ex["fatrop"] = fatrop_vs_ipopt(case)
            if a.scaling:
                ex["mesh_scaling"] = mesh_scaling(case, a.scaling, a.scaling_runs)
            results["extras"][name] = ex
        fname = "compare_peers_extras.json" if a.only_extras else \
            ("compare_peers_side_by_side.json" if a.side_by_side else
             "compare_peers_basin.json" if a.basin is not None else "compare_peers.json")
        (a.out / fname).write_text(json.dumps(results, indent=1, default=float))
    if a.only_scaling:
        return 0
    md = markdown(results) + "\n" + extras_markdown(results)
    (a.out / ("compare_peers_extras.md" if a.only_extras else
              "compare_peers_side_by_side.md" if a.side_by_side else
              "compare_peers_basin.md" if a.basin is not None else "compare_peers.md")).write_text(md)
    print(md)
    void = [(c["problem"], v) for c in results["comparisons"] for v in c["void"]]
    if void:
        print(f"[compare_peers] VOID comparisons (objectives differ by more than {REL_TOL:g} relative): {void}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
