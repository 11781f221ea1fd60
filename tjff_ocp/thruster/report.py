"""Result files of a thruster identification.

* ``thruster_<medium>.yaml``: a ``thrusters: {<medium>: {K_t, K_q, omega_min, omega_max}}``
  fragment in the vehicle-file format (each value with unit and a ``bench: ...`` source), checked
  against :class:`tjff_ocp.params.ThrusterMediumSpec`, to merge into a vehicle file. Written
  only for a fit that passed the physical checks.
* ``fit.json``: status, coefficients with standard errors and 95% intervals, the MAPE table
  (eq. 34, up/down, thrust/torque), segment counts, filter and detector settings.
* ``steady_points.csv``: one row per steady segment, units in the header.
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
    """The ``thrusters: {<medium>: ...}`` vehicle-file fragment (validated).

    Raises
    ------
    ParameterFileError
        If the fragment does not satisfy :class:`~tjff_ocp.params.ThrusterMediumSpec`.
    """
    f = ident.fit
    name = Path(ident.bench.path).name
    m = f.mape
    n = len(ident.fit_segments)

    def src(fit) -> str:  # type: ignore[no-untyped-def]
        q = fit.quantity
        rel = 100 * (fit.ci95[0, 1] - fit.coef[0]) / abs(fit.coef[0])
        const = "" if fit.free[2] else f", {fit.symbol}3 fixed at 0"
        return (f"bench: fitted by tjff-ocp fit-thruster from {name} ({n} steady segments{const}; "
                f"95% CI of {fit.symbol}1 +-{rel:.1f}%), MAPE {q} up {_pct(m[q]['up'])}, down {_pct(m[q]['down'])} "
                f"(eq. 34); valid for omega in [{f.omega_min:.4g}, {f.omega_max:.4g}] rad/s")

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
    Path(path).write_text(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=200))


def summary(ident: Identification, options: IdentifyOptions) -> dict:
    """JSON-ready summary of the identification (see the module docstring)."""
    f = ident.fit
    segs = ident.segments
    return to_jsonable({
        "status": "ok" if f.ok else "refused",
        "problems": list(f.problems),
        "medium": ident.medium,
        "bench_file": ident.bench.path,
        "model": "T = K_t1 w|w| + K_t2 w + K_t3 [N], Q = K_q1 w|w| + K_q2 w + K_q3 [N m] (eqs. 30-31)",
        "omega_range_rad_s": [f.omega_min, f.omega_max],
        "thrust": f.thrust.describe(),
        "torque": f.torque.describe(),
        "mape_percent": f.mape,
        "mape_definition": "eq. 34: 100/N sum |(y_steady - y_model) / y_model| over the steady points",
        "n_points": f.n_points,
        "fits_by_direction": {k: {q: v[q].describe() for q in ("thrust", "torque")}
                              for k, v in f.by_direction.items()},
        "segments": {"count": len(segs), "used_in_fit": len(ident.fit_segments),
                     "up": sum(s.direction == "up" for s in segs),
                     "down": sum(s.direction == "down" for s in segs),
                     "rest": sum(s.direction == "rest" for s in segs)},
        "tare": {"applied": options.tare, "thrust_N": ident.tare[0], "torque_N_m": ident.tare[1]},
        "signs": {"thrust": options.thrust_sign, "torque": options.torque_sign},
        "filter": ident.design.describe(),
        "segment_detector": options.segments.describe(),
        "streams": {"force_samples": int(ident.t.size), "force_rate_Hz": float(1.0 / np.median(np.diff(ident.t))),
                    "speed_samples": int(ident.bench.omega.size), "speed_rate_Hz": ident.bench.fs_omega,
                    "ignored_columns": list(ident.bench.ignored_columns)},
    })


def write_summary(ident: Identification, options: IdentifyOptions, path: str | Path) -> None:
    """Write :func:`summary` as indented JSON (:func:`tjff_ocp.results.write_json`)."""
    write_json(path, summary(ident, options))


def write_steady_points(ident: Identification, path: str | Path) -> None:
    """Write one row per steady segment with :func:`tjff_ocp.results.write_csv` (units in the header).

    Columns: ``segment``, ``direction`` (up/down/rest), ``used_in_fit`` (1/0), ``t_start [s]``,
    ``t_stop [s]``, ``throttle [-]`` (empty without a throttle channel), means and standard
    deviations of ``omega [rad/s]``, ``thrust [N]``, ``torque [N m]``, and the model values
    ``thrust_model [N]``, ``torque_model [N m]`` (empty for rest segments).
    """
    f = ident.fit
    segs = ident.segments
    used = [s.direction != "rest" for s in segs]

    def model(curve, s, u):  # type: ignore[no-untyped-def]
        return float(curve(s.omega)) if u else ""

    write_csv(path, {
        "segment": ("", [str(i) for i in range(len(segs))]),
        "direction": ("", [s.direction for s in segs]),
        "used_in_fit": ("", [str(int(u)) for u in used]),
        "t_start": ("s", [s.t_start for s in segs]),
        "t_stop": ("s", [s.t_stop for s in segs]),
        "throttle": ("-", ["" if math.isnan(s.throttle) else s.throttle for s in segs]),
        "omega": ("rad/s", [s.omega for s in segs]),
        "omega_std": ("rad/s", [s.omega_std for s in segs]),
        "thrust": ("N", [s.thrust for s in segs]),
        "thrust_std": ("N", [s.thrust_std for s in segs]),
        "torque": ("N m", [s.torque for s in segs]),
        "torque_std": ("N m", [s.torque_std for s in segs]),
        "thrust_model": ("N", [model(f.thrust, s, u) for s, u in zip(segs, used)]),
        "torque_model": ("N m", [model(f.torque, s, u) for s, u in zip(segs, used)]),
    })
