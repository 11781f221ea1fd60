"""The maneuver file: a YAML schema (pydantic) for multi-phase optimal-control problems.

A maneuver is a sequence of phases, each in one medium (``water``, ``air`` or ``surface``), with
its duration, rotor-speed range (its gear), tilt and attitude limits, depth or altitude bounds and
boundary conditions at its start and end. Consecutive phases are continuous in every state; the
boundary conditions at a phase's end are the event constraints at that phase boundary (depth at
the surface, vertical speed at breach, roll/pitch limits at breach); the duration of a surface
phase is the dwell for the gear and tilt change. Units at this edge: metres, seconds, degrees
(``*_deg``, ``*_deg_s``); everything is converted to SI/radians inside.

Errors name ``file:line: key.path: what was expected``; unknown keys are errors. The JSON Schema
(for editor completion) is :func:`json_schema` or ``tjff-ocp solve --schema``; the file format is
documented in ``docs/maneuver_files.md``.
"""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import Field, field_validator, model_validator

from tjff_ocp.errors import SpecError
from tjff_ocp.yamlio import StrictModel, check_key_path, dotted, load_yaml, parse_yaml_text, validate_data

__all__ = ["Range", "PointSpec", "PhaseSpec", "ObjectiveSpec", "TranscriptionSpec", "SolverSpec",
           "OutputsSpec", "ManeuverSpec", "load_maneuver", "json_schema", "apply_overrides"]


class Range(StrictModel):
    """An interval ``{min: .., max: ..}``; either end may be omitted (unbounded). A plain number
    ``v`` means the fixed value ``{min: v, max: v}``."""

    min: float | None = None
    max: float | None = None

    @model_validator(mode="before")
    @classmethod
    def _number(cls, data: Any) -> Any:
        if isinstance(data, bool):
            raise ValueError(f"expected a number or {{min, max}} (got {data!r})")
        if isinstance(data, (int, float)):
            return {"min": float(data), "max": float(data)}
        if not isinstance(data, dict):
            raise ValueError(f"expected a number or a mapping {{min: .., max: ..}} (got {data!r})")
        return data

    @model_validator(mode="after")
    def _order(self) -> "Range":
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"lower bound min = {self.min} is above upper bound max = {self.max}")
        for v in (self.min, self.max):
            if v is not None and not math.isfinite(v):
                raise ValueError("bounds must be finite numbers (omit a key for 'unbounded')")
        return self

    def pair(self) -> tuple[float, float]:
        """(lb, ub) with infinities for missing ends."""
        return (-math.inf if self.min is None else self.min, math.inf if self.max is None else self.max)


#: A boundary value: a number (fixed) or a range.
Value = Range


def _pair(v: Range | None, scale: float = 1.0) -> tuple[float, float] | None:
    if v is None:
        return None
    lo, hi = v.pair()
    return lo * scale, hi * scale


class PointSpec(StrictModel):
    """Conditions at a phase start or end. Every value is a number (fixed) or ``{min, max}``.

    Positions in the NED earth frame: ``depth`` = z_n - z_surface [m] (positive below the
    surface) or ``altitude`` = -depth [m]; angles in degrees; body velocities in m/s and deg/s.
    """

    x: Value | None = Field(None, description="north position x_n [m]")
    y: Value | None = Field(None, description="east position y_n [m]")
    depth: Value | None = Field(None, description="depth of the body origin below the surface [m] (NED z)")
    altitude: Value | None = Field(None, description="height of the body origin above the surface [m]")
    roll_deg: Value | None = Field(None, description="roll angle phi [deg]")
    pitch_deg: Value | None = Field(None, description="pitch angle theta [deg] (|theta| < 90)")
    yaw_deg: Value | None = Field(None, description="yaw angle psi [deg]")
    u: Value | None = Field(None, description="body surge velocity [m/s]")
    v: Value | None = Field(None, description="body sway velocity [m/s]")
    w: Value | None = Field(None, description="body heave velocity [m/s] (FRD, + down)")
    p_deg_s: Value | None = Field(None, description="roll rate [deg/s]")
    q_deg_s: Value | None = Field(None, description="pitch rate [deg/s]")
    r_deg_s: Value | None = Field(None, description="yaw rate [deg/s]")
    beta_deg: list[Range | None] | None = Field(None, description="tilt angles beta_1..4 [deg]; null = free",
                                                min_length=4, max_length=4)
    vertical_speed: Value | None = Field(None, description="earth-frame vertical velocity dz_n/dt [m/s] "
                                                           "(NED: negative = rising)")
    rotor_depth: Value | None = Field(None, description="depth of every rotor below the surface [m]")
    at_rest: bool = Field(False, description="all body velocities and rates zero")
    hover: bool = Field(False, description="at rest, zero accelerations and zero tilt rates (a trim)")

    @model_validator(mode="after")
    def _check(self) -> "PointSpec":
        if self.depth is not None and self.altitude is not None:
            raise ValueError("give either depth or altitude, not both")
        for name in ("roll_deg", "pitch_deg"):
            pr = _pair(getattr(self, name))
            if pr is not None and (abs(pr[0]) >= 90 or abs(pr[1]) >= 90) and \
                    (math.isfinite(pr[0]) or math.isfinite(pr[1])):
                if max(abs(x) for x in pr if math.isfinite(x)) >= 90:
                    raise ValueError(f"{name} must stay within (-90, 90) deg (Euler-angle singularity)")
        return self

    def depth_pair(self) -> tuple[float, float] | None:
        """Bounds on depth [m] from ``depth`` or ``altitude``."""
        if self.depth is not None:
            return _pair(self.depth)
        if self.altitude is not None:
            lo, hi = _pair(self.altitude)  # type: ignore[misc]
            return -hi, -lo
        return None


class DurationSpec(StrictModel):
    """A phase duration: a number (fixed, [s]) or ``{min, max, guess}`` with ``min > 0``."""

    fixed: float | None = Field(None, description="fixed duration [s]")
    min: float | None = Field(None, description="lower bound [s], strictly positive")
    max: float | None = Field(None, description="upper bound [s]")
    guess: float | None = Field(None, description="initial guess [s]")

    @model_validator(mode="before")
    @classmethod
    def _number(cls, data: Any) -> Any:
        if isinstance(data, bool):
            raise ValueError(f"expected a duration in s or {{min, max, guess}} (got {data!r})")
        if isinstance(data, (int, float)):
            return {"fixed": float(data)}
        return data

    @model_validator(mode="after")
    def _check(self) -> "DurationSpec":
        if self.fixed is not None:
            if not self.fixed > 0:
                raise ValueError(f"a fixed duration must be > 0 s (got {self.fixed})")
            if self.min is not None or self.max is not None:
                raise ValueError("give either a fixed duration or {min, max}, not both")
            return self
        if self.min is None or not self.min > 0:
            raise ValueError(f"a free duration needs a strictly positive lower bound (min = {self.min}); "
                             "use e.g. min: 0.1")
        if self.max is None:
            raise ValueError("a free duration needs an upper bound max [s]")
        if self.max < self.min:
            raise ValueError(f"lower bound min = {self.min} is above upper bound max = {self.max}")
        if self.guess is not None and not self.min <= self.guess <= self.max:
            raise ValueError(f"guess {self.guess} is outside [min, max] = [{self.min}, {self.max}]")
        return self


class GuessSpec(StrictModel):
    """Initial-guess hints of a phase (optional)."""

    omega: float | None = Field(None, ge=0, le=5000, description="rotor speed guess [rad/s] (all rotors)")
    beta_deg: list[Annotated[float, Field(ge=-180, le=180)]] | None = Field(
        None, min_length=4, max_length=4, description="tilt guess [deg] (constant over the phase)")
    depth: list[float] | None = Field(None, min_length=2, max_length=2,
                                      description="depth guess [m] at the phase start and end (linear between)")


class PhaseSpec(StrictModel):
    """One phase of the maneuver."""

    name: str = Field(min_length=1, description="unique phase name")
    medium: Literal["water", "air", "surface"] = Field(
        description="water: hull and rotors submerged, water gear; air: every rotor out of the water, "
                    "air gear; surface: the crossing, water gear")
    duration: DurationSpec = Field(description="fixed duration [s] or {min, max, guess}")
    intervals: int | None = Field(None, ge=1, le=2000, description="mesh intervals (default: transcription.intervals)")
    omega_min: float | None = Field(None, ge=0, description="rotor speed lower bound [rad/s] (default: the gear's)")
    omega_max: float | None = Field(None, gt=0, description="rotor speed upper bound [rad/s] (default: the gear's)")
    tilt_min_deg: float | None = Field(None, ge=-180, le=180, description="tilt lower bound [deg] (default: vehicle)")
    tilt_max_deg: float | None = Field(None, ge=-180, le=180, description="tilt upper bound [deg] (default: vehicle)")
    tilt_rate_max_deg_s: float | None = Field(None, gt=0, description="tilt rate bound [deg/s] (default: vehicle)")
    tilt_target_deg: list[Annotated[float, Field(ge=-180, le=180)]] | None = Field(
        None, min_length=4, max_length=4, description="tilt angles to reach at the phase end [deg]")
    roll_max_deg: float = Field(45.0, gt=0, lt=90, description="|roll| bound along the phase [deg]")
    pitch_max_deg: float = Field(45.0, gt=0, lt=90, description="|pitch| bound along the phase [deg] (< 90)")
    depth: Range | None = Field(None, description="bounds on the depth of the body origin [m] along the phase")
    altitude: Range | None = Field(None, description="bounds on the altitude of the body origin [m] along the phase")
    start: PointSpec = Field(default_factory=PointSpec, description="conditions at the phase start")
    end: PointSpec = Field(default_factory=PointSpec, description="conditions at the phase end (event constraints)")
    guess: GuessSpec = Field(default_factory=GuessSpec, description="initial-guess hints")

    @model_validator(mode="after")
    def _check(self) -> "PhaseSpec":
        if self.omega_min is not None and self.omega_max is not None and self.omega_min > self.omega_max:
            raise ValueError(f"omega_min = {self.omega_min} is above omega_max = {self.omega_max}")
        if self.tilt_min_deg is not None and self.tilt_max_deg is not None and self.tilt_min_deg > self.tilt_max_deg:
            raise ValueError(f"tilt_min_deg = {self.tilt_min_deg} is above tilt_max_deg = {self.tilt_max_deg}")
        if self.depth is not None and self.altitude is not None:
            raise ValueError("give either depth or altitude bounds, not both")
        # media consistency of the boundary conditions (hull origin depth; surface at 0)
        for where in ("start", "end"):
            dp = getattr(self, where).depth_pair()
            if dp is None:
                continue
            lo, hi = dp
            if self.medium == "water" and hi <= 0:
                raise ValueError(f"{where}: a water phase cannot have its {where} in the air (depth <= {hi:g} m); "
                                 "use medium: surface or air, or a depth > 0")
            if self.medium == "air" and lo >= 0:
                raise ValueError(f"{where}: an air phase cannot have its {where} under water (depth >= {lo:g} m); "
                                 "use medium: surface or water, or a depth < 0")
        return self

    def depth_range(self) -> tuple[float, float]:
        """(lb, ub) on depth [m] along the phase."""
        if self.depth is not None:
            return self.depth.pair()
        if self.altitude is not None:
            lo, hi = self.altitude.pair()
            return -hi, -lo
        return -math.inf, math.inf


class ObjectiveSpec(StrictModel):
    """Weighted sum of objective terms (at least one weight > 0)."""

    min_time: float = Field(0.0, ge=0, description="weight on the total duration [1/s]")
    min_energy: float = Field(0.0, ge=0, description="weight on the rotor energy, integral of model output 'power' [1/J]")
    control_effort: float = Field(0.0, ge=0, description="weight on the integral of sum((u/u_nominal)^2) [1/s]")
    control_rate: float = Field(0.0, ge=0, description="weight on the integral of sum((du/dt / u_nominal)^2) "
                                                      "[s]: smoothness regularization (finite rotor/servo bandwidth)")

    @model_validator(mode="after")
    def _some(self) -> "ObjectiveSpec":
        if self.min_time == 0 and self.min_energy == 0 and self.control_effort == 0:
            raise ValueError("objective: give at least one positive weight (min_time, min_energy, control_effort)")
        return self


class TranscriptionSpec(StrictModel):
    """Transcription method and mesh."""

    method: Literal["radau", "hermite_simpson"] = Field("radau", description="collocation method")
    degree: int = Field(3, ge=1, le=9, description="Radau collocation degree")
    compressed: bool = Field(False, description="Hermite-Simpson: eliminate the midpoint state")
    intervals: int = Field(20, ge=1, le=2000, description="mesh intervals per phase")
    resim_tol: float = Field(1e-3, gt=0, description="max normalized re-simulation error for 'solved'")
    refine: bool = Field(True, description="h-refine the mesh until resim_tol is met")
    max_refinements: int = Field(8, ge=0, le=20, description="maximum mesh-refinement re-solves (the refinement "
                                                             "also stops when the error grows two rounds in a row)")
    presolve_intervals: int | None = Field(
        None, ge=1, le=2000, description="intervals per phase of a coarse pre-solve whose optimum (primal and dual) "
                                         "warm-starts the first mesh (default: none)")


class SolverSpec(StrictModel):
    """The NLP solver, its options and the initial guess. ``solver: fatrop`` is short for
    ``solver: {name: fatrop}``."""

    name: Literal["ipopt", "fatrop"] = Field(
        "ipopt", description="NLP solver: ipopt (default; MUMPS) or fatrop (structure-exploiting, on the "
                             "stage-wise layout; radau only)")
    guess: Literal["interpolate", "simulate"] = Field("interpolate", description="initial-guess strategy")
    guess_tilt_offset_deg: float = Field(
        0.0, ge=-90, le=90, description="added to the four tilt guesses of every phase [deg]: a start off the "
                                        "mirror-symmetric tilt pattern (b, b, -b, -b), which leads the solver to a saddle")
    ipopt: dict[str, Union[float, int, str]] = Field(default_factory=dict, description="IPOPT options")
    fatrop: dict[str, Union[float, int, str, bool]] = Field(default_factory=dict,
                                                            description="FATROP options (with name: fatrop)")
    guess_library: bool = Field(True, description="start from the nearest solved neighbour in the shipped library "
                                                  "of solved maneuvers (same phases and method; skips the pre-solve; "
                                                  "falls back to the cold path if that solve fails); false: the cold "
                                                  "guess and pre-solve only (docs/maneuver_files.md)")
    guess_library_candidates: Optional[int] = Field(
        None, ge=1, le=4, description="with guess_library: the pre-solve starts from this many nearest entries and "
                                      "the lowest converged objective goes on (null: library.CANDIDATES, 1); 2 "
                                      "reached the cold path's minimum or a lower one more often on randomized "
                                      "variants, at the other candidates' pre-solve iterations (docs/maneuver_files.md)")
    warm_predictor: Union[bool, Literal["stretch", "tangent", "homotopy"]] = Field(
        "homotopy", description="with --warm-start, where IPOPT starts: homotopy (two SQP steps to the changed "
                                "bounds, each QP solved by an active-set homotopy), tangent (true: the "
                                "tangential predictor) or stretch (false: the stretched previous optimum); "
                                "BENCHMARKS.md, warm re-solve round 8")

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, data: Any) -> Any:
        if isinstance(data, str):
            return {"name": data}
        return data

    @field_validator("ipopt", mode="before")
    @classmethod
    def _ipopt_options(cls, v: Any) -> Any:
        if isinstance(v, dict):  # names, types and ranges from IPOPT's own option list
            from tjff_ocp.solver_options import check_ipopt_options
            return check_ipopt_options(v)
        return v

    @field_validator("fatrop", mode="before")
    @classmethod
    def _fatrop_options(cls, v: Any) -> Any:
        if isinstance(v, dict) and v:  # FATROP itself says which names it knows
            from tjff_ocp.solver_options import check_fatrop_options
            return check_fatrop_options(v)
        return v


class OutputsSpec(StrictModel):
    """What the CLI writes besides summary.json and the solution file."""

    plots: bool = Field(True, description="write PNG plots")
    samples_per_interval: int = Field(4, ge=1, le=100, description="trajectory.csv samples per mesh interval")


class ManeuverSpec(StrictModel):
    """A maneuver file."""

    name: str = Field(min_length=1, description="maneuver name")
    description: str = Field("", description="free text")
    vehicle: str = Field("vehicles/tjff.yaml", description="vehicle file, relative to this file")
    phases: list[PhaseSpec] = Field(min_length=1, description="phases in sequence")
    objective: ObjectiveSpec = Field(description="objective weights")
    transcription: TranscriptionSpec = Field(default_factory=TranscriptionSpec)
    solver: SolverSpec = Field(default_factory=SolverSpec)
    outputs: OutputsSpec = Field(default_factory=OutputsSpec)

    @model_validator(mode="after")
    def _phases(self) -> "ManeuverSpec":
        names = [p.name for p in self.phases]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"phases: duplicate phase name(s) {sorted(dup)}")
        for a, b in zip(self.phases[:-1], self.phases[1:]):
            if {a.medium, b.medium} == {"water", "air"}:
                raise ValueError(f"phases '{a.name}' ({a.medium}) and '{b.name}' ({b.medium}) are adjacent: "
                                 "the gear change needs a surface phase between water and air")
        if self.solver.name == "fatrop" and self.transcription.method != "radau":
            raise ValueError(f"solver: fatrop needs transcription.method: radau (the stage-wise layout is built "
                             f"for Radau collocation), got {self.transcription.method}; use solver: ipopt")
        if self.solver.name != "fatrop" and self.solver.fatrop:
            raise ValueError("solver.fatrop options are given but solver.name is not fatrop")
        return self


def json_schema() -> dict[str, Any]:
    """The JSON Schema of maneuver files (for editor completion and validation)."""
    schema = ManeuverSpec.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "tjff-ocp maneuver file"
    return schema


def _set_path(data: Any, path: str, value: Any, where: str) -> None:
    """Set ``a.b[0].c`` / ``a.b.0.c`` / ``phases.<name>.c`` in nested data."""
    parts: list[str | int] = []
    for tok in path.replace("[", ".").replace("]", "").split("."):
        if tok == "":
            continue
        parts.append(int(tok) if tok.lstrip("-").isdigit() else tok)
    if not parts:
        raise SpecError(where, "empty key path in --set")
    cur = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(cur, list):
            if isinstance(part, str):
                hits = [k for k, item in enumerate(cur) if isinstance(item, dict) and item.get("name") == part]
                if not hits:
                    raise SpecError(where, f"--set {path}: no list item named {part!r}", key=dotted(tuple(parts[:i + 1])))
                part = hits[0]
            if not -len(cur) <= part < len(cur):
                raise SpecError(where, f"--set {path}: index {part} out of range (0..{len(cur) - 1})",
                                key=dotted(tuple(parts[:i + 1])))
        elif isinstance(cur, dict):
            if not last and part not in cur:
                cur[part] = {}
        else:
            raise SpecError(where, f"--set {path}: {dotted(tuple(parts[:i]))} is not a mapping or list")
        if last:
            cur[part] = value
        else:
            cur = cur[part]


def apply_overrides(data: Any, overrides: list[str], where: str, model: Any = None) -> Any:
    """Apply ``key.path=value`` overrides (values parsed as YAML) to parsed data (a copy).

    With ``model`` (a schema), a key path the schema does not have is an error naming the nearest
    valid path.
    """
    data = copy.deepcopy(data)
    for item in overrides or []:
        if "=" not in item:
            raise SpecError(where, f"--set expects key.path=value (got {item!r})")
        key, text = item.split("=", 1)
        if model is not None:
            parts = [int(t) if t.lstrip("-").isdigit() else t
                     for t in key.strip().replace("[", ".").replace("]", "").split(".") if t]
            check_key_path(model, parts, where, item)
        if text.lstrip().startswith(("!", "&", "*")):
            raise SpecError(where, f"--set {item}: tags, anchors and aliases are not allowed in values "
                                   "(quote the value for a plain string)", key=key.strip())
        try:
            value = parse_yaml_text(text, f"--set {key.strip()}")[0] if text.strip() else None
        except SpecError:
            value = text
        _set_path(data, key.strip(), value, where)
    return data


def load_maneuver(path: str | Path, overrides: list[str] | None = None) -> tuple[ManeuverSpec, Path]:
    """Load and validate a maneuver file; returns the spec and the resolved vehicle file path.

    Raises
    ------
    SpecError
        ``file:line: key.path: message`` for any schema violation (or a bad ``--set``).
    """
    path = Path(path)
    data, lines = load_yaml(path, SpecError)
    if overrides:
        data = apply_overrides(data, overrides, str(path), ManeuverSpec)
    spec = validate_data(data, ManeuverSpec, path, lines, SpecError)
    vehicle = Path(spec.vehicle)
    if not vehicle.is_absolute():
        vehicle = (path.parent / vehicle).resolve()
    if not vehicle.is_file():
        raise SpecError(str(path), f"vehicle file not found: {vehicle}", key="vehicle",
                        line=lines.get(("vehicle",)))
    return spec, vehicle
