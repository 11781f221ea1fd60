"""``tjff-ocp solve SPEC.yaml --out DIR``: solve a maneuver file and write verified results.

Shows a compact progress view while it runs (stage, mesh, iteration, objective, infeasibility,
elapsed time; ``--verbose``: the solver's raw iteration log instead, ``--quiet``: nothing), keeps
the solver's (IPOPT's or, with ``--solver fatrop``, FATROP's) full log in ``DIR/solver.log``,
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
from tjff_ocp.limits import argtype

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
    p.add_argument("--verbose", action="store_true",
                   help="show the solver's raw iteration log instead of the compact progress view "
                        "(it is always in DIR/solver.log)")
    p.add_argument("--quiet", action="store_true", help="no progress view (DIR/solver.log is still written)")
    p.add_argument("--force", action="store_true", help="replace result files already in --out (default: refuse)")
    p.add_argument("--time-budget", type=argtype("time_budget"), default=None, metavar="SECONDS",
                   help="wall-clock budget [s] of the solve: IPOPT's max_wall_time (unless solver.ipopt sets "
                        "it); the best iterate is written and the run exits 1 if it ran out")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``solve``; returns the exit code (0 solved, 1 not solved, 2 bad input, 130 interrupted)."""
    try:
        return _run(args)
    except TjffError as err:
        print(f"tjff-ocp solve: error: {' '.join(str(err).split())}", file=sys.stderr)
        return err.exit_code


def _load_warm_start(path: str, spec, model):  # type: ignore[no-untyped-def]
    """Load a warm-start file and check it matches the problem's phases and sizes."""
    import zipfile

    from tjff_ocp.ocp.solution import load_solution

    try:
        warm = load_solution(path)
    except (KeyError, ValueError, TypeError, IndexError, zipfile.BadZipFile, EOFError) as exc:
        raise SpecError(path, f"--warm-start: not a complete tjff-ocp solution file ({type(exc).__name__}: "
                              f"{str(exc).strip()[:80]})") from None
    names = [p.name for p in spec.phases]
    got = [p.name for p in warm.phases]
    if got != names:
        raise SpecError(path, f"--warm-start has {len(got)} phase(s) {got}; the problem has {len(names)}: {names}")
    for ph in warm.phases:
        x, u = ph.x, ph.u
        if x.ndim != 2 or x.shape[0] != model.nx or u.ndim != 2 or u.shape[0] != model.nu or x.shape[1] < 2:
            raise SpecError(path, f"--warm-start phase {ph.name!r}: arrays x {x.shape}, u {u.shape}; expected "
                                  f"({model.nx}, n) states and ({model.nu}, n) inputs")
        import numpy as np

        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise SpecError(path, f"--warm-start phase {ph.name!r}: holds NaN or inf values")
    return warm


def _run(args: argparse.Namespace) -> int:
    if args.schema:
        from tjff_ocp.ocp.spec import json_schema

        print(json.dumps(json_schema(), indent=2))
        return 0
    if not args.spec:
        raise SpecError("<command line>", "give a maneuver file (SPEC.yaml) or --schema")
    _watch_sigint()
    from tjff_ocp.plotting import PlotWorkers

    workers: list[PlotWorkers] = []
    try:
        return _solve(args, workers)
    finally:
        for w in workers:
            w.close()


def _solve(args: argparse.Namespace, workers: list) -> int:  # type: ignore[no-untyped-def]
    entered = time.perf_counter()
    from tjff_ocp.clock import command_start, elapsed, process_start
    from tjff_ocp.plotting import PlotWorkers
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.diagnose import maneuver_diagnosis_options
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.output import write_outputs
    from tjff_ocp.ocp.progress import Progress
    from tjff_ocp.ocp.solve import solve
    from tjff_ocp.outdir import OUTPUT_NAMES, check_out_dir
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines
    from tjff_ocp.params import load_vehicle

    spec_path = Path(args.spec)
    overrides = list(args.set) + ([f"solver.name={args.solver}"] if getattr(args, "solver", None) else [])
    out = check_out_dir(Path(args.out) if args.out else Path("out") / spec_path.stem, OUTPUT_NAMES["solve"],
                        getattr(args, "force", False))
    spec, vehicle_path = load_maneuver(spec_path, overrides)
    params = load_vehicle(vehicle_path)
    check_maneuver(spec, params, spec_path, load_lines(spec_path))  # contradictions: exit 2 before solving
    # the input is valid: the plot workers start now and import matplotlib on the second core while
    # this process builds and solves (a bad input never starts them)
    plotter = PlotWorkers(2 if spec.outputs.plots else 0)
    workers.append(plotter)
    model = build_model(params)
    warm = _load_warm_start(args.warm_start, spec, model) if args.warm_start else None
    try:
        built = build_problem(spec, model, params)
    except (ValueError, KeyError) as exc:
        raise SpecError(str(spec_path), str(exc).strip("'\"")) from None
    t = spec.transcription
    print(f"tjff-ocp solve {spec_path}: {len(spec.phases)} phases "
          f"({', '.join(f'{p.name}/{p.medium}' for p in spec.phases)}), {built.method}, "
          f"vehicle {vehicle_path.name}, solver {spec.solver.name}", file=sys.stderr, flush=True)
    ipopt_options = dict(spec.solver.ipopt)
    fatrop_options = dict(spec.solver.fatrop)
    budget = getattr(args, "time_budget", None)
    if budget is not None:  # FATROP has no wall-time option: the hard stop below covers it
        ipopt_options.setdefault("max_wall_time", float(budget))
    from tjff_ocp.cli import time_budget

    progress = Progress(log_path=out / "solver.log", raw=bool(getattr(args, "verbose", False)),
                        compact=not args.quiet, t_start=process_start())
    progress.note(f"set up in {elapsed():.2f} s (start-up, imports, model and problem)")
    t0 = time.perf_counter()
    try:
        with time_budget(None if budget is None else 2.0 * budget + 60.0):  # the hard stop (refinements, FATROP)
            kw = dict(guess=spec.solver.guess, ipopt_options=ipopt_options, solver=spec.solver.name,
                      fatrop_options=fatrop_options, resim_tol=t.resim_tol, refine=t.refine,
                      max_refinements=t.max_refinements, presolve=t.presolve_intervals, progress=progress,
                      diagnose=maneuver_diagnosis_options(spec, params, started=command_start(entered)),
                      warm_predictor=spec.solver.warm_predictor)
            guess_record: dict = {"source": "warm_start" if warm is not None else "cold"}
            if warm is None and spec.solver.guess_library and spec.solver.name == "ipopt":
                from tjff_ocp.ocp.library import solve_with_library  # the nearest solved neighbour, else cold

                from tjff_ocp.ocp.diagnose import first_solve_wall

                with first_solve_wall(kw["diagnose"]):  # the library's pre-solve ends at the verdict's wall points too
                    sol, guess_record = solve_with_library(built.problem, built.method,
                                                           candidates=spec.solver.guess_library_candidates, **kw)
            else:
                sol = solve(built.problem, built.method, warm_start=warm, **kw)
        wall = time.perf_counter() - t0
        progress.stage("write summary.json, trajectory.csv, solution.npz" +
                       (" and plots" if spec.outputs.plots else ""))
    finally:
        progress.close()
    # CasADi turns Ctrl-C inside IPOPT into the status NonIpopt_Exception_Thrown: say "interrupted"
    interrupted = str(getattr(sol, "ipopt_status", "")) == "NonIpopt_Exception_Thrown" and _sigint_seen()
    extra = {"spec": str(spec_path), "vehicle": str(vehicle_path), "overrides": overrides,
             "solver": spec.solver.name,
             "warm_start": args.warm_start, "guess": guess_record, "solve_wall_time_s": wall, "wall_time_s": elapsed(),
             "media": {p.name: p.medium for p in spec.phases}}
    if interrupted:
        extra.update(interrupted=True, status="interrupted")
    notes: list[str] = []
    files = write_outputs(sol, out, model, params, extra, spec.outputs.samples_per_interval, spec.outputs.plots,
                          plotter=plotter, before_wait=None if interrupted else lambda: notes.extend(_compile_later()))
    if interrupted:
        print(f"tjff-ocp solve: interrupted (Ctrl-C) after {elapsed():.1f} s; the last iterate is in {out}/solution.npz "
              "(not a solution)", file=sys.stderr)
        return 130
    print(sol.report(), file=sys.stderr)
    for note in notes:
        print(note, file=sys.stderr)
    print(f"wrote {len(files) + 1} files to {out}/ (summary.json, trajectory.csv, solution.npz"
          f"{', plots' if spec.outputs.plots else ''}, solver.log); wall time {elapsed():.1f} s since the start "
          f"(solve {wall:.1f} s)", file=sys.stderr)
    return 0 if sol.success else 1


def _compile_later() -> list[str]:
    """Once summary.json, trajectory.csv and solution.npz are written (while the plots are drawn): the
    problem's hot block functions missing from the compiled-code cache go to a background compiler
    (``TJFF_OCP_COMPILE=auto``, the default; docs/optimal_control.md, "Compiled blocks"), so that a later
    run of the same structure evaluates them as C. Returns the line to show (none if nothing started)."""
    from tjff_ocp.ocp import compiled

    try:
        job = compiled.compile_later()
    except Exception:  # noqa: BLE001 - an optional speed-up never costs the user the plots or the exit code
        return []
    if job is None:
        return []
    return [f"tjff-ocp solve: compiling this problem's block functions in the background into {job.parent} "
            "(nice 19; later runs of the same structure use them; TJFF_OCP_COMPILE=cached: never)"]


_SIGINT = {"seen": False}


def _sigint_seen() -> bool:
    """Whether Ctrl-C was pressed since :func:`_watch_sigint` was installed."""
    return _SIGINT["seen"]


def _watch_sigint() -> None:
    """Record Ctrl-C (and keep Python's KeyboardInterrupt, which CasADi uses to stop IPOPT)."""
    import signal

    def handler(signum, frame):  # type: ignore[no-untyped-def]
        _SIGINT["seen"] = True
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread
        pass
