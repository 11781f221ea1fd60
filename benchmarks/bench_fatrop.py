"""FATROP against IPOPT per iteration on the same problem (issue 6).

For each shipped problem and mesh size N (intervals per phase, Radau degree 3, uniform mesh, the
engine's interpolated guess, no refinement) three solves, interleaved ``--runs`` times in one
process (solvers built once, every run from the same start point):

* ``fatrop``: FATROP on the engine's stage-wise layout (:mod:`tjff_ocp.ocp.stagewise`; collocation
  states are stage controls: a stage of nx + 1 + nu states and d (nx + nu) controls),
* ``fatrop_condensed``: FATROP on the condensed layout (collocation states eliminated inside each
  stage by Newton: nx + 1 + nu states and d nu controls per stage),
* ``ipopt_stagewise``: IPOPT (MUMPS) on the identical stage-wise NLP,
* ``ipopt_engine``: IPOPT on the engine's own layout (block-assembled derivatives), the default.

Reported per solver (medians over the runs): iterations, status, objective, wall time per
iteration, and where it goes: FATROP's own timing (``stats()["fatrop"]``: ``compute_sd_time`` = the
Riccati-based search direction incl. inertia-correction re-factorizations, ``eval_*_time`` =
function evaluations including CasADi's block scatter) and CasADi's ``t_wall_nlp_*`` (function
evaluations) for IPOPT; the rest of IPOPT's time is its linear solver and bookkeeping.

    python3 -m benchmarks.bench_fatrop --problems underwater_transit surface_dive --N 20 50 100 --runs 3 \\
        --out benchmarks/results

writes ``fatrop_vs_ipopt.json`` and a markdown table ``fatrop_vs_ipopt.md``; ``--tiny`` is the CI size.
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import subprocess
import time
from pathlib import Path
from statistics import median
from typing import Any

import numpy as np

from tjff_ocp.ocp import Radau, transcribe
from tjff_ocp.ocp.guess import interpolated_guess
from tjff_ocp.ocp.stagewise import CondensedTranscription, StagewiseTranscription, fatrop_status

REPO = Path(__file__).resolve().parents[1]
SOLVERS = ("fatrop", "fatrop_condensed", "ipopt_stagewise", "ipopt_engine")
IPOPT_OPTS = {"print_level": 0, "tol": 1e-8, "acceptable_tol": 1e-6, "mu_strategy": "adaptive",
              "linear_solver": "mumps", "sb": "yes"}
FATROP_OPTS = {"print_level": 0, "tol": 1e-8, "mu_init": 1e-1}
_EVAL_KEYS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")


def load_problem(name: str, N: int):
    """The shipped ``problems/<name>.yaml`` with ``N`` intervals per phase (``N <= 0``: the file's own
    mesh), read by the engine's parser."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    sets = [] if N <= 0 else [f"transcription.intervals={N}"] + [
        f"phases.{i}.intervals={N}" for i, p in enumerate(load_maneuver(REPO / "problems" / f"{name}.yaml")[0].phases)
        if p.intervals]
    spec, vehicle = load_maneuver(REPO / "problems" / f"{name}.yaml", sets)
    params = load_vehicle(vehicle)
    built = build_problem(spec, build_model(params), params)
    return built.problem, (Radau(N=N, degree=3) if N > 0 else built.method)


class Case:
    """The three solvers of one problem at one N, built once."""

    def __init__(self, name: str, N: int, max_iter: int, solvers: tuple[str, ...] = SOLVERS):
        self.name, self.N = name, N
        self.solver_names = solvers
        problem, method = load_problem(name, N)
        t0 = time.perf_counter()
        self.sw = StagewiseTranscription(copy.deepcopy(problem), method)
        self.sw_graph_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.cd = CondensedTranscription(copy.deepcopy(problem), method)
        self.cd_graph_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        self.tr = transcribe(copy.deepcopy(problem), method, cache=False)
        self.tr_graph_s = time.perf_counter() - t0
        self.max_iter = max_iter
        self.args: dict[str, dict[str, Any]] = {}
        self.solvers: dict[str, Any] = {}
        self.build_s: dict[str, float] = {}
        for solver in solvers:
            tr = self.tr if solver == "ipopt_engine" else self.cd if solver == "fatrop_condensed" else self.sw
            lbx, ubx, lbg, ubg = tr.bounds()
            x0 = np.clip(tr.pack(interpolated_guess(tr)), lbx, ubx)
            self.args[solver] = {"x0": x0, "p": tr.parameters(), "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
            t0 = time.perf_counter()
            if solver == "fatrop":
                s = self.sw.solver(dict(FATROP_OPTS, max_iter=max_iter), equality=lbg == ubg)
            elif solver == "fatrop_condensed":
                s = self.cd.solver(dict(FATROP_OPTS, max_iter=max_iter), equality=lbg == ubg)
            elif solver == "ipopt_stagewise":
                s = self.sw.solver(dict(IPOPT_OPTS, max_iter=max_iter), name="ipopt")
            else:
                s = self.tr.solver(dict(IPOPT_OPTS, max_iter=max_iter))
            self.build_s[solver] = time.perf_counter() - t0
            self.solvers[solver] = s
        self.sizes = {"stagewise_n_w": self.sw.n_w, "stagewise_n_g": self.sw.n_g, "engine_n_w": self.tr.n_w,
                      "engine_n_g": self.tr.n_g, "stages": self.sw.n_stages,
                      "stage_nu_max": max(self.sw.stage_dims()["nu"]), "stage_nx": self.sw.stage_dims()["nx"][0],
                      "condensed_n_w": self.cd.n_w, "condensed_n_g": self.cd.n_g,
                      "condensed_stage_nu_max": max(self.cd.stage_dims()["nu"])}

    def run(self, solver: str) -> dict[str, Any]:
        s = self.solvers[solver]
        t0, c0 = time.perf_counter(), time.process_time()
        res = s(**self.args[solver])
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        st = s.stats()
        it = max(int(st.get("iter_count", 0)), 1)
        evals = sum(float(st.get(f"t_wall_{k}", 0.0)) for k in _EVAL_KEYS)
        out: dict[str, Any] = {"iterations": it, "wall_s": wall, "objective": float(res["f"]),
                               "per_iter_ms": 1e3 * wall / it, "cpu_per_iter_ms": 1e3 * cpu / it,
                               "evals_per_iter_ms": 1e3 * evals / it}
        if solver.startswith("fatrop"):
            f = st["fatrop"]
            out["status"], out["converged"] = fatrop_status(st, self.max_iter)
            out["compute_sd_per_iter_ms"] = 1e3 * f["compute_sd_time"] / it
            fe = sum(f[k] for k in ("eval_hess_time", "eval_jac_time", "eval_cv_time", "eval_grad_time",
                                    "eval_obj_time"))
            out["fatrop_evals_per_iter_ms"] = 1e3 * fe / it
            out["fatrop_total_s"] = f["time_total"]
        else:
            out["status"] = str(st.get("return_status"))
            out["converged"] = out["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
            out["ipopt_internal_per_iter_ms"] = 1e3 * (wall - evals) / it
        return out


def bench(problems: list[str], Ns: list[int], runs: int, max_iter: int, out: Path | None = None,
          solvers: tuple[str, ...] = SOLVERS) -> dict[str, Any]:
    results: list[dict[str, Any]] = []
    for name in problems:
        for N in Ns:
            print(f"[bench_fatrop] {name} N={N}: building", flush=True)
            case = Case(name, N, max_iter, solvers)
            per: dict[str, list[dict[str, Any]]] = {s: [] for s in solvers}
            loads = [os.getloadavg()[0]]
            for r in range(runs):
                for solver in solvers:
                    per[solver].append(case.run(solver))
                    x = per[solver][-1]
                    print(f"[bench_fatrop] {name} N={N} run {r + 1}/{runs} {solver}: {x['iterations']} it, "
                          f"{x['per_iter_ms']:.1f} ms/it, J = {x['objective']:.9g}, {x['status']}", flush=True)
                loads.append(os.getloadavg()[0])
            row: dict[str, Any] = {"problem": name, "N": N, "runs": runs, "load_1min": loads,
                                   "graph_s": {"stagewise": case.sw_graph_s, "condensed": case.cd_graph_s,
                                               "engine": case.tr_graph_s},
                                   "solver_build_s": case.build_s, **case.sizes}
            for solver in solvers:
                xs = per[solver]
                agg = dict(xs[-1])
                for k in agg:
                    if k.endswith("_ms") or k == "wall_s":
                        agg[k] = float(median(x[k] for x in xs))
                agg["per_iter_ms_runs"] = [x["per_iter_ms"] for x in xs]
                row[solver] = agg
            # ratios in the same process, run by run, then the median (wall and CPU)
            for fa in ("fatrop", "fatrop_condensed"):
                for other in ("ipopt_stagewise", "ipopt_engine"):
                    if fa in per and other in per:
                        sfx = "" if fa == "fatrop" else "_condensed"
                        row[f"ratio_fatrop{sfx}_over_{other}"] = float(median(
                            a["per_iter_ms"] / b["per_iter_ms"] for a, b in zip(per[fa], per[other])))
                        row[f"cpu_ratio_fatrop{sfx}_over_{other}"] = float(median(
                            a["cpu_per_iter_ms"] / b["cpu_per_iter_ms"] for a, b in zip(per[fa], per[other])))
            results.append(row)
            if out is not None:  # partial results survive an interrupted run
                _write(out, {"machine": machine(), "results": results})
    return {"machine": machine(), "results": results}


_STEM = "fatrop_vs_ipopt"


def _write(out: Path, data: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{_STEM}.json").write_text(json.dumps(data, indent=1))
    (out / f"{_STEM}.md").write_text(markdown(data) + "\n")


def machine() -> dict[str, str]:
    import casadi

    def sh(cmd: str) -> str:
        try:
            return subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    return {"nproc": sh("nproc"), "cpu": sh("lscpu | grep 'Model name'"), "python": platform.python_version(),
            "casadi": casadi.__version__, "uptime": sh("uptime")}


def markdown(data: dict[str, Any]) -> str:
    L = ["| problem | N | stages (stage nx / max nu) | solver | it | status | objective | wall ms / it | CPU ms / it | "
         "search direction ms / it | evals ms / it | condensed FATROP / this (CPU per it) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        for solver in SOLVERS:
            if solver not in r:
                continue
            x = r[solver]
            sd = f"{x['compute_sd_per_iter_ms']:.1f}" if "compute_sd_per_iter_ms" in x else \
                f"{x['ipopt_internal_per_iter_ms']:.1f} (IPOPT internal)"
            ev = x.get("fatrop_evals_per_iter_ms", x["evals_per_iter_ms"])
            ratio = r.get(f"cpu_ratio_fatrop_condensed_over_{solver}")
            ratio = "" if ratio is None else f"{ratio:.2f}"
            nu = r["condensed_stage_nu_max"] if solver == "fatrop_condensed" else r["stage_nu_max"]
            L.append(f"| {r['problem']} | {r['N']} | {r['stages']} ({r['stage_nx']} / {nu}) | "
                     f"{solver} | {x['iterations']} | {x['status']} | {x['objective']:.9g} | "
                     f"{x['per_iter_ms']:.1f} | {x.get('cpu_per_iter_ms', float('nan')):.1f} | {sd} | {ev:.1f} | {ratio} |")
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=["underwater_transit", "surface_dive"])
    ap.add_argument("--N", nargs="+", type=int, default=[20, 50, 100], help="intervals per phase (0: the file's own)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--max-iter", type=int, default=500)
    ap.add_argument("--tiny", action="store_true", help="CI size: underwater_transit, N = 3, 1 run, 20 iterations")
    ap.add_argument("--out", default=None, help="directory for fatrop_vs_ipopt.json / .md")
    ap.add_argument("--solvers", nargs="+", default=list(SOLVERS), choices=SOLVERS)
    ap.add_argument("--name", default="fatrop_vs_ipopt", help="file stem of the results (default fatrop_vs_ipopt)")
    a = ap.parse_args(argv)
    global _STEM
    _STEM = a.name
    if a.tiny:
        a.problems, a.N, a.runs, a.max_iter = ["underwater_transit"], [3], 1, 20
    out = Path(a.out) if a.out else None
    data = bench(a.problems, a.N, a.runs, a.max_iter, out, tuple(a.solvers))
    print(markdown(data))
    if out is not None:
        _write(out, data)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
