"""``tjff-ocp solve SPEC.yaml --out DIR``: solve a maneuver file and write verified results.

Shows the solver's (IPOPT's or, with ``--solver fatrop``, FATROP's) iteration log while it runs,
then writes ``DIR/summary.json``, ``DIR/trajectory.csv``, ``DIR/solution.npz`` (reload with
:func:`tjff_ocp.ocp.load_solution`, or pass to ``--warm-start``) and PNG plots. Exit code 0 only if
the solve succeeded (the solver converged and the re-simulation is
within tolerance); 1 if it did not (the summary and the best iterate are still written); 2 for bad
input.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tjff_ocp.errors import SpecError, TjffError

__all__ = ["register", "run"]


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``solve`` subcommand."""
    p = subparsers.add_parser(
        "solve", help="solve a multi-phase maneuver (YAML) by direct collocation",
        description="Solve a maneuver file (docs/maneuver_files.md) by direct collocation with IPOPT, verify "
                    "it by re-simulation, and write summary.json, trajectory.csv, solution.npz and plots.")
    p.add_argument("spec", nargs="?", help="maneuver YAML file, e.g. problems/water_exit.yaml")
    p.add_argument("--out", help="output directory (default: out/<spec name>)")
    p.add_argument("--warm-start", metavar="FILE", help="a solution.npz from a previous solve")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                   help="override a YAML value, e.g. --set phases.breach.duration.min=0.2 (repeatable)")
    p.add_argument("--schema", action="store_true", help="print the JSON Schema of maneuver files and exit")
    p.add_argument("--solver", choices=["ipopt", "fatrop"], default=None,
                   help="NLP solver (overrides solver.name; same as --set solver.name=...): ipopt (default) or "
                        "fatrop (structure-exploiting, stage-wise layout, radau only)")
    p.add_argument("--quiet", action="store_true", help="no solver iteration log")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``solve``; returns the exit code (0 solved, 1 not solved, 2 bad input)."""
    try:
        return _run(args)
    except TjffError as err:
        print(f"tjff-ocp solve: error: {err}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    from tjff_ocp.ocp.spec import json_schema, load_maneuver

    if args.schema:
        print(json.dumps(json_schema(), indent=2))
        return 0
    if not args.spec:
        raise SpecError("<command line>", "give a maneuver file (SPEC.yaml) or --schema")
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.diagnose import maneuver_diagnosis_options
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.output import write_outputs
    from tjff_ocp.ocp.solution import load_solution
    from tjff_ocp.ocp.solve import solve
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines
    from tjff_ocp.params import load_vehicle

    spec_path = Path(args.spec)
    overrides = list(args.set) + ([f"solver.name={args.solver}"] if getattr(args, "solver", None) else [])
    spec, vehicle_path = load_maneuver(spec_path, overrides)
    out = Path(args.out) if args.out else Path("out") / spec_path.stem
    if out.exists() and not out.is_dir():
        raise SpecError(str(out), "--out must be a directory (a file of that name exists; not overwriting it)")
    warm = load_solution(args.warm_start) if args.warm_start else None
    params = load_vehicle(vehicle_path)
    check_maneuver(spec, params, spec_path, load_lines(spec_path))  # contradictions: exit 2 before solving
    model = build_model(params)
    try:
        built = build_problem(spec, model, params)
    except (ValueError, KeyError) as exc:
        raise SpecError(str(spec_path), str(exc).strip("'\"")) from None
    t = spec.transcription
    print(f"tjff-ocp solve {spec_path}: {len(spec.phases)} phases "
          f"({', '.join(f'{p.name}/{p.medium}' for p in spec.phases)}), {built.method}, "
          f"vehicle {vehicle_path.name}, solver {spec.solver.name}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    sol = solve(built.problem, built.method, guess=spec.solver.guess, warm_start=warm,
                ipopt_options=dict(spec.solver.ipopt), solver=spec.solver.name,
                fatrop_options=dict(spec.solver.fatrop), resim_tol=t.resim_tol, refine=t.refine,
                max_refinements=t.max_refinements, verbose=not args.quiet,
                diagnose=maneuver_diagnosis_options(spec, params))
    wall = time.perf_counter() - t0
    extra = {"spec": str(spec_path), "vehicle": str(vehicle_path), "overrides": overrides,
             "solver": spec.solver.name,
             "warm_start": args.warm_start, "wall_time_s": wall,
             "media": {p.name: p.medium for p in spec.phases}}
    files = write_outputs(sol, out, model, params, extra, spec.outputs.samples_per_interval, spec.outputs.plots)
    print(sol.report(), file=sys.stderr)
    print(f"wrote {len(files)} files to {out}/ (summary.json, trajectory.csv, solution.npz"
          f"{', plots' if spec.outputs.plots else ''}); wall time {wall:.1f} s", file=sys.stderr)
    return 0 if sol.success else 1
