"""The vehicle parameter file: schema, validation, and the frozen typed parameter set.

A vehicle file (``problems/vehicles/tjff.yaml``) gives every parameter as
``{value: ..., unit: ..., source: ...}``: the unit must be the one the schema expects (so grams
cannot pass for kilograms), and ``source`` says where the value comes from (``paper eq./table``,
``published``, or ``assumed: <reason>``). Loading checks types, signs, and that the added-mass
matrix is symmetric positive definite, and raises :class:`~tjff_ocp.errors.ParameterFileError`
naming the file, line and key path.

The validated file becomes :class:`VehicleParams`, a frozen dataclass of SI numpy values that the
model builder consumes. Damping given as ``from: cfd_tables`` is fitted at load time by
:func:`tjff_ocp.damping.fit_damping` (no hand-typed fitted numbers).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import Field, field_validator, model_validator

from tjff_ocp.damping import fit_damping
from tjff_ocp.errors import ParameterFileError
from tjff_ocp.yamlio import StrictModel, load_yaml_model, validate_data

__all__ = [
    "VehicleFile", "VehicleParams", "ThrusterCurve", "load_vehicle", "load_vehicle_file",
    "vehicle_params_from_file", "dump_vehicle_file", "DEFAULT_VEHICLE", "generic_terms_dict",
]

#: The vehicle file shipped with the project.
DEFAULT_VEHICLE = Path(__file__).resolve().parent.parent / "problems" / "vehicles" / "tjff.yaml"
#: Reach of the near-surface thrust loss [m] when the vehicle file gives none: 1.3 propeller radii
#: (R = 0.1195 m, 9.4 in propeller, paper Table 1), the reach of the loss of effective disc area of
#: Minsaas et al. (1983) (see ``model.propulsion.surface_loss_fraction``).
DEFAULT_SURFACE_LOSS_REACH = 0.155


# --------------------------------------------------------------------------------------------
# File schema (pydantic). Each quantity carries value, unit and provenance.
# --------------------------------------------------------------------------------------------
class _Quantity(StrictModel):
    value: Any
    unit: str
    source: str = Field(min_length=3, description="paper eq./table, published, or assumed: reason")

    _expected_unit: str = ""

    @field_validator("source")
    @classmethod
    def _source_kind(cls, v: str) -> str:
        if not v.split(":")[0].strip().lower().startswith(("paper", "published", "assumed", "identified", "fitted", "bench")):
            raise ValueError("source must start with 'paper', 'published', 'assumed', 'identified', 'fitted' or 'bench'")
        return v


@lru_cache(maxsize=None)
def _q(unit: str, kind: str = "scalar", positive: bool = False, nonneg: bool = False, length: int | None = None):
    """Build a quantity schema that checks the unit, the shape and the sign of the value (one class
    per distinct check, shared by the fields that ask for it: 23 classes for 35 fields, each a
    pydantic schema built at import; BENCHMARKS.md, main job round 8)."""

    class Q(_Quantity):
        @model_validator(mode="after")
        def _check(self):  # type: ignore[no-untyped-def]
            if self.unit != unit:
                raise ValueError(f"unit must be '{unit}' (got '{self.unit}')")
            v = self.value
            if kind == "scalar":
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ValueError(f"value must be a number in {unit} (got {v!r})")
                vals = [float(v)]
            else:
                if not isinstance(v, list) or (length is not None and len(v) != length) or \
                        not all(isinstance(e, (int, float)) and not isinstance(e, bool) for e in v):
                    raise ValueError(f"value must be a list of {length} numbers in {unit} (got {v!r})")
                vals = [float(e) for e in v]
            if not all(np.isfinite(vals)):
                raise ValueError("value must be finite")
            if positive and min(vals) <= 0:
                raise ValueError(f"value must be > 0 {unit} (got {v!r})")
            if nonneg and min(vals) < 0:
                raise ValueError(f"value must be >= 0 {unit} (got {v!r})")
            return self

    Q.__name__ = f"Quantity[{unit}]"
    return Q


class _Matrix6(_Quantity):
    @model_validator(mode="after")
    def _check(self):  # type: ignore[no-untyped-def]
        if self.unit != "SI":
            raise ValueError("unit must be 'SI' (kg, kg m, kg m^2 by block)")
        v = self.value
        if not (isinstance(v, list) and len(v) == 6 and all(isinstance(r, list) and len(r) == 6 for r in v)):
            raise ValueError("value must be a 6x6 list of lists")
        if not all(isinstance(e, (int, float)) and not isinstance(e, bool) and np.isfinite(e) for r in v for e in r):
            raise ValueError("value must be a 6x6 list of lists of finite numbers")
        A = np.array(v, dtype=float)
        if not np.allclose(A, A.T, atol=1e-12):
            i, j = np.argwhere(~np.isclose(A, A.T, atol=1e-12))[0]
            raise ValueError(f"added-mass matrix must be symmetric: entry ({i+1},{j+1}) = {A[i, j]} "
                             f"but ({j+1},{i+1}) = {A[j, i]} (see errata 5)")
        if np.linalg.eigvalsh(A).min() <= 0:
            raise ValueError(f"added-mass matrix must be positive definite (smallest eigenvalue "
                             f"{np.linalg.eigvalsh(A).min():.3g})")
        return self


class EnvironmentSpec(StrictModel):
    g: _q("m/s^2", positive=True)  # type: ignore[valid-type]
    rho_water: _q("kg/m^3", positive=True)  # type: ignore[valid-type]
    rho_air: _q("kg/m^3", positive=True)  # type: ignore[valid-type]
    z_surface: _q("m")  # type: ignore[valid-type]


class RigidBodySpec(StrictModel):
    mass: _q("kg", positive=True)  # type: ignore[valid-type]
    inertia_cg: _q("kg m^2", "vector", positive=True, length=3)  # type: ignore[valid-type]
    r_g: _q("m", "vector", length=3)  # type: ignore[valid-type]
    r_b: _q("m", "vector", length=3)  # type: ignore[valid-type]
    volume: _q("m^3", positive=True)  # type: ignore[valid-type]

    @field_validator("mass")
    @classmethod
    def _mass_range(cls, v: _Quantity) -> _Quantity:
        from tjff_ocp.limits import check
        problem = check("mass", v.value, "mass")
        if problem:
            raise ValueError(problem)
        return v


class HullSpec(StrictModel):
    height: _q("m", positive=True)  # type: ignore[valid-type]


class AddedMassSpec(StrictModel):
    matrix: _Matrix6


class DampingSpec(StrictModel):
    model_config = StrictModel.model_config | {"populate_by_name": True}
    from_: Literal["cfd_tables", "explicit"] = Field(alias="from")
    linear: _q("SI", "vector", nonneg=True, length=6) | None = None  # type: ignore[valid-type]
    quadratic: _q("SI", "vector", nonneg=True, length=6) | None = None  # type: ignore[valid-type]
    coupling_linear: _q("SI", "vector", length=2) | None = None  # type: ignore[valid-type]
    air_scale: _q("1", nonneg=True)  # type: ignore[valid-type]

    @model_validator(mode="after")
    def _explicit(self):  # type: ignore[no-untyped-def]
        if self.from_ == "explicit" and (self.linear is None or self.quadratic is None):
            raise ValueError("damping 'from: explicit' needs both 'linear' and 'quadratic'")
        if self.from_ == "cfd_tables" and (self.linear is not None or self.quadratic is not None):
            raise ValueError("damping 'from: cfd_tables' is fitted from the paper; remove 'linear'/'quadratic' or use 'from: explicit'")
        return self


class ThrusterMediumSpec(StrictModel):
    K_t: _q("N s^2, N s, N", "vector", length=3)  # type: ignore[valid-type]
    K_q: _q("N m s^2, N m s, N m", "vector", length=3)  # type: ignore[valid-type]
    omega_min: _q("rad/s", nonneg=True)  # type: ignore[valid-type]
    omega_max: _q("rad/s", positive=True)  # type: ignore[valid-type]

    @model_validator(mode="after")
    def _range(self):  # type: ignore[no-untyped-def]
        lo, hi = float(self.omega_min.value), float(self.omega_max.value)
        if lo >= hi:
            raise ValueError(f"omega_min ({lo}) must be below omega_max ({hi})")
        kt = [float(v) for v in self.K_t.value]
        if kt[0] <= 0:
            raise ValueError("K_t[0] (the omega|omega| coefficient) must be > 0")
        for w in np.linspace(lo, hi, 21):
            if kt[0] * w * w + kt[1] * w + kt[2] < 0:
                raise ValueError(f"thrust polynomial is negative at omega = {w:.1f} rad/s inside [omega_min, omega_max]")
        return self


class ThrustersSpec(StrictModel):
    arm_length: _q("m", positive=True)  # type: ignore[valid-type]
    spin: _Quantity
    medium_band: _q("m", positive=True)  # type: ignore[valid-type]
    water: ThrusterMediumSpec
    air: ThrusterMediumSpec

    @field_validator("spin")
    @classmethod
    def _spin(cls, v: _Quantity) -> _Quantity:
        if v.unit != "1" or not (isinstance(v.value, list) and len(v.value) == 4 and
                                 all(type(s) is int and s in (1, -1) for s in v.value)):  # True == 1: no booleans
            raise ValueError(f"spin must be {{value: [4 integers, each +1 or -1], unit: '1'}} (got {v.value!r})"[:160])
        return v


class ActuatorsSpec(StrictModel):
    tilt_min_deg: _q("deg")  # type: ignore[valid-type]
    tilt_max_deg: _q("deg")  # type: ignore[valid-type]
    tilt_rate_max: _q("rad/s", positive=True)  # type: ignore[valid-type]
    rotor_lag: _q("s", positive=True) | None = None  # type: ignore[valid-type]
    servo_lag: _q("s", positive=True) | None = None  # type: ignore[valid-type]
    # the tilt servo's rate limit in the model dynamics (a smooth saturation of the servo lag; needs servo_lag)
    servo_rate_limit: _q("rad/s", positive=True) | None = None  # type: ignore[valid-type]

    @model_validator(mode="after")
    def _tilt(self):  # type: ignore[no-untyped-def]
        lo, hi = float(self.tilt_min_deg.value), float(self.tilt_max_deg.value)
        if not (-180.0 <= lo < hi <= 180.0):
            raise ValueError(f"need -180 <= tilt_min_deg < tilt_max_deg <= 180 (got {lo}, {hi})")
        if self.servo_rate_limit is not None and self.servo_lag is None:
            raise ValueError("servo_rate_limit limits the rate of the servo lag: it needs servo_lag")
        return self


class GenericTermSpec(StrictModel):
    """One generic term c (feature - anchor) along a target (see :mod:`tjff_ocp.model.generic`)."""

    target: str
    feature: str
    coefficient: _Quantity
    anchor: _Quantity | None = None
    description: str = ""

    @model_validator(mode="after")
    def _check(self):  # type: ignore[no-untyped-def]
        from tjff_ocp.model.generic import FEATURES, TARGETS, coefficient_unit, feature_unit
        if self.target not in TARGETS:
            raise ValueError(f"target must be one of {', '.join(TARGETS)} (got {self.target!r})")
        if self.feature not in FEATURES:
            raise ValueError(f"feature must be one of {', '.join(FEATURES)} (got {self.feature!r})")
        for name, q, unit in (("coefficient", self.coefficient, coefficient_unit(self.target, self.feature)),
                              ("anchor", self.anchor, feature_unit(self.feature))):
            if q is None:
                continue
            if q.unit != unit:
                raise ValueError(f"{name} unit must be '{unit}' for target {self.target} and feature "
                                 f"{self.feature} (got '{q.unit}')")
            if isinstance(q.value, bool) or not isinstance(q.value, (int, float)) or not np.isfinite(q.value):
                raise ValueError(f"{name} value must be a finite number in {unit} (got {q.value!r})")
        if self.feature == "1" and self.anchor is not None and float(self.anchor.value) != 0.0:
            raise ValueError("a constant feature takes no anchor")
        return self


class EffectsSpec(StrictModel):
    """Physical effects the nominal model does without (all zero by default); identification adds them."""

    current_n: _q("m/s", "vector", length=3) | None = None  # type: ignore[valid-type]
    thrust_inflow_loss: _q("N s^2/m", nonneg=True) | None = None  # type: ignore[valid-type]
    thrust_inflow_quadratic: _q("N s^2/m^2", nonneg=True) | None = None  # type: ignore[valid-type]
    surface_thrust_loss: _q("1", nonneg=True) | None = None  # type: ignore[valid-type]
    surface_loss_reach: _q("m", positive=True) | None = None  # type: ignore[valid-type]
    surface_loss_table: _q("1", "vector", nonneg=True, length=5) | None = None  # type: ignore[valid-type]
    generic_terms: list[GenericTermSpec] | None = None
    #: per-rotor thrust and torque efficiency (1: as the thruster curve; a damaged or fouled propeller < 1)
    rotor_efficiency: _q("1", "vector", positive=True, length=4) | None = None  # type: ignore[valid-type]
    #: per-rotor offset added to the commanded rotor speed (ESC calibration) [rad/s]
    rotor_command_offset: _q("rad/s", "vector", length=4) | None = None  # type: ignore[valid-type]


class SensorsSpec(StrictModel):
    """Where the sensors sit (all zero by default)."""

    #: accelerometer position in the body frame (FRD, from the body origin) [m]
    imu_lever_arm: _q("m", "vector", length=3) | None = None  # type: ignore[valid-type]


class VehicleFile(StrictModel):
    """Schema of a vehicle file (see ``problems/vehicles/tjff.yaml`` for a documented example)."""

    name: str
    environment: EnvironmentSpec
    rigid_body: RigidBodySpec
    hull: HullSpec
    added_mass: AddedMassSpec
    damping: DampingSpec
    thrusters: ThrustersSpec
    actuators: ActuatorsSpec
    effects: EffectsSpec = EffectsSpec()
    sensors: SensorsSpec = SensorsSpec()


# --------------------------------------------------------------------------------------------
# The typed parameter set the model consumes (SI units, radians).
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ThrusterCurve:
    """Thrust and reaction torque of one propulsion unit in one medium (paper eqs. 30-31).

    ``T = K_t[0] w|w| + K_t[1] w + K_t[2]`` [N], ``Q = K_q[0] w|w| + K_q[1] w + K_q[2]`` [N m], with
    ``w`` the propeller speed [rad/s]; valid for ``omega_min <= w <= omega_max`` (errata 7).
    """

    K_t: np.ndarray
    K_q: np.ndarray
    omega_min: float
    omega_max: float


@dataclass(frozen=True)
class VehicleParams:
    """Every parameter of the vehicle in SI units (frozen). See the vehicle file for provenance.

    Frames: body FRD with origin at the centre of buoyancy of the fully submerged hull; NED earth.
    """

    name: str
    g: float                      # [m/s^2]
    rho_water: float              # [kg/m^3]
    rho_air: float                # [kg/m^3]
    z_surface: float              # [m] NED depth of the still water surface
    mass: float                   # [kg]
    inertia_cg: np.ndarray        # (3,) [kg m^2] principal inertias about the CG
    r_g: np.ndarray               # (3,) [m] CG in body frame
    r_b: np.ndarray               # (3,) [m] CB in body frame
    volume: float                 # [m^3] displaced volume fully submerged
    hull_height: float            # [m] vertical extent used for the surface crossing
    added_mass: np.ndarray        # (6,6) M_A fully submerged [kg, kg m, kg m^2]
    damping_linear: np.ndarray    # (6,) d_L [N s/m | N m s/rad]
    damping_quadratic: np.ndarray  # (6,) d_Q [N s^2/m^2 | N m s^2/rad^2]
    damping_coupling: np.ndarray  # (2,) linear sway-roll and surge-pitch coupling [N s | N m s/m]
    damping_air_scale: float      # [-] air damping = scale * water damping
    arm_length: float             # [m]
    spin: np.ndarray              # (4,) +-1
    medium_band: float            # [m] smoothing band of each rotor's air/water switch
    thruster_water: ThrusterCurve
    thruster_air: ThrusterCurve
    tilt_min: float               # [rad]
    tilt_max: float               # [rad]
    tilt_rate_max: float          # [rad/s]
    rotor_lag: float | None       # [s] first-order rotor-speed lag (adds 4 states) or None
    servo_lag: float | None       # [s] first-order tilt-servo lag (adds 4 states) or None
    current_n: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) [m/s] NED water current
    thrust_inflow_loss: float = 0.0   # [N s^2/m] T -= c w V_a (axial inflow)
    thrust_inflow_quadratic: float = 0.0  # [N s^2/m^2] T -= c2 V_a^2 (curvature of the open-water curve)
    surface_thrust_loss: float = 0.0  # [-] fraction of thrust lost at the surface (vanishes at the reach)
    surface_loss_reach: float = DEFAULT_SURFACE_LOSS_REACH  # [m] depth where the near-surface loss vanishes
    surface_loss_table: np.ndarray = field(default_factory=lambda: np.zeros(5))  # (5,) [-] tabulated loss
    generic_terms: tuple = ()         # tuple[model.generic.GenericTerm, ...]: identified generic wrenches
    rotor_efficiency: np.ndarray = field(default_factory=lambda: np.ones(4))  # (4,) [-] thrust and torque factor
    rotor_command_offset: np.ndarray = field(default_factory=lambda: np.zeros(4))  # (4,) [rad/s] added to the command
    imu_lever_arm: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) [m] accelerometer in body FRD
    source_file: str = ""
    servo_rate_limit: float | None = None  # [rad/s] tilt-servo rate limit (smooth saturation of servo_lag) or None

    @property
    def weight(self) -> float:
        """W = m g [N] (errata 1)."""
        return self.mass * self.g

    @property
    def buoyancy_full(self) -> float:
        """B = rho_water g V [N], fully submerged (paper eq. 22)."""
        return self.rho_water * self.g * self.volume

    def replace(self, **changes: Any) -> "VehicleParams":
        """Return a copy with some fields changed (the object itself is frozen)."""
        return replace(self, **changes)


def _v(q: Any) -> Any:
    if q is None:
        return None
    return np.array(q.value, dtype=float) if isinstance(q.value, list) else float(q.value)


def vehicle_params_from_file(vf: VehicleFile, source_file: str = "") -> VehicleParams:
    """Convert a validated :class:`VehicleFile` into :class:`VehicleParams` (fits CFD damping)."""
    if vf.damping.from_ == "cfd_tables":
        fit = fit_damping()
        d_lin, d_quad = fit.linear, fit.quadratic
    else:
        d_lin, d_quad = _v(vf.damping.linear), _v(vf.damping.quadratic)
    eff = vf.effects

    def curve(spec: ThrusterMediumSpec) -> ThrusterCurve:
        return ThrusterCurve(_v(spec.K_t), _v(spec.K_q), _v(spec.omega_min), _v(spec.omega_max))

    return VehicleParams(
        name=vf.name,
        g=_v(vf.environment.g), rho_water=_v(vf.environment.rho_water), rho_air=_v(vf.environment.rho_air),
        z_surface=_v(vf.environment.z_surface),
        mass=_v(vf.rigid_body.mass), inertia_cg=_v(vf.rigid_body.inertia_cg), r_g=_v(vf.rigid_body.r_g),
        r_b=_v(vf.rigid_body.r_b), volume=_v(vf.rigid_body.volume), hull_height=_v(vf.hull.height),
        added_mass=np.array(vf.added_mass.matrix.value, dtype=float),
        damping_linear=np.asarray(d_lin, float), damping_quadratic=np.asarray(d_quad, float),
        damping_coupling=_v(vf.damping.coupling_linear) if vf.damping.coupling_linear else np.zeros(2),
        damping_air_scale=_v(vf.damping.air_scale),
        arm_length=_v(vf.thrusters.arm_length), spin=np.array(vf.thrusters.spin.value, dtype=float),
        medium_band=_v(vf.thrusters.medium_band),
        thruster_water=curve(vf.thrusters.water), thruster_air=curve(vf.thrusters.air),
        tilt_min=np.deg2rad(_v(vf.actuators.tilt_min_deg)), tilt_max=np.deg2rad(_v(vf.actuators.tilt_max_deg)),
        tilt_rate_max=_v(vf.actuators.tilt_rate_max),
        rotor_lag=_v(vf.actuators.rotor_lag), servo_lag=_v(vf.actuators.servo_lag),
        servo_rate_limit=_v(vf.actuators.servo_rate_limit),
        current_n=_v(eff.current_n) if eff.current_n else np.zeros(3),
        thrust_inflow_loss=_v(eff.thrust_inflow_loss) or 0.0,
        thrust_inflow_quadratic=_v(eff.thrust_inflow_quadratic) or 0.0,
        surface_thrust_loss=_v(eff.surface_thrust_loss) or 0.0,
        surface_loss_reach=_v(eff.surface_loss_reach) or DEFAULT_SURFACE_LOSS_REACH,
        surface_loss_table=np.asarray(_v(eff.surface_loss_table), float) if eff.surface_loss_table else np.zeros(5),
        generic_terms=_generic_terms(eff.generic_terms),
        rotor_efficiency=np.asarray(_v(eff.rotor_efficiency), float) if eff.rotor_efficiency else np.ones(4),
        rotor_command_offset=(np.asarray(_v(eff.rotor_command_offset), float) if eff.rotor_command_offset
                              else np.zeros(4)),
        imu_lever_arm=(np.asarray(_v(vf.sensors.imu_lever_arm), float) if vf.sensors.imu_lever_arm
                       else np.zeros(3)),
        source_file=source_file,
    )


def _generic_terms(specs: list[GenericTermSpec] | None) -> tuple:
    from tjff_ocp.model.generic import GenericTerm
    return tuple(GenericTerm(g.target, g.feature, float(g.coefficient.value),
                             float(g.anchor.value) if g.anchor is not None else 0.0, g.description)
                 for g in specs or ())


def generic_terms_dict(terms: tuple, source: str) -> list[dict]:
    """The generic terms of a :class:`VehicleParams` as ``effects.generic_terms`` entries of a vehicle file."""
    from tjff_ocp.model.generic import feature_unit
    out = []
    for t in terms:
        e = {"target": t.target, "feature": t.feature,
             "coefficient": {"value": float(t.coefficient), "unit": t.unit, "source": source}}
        if t.anchor:
            e["anchor"] = {"value": float(t.anchor), "unit": feature_unit(t.feature), "source": source}
        e["description"] = t.description
        out.append(e)
    return out


def load_vehicle_file(path: str | Path) -> VehicleFile:
    """Load and validate a vehicle file into its schema object (keeps units and provenance)."""
    return load_yaml_model(path, VehicleFile, error=ParameterFileError)


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Load a vehicle file into :class:`VehicleParams` (default: the shipped ``tjff.yaml``).

    Raises
    ------
    ParameterFileError
        Naming the file, line and key path, if the file is invalid.
    """
    path = DEFAULT_VEHICLE if path is None else Path(path)
    return vehicle_params_from_file(load_vehicle_file(path), str(path))


def dump_vehicle_file(vf: VehicleFile, path: str | Path, header: str = "") -> None:
    """Write a vehicle file (e.g. an identified, augmented vehicle) that :func:`load_vehicle` accepts.

    Refuses to overwrite an existing file: nothing the user wrote is lost.
    """
    path = Path(path)
    if path.exists():
        raise ParameterFileError(str(path), "file exists; refusing to overwrite it (choose another path)")
    data = vf.model_dump(mode="json", by_alias=True, exclude_none=True)
    text = "".join(f"# {ln}\n" for ln in header.splitlines()) + yaml.safe_dump(data, sort_keys=False)
    validate_data(yaml.safe_load(text), VehicleFile, path, error=ParameterFileError)
    path.write_text(text)
