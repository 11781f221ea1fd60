"""The identifiable parameter vector p of the parametric dynamics f(x, u, p).

Each entry has a name, a unit, and a getter/setter on :class:`~tjff_ocp.params.VehicleParams`, so
that system identification can estimate any subset and write the result back as a vehicle.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from tjff_ocp.model.generic import feature_unit
from tjff_ocp.model.propulsion import SURFACE_TABLE_DEPTHS, SURFACE_TABLE_PARAMS
from tjff_ocp.params import ThrusterCurve, VehicleParams

__all__ = ["ParamEntry", "param_entries", "param_vector", "params_from_vector"]


@dataclass(frozen=True)
class ParamEntry:
    """One identifiable parameter: name, unit, and how to read/write it on VehicleParams."""

    name: str
    unit: str
    description: str
    get: Callable[[VehicleParams], float]
    set: Callable[[VehicleParams, float], VehicleParams]


def _vec_entry(name: str, unit: str, desc: str, field: str, i: int) -> ParamEntry:
    def get(p: VehicleParams) -> float:
        return float(getattr(p, field)[i])

    def set_(p: VehicleParams, v: float) -> VehicleParams:
        arr = np.array(getattr(p, field), dtype=float).copy()
        arr[i] = v
        return p.replace(**{field: arr})

    return ParamEntry(name, unit, desc, get, set_)


def _mat_entry(name: str, unit: str, desc: str, i: int, j: int) -> ParamEntry:
    def get(p: VehicleParams) -> float:
        return float(p.added_mass[i, j])

    def set_(p: VehicleParams, v: float) -> VehicleParams:
        A = p.added_mass.copy()
        A[i, j] = v
        A[j, i] = v
        return p.replace(added_mass=A)

    return ParamEntry(name, unit, desc, get, set_)


def _scalar_entry(name: str, unit: str, desc: str, field: str) -> ParamEntry:
    return ParamEntry(name, unit, desc, lambda p: float(getattr(p, field)),
                      lambda p, v: p.replace(**{field: float(v)}))


def _thruster_entry(name: str, unit: str, desc: str, medium: str, coef: str) -> ParamEntry:
    field = f"thruster_{medium}"

    def get(p: VehicleParams) -> float:
        return float(getattr(getattr(p, field), coef)[0])

    def set_(p: VehicleParams, v: float) -> VehicleParams:
        c: ThrusterCurve = getattr(p, field)
        arr = np.array(getattr(c, coef), dtype=float).copy()
        arr[0] = v
        new = ThrusterCurve(**{**c.__dict__, coef: arr})
        return p.replace(**{field: new})

    return ParamEntry(name, unit, desc, get, set_)


def _generic_entries(params: VehicleParams) -> list[ParamEntry]:
    """``gen_k`` (coefficient) and ``gen_k_x0`` (anchor) of each generic term (model.generic)."""
    out = []
    for k, t in enumerate(params.generic_terms):
        def setter(attr: str, k: int = k):
            def set_(p: VehicleParams, v: float) -> VehicleParams:
                terms = list(p.generic_terms)
                terms[k] = replace(terms[k], **{attr: float(v)})
                return p.replace(generic_terms=tuple(terms))
            return set_
        out.append(ParamEntry(f"gen_{k + 1}", t.unit, f"generic term {k + 1}: {t.target} x {t.feature}",
                              lambda p, k=k: float(p.generic_terms[k].coefficient), setter("coefficient")))
        out.append(ParamEntry(f"gen_{k + 1}_x0", feature_unit(t.feature), f"anchor of generic term {k + 1} ({t.feature})",
                              lambda p, k=k: float(p.generic_terms[k].anchor), setter("anchor")))
    return out


def param_entries(params: VehicleParams) -> tuple[ParamEntry, ...]:
    """The parameter vector layout for this vehicle (lag time constants only if the lag is modelled)."""
    dofs = ("surge", "sway", "heave", "roll", "pitch", "yaw")
    e: list[ParamEntry] = [_scalar_entry("m", "kg", "mass", "mass")]
    e += [_vec_entry(f"I_{a}", "kg m^2", f"inertia about the CG, {a}", "inertia_cg", i) for i, a in enumerate(("xx", "yy", "zz"))]
    e += [_vec_entry(f"{a}_G", "m", f"CG {a} in body frame", "r_g", i) for i, a in enumerate("xyz")]
    e += [_vec_entry(f"{a}_B", "m", f"CB {a} in body frame", "r_b", i) for i, a in enumerate("xyz")]
    e += [_scalar_entry("V", "m^3", "displaced volume", "volume")]
    for k, (i, j) in enumerate([(0, 0), (1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (0, 4), (1, 3)]):
        e.append(_mat_entry(f"MA_{i+1}{j+1}", "SI", f"added mass entry ({i+1},{j+1})", i, j))
    e += [_vec_entry(f"dL_{d}", "SI", f"linear damping, {d}", "damping_linear", i) for i, d in enumerate(dofs)]
    e += [_vec_entry(f"dQ_{d}", "SI", f"quadratic damping, {d}", "damping_quadratic", i) for i, d in enumerate(dofs)]
    e += [_vec_entry("dC_sway_roll", "N s", "linear sway-roll damping coupling", "damping_coupling", 0),
          _vec_entry("dC_surge_pitch", "N s", "linear surge-pitch damping coupling", "damping_coupling", 1)]
    e += [_thruster_entry("Kt_water", "N s^2", "water thrust coefficient (w|w|)", "water", "K_t"),
          _thruster_entry("Kq_water", "N m s^2", "water torque coefficient (w|w|)", "water", "K_q"),
          _thruster_entry("Kt_air", "N s^2", "air thrust coefficient (w|w|)", "air", "K_t"),
          _thruster_entry("Kq_air", "N m s^2", "air torque coefficient (w|w|)", "air", "K_q")]
    e += [_vec_entry(f"vc_{a}", "m/s", f"water current, NED {a}", "current_n", i) for i, a in enumerate(("n", "e", "d"))]
    e += [_scalar_entry("c_inflow", "N s^2/m", "thrust loss per (rotor speed x axial inflow)", "thrust_inflow_loss"),
          _scalar_entry("c_surface", "1", "fraction of thrust lost at the surface", "surface_thrust_loss"),
          _scalar_entry("c_inflow2", "N s^2/m^2", "thrust loss per squared axial inflow (open-water curve curvature)",
                        "thrust_inflow_quadratic"),
          _scalar_entry("L_surface", "m", "reach of the near-surface thrust loss (depth where it vanishes)",
                        "surface_loss_reach")]
    e += [_vec_entry(n, "1", f"tabulated near-surface thrust loss at rotor depth {z:.1f} m", "surface_loss_table", k)
          for k, (n, z) in enumerate(zip(SURFACE_TABLE_PARAMS, SURFACE_TABLE_DEPTHS))]
    e += [_vec_entry(f"eta_{i + 1}", "1", f"thrust and torque efficiency of rotor {i + 1}", "rotor_efficiency", i)
          for i in range(4)]
    e += [_vec_entry(f"domega_{i + 1}", "rad/s", f"command offset of rotor {i + 1}", "rotor_command_offset", i)
          for i in range(4)]
    e += [_vec_entry(f"r_imu_{a}", "m", f"accelerometer lever arm, body {a}", "imu_lever_arm", i)
          for i, a in enumerate("xyz")]
    e += _generic_entries(params)          # last: their number depends on the vehicle file
    if params.rotor_lag is not None:
        e.append(_scalar_entry("tau_rotor", "s", "rotor-speed lag time constant", "rotor_lag"))
    if params.servo_lag is not None:
        e.append(_scalar_entry("tau_servo", "s", "tilt-servo lag time constant", "servo_lag"))
    if params.servo_lag is not None and params.servo_rate_limit is not None:
        # the inverse of the rate limit, so that its null value (no limit) is 0, not infinity
        e.append(ParamEntry("k_servo", "s/rad", "inverse tilt-servo rate limit (1 / servo_rate_limit)",
                            lambda p: 1.0 / float(p.servo_rate_limit),
                            lambda p, v: p.replace(servo_rate_limit=1.0 / float(v))))
    return tuple(e)


def param_vector(params: VehicleParams) -> np.ndarray:
    """Nominal parameter vector p for ``params``, in the order of :func:`param_entries`."""
    return np.array([entry.get(params) for entry in param_entries(params)])


def params_from_vector(params: VehicleParams, p: np.ndarray, names: tuple[str, ...] | None = None) -> VehicleParams:
    """Write (a subset of) a parameter vector back into a VehicleParams.

    Parameters
    ----------
    params : the base parameters
    p : values, either the full vector or one per entry of ``names``
    names : which parameters ``p`` holds (default: all, in order)
    """
    entries = {e.name: e for e in param_entries(params)}
    names = tuple(entries) if names is None else tuple(names)
    out = params
    for n, v in zip(names, np.asarray(p, dtype=float).ravel()):
        out = entries[n].set(out, float(v))
    return out
