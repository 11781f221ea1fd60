"""IPOPT/MUMPS option sets compared per iteration on the same NLP, same guess (issue 14, item 4).

For each option set the shipped problem (its own mesh and guess, no refinement) runs exactly
``--iterations`` IPOPT iterations (``max_iter``), interleaved run by run in one process; per
iteration we record wall and CPU time (``time.process_time``, less sensitive to other jobs on a
shared machine than wall time), the share in function evaluations, the inertia-corrected
iterations, and whether the iterates are identical to the first option set's (max |x - x_ref| of
the final iterate). With ``--converge`` each set also runs to convergence (iterations, objective).

Run: ``python3 -m benchmarks.bench_ipopt_options --problem water_exit --iterations 40 --runs 3
[--converge] [--json benchmarks/results/ipopt_options.json]``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np

from benchmarks.compare_peers import _ipopt_opts, load_problems
from tjff_ocp.ocp import clear_cache, transcribe
from tjff_ocp.ocp.guess import interpolated_guess, simulated_guess

EVAL_KEYS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")

#: name -> IPOPT options on top of the engine's defaults and the problem's own options
OPTION_SETS: dict[str, dict] = {
    "mumps defaults (mem 1000 %, ordering auto)": {"mumps_mem_percent": 1000, "mumps_pivot_order": 7},
    "mumps_mem_percent 5": {"mumps_mem_percent": 5, "mumps_pivot_order": 7},
    "mumps_mem_percent 20": {"mumps_mem_percent": 20, "mumps_pivot_order": 7},
    "mem 5, AMD (0)": {"mumps_mem_percent": 5, "mumps_pivot_order": 0},
    "mem 5, AMF (2)": {"mumps_mem_percent": 5, "mumps_pivot_order": 2},
    "mem 5, PORD (4)": {"mumps_mem_percent": 5, "mumps_pivot_order": 4},
    "mem 5, QAMD (6)": {"mumps_mem_percent": 5, "mumps_pivot_order": 6},
    # second round (s14-speed): the shipped default (mem 20), METIS, the scalings, the pivot tolerance
    "mem 20 (shipped)": {"mumps_mem_percent": 20},
    "mem 20, METIS (5)": {"mumps_mem_percent": 20, "mumps_pivot_order": 5},
    "mem 20, no permuting scaling": {"mumps_mem_percent": 20, "mumps_permuting_scaling": 0},
    "mem 20, mumps_scaling 0": {"mumps_mem_percent": 20, "mumps_scaling": 0},
    "mem 20, mumps_scaling 8": {"mumps_mem_percent": 20, "mumps_scaling": 8},
    "mem 20, pivtol 1e-8": {"mumps_mem_percent": 20, "mumps_pivtol": 1e-8},
    "mem 20, linear_system_scaling none": {"mumps_mem_percent": 20, "linear_system_scaling": "none"},
    "mem 20, linear_system_scaling slack-based": {"mumps_mem_percent": 20, "linear_system_scaling": "slack-based"},
}


def one_run(problem: str, extra: dict, iterations: int | None) -> dict:
    """One solve of ``problem`` with ``extra`` options: ``iterations`` exactly, or to convergence."""
    case = load_problems([problem], None, None)[problem]
    clear_cache()
    tr = transcribe(case.problem, case.method)
    opts = _ipopt_opts(case)
    opts.update(extra)
    if iterations is not None:
        opts["max_iter"] = iterations
    solver = tr.solver(opts)
    guess = simulated_guess(tr) if case.guess == "simulate" else interpolated_guess(tr)
    w0 = tr.pack(guess)
    lbx, ubx, lbg, ubg = tr.bounds()
    tr.recorder.reset(lbg, ubg, lbx, ubx)
    c0, t0 = time.process_time(), time.perf_counter()
    res = solver(x0=np.clip(w0, lbx, ubx), p=tr.parameters(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    st = solver.stats()
    n_it = max(int(st["iter_count"]), 1)
    evals = sum(float(st.get(f"t_wall_{k}", 0.0)) for k in EVAL_KEYS)
    reg = np.asarray(st["iterations"]["regularization_size"])
    return {"iterations": n_it, "status": str(st["return_status"]), "objective": float(res["f"]),
            "wall_ms_per_it": 1e3 * wall / n_it, "cpu_ms_per_it": 1e3 * cpu / n_it,
            "eval_share": evals / wall, "regularized_iterations": int(np.sum(reg > 0)),
            "x": np.array(res["x"]).ravel()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="water_exit")
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--converge", action="store_true", help="also run each set to convergence once")
    ap.add_argument("--sets", nargs="*", help="subset of option-set names (default: all)")
    ap.add_argument("--json")
    a = ap.parse_args()
    sets = {k: v for k, v in OPTION_SETS.items() if not a.sets or k in a.sets}
    rows: dict[str, list[dict]] = {k: [] for k in sets}
    print(f"{a.problem}: {a.iterations} iterations x {a.runs} runs, interleaved; os.getloadavg() = "
          f"{os.getloadavg()}", flush=True)
    for r in range(a.runs):
        for name, extra in sets.items():
            rows[name].append(one_run(a.problem, extra, a.iterations))
            d = rows[name][-1]
            print(f"  run {r}: {name:45s} wall {d['wall_ms_per_it']:7.1f} ms/it  cpu {d['cpu_ms_per_it']:7.1f} "
                  f"ms/it  reg {d['regularized_iterations']}/{d['iterations']}", flush=True)
    ref_name = next(iter(sets))
    x_ref = rows[ref_name][0]["x"]
    ref_cpu = statistics.median(d["cpu_ms_per_it"] for d in rows[ref_name])
    ref_wall = statistics.median(d["wall_ms_per_it"] for d in rows[ref_name])
    out = {"problem": a.problem, "iterations": a.iterations, "runs": a.runs, "sets": {}}
    print(f"\n| option set | wall ms/it (median) | CPU ms/it (median) | CPU ratio | wall ratio | evals share | "
          f"inertia-corrected its | same iterates (max abs dx) |")
    print("|---|---|---|---|---|---|---|---|")
    for name, ds in rows.items():
        cpu = statistics.median(d["cpu_ms_per_it"] for d in ds)
        wall = statistics.median(d["wall_ms_per_it"] for d in ds)
        dx = float(np.max(np.abs(ds[0]["x"] - x_ref)))
        entry = {"options": sets[name], "cpu_ms_per_it": [d["cpu_ms_per_it"] for d in ds],
                 "wall_ms_per_it": [d["wall_ms_per_it"] for d in ds], "cpu_ratio": cpu / ref_cpu,
                 "wall_ratio": wall / ref_wall, "eval_share": statistics.median(d["eval_share"] for d in ds),
                 "regularized_iterations": ds[0]["regularized_iterations"], "max_abs_dx_vs_ref": dx}
        print(f"| {name} | {wall:.1f} | {cpu:.1f} | {cpu / ref_cpu:.3f} | {wall / ref_wall:.3f} | "
              f"{entry['eval_share']:.2f} | {entry['regularized_iterations']}/{a.iterations} | {dx:.1e} |")
        if a.converge:
            c = one_run(a.problem, sets[name], None)
            entry["converged"] = {k: c[k] for k in ("iterations", "status", "objective", "cpu_ms_per_it")}
            print(f"    converged: {c['status']} in {c['iterations']} it, J = {c['objective']:.9f}, "
                  f"cpu {c['cpu_ms_per_it']:.1f} ms/it", flush=True)
        out["sets"][name] = entry
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
