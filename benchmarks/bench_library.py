"""The library of solved neighbours (``solver.guess_library``) against the cold path.

Two parts:

* ``--part shipped``: the four shipped maneuvers through the command line, as a user runs them
  (``python3 -m tjff_ocp.cli solve problems/<name>.yaml --quiet --out DIR``, plots included), once
  with ``--set solver.guess_library=false`` (the cold path) and once with the library, interleaved;
  per run the wall time and the CPU time (user + sys of the child process), IPOPT iterations, the
  objective and the guess record of ``summary.json``.
* ``--part sweep``: the randomized variants of the planner sweep (``bench_planner_sweep.variants``,
  ``--seed``), each solved in this process cold (``solve`` as the CLI calls it) and from the library
  (``library.solve_with_library``): status, objective, iterations, CPU; per family the fraction
  solved and the distribution of ``J_library / J_cold - 1``.

    python3 benchmarks/bench_library.py --part shipped --json benchmarks/results/bench_library_shipped.json
    python3 benchmarks/bench_library.py --part sweep --seed 14 --json benchmarks/results/bench_library_sweep14.json
    python3 benchmarks/bench_library.py --part sweep --seed 15 --per-family 5 --json benchmarks/results/bench_library_sweep15.json
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ("water_exit", "dive", "surface_dive", "underwater_transit")


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_cli(name: str, library: bool, out: Path) -> dict[str, Any]:
    """One ``tjff-ocp solve`` of a shipped maneuver; wall, child CPU and the summary's numbers."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "tjff_ocp.cli", "solve", str(ROOT / "problems" / f"{name}.yaml"), "--out", str(out),
           "--quiet", "--force", "--set", f"solver.guess_library={'true' if library else 'false'}"]
    c0, t0 = _child_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    wall, cpu = time.perf_counter() - t0, _child_cpu() - c0
    s = json.loads((out / "summary.json").read_text())
    return {"problem": name, "library": library, "exit": proc.returncode, "wall_s": wall, "cpu_s": cpu,
            "status": s["status"], "iterations": s["ipopt_iterations"], "objective": s["objective"],
            "solve_time_s": s["solve_time_s"], "solve_wall_time_s": s["solve_wall_time_s"], "guess": s.get("guess"),
            "history_iterations": [h["iterations"] for h in s["history"]],
            "presolve_iterations": (s["history"][0].get("presolve") or {}).get("iterations")}


def part_shipped(problems: list[str], repeats: int) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(repeats):
            for name in problems:
                for lib in (False, True):
                    r = run_cli(name, lib, Path(tmp) / f"{name}_{int(lib)}")
                    r["repeat"] = rep
                    rows.append(r)
                    g = r["guess"] or {}
                    print(f"{name:20s} {'library' if lib else 'cold':8s} {r['status']:10s} it {r['iterations']:4d} "
                          f"{r['history_iterations']} pre {r['presolve_iterations']} J {r['objective']:.8f} "
                          f"cpu {r['cpu_s']:.2f} s wall {r['wall_s']:.2f} s guess {g.get('source')} "
                          f"{g.get('entry', '')} {g.get('distance', '')}", flush=True)
    return rows


def _solve_variant(fam: str, overrides: list[str], library: bool) -> dict[str, Any]:
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.library import solve_with_library
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.solve import solve
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    spec, vpath = load_maneuver(ROOT / "problems" / f"{fam}.yaml", overrides)
    params = load_vehicle(vpath)
    built = build_problem(spec, build_model(params), params)
    t = spec.transcription
    kw = dict(guess=spec.solver.guess, ipopt_options=dict(spec.solver.ipopt), resim_tol=t.resim_tol,
              refine=t.refine, max_refinements=t.max_refinements, presolve=t.presolve_intervals, verbose=False)
    c0 = time.process_time()
    if library:
        sol, rec = solve_with_library(built.problem, built.method, **kw)
    else:
        sol, rec = solve(built.problem, built.method, **kw), {"source": "cold"}
    return {"status": sol.status, "objective": float(sol.objective), "iterations": int(sol.iterations),
            "cpu_s": time.process_time() - c0, "refinements": sol.refinements, "guess": rec}


def part_sweep(seed: int, per_family: int, families: list[str]) -> list[dict[str, Any]]:
    from benchmarks.bench_planner_sweep import variants
    from tjff_ocp.ocp.transcription import clear_cache

    rows = []
    for v in variants(seed, per_family, tuple(families)):
        row: dict[str, Any] = {"family": v["family"], "index": v["index"], "overrides": v["overrides"]}
        for lib in (False, True):
            clear_cache()  # each solve builds its own NLPs, as a fresh command would
            row["library" if lib else "cold"] = _solve_variant(v["family"], v["overrides"], lib)
        c, lb = row["cold"], row["library"]
        row["rel_J"] = lb["objective"] / c["objective"] - 1.0 if c["status"] == lb["status"] == "solved" else None
        rows.append(row)
        g = lb["guess"]
        print(f"{v['family']}[{v['index']}]: cold {c['status']} {c['iterations']} it J {c['objective']:.6f} "
              f"{c['cpu_s']:.1f} s | library {lb['status']} {lb['iterations']} it J {lb['objective']:.6f} "
              f"{lb['cpu_s']:.1f} s ({g['source']}{', ' + g['entry'] if 'entry' in g else ''}"
              f"{', d %.2f' % g['distance'] if 'distance' in g else ''}"
              f"{', fallback: ' + g['library']['fallback'] if g.get('library', {}).get('fallback') else ''})",
              flush=True)
    return rows


def summarize_sweep(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for fam in dict.fromkeys(r["family"] for r in rows):
        rr = [r for r in rows if r["family"] == fam]
        rel = np.array([r["rel_J"] for r in rr if r["rel_J"] is not None])
        out[fam] = {
            "n": len(rr),
            "cold_solved": sum(r["cold"]["status"] == "solved" for r in rr),
            "library_solved": sum(r["library"]["status"] == "solved" for r in rr),
            "library_used": sum(r["library"]["guess"]["source"] == "library" for r in rr),
            "fallbacks": sum(bool(r["library"]["guess"].get("library", {}).get("fallback")) for r in rr),
            "rel_J_median": float(np.median(rel)) if rel.size else None,
            "rel_J_min": float(rel.min()) if rel.size else None,
            "rel_J_max": float(rel.max()) if rel.size else None,
            "rel_J_above_1e-3": int(np.sum(rel > 1e-3)), "rel_J_below_-1e-3": int(np.sum(rel < -1e-3)),
            "iterations_cold_median": float(np.median([r["cold"]["iterations"] for r in rr])),
            "iterations_library_median": float(np.median([r["library"]["iterations"] for r in rr])),
            "cpu_cold_s": float(sum(r["cold"]["cpu_s"] for r in rr)),
            "cpu_library_s": float(sum(r["library"]["cpu_s"] for r in rr)),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=["shipped", "sweep"], default="shipped")
    ap.add_argument("--problems", nargs="+", default=list(SHIPPED))
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--per-family", type=int, default=13)
    ap.add_argument("--families", nargs="+", default=list(SHIPPED))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if args.part == "shipped":
        result: dict[str, Any] = {"rows": part_shipped(args.problems, args.repeats)}
    else:
        rows = part_sweep(args.seed, args.per_family, args.families)
        result = {"seed": args.seed, "per_family": args.per_family, "rows": rows, "summary": summarize_sweep(rows)}
        print(json.dumps(result["summary"], indent=1))
    result["load_average"] = os.getloadavg()
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
