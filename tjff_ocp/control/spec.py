"""Controller specification files (YAML): trim condition, LQR weights, closed-loop checks.

Example (``problems/hover_underwater.yaml``)::

    vehicle: vehicles/tjff.yaml        # relative to this file; default: the shipped vehicle
    trim:
      mode: hover_water                # hover_water | hover_air | float
      depth: 1.0                       # [m] below the surface (hover_water)
      heading_deg: 0.0
      tilts_deg: null                  # [b1, b2, b3, b4] held, or null: the solver picks (min power)
    lqr:
      max_deviation: {x_n: 0.2, phi_deg: 10, p_deg_s: 45, beta_deg: 30}   # Bryson's rule
      max_input: {omega: 20, beta_dot_deg_s: 120}
      Q: {z_n: 50.0}                   # per-state weights in SI units, override Bryson's entries
    closed_loop:
      duration: 20.0                   # [s]
      perturbation: {phi_deg: 10, theta_deg: -10, z_n: 0.2}
      search: {max_scale: 8.0, iterations: 7}

Signal keys are state or input names (``x_n``, ``omega_1``), groups of four (``omega``, ``beta``,
``beta_dot``, ``beta_cmd``), and in ``max_deviation``, ``max_input`` and ``perturbation`` angles may
be given in degrees with ``_deg`` (rad states) or ``_deg_s`` (rad/s signals). Inside the code
everything is SI and radians. Unknown keys, unknown signal names, a Q that is not positive
semi-definite and an R that is not positive definite are errors naming file, line and key.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from tjff_ocp.control.trim import TrimCondition
from tjff_ocp.errors import SpecError
from tjff_ocp.model import build_model
from tjff_ocp.model.vehicle import VehicleModel
from tjff_ocp.params import load_vehicle
from tjff_ocp.yamlio import StrictModel, load_yaml, validate_data

__all__ = ["TrimSpec", "LqrSpec", "SearchSpec", "ClosedLoopSpec", "ControllerSpec", "load_controller_spec",
           "resolve_signals"]

_GROUPS = ("omega", "beta", "beta_dot", "beta_cmd")


def resolve_signals(values: dict[str, float], names: tuple[str, ...], units: tuple[str, ...],
                    what: str, allow_degrees: bool = True) -> dict[str, float]:
    """Map YAML signal keys to SI values per signal name.

    Parameters
    ----------
    values : ``{key: value}`` as written (``phi_deg: 10``, ``omega: 20``, ``z_n: 0.2``)
    names, units : the signals (states or inputs) and their units
    what : 'state' or 'input' (for the error message)
    allow_degrees : accept ``*_deg`` (for 'rad' signals) and ``*_deg_s`` (for 'rad/s' signals)

    Returns
    -------
    dict of signal name -> value in SI units (radians).

    Raises
    ------
    ValueError
        naming the unknown key and the accepted names (pydantic turns it into a SpecError with line).
    """
    out: dict[str, float] = {}
    unit_of = dict(zip(names, units))
    for key, val in values.items():
        base, factor, need_unit = key, 1.0, None
        if allow_degrees and key.endswith("_deg_s"):
            base, factor, need_unit = key[:-6], np.pi / 180.0, "rad/s"
        elif allow_degrees and key.endswith("_deg"):
            base, factor, need_unit = key[:-4], np.pi / 180.0, "rad"
        if base in names:
            targets = [base]
        elif base in _GROUPS and f"{base}_1" in names:
            targets = [f"{base}_{i}" for i in range(1, 5)]
        else:
            raise ValueError(f"unknown {what} '{key}'; expected one of: {', '.join(names)} "
                             f"(or a group {', '.join(g for g in _GROUPS if g + '_1' in names)}"
                             + (", with _deg / _deg_s for angles)" if allow_degrees else ")"))
        for t in targets:
            if need_unit is not None and unit_of[t] != need_unit:
                raise ValueError(f"'{key}': {t} is in {unit_of[t]}, so it takes no '{key[len(base):]}' suffix")
            if t in out:
                raise ValueError(f"'{key}': {t} is given twice")
            out[t] = float(val) * factor
    return out


def _names(info: ValidationInfo, kind: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    ctx = info.context or {}
    if f"{kind}_names" not in ctx:
        raise ValueError("internal: controller specs must be loaded with load_controller_spec")
    return tuple(ctx[f"{kind}_names"]), tuple(ctx[f"{kind}_units"])


class TrimSpec(StrictModel):
    """The equilibrium to design around (YAML edge: degrees, depth/altitude in metres)."""

    mode: Literal["hover_water", "hover_air", "float"] = Field(description="hover_water | hover_air | float")
    depth: float | None = Field(None, description="[m] depth of the body origin below the surface (hover_water)")
    altitude: float | None = Field(None, description="[m] height of the body origin above the surface (hover_air)")
    x_n: float = Field(0.0, description="[m] north position")
    y_n: float = Field(0.0, description="[m] east position")
    heading_deg: float = Field(0.0, description="[deg] heading psi")
    tilts_deg: list[float] | None = Field(None, min_length=4, max_length=4,
                                          description="[deg] tilts beta_1..4 held fixed; null: chosen by the solver")
    level: bool = Field(True, description="roll and pitch fixed at zero (false: chosen by the solver)")
    omega_range: list[float] | None = Field(None, min_length=2, max_length=2,
                                            description="[rad/s] rotor-speed range overriding the gear's")

    @model_validator(mode="after")
    def _mode_keys(self) -> "TrimSpec":
        if self.mode == "hover_water":
            if self.depth is None:
                raise ValueError("mode hover_water needs 'depth' [m] (below the surface)")
            if self.altitude is not None:
                raise ValueError("'altitude' belongs to mode hover_air; use 'depth' for hover_water")
        elif self.mode == "hover_air":
            if self.altitude is None:
                raise ValueError("mode hover_air needs 'altitude' [m] (above the surface)")
            if self.depth is not None:
                raise ValueError("'depth' belongs to mode hover_water; use 'altitude' for hover_air")
        else:
            if self.depth is not None or self.altitude is not None:
                raise ValueError("mode float finds its own depth; remove 'depth'/'altitude'")
            if self.omega_range is not None:
                raise ValueError("mode float has the rotors off; 'omega_range' does not apply")
        if self.omega_range is not None and not 0 <= self.omega_range[0] <= self.omega_range[1]:
            raise ValueError(f"omega_range must be [lo, hi] with 0 <= lo <= hi (got {self.omega_range})")
        return self

    def condition(self, z_surface: float = 0.0) -> TrimCondition:
        """The trim request in SI units."""
        if self.mode == "hover_water":
            z = z_surface + float(self.depth)  # type: ignore[arg-type]
        elif self.mode == "hover_air":
            z = z_surface - float(self.altitude)  # type: ignore[arg-type]
        else:
            z = z_surface
        tilts = None if self.tilts_deg is None else tuple(float(b) for b in np.deg2rad(self.tilts_deg))
        rng = None if self.omega_range is None else (float(self.omega_range[0]), float(self.omega_range[1]))
        return TrimCondition(mode=self.mode, z_n=z, x_n=self.x_n, y_n=self.y_n,
                             psi=float(np.deg2rad(self.heading_deg)), tilts=tilts,  # type: ignore[arg-type]
                             level=self.level, omega_range=rng)


def _check_psd(M: list[list[float]], n: int, label: str, definite: bool) -> np.ndarray:
    A = np.asarray(M, dtype=float)
    if A.shape != (n, n):
        raise ValueError(f"{label} must be {n} x {n} (got {A.shape[0]} x {A.shape[1] if A.ndim == 2 else '?'})")
    if not np.allclose(A, A.T, atol=1e-12 * max(1.0, np.abs(A).max())):
        raise ValueError(f"{label} must be symmetric")
    lam = np.linalg.eigvalsh(A)
    tol = 1e-12 * max(1.0, np.abs(lam).max())
    if definite and lam.min() <= tol:
        raise ValueError(f"{label} is not positive definite (smallest eigenvalue {lam.min():.3g})")
    if not definite and lam.min() < -tol:
        raise ValueError(f"{label} is not positive semi-definite (smallest eigenvalue {lam.min():.3g})")
    return A


def _signal_weights(v: dict[str, float], info: ValidationInfo, kind: str, allow_degrees: bool, strict: bool,
                    message: str) -> dict[str, float]:
    """Resolve named per-signal values to SI and check their sign (> 0 if ``strict``, else >= 0)."""
    if not v:
        return v
    names, units = _names(info, kind)
    out = resolve_signals(v, names, units, kind, allow_degrees=allow_degrees)
    for k, x in out.items():
        if (strict and not x > 0) or (not strict and x < 0):
            raise ValueError(message.format(k=k, x=x))
    return out


class LqrSpec(StrictModel):
    """LQR weights: Bryson's rule from maximum acceptable deviations, with optional overrides."""

    max_deviation: dict[str, float] = Field(default_factory=dict,
                                            description="Bryson: Q_ii = 1 / dev_i^2 (SI, or *_deg, *_deg_s)")
    max_input: dict[str, float] = Field(default_factory=dict,
                                        description="Bryson: R_jj = 1 / du_j^2 about the trim (SI, or *_deg_s)")
    Q: dict[str, float] = Field(default_factory=dict, description="per-state weights (SI units), override Bryson")
    R: dict[str, float] = Field(default_factory=dict, description="per-input weights (SI units), override Bryson")
    Q_matrix: list[list[float]] | None = Field(None, description="full nx x nx state weight (replaces the rest)")
    R_matrix: list[list[float]] | None = Field(None, description="full nu x nu input weight (replaces the rest)")

    @field_validator("max_deviation")
    @classmethod
    def _dev(cls, v: dict[str, float], info: ValidationInfo) -> dict[str, float]:
        return _signal_weights(v, info, "state", True, True, "maximum deviation of {k} must be > 0 (got {x})")

    @field_validator("max_input")
    @classmethod
    def _inp(cls, v: dict[str, float], info: ValidationInfo) -> dict[str, float]:
        return _signal_weights(v, info, "input", True, True, "maximum input deviation of {k} must be > 0 (got {x})")

    @field_validator("Q")
    @classmethod
    def _q(cls, v: dict[str, float], info: ValidationInfo) -> dict[str, float]:
        return _signal_weights(v, info, "state", False, False,
                               "Q is not positive semi-definite: weight of {k} is {x} (must be >= 0)")

    @field_validator("R")
    @classmethod
    def _r(cls, v: dict[str, float], info: ValidationInfo) -> dict[str, float]:
        return _signal_weights(v, info, "input", False, True,
                               "R is not positive definite: weight of {k} is {x} (must be > 0)")

    @field_validator("Q_matrix")
    @classmethod
    def _qm(cls, v: list[list[float]] | None, info: ValidationInfo) -> list[list[float]] | None:
        if v is not None:
            _check_psd(v, len(_names(info, "state")[0]), "Q_matrix", definite=False)
        return v

    @field_validator("R_matrix")
    @classmethod
    def _rm(cls, v: list[list[float]] | None, info: ValidationInfo) -> list[list[float]] | None:
        if v is not None:
            _check_psd(v, len(_names(info, "input")[0]), "R_matrix", definite=True)
        return v


class SearchSpec(StrictModel):
    """Bisection on the scale of the perturbation direction."""

    max_scale: float = Field(8.0, gt=1.0, description="largest scale tried")
    iterations: int = Field(7, ge=1, le=30, description="bisection steps")


class ClosedLoopSpec(StrictModel):
    """Nonlinear closed-loop check from a perturbed initial state."""

    duration: float = Field(20.0, gt=0.0, le=3600.0, description="[s] simulated time (at most an hour)")
    perturbation: dict[str, float] = Field(default_factory=dict,
                                           description="initial deviation from trim (SI, or *_deg, *_deg_s)")
    settle_fraction: float = Field(0.05, gt=0.0, le=1.0,
                                   description="converged if every |x_i - x*_i| <= fraction * max_deviation_i at the end")
    search: SearchSpec | None = Field(None, description="tolerated-perturbation search; null: no search")

    @field_validator("perturbation")
    @classmethod
    def _pert(cls, v: dict[str, float], info: ValidationInfo) -> dict[str, float]:
        if not v:
            return v
        names, units = _names(info, "state")
        return resolve_signals(v, names, units, "state")


class ControllerSpec(StrictModel):
    """A controller design file: vehicle, trim, LQR weights, closed-loop check."""

    vehicle: str | None = Field(None, description="vehicle file, relative to this file (default: shipped)")
    trim: TrimSpec
    lqr: LqrSpec = Field(default_factory=LqrSpec)
    closed_loop: ClosedLoopSpec | None = None


def load_controller_spec(path: str | Path) -> tuple[ControllerSpec, VehicleModel]:
    """Load a controller YAML file and build its vehicle model.

    Returns
    -------
    (spec, model)

    Raises
    ------
    SpecError
        ``file:line: key.path: message`` for any problem in the file.
    """
    path = Path(path)
    data, lines = load_yaml(path, SpecError)
    vehicle: Path | None = None
    if isinstance(data, dict) and isinstance(data.get("vehicle"), str):
        vehicle = (path.parent / data["vehicle"]).resolve()
        if not vehicle.is_file():
            raise SpecError(str(path), f"vehicle file not found: {vehicle}", key="vehicle",
                            line=lines.get(("vehicle",)))
    model = build_model(load_vehicle(vehicle))
    ctx: dict[str, Any] = {"state_names": model.state_names, "state_units": model.state_units,
                           "input_names": model.input_names, "input_units": model.input_units}
    spec = validate_data(data, ControllerSpec, path, lines, SpecError, context=ctx)
    return spec, model
