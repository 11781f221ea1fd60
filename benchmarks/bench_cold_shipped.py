"""Cold solves of the shipped maneuvers through the command line, this checkout against another (issue 14, item 4).

Runs ``python3 -m tjff_ocp.cli solve problems/NAME.yaml --out DIR --quiet`` with an empty
``TJFF_OCP_CACHE_DIR`` (a first run on a fresh machine), single-threaded BLAS, for each maneuver and
each checkout (this one and ``--against``), run by run interleaved, and records per run: the
command's wall time, its CPU (user + system of the child and its plot workers, ``os.wait4``), the
``solve_time_s`` of ``summary.json`` (the IPOPT calls' wall time, what the CLI prints as "solve"),
the IPOPT iterations (pre-solve and per mesh), the first mesh, the objective, the status and the
re-simulation error. Prints the medians and writes every run to ``--json``.

Run::

    git worktree add -q --detach /tmp/base_cold9 e3cd93d
    python3 benchmarks/bench_cold_shipped.py --against /tmp/base_cold9 --runs 5 \\
        --problems dive surface_dive underwater_transit --json benchmarks/results/cold_shipped_s14-cold9.json

``--set KEY.PATH=VALUE`` passes an override to this checkout's runs only (``--variant NAME:K=V,K=V``
adds this checkout again with those overrides as another column).

``--in-process`` instead solves each maneuver in this process as the command does (the library, its
pre-solve, the first mesh, the verification; no plots, no files), the library's pre-solve with
:data:`tjff_ocp.ocp.library.START_IPOPT` ("after") and without it ("before", the pre-solve's own
``tol`` 1e-5), interleaved, the transcription cache cleared before each, and records the CPU
(``time.process_time``) of the whole solve and IPOPT's iterations and wall per mesh::

    python3 benchmarks/bench_cold_shipped.py --in-process --runs 5 --problems dive surface_dive underwater_transit water_exit
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def run_once(checkout: Path, name: str, sets: list[str]) -> dict[str, Any]:
    """One cold ``tjff-ocp solve`` of ``problems/NAME.yaml`` in ``checkout``; its numbers."""
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        cache.mkdir()
        out = Path(tmp) / "out"
        env = {**os.environ, "PYTHONPATH": str(checkout), "TJFF_OCP_CACHE_DIR": str(cache),
               "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        cmd = [sys.executable, "-m", "tjff_ocp.cli", "solve", f"problems/{name}.yaml", "--out", str(out), "--quiet"]
        for s in sets:
            cmd += ["--set", s]
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, cwd=checkout, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        err = p.stderr.read().decode(errors="replace") if p.stderr else ""
        p.stderr.close() if p.stderr else None
        rec: dict[str, Any] = {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime,
                               "exit": os.waitstatus_to_exitcode(status)}
        try:
            s = json.loads((out / "summary.json").read_text())
        except (OSError, ValueError):
            rec["error"] = err[-400:]
            return rec
        h = s.get("history") or [{}]
        pre = h[0].get("presolve") or {}
        rec.update(status=s["status"], objective=s["objective"], iterations=s["ipopt_iterations"],
                   presolve_iterations=pre.get("iterations"), mesh_iterations=[x.get("iterations") for x in h],
                   first_mesh=h[0].get("intervals"), solve_time_s=s["solve_time_s"],
                   solve_wall_time_s=s.get("solve_wall_time_s"),
                   resim_error=s["max_resimulation_error"], max_violation=s["max_constraint_violation"],
                   guess=(s.get("guess") or {}).get("entry") or (s.get("guess") or {}).get("source"))
        return rec


def in_process(names: list[str], runs: int) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """``--in-process``: each maneuver through :func:`~tjff_ocp.ocp.library.solve_with_library`, with
    and without ``START_IPOPT``, interleaved; CPU, iterations, J."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import library as L
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.transcription import clear_cache
    from tjff_ocp.params import load_vehicle

    shipped = dict(L.START_IPOPT)
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for name in names:
        spec, vpath = load_maneuver(ROOT / "problems" / f"{name}.yaml", [])
        params = load_vehicle(vpath)
        built = build_problem(spec, build_model(params), params)
        t = spec.transcription
        kw = dict(verbose=False, guess=spec.solver.guess, ipopt_options=dict(spec.solver.ipopt), resim_tol=t.resim_tol,
                  refine=t.refine, max_refinements=t.max_refinements, presolve=t.presolve_intervals)
        out[name] = {"before": [], "after": []}
        for k in range(runs):
            for col, opts in (("before", {}), ("after", shipped)):
                L.START_IPOPT = dict(opts)
                clear_cache()
                c0 = time.process_time()
                if spec.solver.guess_library:
                    sol, rec = L.solve_with_library(built.problem, built.method, **kw)
                else:
                    from tjff_ocp.ocp.solve import solve

                    sol, rec = solve(built.problem, built.method, **kw), {"source": "cold"}
                cpu = time.process_time() - c0
                h = sol.history
                r = {"cpu_s": cpu, "status": sol.status, "objective": sol.objective, "iterations": sol.iterations,
                     "presolve_iterations": (h[0].get("presolve") or {}).get("iterations"),
                     "mesh_iterations": [x["iterations"] for x in h], "first_mesh": h[0]["intervals"],
                     "solve_time_s": sol.solve_time, "guess": rec.get("entry", rec.get("source"))}
                out[name][col].append(r)
                print(f"run {k} {name:20s} {col:7s} {r['status']} J {r['objective']:.11f} it {r['iterations']} "
                      f"(pre-solve {r['presolve_iterations']}, meshes {r['mesh_iterations']}) mesh {r['first_mesh']} "
                      f"CPU {cpu:.2f} s, IPOPT wall {r['solve_time_s']:.2f} s, {r['guess']}", flush=True)
    L.START_IPOPT = shipped
    for name in names:
        for col in ("before", "after"):
            rs = out[name][col]
            print(f"{name:20s} {col:7s} CPU median {statistics.median(r['cpu_s'] for r in rs):.2f} s, IPOPT wall median "
                  f"{statistics.median(r['solve_time_s'] for r in rs):.2f} s; iterations {sorted({r['iterations'] for r in rs})}; "
                  f"J {sorted({round(r['objective'], 11) for r in rs})}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=["dive", "surface_dive", "underwater_transit", "water_exit"])
    ap.add_argument("--against", metavar="CHECKOUT", help="the baseline checkout, run interleaved")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:K=V,K=V")
    ap.add_argument("--json")
    ap.add_argument("--in-process", action="store_true", help="in this process, the library pre-solve with and "
                                                               "without library.START_IPOPT (CPU)")
    a = ap.parse_args()
    if a.in_process:
        res = in_process(a.problems, a.runs)
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=1))
        return
    columns: list[tuple[str, Path, list[str]]] = [("this", ROOT, list(a.set))]
    for v in a.variant:
        n, _, body = v.partition(":")
        columns.append((n, ROOT, list(a.set) + [kv for kv in body.split(",") if kv]))
    if a.against:
        columns.insert(0, ("base", Path(a.against).resolve(), []))
    runs: dict[str, dict[str, list[dict[str, Any]]]] = {p: {c[0]: [] for c in columns} for p in a.problems}
    for k in range(a.runs):
        for name in a.problems:
            for col, checkout, sets in columns:
                rec = run_once(checkout, name, sets)
                runs[name][col].append(rec)
                print(f"run {k} {name:20s} {col:8s} " + (
                    f"{rec['status']} J {rec['objective']:.11f} it {rec['iterations']} "
                    f"(pre-solve {rec['presolve_iterations']}, meshes {rec['mesh_iterations']}) mesh {rec['first_mesh']} "
                    f"solve {rec['solve_time_s']:.2f} s wall {rec['wall_s']:.2f} s CPU {rec['cpu_s']:.2f} s"
                    if "status" in rec else f"no summary (exit {rec['exit']}): {rec.get('error', '')[-200:]}"),
                    flush=True)
                if a.json:
                    Path(a.json).write_text(json.dumps({"columns": [[c[0], str(c[1]), c[2]] for c in columns],
                                                        "runs": runs}, indent=1))
    print("\nmedians (solve_time_s, wall, CPU) and iterations / J of the runs:")
    for name in a.problems:
        for col, _, _ in columns:
            rs = [r for r in runs[name][col] if "status" in r]
            if not rs:
                continue
            med = {k: statistics.median(r[k] for r in rs) for k in ("solve_time_s", "wall_s", "cpu_s")}
            its = sorted({r["iterations"] for r in rs})
            js = sorted({f"{r['objective']:.11f}" for r in rs})
            print(f"{name:20s} {col:8s} solve {med['solve_time_s']:.2f} s wall {med['wall_s']:.2f} s CPU "
                  f"{med['cpu_s']:.2f} s; iterations {its}; J {js}; {sorted({r['status'] for r in rs})}")


if __name__ == "__main__":
    main()
