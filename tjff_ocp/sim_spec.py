"""Simulation specification files (``tjff-ocp simulate SPEC.yaml``).

Example (``problems/simulate_float.yaml``)::

    vehicle: vehicles/tjff.yaml        # relative to this file
    duration: 10.0                     # [s]
    sample_time: 0.02                  # [s] output and control-hold interval
    initial:
      position_n: [0.0, 0.0, 1.0]      # [m] NED, z down, surface at z = 0
      attitude_deg: [15.0, -10.0, 0.0] # roll, pitch, yaw [deg]
      velocity_b: [0.0, 0.0, 0.0]      # [m/s] body FRD
      rates_b_deg_s: [0.0, 0.0, 0.0]   # [deg/s]
      tilt_deg: [0.0, 0.0, 0.0, 0.0]   # [deg], 0 = thrust up
    controls:                          # piecewise constant, each from its start time on
      - {t: 0.0, omega: [0, 0, 0, 0], tilt_rate_deg_s: [0, 0, 0, 0]}
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field, PrivateAttr, field_validator, model_validator

from tjff_ocp.errors import SpecError
from tjff_ocp.limits import check, check_samples
from tjff_ocp.yamlio import StrictModel, load_yaml, validate_data

__all__ = ["SimulationSpec", "load_simulation_spec"]

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]


class InitialState(StrictModel):
    position_n: Vec3 = (0.0, 0.0, 0.0)
    attitude_deg: Vec3 = (0.0, 0.0, 0.0)
    velocity_b: Vec3 = (0.0, 0.0, 0.0)
    rates_b_deg_s: Vec3 = (0.0, 0.0, 0.0)
    tilt_deg: Vec4 = (0.0, 0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _pitch(self):  # type: ignore[no-untyped-def]
        if abs(self.attitude_deg[1]) >= 89.0:
            raise ValueError("pitch must be within +-89 deg (Euler singularity at 90 deg)")
        return self


class ControlSegment(StrictModel):
    t: float = Field(ge=0.0, description="start time of the segment [s]")
    omega: Vec4 = Field(description="rotor speeds [rad/s]")
    tilt_rate_deg_s: Vec4 = (0.0, 0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _omega(self):  # type: ignore[no-untyped-def]
        if min(self.omega) < 0:
            raise ValueError("rotor speeds must be >= 0 rad/s")
        return self

    @field_validator("omega")
    @classmethod
    def _omega_range(cls, v: Vec4) -> Vec4:
        for w in v:
            problem = check("rotor speed", w, "omega")
            if problem:
                raise ValueError(problem)
        return v


class SimulationSpec(StrictModel):
    """Schema of a simulation file."""

    vehicle: str = "vehicles/tjff.yaml"
    duration: float = Field(gt=0.0)
    sample_time: float = Field(gt=0.0)
    initial: InitialState = InitialState()
    controls: list[ControlSegment] = Field(min_length=1)
    _lines: dict = PrivateAttr(default_factory=dict)

    @field_validator("duration", "sample_time")
    @classmethod
    def _range(cls, v: float, info) -> float:  # type: ignore[no-untyped-def]
        problem = check(info.field_name, v, info.field_name)
        if problem:
            raise ValueError(problem)
        return v

    @model_validator(mode="after")
    def _checks(self):  # type: ignore[no-untyped-def]
        problem = check_samples(self.duration / self.sample_time + 1, f"duration {self.duration:g} s at "
                                                                      f"sample_time {self.sample_time:g} s")
        if problem:
            raise ValueError(problem)
        ts = [c.t for c in self.controls]
        if ts[0] != 0.0:
            raise ValueError("the first control segment must start at t = 0")
        if any(b <= a for a, b in zip(ts, ts[1:])):
            raise ValueError("control segment start times must increase")
        if self.sample_time > self.duration:
            raise ValueError("sample_time must not exceed duration")
        if ts[-1] >= self.duration:
            raise ValueError(f"the last control segment starts at t = {ts[-1]:g} s, not before the end "
                             f"(duration {self.duration:g} s)")
        return self

    def check_vehicle(self, params, path: str | Path) -> None:  # type: ignore[no-untyped-def]
        """Refuse rotor speeds beyond the vehicle's fastest gear by more than 10 % (rpm given as rad/s?).

        Raises
        ------
        SpecError
            naming the control segment.
        """
        top = max(params.thruster_water.omega_max, params.thruster_air.omega_max)
        for i, seg in enumerate(self.controls):
            if max(seg.omega) > 1.1 * top:
                raise SpecError(str(path), f"rotor speed {max(seg.omega):g} rad/s is beyond the vehicle's gear "
                                           f"range (at most {top:g} rad/s); rpm instead of rad/s?",
                                key=f"controls[{i}].omega", line=self._lines.get(("controls", i, "omega")))

    def x0(self, state_names: tuple[str, ...]) -> np.ndarray:
        """Initial state vector (SI, radians) for a model with these state names."""
        vals = dict(zip(("x_n", "y_n", "z_n"), self.initial.position_n))
        vals.update(zip(("phi", "theta", "psi"), np.deg2rad(self.initial.attitude_deg)))
        vals.update(zip(("u", "v", "w"), self.initial.velocity_b))
        vals.update(zip(("p", "q", "r"), np.deg2rad(self.initial.rates_b_deg_s)))
        vals.update(zip((f"beta_{i}" for i in range(1, 5)), np.deg2rad(self.initial.tilt_deg)))
        vals.update(zip((f"beta_cmd_{i}" for i in range(1, 5)), np.deg2rad(self.initial.tilt_deg)))
        vals.update(zip((f"omega_{i}" for i in range(1, 5)), self.controls[0].omega))
        return np.array([vals.get(n, 0.0) for n in state_names])

    def time_grid(self) -> np.ndarray:
        """Output times [s]."""
        n = int(round(self.duration / self.sample_time))
        return np.linspace(0.0, n * self.sample_time, n + 1)

    def control_samples(self, t: np.ndarray) -> np.ndarray:
        """(8, N) zero-order-hold samples: omega_1..4 [rad/s], beta_dot_1..4 [rad/s]."""
        U = np.zeros((8, t.size))
        for seg in self.controls:
            mask = t >= seg.t - 1e-12
            U[:4, mask] = np.array(seg.omega)[:, None]
            U[4:, mask] = np.deg2rad(np.array(seg.tilt_rate_deg_s))[:, None]
        return U


def load_simulation_spec(path: str | Path) -> tuple[SimulationSpec, Path]:
    """Load a simulation spec; returns it and the resolved vehicle-file path."""
    data, lines = load_yaml(path, SpecError)
    spec = validate_data(data, SimulationSpec, path, lines, SpecError)
    spec._lines = lines
    vehicle = (Path(path).parent / spec.vehicle).resolve()
    if not vehicle.is_file():
        raise SpecError(str(path), f"vehicle file not found: {vehicle}", key="vehicle", line=lines.get(("vehicle",)))
    return spec, vehicle
