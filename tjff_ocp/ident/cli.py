"""Subcommands ``identify``, ``evaluate`` and ``synth`` of the ``tjff-ocp`` command line."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from tjff_ocp.errors import DataError

__all__ = ["register", "load_data"]


def load_data(path: str, verbose: bool = True, args: argparse.Namespace | None = None):
    """Load a record as a :class:`~tjff_ocp.ident.data.Dataset`: a PX4 ULog, ArduPilot DataFlash or
    MAVLink tlog (recognised by its first bytes, read through a topic map with the import options
    of ``args``), else the identification CSV."""
    from tjff_ocp.ident.data import read_data_csv
    from tjff_ocp.ident.logfile import open_log, sniff_format

    try:
        sniff_format(path)
    except DataError:
        if Path(path).suffix.lower() in (".ulg", ".bin", ".tlog", ".log"):
            raise               # named as a log but not one: "not a ULog/DataFlash/MAVLink file"
        return select_channels(read_data_csv(path, verbose=verbose), getattr(args, "channels", None))
    from tjff_ocp.ident.inspect import import_options
    from tjff_ocp.ident.topicmap import ImportOptions, build_dataset, load_topic_map
    log = open_log(path)
    opts = import_options(args) if args is not None and hasattr(args, "omega_max") else ImportOptions()
    ds = build_dataset(log, load_topic_map(getattr(args, "topic_map", None), log.format), opts, verbose=verbose)
    return select_channels(ds, getattr(args, "channels", None))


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


def _prepare(ds, fit_rate: float):
    from tjff_ocp.ident.data import dataset_noise_floor, decimate
    if not fit_rate > 0:
        raise DataError("--fit-rate", f"must be positive (got {fit_rate})")
    # the noise floor on each channel's own measured samples (native rate), before decimation
    sigma = dataset_noise_floor(ds)
    bad = [c for c, s in zip(ds.output_names, sigma) if not np.isfinite(s) or s <= 0]
    if bad:
        raise DataError(ds.source, f"no noise floor for {', '.join(bad)}: too few distinct measured samples "
                                   f"(a channel held constant or quantized away?)", key=bad[0])
    q = max(1, int(round((1.0 / ds.dt) / fit_rate)))
    return decimate(ds, q), sigma


def _run_identify(args: argparse.Namespace) -> int:
    from tjff_ocp.ident.pipeline import DEFAULT_FREE, IdentOptions, identify
    from tjff_ocp.ident.report import write_report
    from tjff_ocp.params import load_vehicle

    out = Path(args.out)
    if (out / "report.json").exists():
        raise DataError(str(out), "already holds a report.json; refusing to overwrite it (choose another --out)")
    ds = load_data(args.data, args=args)
    ds, sigma = _prepare(ds, args.fit_rate)
    params = load_vehicle(args.vehicle)
    free = tuple(s for s in args.fit.split(",") if s) if args.fit else DEFAULT_FREE
    opts = IdentOptions(free=free, holdout=args.holdout, max_effects=args.max_effects, acceptance=args.acceptance,
                        time_budget=args.time_budget)
    res = identify(ds, params, opts, sigma=sigma, verbose=True)
    files = write_report(out, res, str(args.data), args.vehicle)
    print(f"identify: verdict {res.verdict}; wrote {', '.join(str(f) for f in files.values())}")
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
    from tjff_ocp.params import load_vehicle
    from tjff_ocp.results import write_json

    ds = load_data(args.data, args=args)
    ds, sigma = _prepare(ds, args.fit_rate)
    model = build_model(load_vehicle(args.vehicle))
    segs = [(0, ds.n)]
    tab, _, _ = error_table(model, ds, model.p_nominal, segs, sigma, args.horizon)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if (out / "errors.json").exists():
        raise DataError(str(out), "already holds errors.json; refusing to overwrite it")
    write_error_csv(out / "errors.csv", tab)
    write_json(out / "errors.json", {"data": str(args.data), "vehicle": str(args.vehicle), "errors": tab.as_dict()})
    for c, a, b in zip(tab.channels, tab.rmse_free, tab.fit_free):
        print(f"{c:6s} RMSE {a:.4g}  fit {b:6.1f} %")
    return 0


def _run_synth(args: argparse.Namespace) -> int:
    from tjff_ocp.ident.data import write_data_csv
    from tjff_ocp.ident.synth import SynthConfig, parse_effect, synthesize
    from tjff_ocp.params import load_vehicle
    from tjff_ocp.results import write_json

    effects = dict(parse_effect(e) for e in (args.effect or []))
    cfg = SynthConfig(duration=args.duration, rate=args.rate, effects=effects, profile=args.profile,
                      sensors=args.sensors, noise_scale=args.noise, seed=args.seed)
    res = synthesize(cfg, load_vehicle(args.vehicle), verbose=True)
    path = write_data_csv(args.out, res.data)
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
    p = subparsers.add_parser("identify", help="trace the effect a model lacks from measured data")
    p.add_argument("data", help="DATA.csv, or a log: PX4 .ulg, ArduPilot .BIN, MAVLink .tlog (see inspect)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--vehicle", default=None, help="nominal vehicle file (default: the shipped one)")
    p.add_argument("--fit", default="", help="comma-separated nominal parameters to refit (default: "
                                             "Kt_water,Kq_water,dL_surge,dL_sway,dL_heave,dL_yaw)")
    p.add_argument("--holdout", type=float, default=0.3, help="held-out fraction at the end of the record")
    p.add_argument("--max-effects", type=int, default=3)
    p.add_argument("--acceptance", choices=("free_run", "kstep"), default="free_run",
                   help="held-out measure that accepts effects: the free run, or k-step predictions (closed-loop "
                        "data of an open-loop unstable vehicle, e.g. a multirotor in flight)")
    p.add_argument("--fit-rate", type=float, default=25.0, help="rate [Hz] the data are decimated to for fitting")
    add_import_arguments(p)
    p.add_argument("--time-budget", type=float, default=None, metavar="SECONDS",
                   help="stop cleanly after this many seconds with the best honest verdict so far (exit 3 if the "
                        "verdict is not final)")
    p.set_defaults(func=_run_identify)

    p = subparsers.add_parser("evaluate", help="error table of a vehicle file on a data set")
    p.add_argument("data")
    p.add_argument("--vehicle", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--horizon", type=float, default=0.5, help="k-step prediction horizon [s]")
    p.add_argument("--fit-rate", type=float, default=25.0)
    add_import_arguments(p)
    p.set_defaults(func=_run_evaluate)

    p = subparsers.add_parser("synth", help="synthetic data with injected effects")
    p.add_argument("--effect", action="append", help="NAME[=V1,V2,...] (SI); repeatable")
    p.add_argument("--out", required=True, help="DATA.csv to write")
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--rate", type=float, default=50.0)
    p.add_argument("--profile", default="deep", choices=("deep", "near_surface", "through_surface"),
                   help="depth profile: deep (~1 m), near_surface (rotors 0.05-0.3 m deep), through_surface "
                        "(depth reference oscillating across the surface: rotors leave and re-enter the water)")
    p.add_argument("--sensors", default="full_state", choices=("full_state", "imu_depth"))
    p.add_argument("--noise", type=float, default=1.0, help="noise scale")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--vehicle", default=None)
    p.set_defaults(func=_run_synth)

    register_inspect(subparsers)
