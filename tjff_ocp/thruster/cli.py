"""``tjff-ocp fit-thruster``: identify a propulsion unit from a bench recording (section 5.1).

Usage::

    tjff-ocp fit-thruster BENCH.csv --medium water --out DIR [--force] [--tare] [--no-constant] ...
    tjff-ocp fit-thruster Log_2019-11-05.csv --medium air --out DIR          # RCbenchmark export
    tjff-ocp fit-thruster T200_table.csv --format table --medium water --out DIR
    python3 -m tjff_ocp.thruster.cli fit-thruster BENCH.csv --medium air --out DIR

Writes into ``DIR`` (created if needed; existing result files are only replaced with
``--force``): ``thruster_<medium>.yaml`` (vehicle-file fragment, only if the forward fit is
physical and has torque), ``fit.json``, ``steady_points.csv``, ``signals.png`` (time series
only), ``fit_thrust.png``, ``fit_torque.png`` (with torque).
Exits 0 on success; a refused fit is saved (``fit.json`` with ``status: refused``) and raised as
:class:`~tjff_ocp.errors.SolveError`, so the command exits non-zero.
"""
from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

from tjff_ocp.errors import SolveError, TjffError
from tjff_ocp.thruster import MEDIA
from tjff_ocp.thruster.bench import FORMATS, read_bench
from tjff_ocp.thruster.segments import SegmentOptions

# scipy, matplotlib and the vehicle schema are imported in run(), so that registering the
# subcommand (every start of the tjff-ocp command line) stays cheap.

__all__ = ["register", "run", "main", "output_names"]


def output_names(medium: str, plots: bool = True) -> list[str]:
    """Names of the files ``fit-thruster`` writes into its output directory."""
    names = [f"thruster_{medium}.yaml", "fit.json", "steady_points.csv"]
    return names + (["signals.png", "fit_thrust.png", "fit_torque.png"] if plots else [])


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0 (got {text})")
    return v


def _poles(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an even integer, got {text!r}") from None
    if v < 2 or v % 2:
        raise argparse.ArgumentTypeError(f"must be an even number >= 2 (magnets on the rotor), got {text}")
    return v


def _sign(text: str) -> float:
    if text not in ("1", "+1", "-1"):
        raise argparse.ArgumentTypeError(f"expected +1 or -1 (got {text!r})")
    return float(text)


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``fit-thruster`` subcommand to ``subparsers``.

    Parameters
    ----------
    subparsers
        From ``parser.add_subparsers()``.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser (``func`` is set to :func:`run`).
    """
    d = SegmentOptions()
    p = subparsers.add_parser(
        "fit-thruster", help="fit thrust and torque curves (eqs. 30-31) to bench data (paper section 5.1)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "Identify T(omega) [N] and Q(omega) [N m] of one propulsion unit (omega = propeller speed [rad/s]) "
            "from a throttle-step bench recording or a table of steady points: zero-phase low-pass filter where "
            "the sample rate allows it, steady segments, forward and reverse quadratic fits with 95% confidence "
            "intervals, MAPE (eq. 34) for throttle up and down. Formats (time series, RCbenchmark/Tyto exports, "
            "steady-point tables), units and refusals: docs/thruster_identification.md.", width=90),
        epilog="example:\n"
               "  tjff-ocp fit-thruster bench_water.csv --medium water --out results/unit1_water --tare\n"
               "  tjff-ocp fit-thruster Log_2019-11-05_171350.csv --medium air --out results/t7056\n"
               "      (RCbenchmark export: Thrust (gf), Torque (N·m), Motor Electrical Speed (RPM))\n"
               "  tjff-ocp fit-thruster t200.csv --format table --medium water --out results/t200\n"
               "      (one row per steady point: PWM (us), RPM, Force (kgf); no torque)")
    p.add_argument("bench", metavar="BENCH.csv", help="bench file: a time series (t [s], omega [rad/s] or "
                   "RPM, thrust [N] or gf/kgf/lbf, optional torque [N m], throttle), an RCbenchmark export, "
                   "or a steady-point table (no time column)")
    p.add_argument("--medium", required=True, choices=MEDIA, help="medium of the recording")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if needed)")
    p.add_argument("--force", action="store_true", help="replace result files already in DIR")
    p.add_argument("--format", dest="fmt", choices=FORMATS, default="auto",
                   help="file layout: 'timeseries' (a time column; each sensor fills its own rows), 'rcbench' "
                        "(an RCbenchmark/Tyto export), 'table' (one row per steady point), 'auto' (default: a "
                        "time column means a time series, else a table)")
    p.add_argument("--poles", type=_poles, default=None, metavar="N",
                   help="motor magnet poles, when the speed comes from an electrical-speed column holding "
                        "commutation rpm (divided by N/2). Default: the column is taken as mechanical rpm, as "
                        "the RCbenchmark software writes it after applying the poles set in its setup")
    p.add_argument("--speed", choices=("auto", "omega", "optical", "electrical"), default="auto",
                   help="speed column when several exist (default: omega, else a non-zero optical column, "
                        "else electrical)")
    p.add_argument("--branches", choices=("both", "forward", "reverse"), default="both",
                   help="curves to fit: forward (speed > 0), reverse (speed < 0, negative thrust) or both "
                        "(default; each branch present is fitted separately)")
    p.add_argument("--no-constant", action="store_true",
                   help="fit without the constant terms K_t3, K_q3 (fixed at 0)")
    p.add_argument("--tare", action="store_true",
                   help="subtract the mean force/torque of the rest segments (rotor stopped) before fitting")
    p.add_argument("--offset-tol", type=_positive, default=0.05, metavar="FRAC",
                   help="refuse a significant constant term larger than FRAC of the largest fitted value "
                        "(default 0.05)")
    p.add_argument("--max-ci", type=_positive, default=0.5, metavar="FRAC",
                   help="refuse a fit whose K_t1 (or K_q1) 95%% interval half-width exceeds FRAC of its value "
                        "(default 0.5)")
    p.add_argument("--level-tol", type=_positive, default=0.02, metavar="FRAC",
                   help="speeds closer than FRAC of the top speed are one level; fewer than 3 levels (4 with "
                        "the constant term) are refused (default 0.02)")
    p.add_argument("--gear-ratio", type=_positive, default=1.0, metavar="R",
                   help="measured speed / propeller speed, if the sensor is on the motor side (default 1)")
    p.add_argument("--thrust-sign", type=_sign, default=1.0, metavar="+1|-1",
                   help="multiply the thrust channel (sensor axis against the thrust)")
    p.add_argument("--torque-sign", type=_sign, default=1.0, metavar="+1|-1",
                   help="multiply the torque channel (sensor axis against the reaction torque)")
    p.add_argument("--f-pass", type=_positive, default=10.0, metavar="HZ", help="filter pass band edge (default 10)")
    p.add_argument("--f-stop", type=_positive, default=40.0, metavar="HZ",
                   help="filter stop band edge (default 40); a channel sampled at or below 2 x HZ (a 5-10 Hz load "
                        "cell) is not filtered: its samples are averaged over each steady segment")
    p.add_argument("--window", type=_positive, default=d.window, metavar="S",
                   help=f"steady-state test window (default {d.window} s; widened to 6 samples of the slowest stream)")
    p.add_argument("--min-duration", type=_positive, default=d.min_duration, metavar="S",
                   help=f"shortest steady segment (default {d.min_duration} s)")
    p.add_argument("--trim", type=float, default=d.trim, metavar="S",
                   help=f"trimmed at both ends of a steady segment (default {d.trim} s)")
    p.add_argument("--rel-tol", type=_positive, default=d.rel_tol, metavar="FRAC",
                   help=f"allowed change within the window relative to the level (default {d.rel_tol})")
    p.add_argument("--range-tol", type=_positive, default=d.range_tol, metavar="FRAC",
                   help=f"allowed change relative to the signal's full range (default {d.range_tol})")
    p.add_argument("--rest-frac", type=_positive, default=d.rest_frac, metavar="FRAC",
                   help=f"segments slower than FRAC of the fastest are rest, not fitted (default {d.rest_frac})")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    p.set_defaults(func=run)
    return p


def _check_args(args: argparse.Namespace) -> None:
    if args.trim < 0:
        raise TjffError(f"--trim must be >= 0 (got {args.trim})")
    if not args.f_pass < args.f_stop:
        raise TjffError(f"--f-pass ({args.f_pass} Hz) must be below --f-stop ({args.f_stop} Hz)")


def _options(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """Build :class:`~tjff_ocp.thruster.pipeline.IdentifyOptions` from the arguments."""
    from tjff_ocp.thruster.pipeline import IdentifyOptions

    seg = SegmentOptions(window=args.window, min_duration=args.min_duration, trim=args.trim,
                         rel_tol=args.rel_tol, range_tol=args.range_tol, rest_frac=args.rest_frac)
    return IdentifyOptions(f_pass=args.f_pass, f_stop=args.f_stop, segments=seg, constant=not args.no_constant,
                           offset_tol=args.offset_tol, tare=args.tare, thrust_sign=args.thrust_sign,
                           torque_sign=args.torque_sign, max_ci=args.max_ci, level_tol=args.level_tol,
                           branches=args.branches)


def _table(ident) -> str:  # type: ignore[no-untyped-def]
    """Per branch: the MAPE table (as the paper's Table 2) and the coefficients with their intervals."""
    def pct(x: float) -> str:
        return "n/a" if x != x else f"{x:.2f} %"

    lines: list[str] = []
    for br, fit in ident.fits.items():
        lines += [f"{br} curve ({sum(fit.n_points.values())} steady points, {fit.n_levels} speed levels)",
                  "MAPE (eq. 34)      throttle up   throttle down"]
        for q in ("thrust", "torque"):
            if getattr(fit, q) is None:
                lines.append(f"{q:<18} not identified (no torque column)")
            else:
                lines.append(f"{q:<18} {pct(fit.mape[q]['up']):>11}   {pct(fit.mape[q]['down']):>13}")
        for pf in fit.curves:
            for i in range(3):
                if pf.free[i]:
                    lo, hi = pf.ci95[i]
                    lines.append(f"{pf.symbol}{i + 1} = {pf.coef[i]:.5g} {pf.coef_units[i]}  (95% CI {lo:.4g} .. {hi:.4g})")
                else:
                    lines.append(f"{pf.symbol}{i + 1} = 0 {pf.coef_units[i]}  (fixed)")
        lines.append(f"valid for omega in [{fit.omega_min:.4g}, {fit.omega_max:.4g}] rad/s")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run ``fit-thruster`` with parsed arguments; return the exit code (0 on success).

    Raises
    ------
    TjffError
        Bad input (:class:`~tjff_ocp.errors.DataError`), existing outputs without ``--force``,
        or a refused fit (:class:`~tjff_ocp.errors.SolveError`, after the results are saved).
    """
    def say(msg: str) -> None:
        if not args.quiet:
            print(f"fit-thruster: {msg}", file=sys.stderr, flush=True)

    _check_args(args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise TjffError(f"{out}: --out must be a directory (it is a file)")
    names = output_names(args.medium, plots=not args.no_plots)
    existing = [n for n in names if (out / n).exists()]
    if existing and not args.force:
        raise TjffError(f"{out / existing[0]}: exists; pass --force to replace the results in {out} "
                        "or choose another --out")
    say(f"reading {args.bench}")
    bench = read_bench(args.bench, fmt=args.fmt, gear_ratio=args.gear_ratio, poles=args.poles, speed=args.speed)
    for n in bench.notes:
        say(f"note: {n}")
    options = _options(args)
    from tjff_ocp.thruster.pipeline import identify
    from tjff_ocp.thruster.report import write_fragment, write_steady_points, write_summary

    ident = identify(bench, args.medium, options, progress=say)
    out.mkdir(parents=True, exist_ok=True)
    written = [out / "steady_points.csv", out / "fit.json"]
    write_steady_points(ident, written[0])
    write_summary(ident, options, written[1])
    if not args.no_plots:
        from tjff_ocp.thruster.plots import save_plots  # matplotlib only when plotting
        say("plotting")
        written += save_plots(ident, out)
    stale = out / f"thruster_{args.medium}.yaml"
    if not ident.ok:
        note = f"; the existing {stale.name} is from an earlier run" if stale.exists() else ""
        raise SolveError(f"{args.bench}: thruster fit refused ({'; '.join(ident.problems)}); "
                         f"details in {out / 'fit.json'}{note}")
    print(_table(ident))
    if "forward" in ident.fits and ident.has_torque:
        write_fragment(ident, stale)
        written.append(stale)
    else:
        why = ("torque not identified (no torque column)" if not ident.has_torque else
               "no forward curve (all thrust negative: --thrust-sign -1 if the load cell points against the thrust)")
        note = f"; the existing {stale.name} is from an earlier run" if stale.exists() else ""
        print(f"no vehicle-file fragment written: {why}; the vehicle file needs K_t and K_q "
              f"(the coefficients are in {out / 'fit.json'}){note}")
    print(f"wrote {', '.join(str(p) for p in written)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python3 -m tjff_ocp.thruster.cli fit-thruster ...``)."""
    parser = argparse.ArgumentParser(prog="tjff-ocp")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except TjffError as err:
        print(f"tjff-ocp fit-thruster: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
