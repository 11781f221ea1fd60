"""Warm re-solves after small changes, with and without the tangential predictor (issue 14, item 4).

For each maneuver the shipped file is solved cold as ``tjff-ocp solve`` solves it; then every small
change (one ``--set`` override: start or end depth/altitude +-0.1 m, horizontal end offset +0.1 m,
pitch limit of the water phase -2 deg) is re-solved from that optimum (primal and dual values, its
mesh) twice: the default warm start (the stretched previous optimum,
:func:`tjff_ocp.ocp.warm.shift_onto_boundaries`) and ``warm_predictor=True``
(:func:`tjff_ocp.ocp.warm.tangent_predictor`), and once cold as the CLI solves it (the reference
objective). Recorded: IPOPT iterations, refinements, status, objective, CPU time
(``time.process_time``; the machine may be shared) of each solve and of the predictor's linear
solves. Medians and maxima per mode are printed.

    python3 benchmarks/bench_warm.py --problems water_exit dive --json benchmarks/results/bench_warm.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

CHANGES: dict[str, list[str]] = {
    "water_exit": ["phases.submerged.start.depth=1.1", "phases.submerged.start.depth=0.9",
                   "phases.airborne.end.altitude=1.1", "phases.airborne.end.altitude=0.9",
                   "phases.airborne.end.x=0.1", "phases.submerged.pitch_max_deg=28"],
    "dive": ["phases.airborne.start.altitude=1.1", "phases.airborne.start.altitude=0.9",
             "phases.submerged.end.depth=1.1", "phases.submerged.end.depth=0.9",
             "phases.submerged.end.x=0.1", "phases.submerged.pitch_max_deg=28"],
    "surface_dive": ["phases.submerged.end.depth=1.1", "phases.submerged.end.depth=0.9",
                     "phases.submerged.end.x=0.1", "phases.submerged.pitch_max_deg=28"],
}


def run(problems: list[str]) -> list[dict[str, Any]]:
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import solve
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    params = load_vehicle(ROOT / "problems" / "vehicles" / "tjff.yaml")
    model = build_model(params)

    def cli_solve(name: str, overrides: list[str], **kw: Any):
        spec, _ = load_maneuver(ROOT / "problems" / f"{name}.yaml", overrides)
        built = build_problem(spec, model, params)
        t = spec.transcription
        c0 = time.process_time()
        sol = solve(built.problem, built.method, verbose=False, ipopt_options=dict(spec.solver.ipopt),
                    resim_tol=t.resim_tol, refine=t.refine, max_refinements=t.max_refinements,
                    presolve=None if "warm_start" in kw else t.presolve_intervals, **kw)
        return sol, time.process_time() - c0

    rows = []
    for name in problems:
        base, cpu = cli_solve(name, [])
        print(f"{name}: cold {base.status}, {base.iterations} it, J = {base.objective:.9f}, {cpu:.1f} s CPU", flush=True)
        for ov in CHANGES[name]:
            row: dict[str, Any] = {"problem": name, "change": ov}
            for mode, kw in (("warm", {}), ("predictor", {"warm_predictor": True}), ("cold", None)):
                sol, cpu = cli_solve(name, [ov]) if kw is None else cli_solve(name, [ov], warm_start=base, **kw)
                pred = [h.get("predictor") for h in sol.history if h.get("predictor")]
                row[mode] = {"status": sol.status, "iterations": sol.iterations, "refinements": sol.refinements,
                             "objective": sol.objective, "cpu_s": cpu,
                             "predictor_sweeps": pred[0]["sweeps"] if pred else 0,
                             "predictor_cpu_s": pred[0]["cpu_s"] if pred else 0.0}
            J = row["cold"]["objective"]
            for mode in ("warm", "predictor"):
                row[mode]["rel_to_cold"] = (row[mode]["objective"] - J) / abs(J)
            row["rel_predictor_to_warm"] = (row["predictor"]["objective"] - row["warm"]["objective"]) / abs(J)
            rows.append(row)
            print(f"  {ov:40s} warm {row['warm']['iterations']:3d} it ({row['warm']['refinements']} ref, "
                  f"{row['warm']['cpu_s']:.1f} s) | predictor {row['predictor']['iterations']:3d} it "
                  f"({row['predictor']['refinements']} ref, {row['predictor']['predictor_sweeps']} solves "
                  f"{row['predictor']['predictor_cpu_s']:.1f} s, total {row['predictor']['cpu_s']:.1f} s) | cold "
                  f"{row['cold']['iterations']:3d} it J {J:.9f} | rel warm {row['warm']['rel_to_cold']:.1e} "
                  f"pred {row['predictor']['rel_to_cold']:.1e} pred-warm {row['rel_predictor_to_warm']:.1e}",
                  flush=True)
    for mode in ("warm", "predictor"):
        its = [r[mode]["iterations"] for r in rows]
        print(f"{mode}: iterations median {statistics.median(its)}, max {max(its)}, <= 10 in "
              f"{sum(i <= 10 for i in its)} of {len(its)}; refinements {sum(r[mode]['refinements'] for r in rows)}; "
              f"solved {sum(r[mode]['status'] == 'solved' for r in rows)}; CPU median "
              f"{statistics.median(r[mode]['cpu_s'] for r in rows):.2f} s", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=["water_exit", "dive"], choices=sorted(CHANGES))
    ap.add_argument("--json", type=Path, help="write the rows here")
    args = ap.parse_args()
    rows = run(args.problems)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
