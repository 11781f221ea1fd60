"""Result files of a thruster identification.

* ``thruster_<medium>.yaml``: a ``thrusters: {<medium>: {K_t, K_q, omega_min, omega_max}}``
  fragment in the vehicle-file format (each value with unit and a ``bench: ...`` source), checked
  against :class:`tjff_ocp.params.ThrusterMediumSpec`, to merge into a vehicle file. Written
  only for a forward fit that passed the physical checks and has a torque curve (the vehicle
  file needs ``K_q``); a reverse curve is in ``fit.json`` only (the vehicle model has one curve).
* ``fit.json``: status, the input (format, speed source, notes), coefficients with standard
  errors and 95% intervals per branch (forward/reverse), the MAPE table (eq. 34, up/down,
  thrust/torque), segment counts, per-channel filter and detector settings.
* ``steady_points.csv``: one row per steady segment or table row, units in the header.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from tjff_ocp.errors import ParameterFileError
from tjff_ocp.params import ThrusterMediumSpec
from tjff_ocp.results import to_jsonable, write_csv, write_json
from tjff_ocp.thruster.pipeline import Identification, IdentifyOptions
from tjff_ocp.yamlio import validate_data

__all__ = ["fragment", "write_fragment", "summary", "write_summary", "write_steady_points"]


def _r(x: float) -> float:
    return float(f"{x:.6g}")


def _pct(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{x:.2f}%"


def fragment(ident: Identification) -> dict:
    """The ``thrusters: {<medium>: ...}`` vehicle-file fragment of the forward curve (validated).

    Raises
    ------
    ParameterFileError
        If the fragment does not satisfy :class:`~tjff_ocp.params.ThrusterMediumSpec`.
    ValueError
        Without a forward fit with torque (the vehicle file needs both curves).
    """
    if "forward" not in ident.fits or ident.fits["forward"].torque is None:
        raise ValueError("a vehicle-file fragment needs a forward fit of thrust and torque")
    f = ident.fits["forward"]
    name = Path(ident.bench.path).name
    m = f.mape
    n = sum(s.branch == "forward" for s in ident.fit_segments)

    def src(fit) -> str:  # type: ignore[no-untyped-def]
        q = fit.quantity
        rel = 100 * (fit.ci95[0, 1] - fit.coef[0]) / abs(fit.coef[0])
        const = "" if fit.free[2] else f", {fit.symbol}3 fixed at 0"
        return (f"bench: fitted by tjff-ocp fit-thruster from {name} ({n} steady segments{const}; "
                f"95% CI of {fit.symbol}1 +-{rel:.1f}%), MAPE {q} up {_pct(m[q]['up'])}, down {_pct(m[q]['down'])} "
                f"(eq. 34); valid for omega in [{f.omega_min:.4g}, {f.omega_max:.4g}] rad/s")

    assert f.torque is not None
    body = {
        "K_t": {"value": [_r(v) for v in f.thrust.coef], "unit": "N s^2, N s, N", "source": src(f.thrust)},
        "K_q": {"value": [_r(v) for v in f.torque.coef], "unit": "N m s^2, N m s, N m", "source": src(f.torque)},
        "omega_min": {"value": _r(f.omega_min), "unit": "rad/s",
                      "source": f"bench: slowest steady segment in {name}"},
        "omega_max": {"value": _r(f.omega_max), "unit": "rad/s",
                      "source": f"bench: fastest steady segment in {name}"},
    }
    validate_data(body, ThrusterMediumSpec, f"thruster_{ident.medium}.yaml", error=ParameterFileError)
    return {"thrusters": {ident.medium: body}}


def write_fragment(ident: Identification, path: str | Path) -> None:
    """Write :func:`fragment` as YAML with an explanatory header comment."""
    data = fragment(ident)
    header = (f"# Thruster coefficients ({ident.medium}) identified by `tjff-ocp fit-thruster` from\n"
              f"# {ident.bench.path}. T = K_t1 w|w| + K_t2 w + K_t3, Q = K_q1 w|w| + K_q2 w + K_q3\n"
              f"# (w = propeller speed [rad/s]), valid between omega_min and omega_max. Merge the\n"
              f"# `{ident.medium}:` block into the `thrusters:` section of a vehicle file.\n")
    if "reverse" in ident.fits:
        rv = ident.fits["reverse"]
        header += (f"# A reverse curve was fitted too (K_t = {', '.join(f'{v:.4g}' for v in rv.thrust.coef)} for "
                   f"omega in [{rv.omega_min:.4g}, {rv.omega_max:.4g}] rad/s); it is in fit.json only.\n")
    Path(path).write_text(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=200))


def _branch(f) -> dict:  # type: ignore[no-untyped-def]
    return {"status": "ok" if f.ok else "refused", "problems": list(f.problems),
            "omega_range_rad_s": [f.omega_min, f.omega_max], "n_points": f.n_points,
            "n_speed_levels": f.n_levels, "thrust": f.thrust.describe(),
            "torque": f.torque.describe() if f.torque is not None else None,
            "mape_percent": f.mape,
            "fits_by_direction": {k: {q: c.describe() for q, c in v.items()} for k, v in f.by_direction.items()}}


def summary(ident: Identification, options: IdentifyOptions) -> dict:
    """JSON-ready summary of the identification (see the module docstring).

    The top-level ``thrust``, ``torque``, ``mape_percent``, ``n_points`` and ``omega_range_rad_s``
    are those of the forward branch (the reverse one if there is none); ``branches`` has both.
    """
    f = ident.fit
    segs = ident.segments
    b = ident.bench
    streams: dict = {"ignored_columns": list(b.ignored_columns)}
    if not ident.is_table:
        streams.update({"thrust_samples": int(b.t.size), "thrust_rate_Hz": b.fs,
                        "torque_samples": int(b.torque.size) if b.torque is not None else 0,
                        "torque_rate_Hz": b.fs_torque if b.torque is not None else None,
                        "speed_samples": int(b.omega.size), "speed_rate_Hz": b.fs_omega,
                        "detector_grid_Hz": float(1.0 / np.median(np.diff(ident.t))) if ident.t.size > 1 else None})
    return to_jsonable({
        "status": "ok" if ident.ok else "refused",
        "problems": ident.problems,
        "medium": ident.medium,
        "bench_file": b.path,
        "input": {"format": b.fmt, "speed_source": b.speed_source, "torque_identified": ident.has_torque,
                  "command_unit": b.throttle_unit if b.throttle is not None else None,
                  "notes": list(ident.notes)},
        "model": "T = K_t1 w|w| + K_t2 w + K_t3 [N], Q = K_q1 w|w| + K_q2 w + K_q3 [N m] (eqs. 30-31), "
                 "forward (w > 0) and reverse (w < 0) fitted separately",
        "omega_range_rad_s": [f.omega_min, f.omega_max],
        "thrust": f.thrust.describe(),
        "torque": f.torque.describe() if f.torque is not None else None,
        "mape_percent": f.mape,
        "mape_definition": "eq. 34: 100/N sum |(y_steady - y_model) / y_model| over the steady points",
        "n_points": f.n_points,
        "fits_by_direction": {k: {q: v[q].describe() for q in v} for k, v in f.by_direction.items()},
        "branches": {k: _branch(v) for k, v in ident.fits.items()},
        "segments": {"count": len(segs), "used_in_fit": len(ident.fit_segments),
                     "up": sum(s.direction == "up" for s in segs),
                     "down": sum(s.direction == "down" for s in segs),
                     "rest": sum(s.direction == "rest" for s in segs),
                     "forward": sum(s.branch == "forward" and s.direction != "rest" for s in segs),
                     "reverse": sum(s.branch == "reverse" and s.direction != "rest" for s in segs)},
        "tare": {"applied": options.tare, "thrust_N": ident.tare[0], "torque_N_m": ident.tare[1]},
        "signs": {"thrust": options.thrust_sign, "torque": options.torque_sign},
        "filter": {k: c.describe(options) for k, c in ident.channels.items()} if ident.channels else None,
        "segment_detector": options.segments.describe(),
        "checks": {"max_ci_K1": options.max_ci, "offset_tol": options.offset_tol,
                   "level_tol": options.level_tol},
        "streams": streams,
    })


def write_summary(ident: Identification, options: IdentifyOptions, path: str | Path) -> None:
    """Write :func:`summary` as indented JSON (:func:`tjff_ocp.results.write_json`)."""
    write_json(path, summary(ident, options))


def write_steady_points(ident: Identification, path: str | Path) -> None:
    """Write one row per steady segment (or table row) with :func:`tjff_ocp.results.write_csv`.

    Columns: ``segment``, ``branch`` (forward/reverse), ``direction`` (up/down/rest),
    ``used_in_fit`` (1/0), ``line`` (table row, empty for a time series), ``t_start [s]``,
    ``t_stop [s]``, ``throttle`` (the command in its own unit, empty without one), means and
    standard deviations of ``omega [rad/s]``, ``thrust [N]``, ``torque [N m]`` (empty without
    torque), the numbers of thrust and torque samples averaged, and the model values
    ``thrust_model [N]``, ``torque_model [N m]`` (empty for rest segments).
    """
    segs = ident.segments
    used = [s.direction != "rest" and s.branch in ident.fits for s in segs]

    def cell(x: float) -> float | str:
        return "" if math.isnan(x) else x

    def model(q: str, s, u):  # type: ignore[no-untyped-def]
        if not u:
            return ""
        c = getattr(ident.fits[s.branch], q)
        return float(c(s.omega)) if c is not None else ""

    unit = ident.bench.throttle_unit if ident.bench.throttle is not None else "-"
    write_csv(path, {
        "segment": ("", [str(i) for i in range(len(segs))]),
        "branch": ("", [s.branch for s in segs]),
        "direction": ("", [s.direction for s in segs]),
        "used_in_fit": ("", [str(int(u)) for u in used]),
        "line": ("", [str(s.line) if s.line else "" for s in segs]),
        "t_start": ("s", [cell(s.t_start) for s in segs]),
        "t_stop": ("s", [cell(s.t_stop) for s in segs]),
        "throttle": (unit, [cell(s.throttle) for s in segs]),
        "omega": ("rad/s", [s.omega for s in segs]),
        "omega_std": ("rad/s", [cell(s.omega_std) for s in segs]),
        "thrust": ("N", [s.thrust for s in segs]),
        "thrust_std": ("N", [cell(s.thrust_std) for s in segs]),
        "torque": ("N m", [cell(s.torque) for s in segs]),
        "torque_std": ("N m", [cell(s.torque_std) for s in segs]),
        "n_thrust": ("", [str(s.n_thrust) for s in segs]),
        "n_torque": ("", [str(s.n_torque) for s in segs]),
        "thrust_model": ("N", [model("thrust", s, u) for s, u in zip(segs, used)]),
        "torque_model": ("N m", [model("torque", s, u) for s, u in zip(segs, used)]),
    })
