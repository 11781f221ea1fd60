"""Benchmark of the collocation engine on the shipped maneuvers (not a test).

For each shipped problem and mesh size: symbolic build time (cold, cache cleared), IPOPT solve
time and iterations of a cold single solve (no mesh refinement), and the ratio build/solve;
medians of repeated runs in this process.

    python3 benchmarks/bench_ocp.py                  # all problems, N = 10, 20, 40, 3 repeats
    python3 benchmarks/bench_ocp.py --quick          # tiny: water exit, N = 8, 1 repeat (CI)
    python3 benchmarks/bench_ocp.py --problems water_exit --intervals 15 30 --repeats 5 --json out.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from tjff_ocp.model import build_model
from tjff_ocp.ocp import clear_cache, solve
from tjff_ocp.ocp.maneuver import build_problem
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.params import load_vehicle

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS = ("water_exit", "dive", "surface_dive", "underwater_transit")


def bench(name: str, intervals: int, repeats: int, method: str) -> dict:
    spec, vehicle = load_maneuver(ROOT / "problems" / f"{name}.yaml",
                                  [f"transcription.intervals={intervals}", f"transcription.method={method}"])
    params = load_vehicle(vehicle)
    model = build_model(params)
    rows = []
    for _ in range(repeats):
        clear_cache()
        built = build_problem(spec, model, params)
        t0 = time.perf_counter()
        sol = solve(built.problem, built.method, verbose=False, refine=False,
                    ipopt_options=dict(spec.solver.ipopt))
        wall = time.perf_counter() - t0
        rows.append({"build": sol.build_time, "solve": sol.solve_time, "iterations": sol.iterations,
                     "wall": wall, "status": sol.status, "resim": sol.resim_error, "objective": sol.objective})
    med = {k: statistics.median(r[k] for r in rows) for k in ("build", "solve", "iterations", "wall", "resim")}
    n_var = None
    return {"problem": name, "intervals_per_phase": intervals, "method": method, "repeats": repeats,
            "build_s": med["build"], "solve_s": med["solve"], "iterations": med["iterations"],
            "wall_s": med["wall"], "build_over_solve": med["build"] / med["solve"],
            "per_iteration_ms": 1e3 * med["solve"] / max(med["iterations"], 1),
            "resim_error": med["resim"], "statuses": sorted({r["status"] for r in rows}),
            "objective": rows[-1]["objective"], "n_var": n_var}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    ap.add_argument("--intervals", nargs="+", type=int, default=[10, 20, 40])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--method", default="radau", choices=["radau", "hermite_simpson"])
    ap.add_argument("--quick", action="store_true", help="tiny run for CI")
    ap.add_argument("--json", help="also write the table as JSON")
    args = ap.parse_args()
    if args.quick:
        args.problems, args.intervals, args.repeats = ["water_exit"], [8], 1
    out = []
    print(f"{'problem':<20} {'N':>4} {'build s':>8} {'solve s':>8} {'iter':>5} {'ms/iter':>8} {'build/solve':>11} "
          f"{'resim':>8}  status")
    for name in args.problems:
        for n in args.intervals:
            r = bench(name, n, args.repeats, args.method)
            out.append(r)
            print(f"{name:<20} {n:>4} {r['build_s']:>8.2f} {r['solve_s']:>8.2f} {r['iterations']:>5.0f} "
                  f"{r['per_iteration_ms']:>8.1f} {r['build_over_solve']:>11.2f} {r['resim_error']:>8.1e}  "
                  f"{','.join(r['statuses'])}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
