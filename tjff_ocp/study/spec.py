"""The study file: a base spec, what varies, what to collect, where to run.

Example (``problems/studies/water_exit_design.yaml``)::

    name: water_exit_design
    base:
      kind: solve                      # solve | linearize | track
      spec: ../water_exit.yaml         # relative to this file
      set: {transcription.intervals: 12, outputs.plots: false}   # fixed --set overrides
    vary:
      method: grid                     # grid | random | lhs
      parameters:
        - key: spec.phases.submerged.tilt_rate_max_deg_s   # any --set key path, prefixed spec.
          name: tilt_rate_max
          values: [60, 120, 172]
        - key: spec.phases.submerged.start.depth
          name: start_depth
          range: {min: 0.6, max: 1.4, steps: 3}
    outputs: [objective, final_time, resim_error, summary.phase_durations_s.breach]

A parameter key is ``spec.<--set key path>`` (a key of the base spec, as ``tjff-ocp solve --set``
takes it) or ``vehicle.<vehicle file key>`` (``vehicle.rigid_body.volume``,
``vehicle.effects.current_n[0]``; the ``value`` of that quantity), plus the factors
``vehicle.damping.scale`` (linear, quadratic and coupling damping) and ``vehicle.added_mass.scale``.
Errors name ``file:line: key.path: message``; a bad key path names the nearest valid one.
"""
from __future__ import annotations

import copy
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, model_validator

from tjff_ocp.errors import SpecError
from tjff_ocp.yamlio import KeyLines, StrictModel, dotted, load_yaml, validate_data

__all__ = ["Distribution", "RangeSpec", "ParameterSpec", "VarySpec", "BaseSpec", "TrackingSpec",
           "ContinuationSpec", "ClusterSpec", "PlotSpec", "StudySpec", "Study", "load_study",
           "OUTPUTS", "SUMMARY_KEYS", "VEHICLE_FACTORS", "parse_path", "get_path", "set_path"]

#: Outputs each kind of base spec can collect, with their units (besides ``summary.<path>``).
OUTPUTS: dict[str, dict[str, str]] = {
    "solve": {"objective": "", "final_time": "s", "resim_error": "", "max_violation": "",
              "refinements": "", "build_time": "s", "solve_time": "s"},
    "linearize": {"trim_power": "W", "trim_residual": "", "stability_margin": "1/s",
                  "closed_loop_converged": "", "tolerated_scale": "", "saturated_fraction": "",
                  "trim_iterations": ""},
    "track": {"tracking_error": "m", "final_position_error": "m", "open_loop_error": "m",
              "saturated_fraction": "", "plan_objective": "", "plan_final_time": "s", "plan_iterations": ""},
}

#: Top-level keys of the summary each kind writes (``summary.<key>...`` outputs are checked against them).
SUMMARY_KEYS: dict[str, tuple[str, ...]] = {
    "solve": ("status", "success", "message", "ipopt_status", "objective", "final_time_s", "phase_durations_s",
              "phase_intervals", "method", "ipopt_iterations", "build_time_s", "solve_time_s",
              "max_resimulation_error", "resimulation_error_per_phase", "resimulation_tolerance",
              "max_constraint_violation", "worst_violations", "mesh_refinements", "history"),
    "linearize": ("vehicle", "trim_mode", "state_names", "state_units", "input_names", "input_units", "trim",
                  "A", "B", "K", "Q", "R", "open_loop_eigenvalues", "closed_loop_eigenvalues", "open_loop_modes",
                  "stabilizable", "closed_loop_stable", "closed_loop"),
    "track": ("tracking_error_m", "final_position_error_m", "open_loop_error_m", "simulation_success",
              "saturated_fraction", "max_error_per_axis_m", "plan", "tracked"),
}

#: Study-level factors on vehicle parameters a vehicle file does not hold as numbers
#: (damping given ``from: cfd_tables`` is fitted at load time).
VEHICLE_FACTORS = {"damping.scale": "damping_linear, damping_quadratic and damping_coupling x factor",
                   "added_mass.scale": "added-mass matrix x factor"}

#: Units and lengths of the optional ``effects`` entries (created when a study sets one the file omits).
_EFFECT_UNITS = {"current_n": ("m/s", 3), "thrust_inflow_loss": ("N s^2/m", None),
                 "thrust_inflow_quadratic": ("N s^2/m^2", None), "surface_thrust_loss": ("1", None),
                 "surface_loss_reach": ("m", None), "surface_loss_table": ("1", 5)}


class Distribution(StrictModel):
    """A Monte-Carlo distribution of one parameter.

    ``uniform`` {min, max}; ``normal`` {mean, std}; ``truncnormal`` {mean, std, min, max};
    ``relative`` {percent, shape: uniform | normal}: the nominal value (the base spec's or the
    vehicle file's) times 1 + percent/100 * s, with s uniform in [-1, 1] or standard normal.
    """

    kind: Literal["uniform", "normal", "truncnormal", "relative"] = Field(description="distribution family")
    min: float | None = Field(None, description="lower end (uniform, truncnormal)")
    max: float | None = Field(None, description="upper end (uniform, truncnormal)")
    mean: float | None = Field(None, description="mean (normal, truncnormal)")
    std: float | None = Field(None, gt=0, description="standard deviation (normal, truncnormal)")
    percent: float | None = Field(None, gt=0, lt=100, description="relative spread [%] (relative)")
    shape: Literal["uniform", "normal"] = Field("uniform", description="relative: uniform in +-percent or "
                                                                      "normal with std = percent")

    @model_validator(mode="after")
    def _keys(self) -> "Distribution":
        need = {"uniform": ("min", "max"), "normal": ("mean", "std"), "truncnormal": ("mean", "std", "min", "max"),
                "relative": ("percent",)}[self.kind]
        allowed = set(need) | ({"shape"} if self.kind == "relative" else set())
        for k in ("min", "max", "mean", "std", "percent"):
            v = getattr(self, k)
            if k in need and v is None:
                raise ValueError(f"a {self.kind} distribution needs {', '.join(need)} (missing {k})")
            if k not in allowed and v is not None:
                raise ValueError(f"a {self.kind} distribution takes {', '.join(sorted(allowed))}, not {k}")
            if v is not None and not math.isfinite(v):
                raise ValueError(f"{k} must be a finite number")
        if self.min is not None and self.max is not None and not self.min < self.max:
            raise ValueError(f"min = {self.min} must be below max = {self.max}")
        return self


class RangeSpec(StrictModel):
    """A grid axis: ``steps`` evenly spaced values from ``min`` to ``max`` (both included)."""

    min: float
    max: float
    steps: int = Field(ge=2, le=1000, description="number of values (>= 2)")

    @model_validator(mode="after")
    def _order(self) -> "RangeSpec":
        if not self.min < self.max:
            raise ValueError(f"min = {self.min} must be below max = {self.max}")
        return self


class ParameterSpec(StrictModel):
    """One varied parameter: a key and exactly one of ``values``, ``range`` (grids) or ``distribution``."""

    key: str = Field(min_length=3, description="spec.<--set key path> or vehicle.<vehicle file key>")
    name: str | None = Field(None, min_length=1, description="column name (default: the key)")
    unit: str | None = Field(None, description="unit for the column header (default: inferred)")
    values: list[float] | None = Field(None, min_length=1, description="grid values")
    range: RangeSpec | None = Field(None, description="grid {min, max, steps}")
    distribution: Distribution | None = Field(None, description="Monte-Carlo distribution (random, lhs)")

    @model_validator(mode="after")
    def _one(self) -> "ParameterSpec":
        given = [k for k in ("values", "range", "distribution") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of values, range, distribution (got {', '.join(given) or 'none'})")
        if not self.key.startswith(("spec.", "vehicle.")):
            raise ValueError(f"key {self.key!r} must start with 'spec.' (a key of the base spec, as --set takes "
                             "it) or 'vehicle.' (a vehicle file key)")
        if self.values is not None and not all(math.isfinite(v) for v in self.values):
            raise ValueError("values must be finite numbers")
        return self

    @property
    def column(self) -> str:
        """The column name in the results table."""
        return self.name or self.key


class VarySpec(StrictModel):
    """What varies and how the cases are drawn."""

    method: Literal["grid", "random", "lhs"] = Field("grid", description="grid: every combination of the "
                                                     "values; random: independent draws; lhs: Latin hypercube")
    samples: int | None = Field(None, ge=1, le=100000, description="number of cases (random, lhs)")
    seed: int = Field(0, ge=0, description="random seed (random, lhs): the same seed draws the same cases")
    parameters: list[ParameterSpec] = Field(min_length=1, description="the varied parameters")

    @model_validator(mode="after")
    def _method(self) -> "VarySpec":
        cols = [p.column for p in self.parameters]
        dup = sorted({c for c in cols if cols.count(c) > 1})
        if dup:
            raise ValueError(f"parameter names must be unique (repeated: {', '.join(dup)})")
        if self.method == "grid":
            for i, p in enumerate(self.parameters):
                if p.distribution is not None:
                    raise ValueError(f"parameters[{i}] ({p.column}): method grid takes values or range; "
                                     "a distribution needs method random or lhs")
            if self.samples is not None:
                raise ValueError("samples applies to method random or lhs; a grid has one case per combination")
        else:
            for i, p in enumerate(self.parameters):
                if p.distribution is None:
                    raise ValueError(f"parameters[{i}] ({p.column}): method {self.method} draws from a "
                                     "distribution; give distribution: {kind: uniform, min: .., max: ..}")
            if self.samples is None:
                raise ValueError(f"method {self.method} needs samples (the number of cases)")
        return self


class BaseSpec(StrictModel):
    """The spec every case starts from."""

    kind: Literal["solve", "linearize", "track"] = Field(
        description="solve: a maneuver file (tjff-ocp solve); linearize: a trim/LQR file (tjff-ocp linearize); "
                    "track: TVLQR tracking of the maneuver file's planned solution on each case's vehicle")
    spec: str = Field(min_length=1, description="the base spec file, relative to the study file")
    set: dict[str, Any] = Field(default_factory=dict, description="fixed overrides {key.path: value} (as --set)")
    vehicle: dict[str, Any] = Field(default_factory=dict, description="fixed vehicle overrides {vehicle file key: value}")


class TrackingSpec(StrictModel):
    """The closed-loop tracking run (base kind ``track``)."""

    omega_margin: float = Field(0.85, gt=0.1, le=1.0, description="the plan keeps its rotor speeds below this "
                                "fraction of each gear's maximum (the tracking controller gets the full range)")
    points_per_interval: int = Field(4, ge=1, le=20, description="reference samples per mesh interval")
    max_position_error: float = Field(0.1, gt=0, description="[m] a case is tracked if the worst position error "
                                                             "stays below this")
    open_loop: bool = Field(True, description="also replay the planned controls open loop (open_loop_error)")


class ContinuationSpec(StrictModel):
    """Warm start from the nearest solved neighbour (base kind ``solve``)."""

    enabled: bool = Field(True, description="start each case from its nearest solved neighbour's primal and dual "
                                            "values (IPOPT warm start)")
    cold_retry: bool = Field(True, description="re-solve from the cold guess if the warm-started solve fails")
    max_distance: float = Field(1.0, gt=0, description="largest neighbour distance used (parameters scaled to "
                                                       "their ranges over the study, Euclidean)")


class ClusterSpec(StrictModel):
    """An existing Dask distributed cluster (``dask://HOST:PORT`` or ``tcp://HOST:PORT``)."""

    address: str = Field(min_length=3, description="scheduler address")


class PlotSpec(StrictModel):
    """One plot from the table: ``response`` (z over x, or over x and y) or ``success`` (rate map)."""

    kind: Literal["response", "success", "histogram"] = Field(description="response, success (rate map) or histogram")
    x: str = Field(description="parameter column (histogram: the output)")
    y: str | None = Field(None, description="second parameter column (2-D maps)")
    z: str | None = Field(None, description="output column (response)")
    bins: int = Field(6, ge=2, le=100, description="bins per axis for sampled (non-grid) parameters")


class StudySpec(StrictModel):
    """A study file."""

    name: str = Field(min_length=1, description="study name")
    description: str = Field("", description="free text")
    base: BaseSpec
    vary: VarySpec
    outputs: list[str] = Field(default_factory=list, description="outputs to collect (besides status, "
                               "iterations, wall time): builtin names or summary.<dotted path>")
    tracking: TrackingSpec | None = Field(None, description="tracking options (kind: track)")
    continuation: ContinuationSpec = Field(default_factory=ContinuationSpec)
    cluster: ClusterSpec | None = Field(None, description="run on a Dask cluster (default: local process pool)")
    workers: int | None = Field(None, ge=1, le=1024, description="local pool size (default: the machine's cores)")
    plots: list[PlotSpec] | None = Field(None, description="plots (default: chosen from the varied parameters)")

    @model_validator(mode="after")
    def _kind(self) -> "StudySpec":
        if self.tracking is not None and self.base.kind != "track":
            raise ValueError(f"tracking options apply to base.kind track (this study is {self.base.kind})")
        known = OUTPUTS[self.base.kind]
        for i, name in enumerate(self.outputs):
            if name.startswith("summary."):
                top = parse_path(name[len("summary."):])
                if not top or top[0] not in SUMMARY_KEYS[self.base.kind]:
                    near = _nearest(str(top[0]) if top else "", SUMMARY_KEYS[self.base.kind], "summary.")
                    raise ValueError(f"outputs[{i}]: {name!r} is not a field of the {self.base.kind} summary"
                                     f"{near}")
            elif name not in known:
                near = _nearest(name, list(known) + ["summary."], "")
                raise ValueError(f"outputs[{i}]: unknown output {name!r} for base.kind {self.base.kind}; expected "
                                 f"one of {', '.join(known)} or summary.<path>{near}")
        if len(set(self.outputs)) != len(self.outputs):
            raise ValueError("outputs: an output is listed twice")
        params = [p.column for p in self.vary.parameters]
        columns = params + list(self.outputs) + ["iterations", "wall_time"]
        for i, ps in enumerate(self.plots or []):
            for axis in ("x", "y", "z"):
                col = getattr(ps, axis)
                pool = columns if (ps.kind == "histogram" or axis == "z") else params
                if col is not None and col not in pool:
                    raise ValueError(f"plots[{i}].{axis}: {col!r} is not a "
                                     f"{'column' if pool is columns else 'parameter'} of this study; expected one "
                                     f"of {', '.join(pool)}{_nearest(col, pool, '')}")
            if ps.kind == "response" and ps.z is None:
                raise ValueError(f"plots[{i}]: a response plot needs z (the output to draw)")
        return self


def _nearest(word: str, options, prefix: str) -> str:
    hit = difflib.get_close_matches(word, list(options), n=1, cutoff=0.4)
    return f" (nearest: {prefix}{hit[0]})" if hit else ""


# ------------------------------------------------------------------------------------------------
# key paths
# ------------------------------------------------------------------------------------------------
def parse_path(path: str) -> list[str | int]:
    """``a.b[0].c`` or ``a.b.0.c`` -> ``['a', 'b', 0, 'c']``."""
    parts: list[str | int] = []
    for tok in path.replace("[", ".").replace("]", "").split("."):
        if tok == "":
            continue
        parts.append(int(tok) if tok.lstrip("-").isdigit() else tok)
    return parts


def _step(cur: Any, part: str | int) -> Any:
    if isinstance(cur, list):
        if isinstance(part, str):
            hits = [item for item in cur if isinstance(item, dict) and item.get("name") == part]
            if not hits:
                raise KeyError(part)
            return hits[0]
        return cur[part]
    if isinstance(cur, dict):
        return cur[part]
    raise KeyError(part)


def get_path(data: Any, path: str | list) -> Any:
    """The value at a key path (list items by index or by ``name``); raises KeyError/IndexError."""
    cur = data
    for part in parse_path(path) if isinstance(path, str) else path:
        cur = _step(cur, part)
    return cur


def set_path(data: Any, path: str | list, value: Any) -> None:
    """Set the value at a key path, creating missing mappings (list items by index or ``name``)."""
    parts = parse_path(path) if isinstance(path, str) else list(path)
    cur = data
    for i, part in enumerate(parts[:-1]):
        if isinstance(cur, dict) and part not in cur:
            cur[part] = {}
        cur = _step(cur, part)
    last = parts[-1]
    if isinstance(cur, list) and isinstance(last, str):
        raise KeyError(last)
    cur[last] = value


def _schema_paths(model: Any, data: Any, prefix: str = "") -> list[str]:
    """Every key path of a pydantic model, walking list items of the data by name or index."""
    from pydantic import BaseModel

    out: list[str] = []
    for fname, finfo in getattr(model, "model_fields", {}).items():
        path = f"{prefix}{fname}"
        out.append(path)
        sub = data.get(fname) if isinstance(data, dict) else None
        inner = _inner(finfo.annotation)
        origin = getattr(finfo.annotation, "__origin__", None)
        if inner is not None and isinstance(inner, type) and issubclass(inner, BaseModel):
            if isinstance(sub, list) or origin is list:
                for k, item in enumerate(sub or []):
                    tag = item.get("name") if isinstance(item, dict) and isinstance(item.get("name"), str) else k
                    out += _schema_paths(inner, item, f"{path}.{tag}.")
            else:
                out += _schema_paths(inner, sub if isinstance(sub, dict) else {}, f"{path}.")
    return out


def _inner(ann: Any) -> Any:
    from pydantic import BaseModel

    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        found = _inner(arg)
        if found is not None:
            return found
    return None


# ------------------------------------------------------------------------------------------------
# the loaded study
# ------------------------------------------------------------------------------------------------
@dataclass
class Study:
    """A validated study: the file, its base spec and vehicle data, and the nominal values.

    Attributes
    ----------
    spec : the validated study file
    path : the study file
    base_path : the base spec file
    base_data : the base spec's parsed data with the fixed ``base.set`` overrides applied
    vehicle_path : the vehicle file of the base spec
    vehicle_data : the vehicle file's parsed data with the fixed ``base.vehicle`` overrides applied
    nominal : nominal value of each varied parameter by column (None where the base has none)
    units : unit of each parameter column
    """

    spec: StudySpec
    path: Path
    base_path: Path
    base_data: dict
    vehicle_path: Path
    vehicle_data: dict
    nominal: dict[str, float | None] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    lines: KeyLines = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return self.spec.base.kind

    @property
    def parameters(self) -> list[ParameterSpec]:
        return list(self.spec.vary.parameters)

    def line(self, *path: Any) -> int | None:
        for n in range(len(path), -1, -1):
            if tuple(path[:n]) in self.lines:
                return self.lines[tuple(path[:n])]
        return None

    def error(self, message: str, *path: Any) -> SpecError:
        """A one-line error at a key of the study file."""
        return SpecError(str(self.path), message, key=dotted(tuple(path)) if path else None, line=self.line(*path))

    def case_inputs(self, values: dict[str, float]) -> tuple[dict, dict]:
        """The base spec data and the vehicle data of one case (copies with the case's values set)."""
        base = copy.deepcopy(self.base_data)
        veh = copy.deepcopy(self.vehicle_data)
        for p in self.parameters:
            v = float(values[p.column])
            if p.key.startswith("spec."):
                set_path(base, p.key[len("spec."):], v)
            else:
                set_vehicle_value(veh, p.key[len("vehicle."):], v)
        return base, veh


def set_vehicle_value(data: dict, key: str, value: Any) -> None:
    """Set a vehicle file quantity's value (``rigid_body.volume``, ``effects.current_n[0]``) or a
    study factor (``damping.scale``, stored under ``_study_factors``)."""
    if key in VEHICLE_FACTORS:
        data.setdefault("_study_factors", {})[key] = float(value)
        return
    parts = parse_path(key)
    idx = parts[-1] if isinstance(parts[-1], int) else None
    qpath = parts[:-1] if idx is not None else parts
    if qpath and qpath[0] == "effects" and len(qpath) == 2 and qpath[1] in _EFFECT_UNITS:
        eff = data.setdefault("effects", {}) or {}
        data["effects"] = eff
        if qpath[1] not in eff:
            unit, n = _EFFECT_UNITS[str(qpath[1])]
            eff[qpath[1]] = {"value": [0.0] * n if n else 0.0, "unit": unit, "source": "assumed: study variable"}
    q = get_path(data, qpath)
    if not isinstance(q, dict) or "value" not in q:
        raise KeyError(".".join(str(p) for p in qpath))
    if idx is not None:
        if not isinstance(q["value"], list):
            raise KeyError(f"[{idx}]")
        q["value"][idx] = float(value)
    else:
        if isinstance(q["value"], list):
            raise KeyError("(a vector: give an index, e.g. [0])")
        q["value"] = float(value)


def vehicle_value(data: dict, key: str) -> float | None:
    """The nominal value of a vehicle key (1.0 for a study factor)."""
    if key in VEHICLE_FACTORS:
        return 1.0
    parts = parse_path(key)
    idx = parts[-1] if isinstance(parts[-1], int) else None
    qpath = parts[:-1] if idx is not None else parts
    try:
        q = get_path(data, qpath)
    except (KeyError, IndexError, TypeError):
        return 0.0 if qpath and qpath[0] == "effects" else None
    v = q.get("value") if isinstance(q, dict) else None
    if idx is not None and isinstance(v, list):
        v = v[idx]
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _vehicle_unit(data: dict, key: str) -> str:
    if key in VEHICLE_FACTORS:
        return "1"
    parts = parse_path(key)
    qpath = parts[:-1] if isinstance(parts[-1], int) else parts
    try:
        return str(get_path(data, qpath).get("unit", ""))
    except (KeyError, IndexError, TypeError, AttributeError):
        if len(qpath) == 2 and qpath[0] == "effects" and qpath[1] in _EFFECT_UNITS:
            return _EFFECT_UNITS[str(qpath[1])][0]
        return ""


def _spec_unit(key: str) -> str:
    last = str(parse_path(key)[-1]) if parse_path(key) else ""
    parent = [str(p) for p in parse_path(key)[-3:]]
    if last.endswith("_deg_s"):
        return "deg/s"
    if last.endswith("_deg"):
        return "deg"
    if any(p in ("depth", "altitude", "x", "y", "rotor_depth") for p in parent):
        return "m"
    if "duration" in parent:
        return "s"
    if last.startswith("omega"):
        return "rad/s"
    return ""


def _vehicle_paths(data: dict) -> list[str]:
    out = list(VEHICLE_FACTORS)

    def walk(d: Any, prefix: str) -> None:
        if isinstance(d, dict):
            if "value" in d and "unit" in d:
                v = d["value"]
                if isinstance(v, list) and v and not isinstance(v[0], list):
                    out.extend(f"{prefix}[{i}]" for i in range(len(v)))
                elif not isinstance(v, list):
                    out.append(prefix)
                return
            for k, v in d.items():
                walk(v, f"{prefix}.{k}" if prefix else str(k))
    walk(data, "")
    for name, (_, n) in _EFFECT_UNITS.items():
        out.extend([f"effects.{name}[{i}]" for i in range(n)] if n else [f"effects.{name}"])
    return sorted(set(out))


def _validate_base(kind: str, data: dict, vehicle_data: dict, where: str) -> Any:
    """Validate a base spec's data (kind solve/track: maneuver file; linearize: controller file)."""
    if kind in ("solve", "track"):
        from tjff_ocp.ocp.spec import ManeuverSpec

        return validate_data(data, ManeuverSpec, where, None, SpecError)
    from tjff_ocp.control.spec import ControllerSpec

    return validate_data(data, ControllerSpec, where, None, SpecError, context=_controller_context())


_CTX: dict[str, Any] = {}


def _controller_context() -> dict[str, Any]:
    """State and input names/units for validating a controller spec (the model's, built once)."""
    if not _CTX:
        from tjff_ocp.model import build_model
        from tjff_ocp.params import load_vehicle

        m = build_model(load_vehicle())
        _CTX.update({"state_names": m.state_names, "state_units": m.state_units,
                     "input_names": m.input_names, "input_units": m.input_units})
    return _CTX


def _base_model(kind: str):
    if kind in ("solve", "track"):
        from tjff_ocp.ocp.spec import ManeuverSpec

        return ManeuverSpec
    from tjff_ocp.control.spec import ControllerSpec

    return ControllerSpec


def load_study(path: str | Path, overrides: list[str] | None = None) -> Study:
    """Load and validate a study file, its base spec and vehicle, and every parameter key.

    ``overrides`` (``key.path=value``, as ``tjff-ocp solve --set``) are applied to the base spec
    after the study's ``base.set`` (e.g. ``transcription.intervals=12`` for a quick run).

    Raises
    ------
    SpecError
        ``file:line: key.path: message`` for any problem (a bad key path names the nearest valid one).
    """
    from tjff_ocp.params import DEFAULT_VEHICLE, VehicleFile

    path = Path(path)
    data, lines = load_yaml(path, SpecError)
    spec = validate_data(data, StudySpec, path, lines, SpecError)
    st = Study(spec=spec, path=path, base_path=Path(), base_data={}, vehicle_path=Path(), vehicle_data={},
               lines=lines)
    base_path = Path(spec.base.spec)
    if not base_path.is_absolute():
        base_path = (path.parent / base_path).resolve()
    if not base_path.is_file():
        raise st.error(f"base spec file not found: {base_path}", "base", "spec")
    base_data, _ = load_yaml(base_path, SpecError)
    if not isinstance(base_data, dict):
        raise st.error(f"{base_path} is not a mapping of keys", "base", "spec")
    model = _base_model(spec.base.kind)
    valid_spec_paths = _schema_paths(model, base_data)
    for key, value in spec.base.set.items():
        try:
            set_path(base_data, key, value)
        except (KeyError, IndexError, TypeError):
            raise st.error(f"{key!r} is not a key of {base_path.name}{_nearest(key, valid_spec_paths, '')}",
                           "base", "set", key) from None
    if overrides:
        from tjff_ocp.ocp.spec import apply_overrides

        base_data = apply_overrides(base_data, list(overrides), "--set")
    veh = base_data.get("vehicle")
    if spec.base.kind == "linearize" and veh is None:
        vehicle_path = DEFAULT_VEHICLE
    else:
        vehicle_path = Path(veh if isinstance(veh, str) else "vehicles/tjff.yaml")
        if not vehicle_path.is_absolute():
            vehicle_path = (base_path.parent / vehicle_path).resolve()
    if not vehicle_path.is_file():
        raise st.error(f"vehicle file of {base_path.name} not found: {vehicle_path}", "base", "spec")
    vehicle_data, _ = load_yaml(vehicle_path, SpecError)
    vpaths = _vehicle_paths(vehicle_data)
    for key, value in spec.base.vehicle.items():
        try:
            set_vehicle_value(vehicle_data, key, value)
        except (KeyError, IndexError, TypeError, ValueError):
            raise st.error(f"{key!r} is not a numeric quantity of {vehicle_path.name}"
                           f"{_nearest(key, vpaths, '')}", "base", "vehicle", key) from None
    st.base_path, st.base_data, st.vehicle_path, st.vehicle_data = base_path, base_data, vehicle_path, vehicle_data
    try:
        base_obj = _validate_base(spec.base.kind, base_data, vehicle_data, str(base_path))
    except SpecError as exc:
        raise st.error(f"the base spec with base.set and --set applied is invalid: {exc}", "base", "set") from None
    base_dump = base_obj.model_dump(mode="python")
    # every parameter key: it exists, has a nominal value where a relative distribution needs one,
    # and the base spec (or vehicle file) with that key set to a trial value is still valid
    for i, p in enumerate(spec.vary.parameters):
        where = ("vary", "parameters", i, "key")
        if p.key.startswith("spec."):
            sub = p.key[len("spec."):]
            parts = parse_path(sub)
            nominal = _nominal_spec(base_dump, base_data, parts)
            trial = _trial_value(p, nominal)
            test = copy.deepcopy(base_data)
            try:
                set_path(test, parts, trial)
                _validate_base(spec.base.kind, test, vehicle_data, str(base_path))
            except (KeyError, IndexError, TypeError):
                raise st.error(f"{p.key!r} is not a key of {base_path.name}"
                               f"{_nearest(sub, valid_spec_paths, 'spec.')}", *where) from None
            except SpecError as exc:
                if "unknown key" in exc.message:
                    raise st.error(f"{p.key!r} is not a valid key of {base_path.name} ({exc.message.split(';')[0]})"
                                   f"{_nearest(sub, valid_spec_paths, 'spec.')}", *where) from None
                raise st.error(f"{p.key} = {trial!r}: {exc.message}", *where) from None
            st.units[p.column] = p.unit if p.unit is not None else _spec_unit(sub)
        else:
            sub = p.key[len("vehicle."):]
            nominal = vehicle_value(vehicle_data, sub)
            test = copy.deepcopy(vehicle_data)
            try:
                set_vehicle_value(test, sub, _trial_value(p, nominal))
            except (KeyError, IndexError, TypeError):
                raise st.error(f"{p.key!r} is not a numeric quantity of {vehicle_path.name}"
                               f"{_nearest(sub, vpaths, 'vehicle.')}", *where) from None
            test.pop("_study_factors", None)
            validate_data(test, VehicleFile, vehicle_path, None, SpecError)
            st.units[p.column] = p.unit if p.unit is not None else _vehicle_unit(vehicle_data, sub)
        if p.distribution is not None and p.distribution.kind == "relative" and not nominal:
            raise st.error(f"a relative distribution needs a nonzero nominal value, and {p.key} has "
                           f"{'none' if nominal is None else 'nominal 0'} in the base; give an absolute "
                           "distribution (uniform, normal, truncnormal)", "vary", "parameters", i, "distribution")
        st.nominal[p.column] = nominal
    return st


def _nominal_spec(dump: dict, data: dict, parts: list) -> float | None:
    for src in (data, dump):
        try:
            v = get_path(src, parts)
        except (KeyError, IndexError, TypeError):
            continue
        if isinstance(v, dict) and v.get("min") is not None and v.get("min") == v.get("max"):
            v = v["min"]
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(v)
    return None


def _trial_value(p: ParameterSpec, nominal: float | None) -> float:
    if p.values is not None:
        return float(p.values[0])
    if p.range is not None:
        return float(p.range.min)
    d = p.distribution
    assert d is not None
    if d.kind == "relative":
        return float(nominal) if nominal else 1.0
    if d.kind == "uniform":
        return 0.5 * (float(d.min) + float(d.max))  # type: ignore[arg-type]
    return float(d.mean)  # type: ignore[arg-type]
