"""Subcommands ``identify``, ``evaluate`` and ``synth`` of the ``tjff-ocp`` command line."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tjff_ocp.errors import DataError, UsageError
from tjff_ocp.limits import argtype

__all__ = ["register", "load_data", "SYNTH_EFFECTS"]

#: The effect names of ``synth --effect`` (``tjff_ocp.ident.synth.EFFECTS``, repeated here so that
#: ``--help`` does not import the simulator; tests/cli/test_help.py checks they agree).
SYNTH_EFFECTS = ("current", "rotor_lag", "servo_lag", "cg_offset", "buoyancy", "coupled_damping", "inflow_loss",
                 "surface_loss", "cg_height", "wave")


def load_data(path: str, verbose: bool = True, args: argparse.Namespace | None = None, params=None):  # type: ignore[no-untyped-def]
    """Load a record as a :class:`~tjff_ocp.ident.data.Dataset`: a PX4 ULog, ArduPilot DataFlash or
    MAVLink tlog (recognised by its first bytes, read through a topic map with the import options
    of ``args``), else the identification CSV; refuse data whose units do not fit the header (see
    :func:`check_units`, with the vehicle ``params`` or the shipped one)."""
    from tjff_ocp.ident.data import read_data_csv
    from tjff_ocp.ident.logfile import open_log, sniff_format

    try:
        sniff_format(path)
    except DataError:
        if Path(path).suffix.lower() in (".ulg", ".bin", ".tlog", ".log"):
            raise               # named as a log but not one: "not a ULog/DataFlash/MAVLink file"
        try:
            raw = read_data_csv(path, verbose=verbose)
        except DataError as err:
            if _thrust_stand_header(path):
                raise DataError(err.path, f"{err.message}; this looks like a thrust-stand export (thrust and torque "
                                          "columns), not an identification record: fit it with tjff-ocp fit-thruster "
                                          "FILE --medium air|water (docs/thruster_identification.md)",
                                key=err.key, line=err.line) from None
            raise
        ds = select_channels(raw, getattr(args, "channels", None))
        check_units(ds, params)
        return ds
    from tjff_ocp.ident.inspect import import_options
    from tjff_ocp.ident.topicmap import ImportOptions, build_dataset, load_topic_map
    log = open_log(path)
    opts = import_options(args) if args is not None and hasattr(args, "omega_max") else ImportOptions()
    ds = build_dataset(log, load_topic_map(getattr(args, "topic_map", None), log.format), opts, verbose=verbose)
    ds = select_channels(ds, getattr(args, "channels", None))
    check_units(ds, params, from_log=True, omega_max=opts.omega_max)
    return ds


def _thrust_stand_header(path: str) -> bool:
    """The first line of ``path`` names a thrust column and a torque, ESC or motor-speed column (an
    RCbenchmark / Tyto export or a bench CSV of ``fit-thruster``), with no identification column."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096).decode("utf-8", errors="replace").lstrip("\ufeff").splitlines()
    except OSError:
        return False
    names = [c.split("[")[0].split("(")[0].strip().lower() for c in (head[0].split(",") if head else [])]
    return any(n.startswith("thrust") for n in names) and \
        any(n.startswith(("torque", "esc signal", "motor electrical speed", "motor optical speed", "omega"))
            for n in names) and not any(n in ("phi", "theta", "psi", "omega_1") for n in names)


def select_channels(ds, channels: str | None):
    """Keep only the comma-separated output ``channels`` (``None``: all)."""
    if not channels:
        return ds
    want = [c.strip() for c in channels.split(",") if c.strip()]
    bad = [c for c in want if c not in ds.output_names]
    if bad or not want:
        raise DataError("--channels", f"not in the data: {', '.join(bad) or '(none given)'}; the data have "
                                      f"{', '.join(ds.output_names)}", key=bad[0] if bad else None)
    return ds.select([c for c in ds.output_names if c in want])


#: Longest sample interval of a record usable for identification [s] (2 Hz; 20 "seconds" or the
#: 1 "second" of a 1 kHz log are milliseconds).
MAX_SAMPLE_INTERVAL = 0.5


def check_units(ds, params=None, from_log: bool = False,  # type: ignore[no-untyped-def]
                omega_max: float | None = None) -> None:
    """Refuse a record whose numbers do not fit its header's units.

    - a median sample interval above :data:`MAX_SAMPLE_INTERVAL` (time in ms under ``[s]``);
    - rotor speeds beyond the gear's range by more than 50 % (the water gear for a record whose
      median depth is under the surface, else the fastest gear): rpm under ``[rad/s]`` are 9.55
      times too large;
    - an output channel that never changes (a stuck sensor).

    ``from_log``: the rotor speeds come from a log's command through the declared calibration
    (``--omega-max``, the topic map's ``rotor_speed``), so that is what the message points to;
    ``omega_max``: the declared linear calibration, if any: rotors resting at half of it (a PWM of
    1500 us, the neutral of a bidirectional thruster) add that hint.

    Raises
    ------
    DataError
        naming the file, the column and what was expected.
    """
    import numpy as np

    from tjff_ocp.params import load_vehicle

    dt = float(np.median(np.diff(ds.t)))
    if dt > MAX_SAMPLE_INTERVAL:
        raise DataError(ds.source, f"median sample interval {dt:.4g} s; expected at most {MAX_SAMPLE_INTERVAL:g} s "
                                   "(time in ms under a [s] header?)", key="t")
    params = params if params is not None else load_vehicle()
    top = max(params.thruster_water.omega_max, params.thruster_air.omega_max)
    gear = "fastest gear"
    if "z" in ds.output_names and np.median(ds.outputs[list(ds.output_names).index("z")]) > params.z_surface:
        top, gear = params.thruster_water.omega_max, "water gear"  # a record under water: the water gear
    w = ds.inputs[:4]
    if np.max(np.abs(w)) > 1.5 * top:
        i = int(np.argmax(np.max(np.abs(w), axis=1)))
        hint = ("the log's rotor command through the declared calibration (--omega-max, or rotor_speed in the topic "
                "map) gives that: declare this vehicle's own calibration, or give the vehicle file that flew it "
                "(--vehicle)") if from_log else "rpm under a [rad/s] header? (divide by 9.549)"
        if from_log and omega_max and abs(float(np.median(w)) / omega_max - 0.5) < 0.03:
            hint += ("; the command sits at mid-range (PWM about 1500 us): if the thrusters are bidirectional (an "
                     "ROV's), that is their neutral and a linear 0..omega_max calibration does not fit them: declare "
                     "a table with zero speed there (rotor_speed: {table: ...}, docs/real_logs.md)")
        raise DataError(ds.source, f"rotor speed up to {np.max(np.abs(w[i])):.6g} rad/s, beyond the vehicle's {gear} "
                                   f"(at most {top:g} rad/s); {hint}", key=f"omega_{i + 1}")
    stuck = [name for k, name in enumerate(ds.output_names) if np.ptp(ds.outputs[k]) == 0.0]
    if stuck and from_log:      # a log: the channels come from the topic map, --channels leaves them out
        rest = [n for n in ds.output_names if n not in stuck]
        raise DataError(ds.source, f"the {', '.join(stuck)} channel(s) constant over the whole record (no source for "
                                   f"them in the log, e.g. an estimator without a position fix?): leave them out, "
                                   f"--channels {','.join(rest)}", key=stuck[0])
    for k, name in enumerate(ds.output_names):
        if np.ptp(ds.outputs[k]) == 0.0:
            raise DataError(ds.source, f"the {name} channel is constant ({ds.outputs[k][0]:.6g}) over the whole record: "
                                       "a stuck sensor? remove the column or fix the record", key=name)


def _prepare(ds, fit_rate: float):
    import numpy as np

    from tjff_ocp.ident.data import dataset_noise_floor, decimate
    if not fit_rate > 0:
        raise DataError("--fit-rate", f"must be positive (got {fit_rate})")
    # the noise floor on each channel's own measured samples (native rate), before decimation
    sigma = dataset_noise_floor(ds)
    bad = [c for c, s in zip(ds.output_names, sigma) if not np.isfinite(s) or s <= 0]
    if bad:
        rest = ",".join(c for c in ds.output_names if c not in bad)
        raise DataError(ds.source, f"no noise floor for {', '.join(bad)}: too few distinct measured samples "
                                   f"(a channel held constant or quantized away?)"
                                   f"{f'; leave them out: --channels {rest}' if rest else ''}", key=bad[0])
    q = max(1, int(round((1.0 / ds.dt) / fit_rate)))
    return decimate(ds, q), sigma


#: Share of ``--time-budget`` kept for writing the report and plots after the loop (at least 1 s, at most 10 s).
REPORT_RESERVE = 0.1


def _run_identify(args: argparse.Namespace) -> int:
    import time

    t_cmd = time.time()
    from tjff_ocp.ident.pipeline import DEFAULT_FREE, IdentOptions, identify
    from tjff_ocp.ident.report import write_report
    from tjff_ocp.outdir import OUTPUT_NAMES, check_out_dir
    from tjff_ocp.params import load_vehicle

    out = check_out_dir(args.out, OUTPUT_NAMES["identify"], getattr(args, "force", False))
    params = load_vehicle(args.vehicle)
    ds = load_data(args.data, args=args, params=params)
    ds, sigma = _prepare(ds, args.fit_rate)
    free = tuple(s for s in args.fit.split(",") if s) if args.fit else DEFAULT_FREE
    budget = None
    if args.time_budget is not None:
        # the budget is the whole command's: what loading took is spent, and the report needs its share
        reserve = min(max(REPORT_RESERVE * args.time_budget, 1.0), 10.0)
        budget = max(args.time_budget - (time.time() - t_cmd) - reserve, 0.0)
    opts = IdentOptions(free=free, holdout=args.holdout, max_effects=args.max_effects, acceptance=args.acceptance,
                        time_budget=budget, screen=args.screen_static, stop_implausible_base=args.screen_static)
    res = identify(ds, params, opts, sigma=sigma, verbose=True)
    files = write_report(out, res, str(args.data), args.vehicle)
    print(f"identify: verdict {res.verdict}; wrote {', '.join(str(f) for f in files.values())}")
    for a in res.accepted:
        if a.get("varying_during_record"):
            print(f"identify: {a['name']}: {a['varying_during_record']['note']}")
    if res.not_observable and not res.failed:
        print("identify: not observable with these sensors, so neither found nor excluded: "
              + ", ".join(f"{o['name']} ({', '.join(o['params'])})" for o in res.not_observable))
    if res.failed:
        print(f"identify: failed: {res.reason}", file=sys.stderr)
        return 1
    if not res.final:
        print(f"identify: time budget reached ({args.time_budget:g} s): verdict {res.verdict} is not final "
              f"({res.reason})", file=sys.stderr)
        return 3
    return 0


def _run_evaluate(args: argparse.Namespace) -> int:
    from tjff_ocp.ident.pipeline import split_segments
    from tjff_ocp.ident.report import write_error_csv
    from tjff_ocp.ident.residual import error_table
    from tjff_ocp.model import build_model
    from tjff_ocp.outdir import OUTPUT_NAMES, check_out_dir
    from tjff_ocp.params import load_vehicle
    from tjff_ocp.results import write_json

    out = check_out_dir(args.out, OUTPUT_NAMES["evaluate"], getattr(args, "force", False))
    params = load_vehicle(args.vehicle)
    ds = load_data(args.data, args=args, params=params)
    if args.horizon > ds.t[-1] - ds.t[0]:
        raise DataError(str(args.data), f"--horizon {args.horizon:g} s is longer than the record "
                                        f"({ds.t[-1] - ds.t[0]:.3g} s)")
    ds, sigma = _prepare(ds, args.fit_rate)
    model = build_model(params)
    segs = [(0, ds.n)]
    tab, _, _ = error_table(model, ds, model.p_nominal, segs, sigma, args.horizon)
    out.mkdir(parents=True, exist_ok=True)
    write_error_csv(out / "errors.csv", tab)
    write_json(out / "errors.json", {"data": str(args.data), "vehicle": str(args.vehicle), "errors": tab.as_dict()})
    print(f"{'channel':7s} {'free run: RMSE':>15s} {'fit %':>7s}   {f'{tab.horizon_s:.3g} s k-step: RMSE':>20s} "
          f"{'fit %':>7s}   {'noise':>9s}")
    for c, a, b, d, e, n in zip(tab.channels, tab.rmse_free, tab.fit_free, tab.rmse_k, tab.fit_k, tab.noise):
        print(f"{c:7s} {a:15.4g} {b:7.1f}   {d:20.4g} {e:7.1f}   {n:9.3g}")
    return 0


def _run_synth(args: argparse.Namespace) -> int:
    from tjff_ocp.ident.data import write_data_csv
    from tjff_ocp.ident.synth import SynthConfig, parse_effect, synthesize
    from tjff_ocp.limits import check_samples
    from tjff_ocp.outdir import check_out_file
    from tjff_ocp.params import load_vehicle
    from tjff_ocp.results import write_json

    check_out_file(args.out, (".truth.json",), getattr(args, "force", False))
    too_long = check_samples(args.duration * args.rate, f"--duration {args.duration:g} s at --rate {args.rate:g} Hz")
    if too_long:
        raise UsageError("--duration", too_long)
    if args.duration * args.rate < 50:
        raise UsageError("--duration", f"--duration {args.duration:g} s at --rate {args.rate:g} Hz gives "
                                       f"{args.duration * args.rate:.0f} samples; identification needs at least 50")
    effects = dict(parse_effect(e) for e in (args.effect or []))
    cfg = SynthConfig(duration=args.duration, rate=args.rate, effects=effects, profile=args.profile,
                      sensors=args.sensors, noise_scale=args.noise, seed=args.seed)
    res = synthesize(cfg, load_vehicle(args.vehicle), verbose=True)
    path = write_data_csv(args.out, res.data, overwrite=getattr(args, "force", False))
    truth_path = Path(str(path) + ".truth.json")
    write_json(truth_path, {"effects": {k: list(v) for k, v in effects.items()}, "equivalent_values": res.truth,
                            "noise_sigma": res.noise_sigma, "config": {"duration": cfg.duration, "rate": cfg.rate,
                                                                        "profile": cfg.profile, "sensors": cfg.sensors,
                                                                        "seed": cfg.seed}})
    print(f"synth: wrote {path} ({res.data.n} samples) and {truth_path}")
    return 0


def register(subparsers) -> None:
    """Add ``identify``, ``evaluate``, ``synth`` and ``inspect`` to the ``tjff-ocp`` command line."""
    from tjff_ocp.ident.inspect import add_import_arguments, register as register_inspect
    p = subparsers.add_parser("identify", help="trace the effect a model lacks from measured data",
                              description="Trace the effect the nominal model lacks from a measured record: "
                                          "refit nominal parameters, rank candidate effects on held-out data, "
                                          "write a report and an augmented vehicle file.")
    p.add_argument("data", help="DATA.csv (identification CSV, SI units, radians), or a log: PX4 .ulg, "
                                "ArduPilot .BIN, MAVLink .tlog (see inspect)")
    p.add_argument("--out", required=True, help="output folder (report.json, report.md, error tables, plots)")
    p.add_argument("--vehicle", default=None, help="nominal vehicle file (default: the shipped one)")
    p.add_argument("--fit", default="", help="comma-separated nominal parameters to refit (default: "
                                             "Kt_water,Kq_water,dL_surge,dL_sway,dL_heave,dL_yaw)")
    p.add_argument("--holdout", type=argtype("holdout"), default=0.3,
                   help="held-out fraction at the end of the record (0 .. 0.9, default 0.3)")
    p.add_argument("--max-effects", type=argtype("max_effects"), default=3,
                   help="most effects added to the model (0 .. 20, default 3)")
    p.add_argument("--acceptance", choices=("free_run", "kstep"), default="free_run",
                   help="held-out measure that accepts effects: the free run, or k-step predictions (closed-loop "
                        "data of an open-loop unstable vehicle, e.g. a multirotor in flight)")
    p.add_argument("--screen-static", dest="screen_static", action="store_true", default=True,
                   help="when the base fit runs away, also fit the static faults (per-rotor efficiency, payload + "
                        "CG height, CG offset) jointly with the base parameters from nominal (names a damaged "
                        "propeller or a payload the base fit absorbs; the default)")
    p.add_argument("--no-screen-static", dest="screen_static", action="store_false",
                   help="do not screen the static faults (the ranking alone)")
    p.add_argument("--fit-rate", type=argtype("fit_rate"), default=25.0,
                   help="rate [Hz] the data are decimated to for fitting (0.5 .. 1000, default 25)")
    add_import_arguments(p)
    p.add_argument("--time-budget", type=argtype("time_budget"), default=None, metavar="SECONDS",
                   help="stop cleanly after this many seconds with the best honest verdict so far (exit 3 if the "
                        "verdict is not final)")
    p.set_defaults(func=_run_identify)

    p = subparsers.add_parser("evaluate", help="error table of a vehicle file on a data set",
                              description="Error table of a vehicle file on a measured record: per output "
                                          "channel the RMSE (in the channel's unit) and the fit [%] of the free "
                                          "run (simulated from the record's first state with its commands) and of "
                                          "the k-step-ahead prediction over --horizon (from the smoothed state at "
                                          "every sample), with the noise floor; printed and written to errors.csv "
                                          "and errors.json.")
    p.add_argument("data", help="DATA.csv (identification CSV, SI units, radians), or a log: PX4 .ulg, "
                                "ArduPilot .BIN, MAVLink .tlog")
    p.add_argument("--vehicle", required=True, help="vehicle YAML file to evaluate, e.g. problems/vehicles/tjff.yaml")
    p.add_argument("--out", required=True, help="output folder (errors.csv, errors.json)")
    p.add_argument("--horizon", type=argtype("horizon"), default=0.5,
                   help="k-step prediction horizon [s] (> 0 .. 60, default 0.5)")
    p.add_argument("--fit-rate", type=argtype("fit_rate"), default=25.0,
                   help="rate [Hz] the data are decimated to (0.5 .. 1000, default 25)")
    add_import_arguments(p)
    p.set_defaults(func=_run_evaluate)

    EFFECTS = SYNTH_EFFECTS
    p = subparsers.add_parser("synth", help="synthetic data with injected effects",
                              description="Simulate the vehicle under closed-loop multisine excitation with "
                                          "injected effects and write noisy measurements (the identification "
                                          f"CSV format). Effects: {', '.join(EFFECTS)}.")
    p.add_argument("--effect", action="append", metavar="NAME[=V1,V2,...]",
                   help=f"inject an effect (values in SI units; default values without '='); repeatable. "
                        f"NAME is one of: {', '.join(EFFECTS)}")
    p.add_argument("--out", required=True, help="DATA.csv to write (and DATA.csv.truth.json)")
    p.add_argument("--duration", type=argtype("duration"), default=20.0, help="record length [s] (> 0 .. 3600, "
                                                                              "default 20)")
    p.add_argument("--rate", type=argtype("rate"), default=50.0, help="sample rate [Hz] (0.1 .. 10000, default 50)")
    p.add_argument("--profile", default="deep", choices=("deep", "near_surface", "through_surface"),
                   help="depth profile: deep (~1 m), near_surface (rotors 0.05-0.3 m deep), through_surface "
                        "(depth reference oscillating across the surface: rotors leave and re-enter the water)")
    p.add_argument("--sensors", default="full_state", choices=("full_state", "imu_depth"))
    p.add_argument("--noise", type=argtype("noise_scale"), default=1.0,
                   help="noise scale (x the nominal sensor noise; 0 .. 100, default 1)")
    p.add_argument("--seed", type=argtype("seed"), default=0, help="random seed (integer 0 .. 2^32-1, default 0)")
    p.add_argument("--vehicle", default=None, help="vehicle file (default: the shipped one)")
    p.add_argument("--force", action="store_true", help="replace DATA.csv and its .truth.json if they exist")
    p.set_defaults(func=_run_synth)

    register_inspect(subparsers)
