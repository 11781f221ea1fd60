"""The ``tjff-ocp`` command line: ``simulate``, ``solve``, ``linearize``, ``identify``, ``evaluate``,
``synth`` and ``fit-thruster``.

Every subcommand module exposes ``register(subparsers)`` (light: the solvers are imported only when
a command runs, so ``--help`` answers at once). One error path for every command
(``docs/errors.md``):

- a user error (:class:`~tjff_ocp.errors.TjffError`, or a bad argument) prints one line on stderr,
  ``tjff-ocp CMD: error: FILE[:LINE]: KEY.PATH: what was expected (got ...)``, and exits 2 for bad
  input, 1 for a run that did not succeed (its exit code);
- Ctrl-C prints ``tjff-ocp CMD: interrupted`` and exits 130;
- anything unexpected prints one line naming a saved traceback log and exits 1, never a raw
  traceback on the terminal;
- every command takes ``--time-budget SECONDS`` (a wall-clock limit: the run ends with a one-line
  error, exit 1, and what it could save) and, where it writes files, ``--force`` (replace result
  files already in the output folder; without it the run refuses, see :mod:`tjff_ocp.outdir`).
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from tjff_ocp.errors import BudgetExceeded, SimulationError, TjffError

__all__ = ["main", "console_main", "build_parser", "SUBCOMMAND_MODULES", "COMMAND_MODULES", "EXAMPLES"]

#: Subcommand modules, each with ``register(subparsers)``.
SUBCOMMAND_MODULES = (
    "tjff_ocp.ocp.cli",
    "tjff_ocp.control.cli",
    "tjff_ocp.ident.cli",
    "tjff_ocp.thruster.cli",
    "tjff_ocp.study.cli",
)

#: The module that registers each command (``None``: defined here). ``main`` registers only the
#: command it runs (the other modules' imports, e.g. the log readers of ``identify``, cost tenths
#: of a second at every start); ``--help``, an unknown command and :func:`build_parser` without
#: arguments register them all.
COMMAND_MODULES: dict[str, str | None] = {
    "simulate": None,
    "solve": "tjff_ocp.ocp.cli",
    "linearize": "tjff_ocp.control.cli",
    "identify": "tjff_ocp.ident.cli",
    "evaluate": "tjff_ocp.ident.cli",
    "synth": "tjff_ocp.ident.cli",
    "inspect": "tjff_ocp.ident.cli",
    "fit-thruster": "tjff_ocp.thruster.cli",
    "study": "tjff_ocp.study.cli",
}

#: Exit codes: bad input, a run that did not succeed, Ctrl-C.
EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED = 2, 1, 130

#: File format, units and an example of every command, shown at the end of its ``--help``
#: (a subcommand may give its own ``epilog`` instead).
EXAMPLES: dict[str, str] = {
    "simulate": (
        "file format: a simulation YAML (docs/quickstart.md; problems/simulate_float.yaml): vehicle, duration [s], "
        "sample_time [s], initial state (position_n [m], attitude_deg, velocity_b [m/s], rates_b_deg_s, "
        "tilt_deg), controls (t [s], omega [rad/s], tilt_rate_deg_s).\n"
        "writes: simulation.csv (units in the header), summary.json, 5 PNG plots.\n"
        "example:\n  tjff-ocp simulate problems/simulate_float.yaml --out out/float"),
    "solve": (
        "file format: a maneuver YAML (docs/maneuver_files.md; JSON Schema: tjff-ocp solve --schema): phases with "
        "medium, duration [s], depth/altitude [m], angles in *_deg keys, rotor speeds [rad/s]; objective; "
        "transcription; solver options (IPOPT's or FATROP's own names, checked).\n"
        "writes: summary.json, trajectory.csv, solution.npz, PNG plots; exit 0 solved, 1 not solved, 2 bad input.\n"
        "example:\n  tjff-ocp solve problems/water_exit.yaml --out out/water_exit "
        "--set phases.breach.duration.min=0.2 --time-budget 600"),
    "linearize": (
        "file format: a controller YAML (docs/control.md; problems/hover_underwater.yaml): vehicle, trim "
        "(mode, depth [m], ...), lqr weights (max_deviation in SI units, *_deg keys in degrees), closed_loop "
        "(perturbation, duration [s]).\n"
        "writes: lqr.json, closed_loop.csv.\n"
        "example:\n  tjff-ocp linearize problems/hover_underwater.yaml --out out/hover"),
    "identify": (
        "file format: a data CSV (docs/identification.md; header 'name [unit]': t [s], omega_1..4 [rad/s], "
        "beta_1..4 [rad], phi/theta/psi [rad], x,y,z [m], u,v,w [m/s], p,q,r [rad/s], ax,ay,az [m/s^2]), or a "
        "log read through a topic map: a PX4 ULog (.ulg), an ArduPilot DataFlash log (.BIN, e.g. ArduSub) "
        "or a MAVLink telemetry log (.tlog); a log is recognised by its first bytes (tjff-ocp inspect LOG shows "
        "what it holds; docs/real_logs.md).\n"
        "writes: report.json, report.md, errors_before/after.csv, plots, vehicle_augmented.yaml.\n"
        "example:\n  tjff-ocp synth --effect current --out data/cur.csv\n"
        "  tjff-ocp identify data/cur.csv --out out/ident --time-budget 1800"),
    "evaluate": (
        "file format: a data CSV or a log (.ulg, .BIN, .tlog) as for identify (SI units, radians) and a vehicle YAML "
        "(problems/vehicles/tjff.yaml; every value with its unit).\n"
        "writes: errors.csv and errors.json (per channel: RMSE in the channel's unit and fit in % of the free "
        "run and of the k-step prediction over --horizon seconds, noise floor); stdout shows the same table.\n"
        "example:\n  tjff-ocp evaluate data/cur.csv --vehicle problems/vehicles/tjff.yaml --out out/eval"),
    "synth": (
        "writes: DATA.csv (the identification CSV format, SI units, radians) and DATA.csv.truth.json (the "
        "injected effects and their equivalent parameter values); refuses to replace either without --force.\n"
        "example:\n  tjff-ocp synth --effect current=0.1,0,0 --effect rotor_lag --duration 30 --rate 50 "
        "--out data/cur.csv"),
    "fit-thruster": (
        "file format: a bench CSV (docs/thruster_identification.md): t [s], omega [rad/s], thrust [N], "
        "torque [N m], optional t_omega [s], throttle [-].\n"
        "writes: thruster_<medium>.yaml, fit.json, steady_points.csv, 3 PNG plots.\n"
        "example:\n  tjff-ocp fit-thruster bench.csv --medium water --out out/bench_water"),
}


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line: ``tjff-ocp CMD: error: ... (see --help)``."""

    def error(self, message: str) -> None:  # type: ignore[override]
        message = " ".join(message.split())
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _VersionAction(argparse.Action):
    """``--version``: looks the installed version up only when asked (``importlib.metadata`` costs
    ~0.05-0.2 s at every start otherwise)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,  # type: ignore[no-untyped-def]
                 help="show program's version number and exit"):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):  # type: ignore[no-untyped-def]
        print(f"tjff-ocp {_version()}", file=sys.stdout)
        parser.exit()


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("tjff-ocp")
    except Exception:  # noqa: BLE001 - not installed: the source tree's version
        return "0.1.0"


def _run_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from tjff_ocp.model import build_model
    from tjff_ocp.outdir import OUTPUT_NAMES, check_out_dir
    from tjff_ocp.params import load_vehicle
    from tjff_ocp.plotting import plot_all
    from tjff_ocp.results import write_json
    from tjff_ocp.sim_spec import load_simulation_spec
    from tjff_ocp.simulate import simulate

    out = check_out_dir(args.out, OUTPUT_NAMES["simulate"], args.force)
    spec, vehicle_path = load_simulation_spec(args.spec)
    params = load_vehicle(vehicle_path)
    spec.check_vehicle(params, args.spec)
    model = build_model(params)
    t = spec.time_grid()
    print(f"simulating {args.spec}: {spec.duration:g} s, {t.size} samples, vehicle {vehicle_path.name}", file=sys.stderr)
    res = simulate(model, spec.x0(model.state_names), spec.control_samples(t), t,
                   outputs=("submerged_fraction", "buoyancy", "thrust"))
    out.mkdir(parents=True, exist_ok=True)
    res.to_csv(out / "simulation.csv")
    write_json(out / "summary.json", {
        "status": "success" if res.success else "failed", "message": res.message, "spec": str(args.spec),
        "vehicle": str(vehicle_path), "duration_s": float(t[-1]), "samples": int(t.size), "rhs_evaluations": res.nfev,
        "final_state": dict(zip(model.state_names, res.x[:, -1])),
    })
    if not res.success:
        raise SimulationError(f"simulation of {args.spec} failed: {res.message} (partial results in {out})")
    plot_all(res.t, res.x, res.u, model.state_names, model.input_names, out, params.z_surface, params.hull_height,
             (params.tilt_min, params.tilt_max))
    z = res["z_n"]
    print(f"done: final depth {z[-1]:.3f} m, max |roll| {np.rad2deg(np.abs(res['phi']).max()):.1f} deg; "
          f"wrote {out}/simulation.csv, summary.json and 5 plots", file=sys.stderr)
    return 0


def _add_common_options(sub: argparse._SubParsersAction) -> None:
    """``--time-budget`` for every command, ``--force`` where it writes, examples in every --help."""
    from tjff_ocp.limits import argtype

    for name, p in sub.choices.items():
        opts = p._option_string_actions
        if "--time-budget" not in opts:
            p.add_argument("--time-budget", type=argtype("time_budget"), default=None, metavar="SECONDS",
                           help="wall-clock budget [s]: when it runs out the run stops with a one-line error "
                                "(exit 1), keeping what it could save")
            p.set_defaults(_generic_budget=True)
        if "--force" not in opts and "--out" in opts:
            p.add_argument("--force", action="store_true",
                           help="replace result files already in the output folder (default: refuse)")
        if p.epilog is None and name in EXAMPLES:
            p.epilog = EXAMPLES[name]
            p.formatter_class = argparse.RawDescriptionHelpFormatter


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every available subcommand (registration imports no solver).

    ``only``: a command name of :data:`COMMAND_MODULES`; register just the module that defines it
    (what :func:`main` does for the command it runs)."""
    parser = _Parser(
        prog="tjff-ocp",
        description="Optimal control, trajectory planning and identification for the TJ-FlyingFish "
                    "aerial-aquatic quadrotor. Errors, exit codes, --force and --time-budget: docs/errors.md.")
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim = sub.add_parser("simulate", help="simulate a vehicle under piecewise-constant controls from a YAML spec",
                         description="Simulate the vehicle model under piecewise-constant controls (adaptive "
                                     "DOP853 integration) from a simulation YAML file.")
    sim.add_argument("spec", help="simulation YAML file, e.g. problems/simulate_float.yaml")
    sim.add_argument("--out", required=True, help="output folder (CSV, JSON summary, PNG plots)")
    sim.set_defaults(func=_run_simulate)
    modules = SUBCOMMAND_MODULES if only is None else tuple(m for m in (COMMAND_MODULES.get(only),) if m)
    for name in modules:
        try:
            module = _import_registration(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and name.startswith(exc.name):
                continue  # subpackage not installed in this checkout
            raise
        if module is None:
            continue
        module.register(sub)
    _add_common_options(sub)
    return parser


def _import_registration(name: str):  # type: ignore[no-untyped-def]
    """Import a subcommand module without running its package's ``__init__`` (which imports the
    solvers for its public API): the module itself imports only argparse-level code at the top and
    its heavy parts when the command runs. Modules outside this package are imported normally.
    Returns None if the module's file does not exist in this checkout."""
    if name in sys.modules:
        return sys.modules[name]
    parts = name.split(".")
    if parts[0] != __package__ or len(parts) < 3 or ".".join(parts[:-1]) in sys.modules:
        return importlib.import_module(name)
    path = Path(__file__).resolve().parent.joinpath(*parts[1:]).with_suffix(".py")
    if not path.is_file():
        return None
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)  # type: ignore[union-attr]
    except BaseException:
        del sys.modules[name]
        raise
    return module


class _Budget:
    """Raise :class:`BudgetExceeded` in the main thread after ``seconds`` (SIGALRM timer)."""

    def __init__(self, seconds: float):
        self.seconds = seconds

    def _fire(self, signum, frame):  # type: ignore[no-untyped-def]
        raise BudgetExceeded(f"--time-budget: the wall-clock budget of {self.seconds:g} s ran out; "
                             "the run was stopped (files already written are kept)")


@contextmanager
def time_budget(seconds: float | None) -> Iterator[None]:
    """Context in which the run is stopped by :class:`BudgetExceeded` after ``seconds`` (None: no limit).

    Uses a SIGALRM interval timer, so only in the main thread on POSIX; elsewhere it does nothing.
    """
    usable = seconds is not None and hasattr(signal, "setitimer") and \
        threading.current_thread() is threading.main_thread()
    if not usable:
        yield
        return
    old = signal.signal(signal.SIGALRM, _Budget(float(seconds))._fire)  # type: ignore[arg-type]
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


def _watch_interrupts(seen: dict[str, bool]):  # type: ignore[no-untyped-def]
    """Install a SIGINT handler that remembers Ctrl-C in ``seen`` and raises KeyboardInterrupt as
    usual, so an interrupt that an extension module swallows or garbles is still reported (main
    thread only)."""

    def handler(signum, frame):  # type: ignore[no-untyped-def]
        seen["interrupted"] = True
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        try:
            return signal.signal(signal.SIGINT, handler)  # the previous handler
        except ValueError:
            pass
    return None


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _save_traceback(args: argparse.Namespace | None, command: str) -> Path | None:
    """Write the current exception's traceback to the output folder (if it is one) or a temp file."""
    text = f"tjff-ocp {command} {' '.join(sys.argv[1:])}\n{time.strftime('%Y-%m-%d %H:%M:%S')}\n\n" + \
        traceback.format_exc()
    out = getattr(args, "out", None)
    candidates = []
    if out and Path(out).is_dir():
        candidates.append(Path(out) / f"tjff-ocp-{command}-error.log")
    fd, tmp = tempfile.mkstemp(prefix=f"tjff-ocp-{command}-", suffix=".log")
    os.close(fd)
    candidates.append(Path(tmp))
    for path in candidates:
        try:
            path.write_text(text)
            if path != Path(tmp):
                os.unlink(tmp)
            return path
        except OSError:
            continue
    return None


def _command_of(argv: list[str]) -> str | None:
    """The command ``argv`` runs, if its first word is a known command (``--help`` and an unknown
    word get the full parser)."""
    if argv and argv[0] in COMMAND_MODULES:
        return argv[0]
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tjff-ocp`` console script; returns the exit code."""
    command = "?"
    args: argparse.Namespace | None = None
    seen = {"interrupted": False}
    try:
        only = _command_of(sys.argv[1:] if argv is None else argv)
        parser = build_parser(only) if only else build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help, --version, or a one-line argument error
            return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_BAD_INPUT
        command = args.command
        budget = args.time_budget if getattr(args, "_generic_budget", False) else None
        previous = _watch_interrupts(seen)
        try:
            with time_budget(budget):
                code = int(args.func(args) or 0)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        if seen["interrupted"] and code == 0:  # a Ctrl-C swallowed by an extension (CasADi evaluations)
            print(f"tjff-ocp {command}: interrupted (Ctrl-C; the run went on to its end, its files are written)",
                  file=sys.stderr)
            return EXIT_INTERRUPTED
        return code
    except TjffError as err:
        print(f"tjff-ocp {command}: error: {_one_line(err)}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"tjff-ocp{'' if command == '?' else ' ' + command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print(f"tjff-ocp {command}: error: out of memory (the inputs ask for more than this machine has; "
              "see docs/errors.md for the limits)", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:  # noqa: BLE001 - the last resort: one line and a saved traceback
        if seen["interrupted"]:  # Ctrl-C inside an extension surfaces as e.g. SystemError
            print(f"tjff-ocp {command}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        log = _save_traceback(args, command)
        where = f"; traceback saved in {log}" if log else ""
        print(f"tjff-ocp {command}: internal error: {type(exc).__name__}: {_one_line(exc)[:200]}{where} "
              "(please report it)", file=sys.stderr)
        return EXIT_FAILED


def console_main() -> None:
    """The console script: :func:`main`, then the exit handlers (``atexit``), then the process ends
    without tearing the interpreter down. Freeing the symbolic graphs, the solver instances and
    every module one by one took 0.05-0.1 s of CPU (0.5 s wall on a loaded machine) after the last
    line was printed; the operating system reclaims the memory at once."""
    code = main()
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


if __name__ == "__main__":
    console_main()
