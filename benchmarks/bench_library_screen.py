"""Which library candidate leads to the lowest pre-solve minimum, and what predicts it cheaply?

For each variant of the planner sweep (``--seed``, ``--only``) the ``--candidates`` nearest library
entries (within ``library.MAX_DISTANCE``) are each laid onto the variant's pre-solve mesh and
converged there (``library.library_presolve``, as ``tjff-ocp solve`` does for the nearest one). Per
candidate it records the distance, the objective and constraint violation of the mapped start (one
function evaluation), IPOPT's objective and primal infeasibility at every iteration, and the
converged coarse objective, iterations and CPU. The screens of :mod:`tjff_ocp.ocp.library` are then
judged offline against the lowest converged coarse objective (the pre-solve's objective ranked the
fine optima right in every case s14-sweep7 checked).

    python3 benchmarks/bench_library_screen.py --seed 16 --only 0 1 2 --json OUT.json
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("bench_planner_sweep", ROOT / "benchmarks" / "bench_planner_sweep.py")
bps = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bps)


def start_merit(tr_c, start: dict) -> dict:
    """Objective and the largest scaled bound violation of the constraint rows at a mapped start."""
    import casadi as ca

    lbx, ubx, lbg, ubg = tr_c.bounds()
    w = np.clip(start["w"], lbx, ubx)
    fg = ca.Function("fg", [tr_c.nlp["x"], tr_c.nlp["p"]], [tr_c.nlp["f"], tr_c.nlp["g"]])
    f, g = fg(w, tr_c.parameters())
    g = np.asarray(g).ravel()
    viol = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
    return {"f0": float(f), "inf0": float(viol.max() if viol.size else 0.0),
            "inf0_l1": float(viol.sum())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--only", nargs="+", type=int, default=list(range(15)))
    ap.add_argument("--families", nargs="+", default=list(bps.FAMILIES))
    ap.add_argument("--candidates", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--library", type=Path, default=None, help="a library folder (default: the shipped one)")
    ap.add_argument("--compare", type=Path, default=None,
                    help="a second library folder: its nearest entries' pre-solves too (row key compare)")
    args = ap.parse_args()
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import library as L
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.transcription import clear_cache, transcribe
    from tjff_ocp.params import load_vehicle

    lib = L.Library.load(args.library) if args.library else L.default_library()
    other = L.Library.load(args.compare) if args.compare else None
    vs = bps.variants(args.seed, max(args.only) + 1, tuple(args.families))
    jobs = sorted((v for v in vs if v["index"] in args.only), key=lambda v: (v["index"], v["family"]))
    rows = []
    for v in jobs:
        spec, veh = load_maneuver(ROOT / "problems" / f"{v['family']}.yaml", v["overrides"])
        params = load_vehicle(veh)
        built = build_problem(spec, build_model(params), params)
        n_pre = spec.transcription.presolve_intervals
        ranked, _ = lib.ranked(built.problem, built.method)
        row = {"family": v["family"], "index": v["index"], "candidates": []}
        clear_cache()
        for d, e in ranked[:args.candidates]:
            if d > L.MAX_DISTANCE:
                break
            e.load()
            tr_c = transcribe(built.problem, built.method, L._uniform(built.problem, n_pre))
            m = start_merit(tr_c, L._start_on(tr_c, e.coarse))
            c0 = time.process_time()
            tr_c2, sol_c, info = L.library_presolve(built.problem, built.method, e, n_pre, {"print_level": 0})
            cpu = time.process_time() - c0
            it = list(tr_c2._solvers.values())[-1].stats().get("iterations", {})  # the solver just run
            c = {"entry": e.name, "distance": d, "entry_objective": e.objective,
                 "entry_start": e.meta.get("start"), **m, "converged": sol_c is not None,
                 "iterations": info["iterations"], "status": info["ipopt_status"], "objective": info["objective"],
                 "cpu_s": cpu}
            c["history"] = {k: [float(x) for x in it.get(k, [])] for k in ("obj", "inf_pr", "inf_du")}
            row["candidates"].append(c)
        if args.compare is not None:  # the same variant's pre-solve from the other library's nearest entries
            row["compare"] = []
            for d, e in other.ranked(built.problem, built.method)[0][:args.candidates]:
                if d > L.MAX_DISTANCE:
                    break
                c0 = time.process_time()
                _, sol_c, info = L.library_presolve(built.problem, built.method, e.load(), n_pre, {"print_level": 0})
                row["compare"].append({"entry": e.name, "distance": d, "entry_objective": e.objective,
                                       "relaxed_from": e.meta.get("relaxed_from"), "converged": sol_c is not None,
                                       "iterations": info["iterations"], "status": info["ipopt_status"],
                                       "objective": info["objective"], "cpu_s": time.process_time() - c0})
        rows.append(row)
        print(json.dumps({k: (v if k != "candidates" else [{kk: vv for kk, vv in c.items() if kk != "history"}
                                                             for c in v]) for k, v in row.items()}), flush=True)
    if args.json:
        args.json.write_text(json.dumps({"seed": args.seed, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
