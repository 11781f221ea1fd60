"""Cold solves of the shipped maneuvers, as ``tjff-ocp solve`` runs them, timed in CPU (issue 14, item 4).

For every maneuver file and every variant (IPOPT option sets and ``--set`` overrides, e.g. another
mesh) this runs :func:`tjff_ocp.ocp.solve.solve` exactly as the CLI does (the file's mesh, guess,
re-simulation tolerance and refinement policy; no plots, no output files) and records the CPU
time (``time.process_time``: the machine is shared, wall time is not comparable) of the build plus
all solves and verifications, the IPOPT iterations per mesh (the pre-solve's first), the
iterations with an inertia correction, IPOPT's own CPU and the linear solver's and evaluations'
shares of it (from IPOPT's ``print_timing_statistics``), the objective, the status and the
re-simulation error per mesh and phase. Variants are
interleaved run by run in one process; the symbolic cache is cleared before every run (a cold
solve).

    python3 benchmarks/bench_planner_speed.py --problems water_exit dive --runs 1
    python3 benchmarks/bench_planner_speed.py --problems water_exit --variant base= \
        --variant "amd=ipopt:mumps_pivot_order=0" --variant "mesh=set:transcription.intervals=24" \
        --variant "pretol=presolve:tol=1e-5"
    python3 benchmarks/bench_planner_speed.py --variant "none=predict:q=none" --variant "pred=" \
        --variant "cold_escape=escape:cold=1,duals=0,saddle_step=0.1" --variant "wmu=warm:mu_init=1e-8"

``predict:q=Q`` sets the exponent of the first mesh's prediction (``none``: no prediction,
:data:`tjff_ocp.ocp.presolve.PREDICT_EXPONENT`); ``escape:`` takes IPOPT options and ``saddle_step``,
``duals`` (0/1) and ``cold=1`` (no warm-start options) for the solve after a saddle escape;
``start:`` the IPOPT options of the first mesh after the pre-solve
(:data:`tjff_ocp.ocp.presolve.PRESOLVE_START_OPTIONS`, ``start:off=1``: none, the warm re-solve's).
"""
from __future__ import annotations

import argparse
import importlib
import io
import json
import os
import re
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ("water_exit", "dive", "surface_dive", "underwater_transit")


def _parse_variant(text: str) -> tuple[str, dict[str, Any], list[str]]:
    """``name=ipopt:key=value,key=value;set:key.path=value;...`` -> (name, ipopt options, overrides)."""
    name, _, rest = text.partition("=")
    ipopt: dict[str, Any] = {}
    sets: list[str] = []
    for part in filter(None, rest.split(";")):
        kind, _, body = part.partition(":")
        if kind == "ipopt":
            for kv in filter(None, body.split(",")):
                k, _, v = kv.partition("=")
                ipopt[k] = _value(v)
        elif kind == "set":
            sets.append(body)
        elif kind in ("presolve", "escape", "warm", "predict", "start"):
            # IPOPT options of the pre-solve, of its solve after a saddle escape, of a warm start
            # (presolve.PRESOLVE_IPOPT, presolve.ESCAPE_IPOPT, solve.WARM_START_OPTIONS); predict:q=...;
            # start: the first mesh's options after the pre-solve (presolve.PRESOLVE_START_OPTIONS;
            # start:off=1 clears them)
            for kv in filter(None, body.split(",")):
                k, _, v = kv.partition("=")
                ipopt.setdefault(f"__{kind}__", {})[k] = _value(v)
        else:
            raise SystemExit(f"variant {text!r}: parts are ipopt:K=V,... or set:KEY.PATH=VALUE")
    return name, ipopt, sets


def _value(v: str) -> Any:
    """An option value from text: int, else float, else the string."""
    try:
        return int(v)
    except ValueError:
        try:
            return float(v)
        except ValueError:
            return v


def _timing(log: str) -> dict[str, float]:
    """CPU (user + sys) of IPOPT's parts from its ``print_timing_statistics``, summed over the solves."""
    out = {}
    for key, name in (("overall", "OverallAlgorithm"), ("linsys", "PDSystemSolverTotal"),
                      ("evals", "Function Evaluations")):
        out[key] = sum(float(m.group(1)) + float(m.group(2))
                       for m in re.finditer(name + r"[.]*:\s+([\d.]+) \(sys:\s+([\d.]+)", log))
    return out


def one_run(problem: str, ipopt: dict[str, Any], sets: list[str]) -> dict[str, Any]:
    """Solve ``problems/<problem>.yaml`` as the CLI does, with extra IPOPT options and overrides."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import clear_cache
    from tjff_ocp.ocp import presolve as presolve_mod
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.progress import Progress
    from tjff_ocp.ocp.solve import solve
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    solve_mod = importlib.import_module("tjff_ocp.ocp.solve")  # the module (the package exports the function)

    spec, vehicle_path = load_maneuver(ROOT / "problems" / f"{problem}.yaml", list(sets))
    params = load_vehicle(vehicle_path)
    model = build_model(params)
    clear_cache()
    opts = dict(spec.solver.ipopt)
    opts.update({"print_timing_statistics": "yes"})
    ipopt = dict(ipopt)
    pre_opts = ipopt.pop("__presolve__", None)
    esc_opts = dict(ipopt.pop("__escape__", {}))
    warm_opts = dict(ipopt.pop("__warm__", {}))
    start_opts = dict(ipopt.pop("__start__", {}))
    predict = ipopt.pop("__predict__", {})  # predict:q=3 (q=none: no prediction) sets presolve.PREDICT_EXPONENT
    step = esc_opts.pop("saddle_step", None)  # escape:saddle_step=0.3 sets presolve.SADDLE_STEP
    esc_duals = esc_opts.pop("duals", None)  # escape:duals=1 sets presolve.ESCAPE_DUALS
    opts.update(ipopt)
    saved = dict(presolve_mod.PRESOLVE_IPOPT), dict(presolve_mod.ESCAPE_IPOPT), presolve_mod.SADDLE_STEP
    saved_warm = dict(solve_mod.WARM_START_OPTIONS)
    saved_start = dict(presolve_mod.PRESOLVE_START_OPTIONS)
    if start_opts.pop("off", None):
        presolve_mod.PRESOLVE_START_OPTIONS.clear()
    presolve_mod.PRESOLVE_START_OPTIONS.update(start_opts)
    saved_q, saved_duals = presolve_mod.PREDICT_EXPONENT, presolve_mod.ESCAPE_DUALS
    if "q" in predict:
        presolve_mod.PREDICT_EXPONENT = None if predict["q"] == "none" else float(predict["q"])
    solve_mod.WARM_START_OPTIONS.update(warm_opts)
    if pre_opts is not None:
        presolve_mod.PRESOLVE_IPOPT.update(pre_opts)
    if esc_opts.pop("cold", None):  # escape:cold=1,duals=0,saddle_step=0.1: the cold escape of before
        presolve_mod.ESCAPE_IPOPT.clear()
    presolve_mod.ESCAPE_IPOPT.update(esc_opts)
    if step is not None:
        presolve_mod.SADDLE_STEP = float(step)
    if esc_duals is not None:
        presolve_mod.ESCAPE_DUALS = bool(esc_duals)
    t = spec.transcription
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "solver.log"
        progress = Progress(stream=io.StringIO(), log_path=log, compact=False)
        c0, t0 = time.process_time(), time.perf_counter()
        built = build_problem(spec, model, params)
        sol = solve(built.problem, built.method, guess=spec.solver.guess, ipopt_options=opts,
                    resim_tol=t.resim_tol, refine=t.refine, max_refinements=t.max_refinements, progress=progress,
                    presolve=t.presolve_intervals)
        cpu, wall = time.process_time() - c0, time.perf_counter() - t0
        progress.close()
        text = log.read_text()
    for d_mod, d_saved in zip((presolve_mod.PRESOLVE_IPOPT, presolve_mod.ESCAPE_IPOPT), saved[:2]):
        d_mod.clear()
        d_mod.update(d_saved)
    presolve_mod.SADDLE_STEP = saved[2]
    presolve_mod.ESCAPE_DUALS = saved_duals
    solve_mod.WARM_START_OPTIONS.clear()
    solve_mod.WARM_START_OPTIONS.update(saved_warm)
    presolve_mod.PRESOLVE_START_OPTIONS.clear()
    presolve_mod.PRESOLVE_START_OPTIONS.update(saved_start)
    presolve_mod.PREDICT_EXPONENT = saved_q
    regs = [int(m.group(1)) for m in re.finditer(r"inertia corrected in (\d+) of", text)]
    tim = _timing(text)
    return {"status": sol.status, "objective": float(sol.objective), "iterations": int(sol.iterations),
            "per_mesh": ([("pre", sol.history[0]["presolve"]["intervals"], sol.history[0]["presolve"]["iterations"])] if sol.history and "presolve" in sol.history[0]
                         else []) + [(h["intervals"], h["iterations"]) for h in sol.history],
            "resim_error": float(sol.resim_error),
            "resim_per_mesh": [[float(f"{e:.2e}") for e in h["resim_error_per_phase"]] for h in sol.history], "cpu_s": cpu, "wall_s": wall,
            "regularized": regs, "ipopt_cpu_s": tim["overall"], "linsys_cpu_s": tim["linsys"],
            "eval_cpu_s": tim["evals"],
            "saddle_checks": sol.history[0].get("presolve", {}).get("saddle_checks") if sol.history else None,
            "predicted_mesh": sol.history[0].get("presolve", {}).get("predicted_mesh") if sol.history else None}


def _saddles(d: dict[str, Any]) -> list[tuple[float, float, float]]:
    """(coarse objective, least curvature, CPU s) of each saddle check of the pre-solve."""
    return [(round(c["objective"], 6), round(min(c.get("eigenvalues") or [0.0]), 7), round(c["cpu_s"], 2))
            for c in (d.get("saddle_checks") or [])]


def _predicted(d: dict[str, Any]) -> list[tuple[float, float, float]] | None:
    """(coarse, predicted first-mesh, predicted after the refinement) re-simulation error per phase."""
    p = d.get("predicted_mesh") or {}
    if not p.get("exponent"):
        return None
    return [(float(f"{a:.2e}"), float(f"{b:.2e}"), float(f"{c:.2e}"))
            for a, b, c in zip(p["coarse_error"], p["predicted_error"], p["predicted_after"])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="*", default=list(PROBLEMS))
    ap.add_argument("--variant", action="append", default=None,
                    help="NAME=ipopt:K=V,K=V;set:KEY.PATH=VALUE (repeatable; default: one variant 'default')")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--json")
    a = ap.parse_args()
    variants = [_parse_variant(v) for v in (a.variant or ["default="])]
    print(f"load {os.getloadavg()}", flush=True)
    rows: dict[str, dict[str, list[dict[str, Any]]]] = {p: {v[0]: [] for v in variants} for p in a.problems}
    for r in range(a.runs):
        for p in a.problems:
            for name, ipopt, sets in variants:
                d = one_run(p, ipopt, sets)
                rows[p][name].append(d)
                print(f"run {r} {p:20s} {name:24s} {d['status']:10s} it {d['iterations']:4d} {d['per_mesh']} "
                      f"reg {d['regularized']} cpu {d['cpu_s']:6.2f} s (ipopt {d['ipopt_cpu_s']:.2f}: linsys "
                      f"{d['linsys_cpu_s']:.2f}, evals {d['eval_cpu_s']:.2f}) wall {d['wall_s']:6.2f} J {d['objective']:.9f} "
                      f"resim {d['resim_error']:.2e} {d['resim_per_mesh']} saddle {_saddles(d)} predicted {_predicted(d)}", flush=True)
    print(f"load {os.getloadavg()}")
    summary = {}
    for p, per in rows.items():
        for name, ds in per.items():
            summary[f"{p}/{name}"] = {"cpu_s_median": statistics.median(d["cpu_s"] for d in ds), "runs": ds}
    if a.json:
        Path(a.json).write_text(json.dumps(summary, indent=1, default=str) + "\n")


if __name__ == "__main__":
    main()
