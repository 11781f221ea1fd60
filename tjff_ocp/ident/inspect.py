"""``tjff-ocp inspect LOG``: what a log holds and what the identification would take from it.

:func:`inspect_log` summarizes a log (format, topics or messages with their fields, sample counts
and rates, duration, armed and in-water segments) and resolves the topic map on it: which source
each signal takes, the rotor-speed calibration, the tilt, the depth reference, and every missing
signal at once, each with what it is needed for. :func:`format_report` prints it on one screen;
``--json`` writes the whole dictionary.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from tjff_ocp.errors import DataError

__all__ = ["inspect_log", "format_report", "register", "add_import_arguments", "import_options"]

_FORMAT_NAMES = {"ulog": "PX4 ULog", "dataflash": "ArduPilot DataFlash", "tlog": "MAVLink telemetry log",
                 "csv": "identification CSV"}


def _intervals_text(iv: list[tuple[float, float]]) -> str:
    return ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in iv) if iv else "none"


def inspect_log(path: str | Path, topic_map: str | Path | None = None, options=None) -> dict:
    """A JSON-ready summary of a log and of its mapping (see the module docstring).

    A CSV in the identification format is summarized by its columns and rate.

    Raises
    ------
    DataError
        the file is not a readable log (one line).
    """
    from tjff_ocp.ident.logfile import open_log, sniff_format
    from tjff_ocp.ident.topicmap import (SIGNALS, ImportOptions, _mean_rate, armed_intervals, build_dataset,
                                         depth_series, load_topic_map, resolve)

    path = str(path)
    opts = options or ImportOptions()
    try:
        sniff_format(path)
    except DataError:
        if path.lower().endswith(".csv"):
            return _inspect_csv(path)
        raise
    log = open_log(path)
    tm = load_topic_map(topic_map, log.format)
    res, data = resolve(log, tm, opts)
    topics = []
    for (name, inst), tp in sorted(log.topics.items()):
        topics.append({"topic": name, "instance": inst, "samples": tp.n, "rate_hz": round(tp.rate, 3),
                       "t_start_s": float(tp.t[0]) if tp.n else None, "t_end_s": float(tp.t[-1]) if tp.n else None,
                       "fields": list(tp.fields)})
    signals = {}
    for name in SIGNALS:
        s = res.chosen.get(name)
        if s is None:
            signals[name] = {"source": None, "tried": [f"{a}: {b}" for a, b in res.tried.get(name, [])]}
            continue
        cols = data[name]
        signals[name] = {"source": s.label(), "kind": s.kind or s.form, "note": s.note,
                         "samples": int(cols[0][0].size), "rate_hz": round(_mean_rate(cols[0][0]), 3),
                         "tried": [f"{a}: {b}" for a, b in res.tried.get(name, [])]}
    armed = armed_intervals(res, data, log.t_end)
    zs = depth_series(log, tm, opts, res, data)
    in_water: list[tuple[float, float]] = []
    z_range = None
    if zs is not None:
        from tjff_ocp.ident.topicmap import _segments
        tz, z = zs
        z_range = [float(np.min(z)), float(np.max(z))]
        in_water = [(float(tz[a]), float(tz[b - 1])) for a, b in _segments(z > tm.window.in_water_depth_m) if b - a > 1]
    out = {"file": path, "format": log.format, "format_name": _FORMAT_NAMES[log.format], "info": log.info,
           "topic_map": str(topic_map) if topic_map else f"shipped default ({log.format})",
           "t_start_s": log.t_start, "t_end_s": log.t_end, "duration_s": log.t_end - log.t_start,
           "n_topics": len(log.topics), "n_params": len(log.params),
           "armed_segments": armed, "in_water_segments": in_water, "in_water_depth_m": tm.window.in_water_depth_m, "depth_range_m": z_range,
           "signals": signals, "rotor_speed": res.calibration, "tilt": res.tilt, "surface": res.surface,
           "missing": [{"signal": n, "needed_for": why, "tried": tr} for n, why, tr in res.missing],
           "notes": res.notes, "topics": topics}
    if not res.missing:
        try:
            ds = build_dataset(log, tm, opts)
            out["dataset"] = {"samples": ds.n, "rate_hz": 1.0 / ds.dt, "t_start_s": float(ds.t[0]),
                              "t_end_s": float(ds.t[-1]), "channels": list(ds.output_names),
                              "sensor_set": ds.sensor_set,
                              "native_samples": {c: int(m.sum()) for c, m in zip(ds.output_names, ds.mask)},
                              "notices": list(ds.notices)}
        except DataError as err:
            out["dataset_error"] = str(err)
    return out


def _inspect_csv(path: str) -> dict:
    from tjff_ocp.ident.data import read_data_csv

    ds = read_data_csv(path, verbose=False)
    return {"file": path, "format": "csv", "format_name": _FORMAT_NAMES["csv"], "info": {},
            "t_start_s": float(ds.t[0]), "t_end_s": float(ds.t[-1]), "duration_s": float(ds.t[-1] - ds.t[0]),
            "n_topics": 1, "n_params": 0, "armed_segments": [], "in_water_segments": [], "in_water_depth_m": 0.0, "depth_range_m": None,
            "signals": {}, "rotor_speed": "omega_1..4 columns [rad/s]", "tilt": "beta_1..4 columns [rad]",
            "surface": "z column (the CSV's z is from the surface by definition)", "missing": [], "notes": list(ds.notices),
            "topics": [{"topic": "csv", "instance": 0, "samples": ds.n, "rate_hz": 1.0 / ds.dt,
                        "t_start_s": float(ds.t[0]), "t_end_s": float(ds.t[-1]),
                        "fields": ["t", *ds.output_names, "omega_1..4", "beta_1..4"]}],
            "dataset": {"samples": ds.n, "rate_hz": 1.0 / ds.dt, "t_start_s": float(ds.t[0]), "t_end_s": float(ds.t[-1]),
                        "channels": list(ds.output_names), "sensor_set": ds.sensor_set,
                        "native_samples": {c: ds.n for c in ds.output_names}, "notices": list(ds.notices)}}


def format_report(rep: dict, all_topics: bool = False, width: int = 100) -> str:
    """The summary as text for one screen (``all_topics``: every topic with its fields)."""
    info = ", ".join(v for k, v in rep["info"].items() if k in ("sys_name", "ver_hw", "firmware", "ver_sw_branch"))
    lines = [f"{rep['file']}: {rep['format_name']}{' (' + info + ')' if info else ''}",
             f"  {rep['n_topics']} topics/messages, {rep['n_params']} parameters, {rep['t_start_s']:.2f}-"
             f"{rep['t_end_s']:.2f} s ({rep['duration_s']:.2f} s)"]
    if rep["format"] != "csv":
        lines.append(f"  armed: {_intervals_text(rep['armed_segments'])}; in water (z > {rep['in_water_depth_m']:g} m): "
                     + (_intervals_text(rep["in_water_segments"]) if rep["depth_range_m"] is not None else
                        "unknown (no depth reference)")
                     + (f"; z {rep['depth_range_m'][0]:.3g}..{rep['depth_range_m'][1]:.3g} m" if rep["depth_range_m"] else ""))
    lines.append(f"mapping ({rep.get('topic_map', '')}):")
    for name, s in rep["signals"].items():
        if s["source"] is None:
            lines.append(f"  {name:15s} -" + (f"   (tried {'; '.join(s['tried'])})" if s["tried"] else ""))
        else:
            fb = "  [fallback]" if s["tried"] else ""
            rate = "    events" if s["kind"] == "boolean" else f"{s['rate_hz']:7.1f} Hz"
            lines.append(f"  {name:15s} {s['source']:44s} {s['samples']:6d} samples {rate}  "
                         f"{s['kind'] or ''}{fb}")
    lines.append(f"  {'rotor speed':15s} {rep['rotor_speed'] or '-'}")
    lines.append(f"  {'tilt':15s} {rep['tilt'] or '-'}")
    lines.append(f"  {'surface':15s} {rep['surface'] or '-'}")
    if rep["missing"]:
        lines.append(f"MISSING ({len(rep['missing'])}): identify cannot run until these are mapped or declared")
        for m in rep["missing"]:
            lines.append(f"  {m['signal']}: needed for {m['needed_for']}")
            lines.append(f"      {m['tried']}")
    ds = rep.get("dataset")
    if ds:
        lines.append(f"identification data: {ds['samples']} samples at {ds['rate_hz']:.4g} Hz, "
                     f"{ds['t_start_s']:.2f}-{ds['t_end_s']:.2f} s, sensor set {ds['sensor_set']}")
        lines.append("  native samples: " + ", ".join(f"{c} {n}" for c, n in ds["native_samples"].items()))
    if rep.get("dataset_error"):
        lines.append(f"import: {rep['dataset_error']}")
    if all_topics:
        lines.append("topics:")
        for tp in rep["topics"]:
            key = tp["topic"] + (f"[{tp['instance']}]" if tp["instance"] else "")
            lines.append(f"  {key:34s} {tp['samples']:7d} {tp['rate_hz']:8.1f} Hz  {', '.join(tp['fields'])}")
    else:
        mapped = {s["source"].split(".")[0].split("[")[0] for s in rep["signals"].values() if s["source"]}
        shown = [tp for tp in rep["topics"] if tp["samples"] > 1]
        text = ", ".join(f"{tp['topic']}{'[' + str(tp['instance']) + ']' if tp['instance'] else ''} "
                         f"{tp['rate_hz']:.0f} Hz" for tp in shown if tp["topic"] not in mapped)
        import textwrap
        lines.append(f"other topics ({len(shown)} with 2+ samples; --all lists their fields):")
        lines += textwrap.wrap(text, width, initial_indent="  ", subsequent_indent="  ")[:6]
    return "\n".join(lines)


# ---- command line -------------------------------------------------------------------------------------
def add_import_arguments(p: argparse.ArgumentParser) -> None:
    """Options shared by ``inspect`` and ``identify`` for reading a log through a topic map."""
    g = p.add_argument_group("log import (ULog, DataFlash, tlog)")
    g.add_argument("--topic-map", default=None, help="topic-map YAML (default: the shipped map of the log's format)")
    g.add_argument("--rate", type=float, default=None,
                   help="common grid rate [Hz] of the import (default: the fastest mapped output channel)")
    g.add_argument("--start", type=float, default=None, help="start of the time window [s of log time]")
    g.add_argument("--end", type=float, default=None, help="end of the time window [s of log time]")
    g.add_argument("--segments", choices=("all", "armed", "in_water"), default=None,
                   help="import the longest armed or in-water segment (default: as the map says, else all)")
    g.add_argument("--fixed-tilt-deg", default=None,
                   help="fixed tilt of every rotor [deg]: one value or four comma-separated (no tilt servos)")
    g.add_argument("--omega-max", type=float, default=None,
                   help="rotor speed [rad/s] at the top of the command range (linear calibration)")
    g.add_argument("--surface-z", type=float, default=None,
                   help="declared water surface at this z [m, NED down] of the log's position frame")
    g.add_argument("--surface-pressure", type=float, default=None, help="pressure at the water surface [Pa]")
    g.add_argument("--water-density", type=float, default=None, help="water density [kg/m^3] for a pressure depth")
    g.add_argument("--channels", default=None,
                   help="comma-separated output channels to keep (e.g. phi,theta,psi,p,q,r,ax,ay,az,z: the raw sensors, "
                        "without the estimator's smoothed position and velocity)")


def import_options(args: argparse.Namespace):
    """:class:`~tjff_ocp.ident.topicmap.ImportOptions` from the parsed options."""
    from tjff_ocp.ident.topicmap import ImportOptions

    fixed = None
    if getattr(args, "fixed_tilt_deg", None):
        try:
            vals = [float(v) for v in str(args.fixed_tilt_deg).split(",")]
        except ValueError:
            raise DataError("--fixed-tilt-deg", f"expected one or four numbers, got {args.fixed_tilt_deg!r}") from None
        if len(vals) not in (1, 4):
            raise DataError("--fixed-tilt-deg", f"expected one or four numbers, got {len(vals)}")
        fixed = tuple(vals * 4 if len(vals) == 1 else vals)
    for k in ("rate", "omega_max", "surface_pressure", "water_density"):
        v = getattr(args, k, None)
        if v is not None and not v > 0:
            raise DataError(f"--{k.replace('_', '-')}", f"must be positive (got {v})")
    return ImportOptions(rate=args.rate, start=args.start, end=args.end, segments=args.segments, fixed_tilt_deg=fixed,
                         omega_max=args.omega_max, surface_z=args.surface_z, surface_pressure=args.surface_pressure,
                         water_density=args.water_density)


def _run_inspect(args: argparse.Namespace) -> int:
    rep = inspect_log(args.log, args.topic_map, import_options(args))
    if args.json:
        from tjff_ocp.results import to_jsonable
        text = json.dumps(to_jsonable(rep), indent=1)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n")
            print(f"inspect: wrote {args.json}", file=sys.stderr)
    if args.json != "-":
        print(format_report(rep, args.all))
    return 0


def register(subparsers) -> None:
    """Add ``inspect`` to the ``tjff-ocp`` command line."""
    p = subparsers.add_parser("inspect", help="what a log holds and what identification would take from it")
    p.add_argument("log", help="a PX4 .ulg, ArduPilot .BIN, MAVLink .tlog or identification CSV")
    p.add_argument("--json", nargs="?", const="-", default=None, metavar="FILE",
                   help="write the full summary as JSON to FILE (or stdout without FILE)")
    p.add_argument("--all", action="store_true", help="list every topic with its fields")
    add_import_arguments(p)
    p.set_defaults(func=_run_inspect)
