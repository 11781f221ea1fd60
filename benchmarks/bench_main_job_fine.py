"""The main job's own IPOPT solves re-run with other IPOPT/MUMPS options (issue 14, item 4; s14-main8).

Runs ``tjff-ocp solve problems/water_exit.yaml`` in this process, captures every IPOPT call of it
(the transcription, its options and the exact start: primal and dual values, bounds; for the water
exit from the library: the pre-solve on 10/10/10 and the fine mesh 30/40/30), then solves the
captured NLP again from the same start for each option set, interleaved ``--runs`` times. Per
set: IPOPT iterations, objective, CPU seconds (``time.process_time``: other jobs on a shared
machine disturb it less than wall time) and CPU per iteration. A new ``nlpsol`` instance per run
(MUMPS's analysis is in every row).

Run: ``python3 -m benchmarks.bench_main_job_fine --mesh fine --runs 2 [--json FILE]``
(``--mesh coarse``: the pre-solve; ``--sets NAME ...``: a subset of :data:`OPTION_SETS`).
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import casadi as ca

from tjff_ocp.ocp import transcription as T

#: name -> IPOPT options on top of those the main job used for that solve (since s14-main8 the water exit's
#: file sets ``mumps_scaling: 0``, so "as shipped" is that and the 77 row is IPOPT's default)
OPTION_SETS: dict[str, dict[str, Any]] = {
    "as shipped": {},
    "no iteration callback": {"_no_callback": True},
    "mumps_pivtol 1e-8": {"mumps_pivtol": 1e-8},
    "mumps_pivtol 0": {"mumps_pivtol": 0.0},
    "mumps_scaling 77 (IPOPT's default)": {"mumps_scaling": 77},
    "mumps_scaling 0": {"mumps_scaling": 0},
    "mumps_scaling -2 (during analysis)": {"mumps_scaling": -2},
    "mumps_scaling 1 (diagonal)": {"mumps_scaling": 1},
    "mumps_scaling 7 (iterative row/column)": {"mumps_scaling": 7},
    "mumps_scaling 8": {"mumps_scaling": 8},
    "mumps_permuting_scaling 0": {"mumps_permuting_scaling": 0},
    "mumps_pivot_order 0 (AMD)": {"mumps_pivot_order": 0},
    "mumps_pivot_order 3 (SCOTCH)": {"mumps_pivot_order": 3},
    "mumps_pivot_order 4 (PORD)": {"mumps_pivot_order": 4},
    "mumps_pivot_order 6 (QAMD)": {"mumps_pivot_order": 6},
    "mumps_pivot_order 7 (auto)": {"mumps_pivot_order": 7},
    "linear_solver spral": {"linear_solver": "spral"},
    "min_refinement_steps 0": {"min_refinement_steps": 0},
    "mu_oracle probing": {"mu_oracle": "probing"},
    "mu_oracle loqo": {"mu_oracle": "loqo"},
    "adaptive_mu_globalization kkt-error": {"adaptive_mu_globalization": "kkt-error"},
    "adaptive_mu_globalization never-monotone-mode": {"adaptive_mu_globalization": "never-monotone-mode"},
    "quality_function_max_section_steps 4": {"quality_function_max_section_steps": 4},
    "quality_function_centrality log": {"quality_function_centrality": "log"},
    "quality_function_balancing_term cubic": {"quality_function_balancing_term": "cubic"},
    "sigma_max 10": {"sigma_max": 10.0},
    "warm-start push/frac 1e-5": {k: 1e-5 for k in ("warm_start_bound_push", "warm_start_bound_frac",
                                                    "warm_start_slack_bound_push", "warm_start_slack_bound_frac",
                                                    "warm_start_mult_bound_push")},
    "nlp_scaling_method none": {"nlp_scaling_method": "none"},
    "adaptive_mu_kkterror_red_fact 0.5": {"adaptive_mu_kkterror_red_fact": 0.5},
    "corrector_type affine": {"corrector_type": "affine"},
    # s14-main9: the barrier's tail (the last three iterations bring mu from 1e-8 to 1e-11)
    "mu_init 1e-7": {"mu_init": 1e-7},
    "mu_init 1e-8": {"mu_init": 1e-8},
    "mu_init 1e-5": {"mu_init": 1e-5},
    "mu_superlinear_decrease_power 1.9": {"mu_superlinear_decrease_power": 1.9},
    "mu_linear_decrease_factor 0.1": {"mu_linear_decrease_factor": 0.1},
    "barrier_tol_factor 100": {"barrier_tol_factor": 100.0},
    "barrier_tol_factor 1": {"barrier_tol_factor": 1.0},
    "adaptive_mu_monotone_init_factor 0.1": {"adaptive_mu_monotone_init_factor": 0.1},
    # the fine mesh's iterations 7-11 take primal steps of 0.98-0.99 (the fraction to the boundary) while
    # the dual infeasibility stays at 2-8e-5
    "tau_min 0.999": {"tau_min": 0.999},
    "tau_min 0.9999": {"tau_min": 0.9999},
    "alpha_for_y full": {"alpha_for_y": "full"},
    "alpha_for_y primal-and-full": {"alpha_for_y": "primal-and-full"},
    "alpha_for_y dual-and-full": {"alpha_for_y": "dual-and-full"},
}


def capture(spec: str) -> list[tuple[Any, dict[str, Any], dict[str, Any]]]:
    """``(transcription, options, call arguments)`` of every IPOPT call of the main job on ``spec``."""
    from tjff_ocp import cli

    caps: list[tuple[Any, dict[str, Any], dict[str, Any]]] = []
    orig = T.Transcription.solver

    def solver(self, opts=None):  # type: ignore[no-untyped-def]
        s = orig(self, opts)
        tr = self

        class Recorded:
            def __call__(self, **kw):  # type: ignore[no-untyped-def]
                caps.append((tr, dict(opts or {}), kw))
                return s(**kw)

            def stats(self):  # type: ignore[no-untyped-def]
                return s.stats()

        return Recorded()

    T.Transcription.solver = solver
    try:
        with tempfile.TemporaryDirectory() as tmp:
            cli.main(["solve", spec, "--out", str(Path(tmp) / "o"), "--quiet"])
    finally:
        T.Transcription.solver = orig
    return caps


def run(cap: tuple[Any, dict[str, Any], dict[str, Any]], extra: dict[str, Any]) -> dict[str, Any]:
    """Solve a captured call again with ``extra`` on top of its options; iterations, J, CPU."""
    tr, opts, kw = cap
    extra = dict(extra)
    callback = not extra.pop("_no_callback", False)
    ipopt = {**T.DEFAULT_IPOPT, **opts, **extra, "print_level": 0}
    ipopt.pop("print_user_options", None)
    o: dict[str, Any] = {"ipopt": ipopt, "print_time": False, **tr._derivatives}
    if callback:
        tr.recorder.stall_after = None
        tr.recorder.reset(kw["lbg"], kw["ubg"], kw["lbx"], kw["ubx"])
        o.update(iteration_callback=tr.recorder, iteration_callback_ignore_errors=True)
    s = ca.nlpsol("s", "ipopt", tr.nlp, o)
    c = time.process_time()
    r = s(**kw)
    cpu = time.process_time() - c
    st = s.stats()
    it = int(st["iter_count"])
    return {"iterations": it, "objective": float(r["f"]), "cpu_s": cpu, "cpu_ms_per_iteration": 1e3 * cpu / max(it, 1),
            "status": str(st["return_status"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="problems/water_exit.yaml")
    ap.add_argument("--mesh", choices=["fine", "coarse"], default="fine", help="the last IPOPT call or the first")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--sets", nargs="*", default=None, help="names of OPTION_SETS (default: all)")
    ap.add_argument("--json")
    a = ap.parse_args()
    caps = capture(a.spec)
    cap = caps[-1] if a.mesh == "fine" else caps[0]
    names = a.sets or list(OPTION_SETS)
    print(f"{a.spec}: {len(caps)} IPOPT calls; re-running the {a.mesh} one ({cap[0].n_w} variables)")
    out: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    for _ in range(a.runs):
        for n in names:
            rec = run(cap, OPTION_SETS[n])
            out[n].append(rec)
            print(f"{n:48s} it {rec['iterations']:4d} J {rec['objective']:.12f} CPU {rec['cpu_s']:.3f} s "
                  f"({rec['cpu_ms_per_iteration']:.1f} ms/it) {rec['status']}", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
