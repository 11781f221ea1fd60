"""Trim: equilibria (x*, u*) with f(x*, u*) = 0 for hover under water, hover in air and floating.

A trim is found by a small nonlinear program (CasADi SX, IPOPT)::

    minimise    P_rotor(x, u) / P_ref                (rotor power, model output 'power')
    subject to  f(x, u) = 0                           (all state derivatives, incl. nu_dot = 0)
                omega_lo <= omega_i <= omega_hi       (the gear's range, or a user override)
                beta_dot_i = 0                        (tilts held)
                fixed position, heading and (optionally) level attitude

with the tilt angles either given or left to the solver. If IPOPT cannot drive f(x, u) to zero (no
equilibrium in the allowed range), :class:`~tjff_ocp.errors.TrimError` names the state derivative
whose residual stays largest and the net force that could not be held.

Under water the vehicle is positively buoyant (B - W = +0.36 N with the shipped file) and the
water gear cannot spin slower than omega_min (0.9 N per unit at 10 rad/s), so a hover needs tilted
units. The minimum-power trim is the symmetric one beta = (b, b, -b, -b) with
cos b = -(B - W) / (4 T(omega_min)): all horizontal forces, moments and reaction torques cancel and
the vertical components hold the net buoyancy down. Floating at the surface is an equilibrium with
the rotors off (omega = 0): the depth at which the partially submerged hull's buoyancy equals the
weight.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from tjff_ocp.errors import TrimError
from tjff_ocp.model.surface import fluid_scale, submerged_fraction
from tjff_ocp.model.vehicle import VehicleModel

__all__ = ["TrimMode", "TrimCondition", "Trim", "find_trim", "symmetric_water_tilt", "tilts_from_deg", "TRIM_RESIDUAL_TOL"]

TrimMode = Literal["hover_water", "hover_air", "float"]

#: Largest accepted |f(x*, u*)| component of a trim [SI units of the state derivatives].
TRIM_RESIDUAL_TOL = 1e-8

#: Attitude bound when the solver may choose roll and pitch [rad].
_ATTITUDE_BOUND = np.deg2rad(45.0)

_RESIDUAL_MEANING = {
    "x_n": "north velocity", "y_n": "east velocity", "z_n": "down velocity",
    "phi": "roll rate", "theta": "pitch rate", "psi": "yaw rate",
    "u": "surge acceleration (net X force)", "v": "sway acceleration (net Y force)",
    "w": "heave acceleration (net Z force)", "p": "roll acceleration (net K moment)",
    "q": "pitch acceleration (net M moment)", "r": "yaw acceleration (net N moment)",
}


@dataclass(frozen=True)
class TrimCondition:
    """What equilibrium to look for (SI units, radians).

    Parameters
    ----------
    mode : 'hover_water' (hover at depth ``z_n`` > h/2, hull fully submerged), 'hover_air' (hover at
        ``z_n`` < 0 above the surface) or 'float' (rotors off, depth found by the solver)
    z_n : NED depth of the body origin [m] (positive below the surface); ignored for 'float'
    x_n, y_n : position [m]
    psi : heading [rad]
    tilts : (4,) tilt angles [rad] held fixed, or None to let the solver choose them
    level : if True roll and pitch are fixed at zero, else the solver chooses them within +-45 deg
    omega_range : (lo, hi) rotor-speed range [rad/s]; default the gear range of the medium
        (params.thruster_water or params.thruster_air); ignored for 'float' (rotors off)
    """

    mode: TrimMode
    z_n: float = 0.0
    x_n: float = 0.0
    y_n: float = 0.0
    psi: float = 0.0
    tilts: tuple[float, float, float, float] | None = None
    level: bool = True
    omega_range: tuple[float, float] | None = None


@dataclass(frozen=True)
class Trim:
    """An equilibrium of the model.

    Attributes
    ----------
    condition : the request it solves
    x, u : (nx,), (nu,) trim state and input (SI, radians)
    state_names, input_names : signal names
    residual : (nx,) f(x, u) at the trim
    power : rotor power at the trim [W]
    omega_range : (lo, hi) rotor-speed range used [rad/s] (the controller's saturation)
    iterations : IPOPT iterations (or least-squares evaluations when the tilts and attitude are all given)
    """

    condition: TrimCondition
    x: np.ndarray
    u: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    residual: np.ndarray
    power: float
    omega_range: tuple[float, float]
    iterations: int

    @property
    def max_residual(self) -> float:
        """Largest |f(x*, u*)| component."""
        return float(np.max(np.abs(self.residual)))

    def state(self, name: str) -> float:
        """A trim state by name."""
        return float(self.x[self.state_names.index(name)])

    def input(self, name: str) -> float:
        """A trim input by name."""
        return float(self.u[self.input_names.index(name)])

    def summary(self) -> str:
        """A few readable lines: mode, depth, attitude, tilts [deg], rotor speeds, power, residual."""
        deg = np.rad2deg
        beta = [self.state(f"beta_{i}") for i in range(1, 5)]
        omega = [self.input(f"omega_{i}") for i in range(1, 5)]
        return "\n".join([
            f"trim ({self.condition.mode}): z_n = {self.state('z_n'):.4f} m, "
            f"phi = {deg(self.state('phi')):.3f} deg, theta = {deg(self.state('theta')):.3f} deg, "
            f"psi = {deg(self.state('psi')):.3f} deg",
            "  tilts beta_1..4 = [" + ", ".join(f"{deg(b):.3f}" for b in beta) + "] deg",
            "  rotor speeds omega_1..4 = [" + ", ".join(f"{w:.3f}" for w in omega) + "] rad/s",
            f"  rotor power {self.power:.4g} W, max |f(x*, u*)| = {self.max_residual:.2e} "
            f"({self.iterations} IPOPT iterations)",
        ])


def _float_depth_guess(model: VehicleModel) -> float:
    """Depth where the partially submerged hull's buoyancy equals the weight (bisection)."""
    p = model.params
    h = p.hull_height
    lo, hi = p.z_surface - h / 2, p.z_surface + h / 2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        k = float(fluid_scale(submerged_fraction(mid - p.z_surface, h), p.rho_water, p.rho_air))
        if p.rho_water * p.g * p.volume * k > p.weight:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def _guess_and_bounds(model: VehicleModel, cond: TrimCondition) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                                        np.ndarray, np.ndarray, tuple[float, float]]:
    """Initial guess and bounds of (x, u) for a trim condition."""
    p = model.params
    names = model.state_names
    nx, nu = model.nx, model.nu
    x0, xlo, xhi = np.zeros(nx), np.full(nx, -np.inf), np.full(nx, np.inf)
    u0, ulo, uhi = np.zeros(nu), np.zeros(nu), np.zeros(nu)

    def fix(name: str, value: float) -> None:
        i = names.index(name)
        x0[i] = xlo[i] = xhi[i] = value

    h = p.hull_height
    if cond.mode == "hover_water":
        if cond.z_n - p.z_surface <= h / 2:
            raise TrimError(f"hover_water needs the hull fully submerged: z_n = {cond.z_n:.3f} m must be "
                            f"> z_surface + h/2 = {p.z_surface + h / 2:.3f} m")
        curve = p.thruster_water
    elif cond.mode == "hover_air":
        if cond.z_n - p.z_surface >= -(h / 2 + p.arm_length):
            raise TrimError(f"hover_air needs hull and rotors clear of the water: z_n = {cond.z_n:.3f} m must be "
                            f"< z_surface - (h/2 + L) = {p.z_surface - h / 2 - p.arm_length:.3f} m")
        curve = p.thruster_air
    elif cond.mode == "float":
        curve = None
    else:
        raise TrimError(f"unknown trim mode '{cond.mode}'; expected hover_water, hover_air or float")

    if curve is None:
        omega_range = (0.0, 0.0)
    else:
        omega_range = (float(curve.omega_min), float(curve.omega_max)) if cond.omega_range is None \
            else (float(cond.omega_range[0]), float(cond.omega_range[1]))
        if not 0 <= omega_range[0] <= omega_range[1]:
            raise TrimError(f"rotor-speed range must satisfy 0 <= lo <= hi (got {omega_range})")

    for n in ("x_n", "y_n", "psi"):
        fix(n, getattr(cond, n))
    for n in ("u", "v", "w", "p", "q", "r"):
        fix(n, 0.0)
    if cond.mode == "float":
        z_guess = _float_depth_guess(model)
        i = names.index("z_n")
        x0[i], xlo[i], xhi[i] = z_guess, p.z_surface - h / 2, p.z_surface + h / 2
    else:
        fix("z_n", cond.z_n)
    for n in ("phi", "theta"):
        if cond.level or cond.mode == "float":
            fix(n, 0.0)
        else:
            i = names.index(n)
            xlo[i], xhi[i] = -_ATTITUDE_BOUND, _ATTITUDE_BOUND

    # tilt and rotor-speed guess: symmetric (b, b, -b, -b) holding the net vertical force
    beta_idx = [names.index(f"beta_{i}") for i in range(1, 5)]
    if curve is None:
        beta0 = np.zeros(4) if cond.tilts is None else np.asarray(cond.tilts, float)
        w0 = 0.0
    else:
        k_medium = 1.0 if cond.mode == "hover_water" else p.rho_air / p.rho_water
        net_up = p.rho_water * p.g * p.volume * k_medium - p.weight   # > 0: buoyant, thrust must push down
        Kt = float(curve.K_t[0])
        t_lo, t_hi = Kt * omega_range[0] ** 2, Kt * omega_range[1] ** 2
        t_need = min(max(abs(net_up) / 4, t_lo), t_hi) if t_hi > 0 else 0.0
        w0 = float(np.sqrt(t_need / Kt)) if t_need > 0 else omega_range[0]
        c = np.clip(-net_up / (4 * t_need), -1.0, 1.0) if t_need > 0 else 0.0
        b = float(np.arccos(c))
        beta0 = np.array([b, b, -b, -b]) if cond.tilts is None else np.asarray(cond.tilts, float)
    for k, i in enumerate(beta_idx):
        if cond.tilts is None:
            x0[i], xlo[i], xhi[i] = beta0[k], p.tilt_min, p.tilt_max
        else:
            x0[i] = xlo[i] = xhi[i] = beta0[k]
    # actuator-lag states equal their commands at a trim
    for k in range(4):
        if f"omega_{k + 1}" in names:
            i = names.index(f"omega_{k + 1}")
            x0[i], xlo[i], xhi[i] = w0, omega_range[0], omega_range[1]
        if f"beta_cmd_{k + 1}" in names:
            i = names.index(f"beta_cmd_{k + 1}")
            x0[i], xlo[i], xhi[i] = beta0[k], p.tilt_min, p.tilt_max
    u0[:4], ulo[:4], uhi[:4] = min(max(w0, omega_range[0]), omega_range[1]), omega_range[0], omega_range[1]
    return x0, xlo, xhi, u0, ulo, uhi, omega_range


def find_trim(model: VehicleModel, condition: TrimCondition, verbose: bool = False) -> Trim:
    """Find an equilibrium of ``model`` for ``condition`` (minimum rotor power).

    Parameters
    ----------
    model : the vehicle model
    condition : the requested equilibrium
    verbose : print IPOPT's iterations

    Returns
    -------
    Trim
        with max |f(x*, u*)| <= :data:`TRIM_RESIDUAL_TOL`.

    Raises
    ------
    TrimError
        if no equilibrium exists in the allowed ranges (or IPOPT found none): the message names the
        state derivative with the largest remaining residual and the net buoyancy to be held.
    """
    x0, xlo, xhi, u0, ulo, uhi, omega_range = _guess_and_bounds(model, condition)
    nx, nu = model.nx, model.nu
    z0, zlo, zhi = np.concatenate([x0, u0]), np.concatenate([xlo, ulo]), np.concatenate([xhi, uhi])
    free = np.flatnonzero(zlo < zhi)                 # fixed entries are substituted, not constrained
    w = ca.SX.sym("w", free.size)
    parts = [w[int(np.searchsorted(free, k))] if k in free else ca.SX(float(z0[k])) for k in range(nx + nu)]
    z = ca.vertcat(*parts)
    x_s, u_s = z[:nx], z[nx:]
    xdot = model.f(x_s, u_s)
    rows = [i for i in range(nx) if not xdot[i].is_zero()]    # eta_dot = J nu vanishes with nu = 0
    power = model.output("power")(x_s, u_s)
    p_ref = max(float(model.output("power")(x0, u0)), 1e-3)
    if free.size >= len(rows):
        nlp = {"x": w, "f": power / p_ref, "g": xdot[rows]}
        opts = {"ipopt.print_level": 5 if verbose else 0, "print_time": False, "ipopt.tol": 1e-12,
                "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 300, "ipopt.sb": "yes"}
        solver = ca.nlpsol("trim", "ipopt", nlp, opts)
        sol = solver(x0=z0[free], lbx=zlo[free], ubx=zhi[free], lbg=0.0, ubg=0.0)
        stats = solver.stats()
        w_opt = np.array(sol["x"]).ravel()
        ok, status, iters = bool(stats["success"]), f"IPOPT: {stats['return_status']}", int(stats["iter_count"])
    else:   # more conditions than unknowns (e.g. tilts given, level): bounded least squares, then check
        g_fun = ca.Function("trim_residual", [w], [xdot[rows]])
        jac_fun = ca.Function("trim_jacobian", [w], [ca.jacobian(xdot[rows], w)])
        fit = least_squares(lambda v: np.array(g_fun(v)).ravel(), np.clip(z0[free], zlo[free], zhi[free]),
                            jac=lambda v: np.array(jac_fun(v)), bounds=(zlo[free], zhi[free]),
                            xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200, verbose=2 if verbose else 0)
        w_opt = fit.x
        ok, status, iters = bool(fit.success), "bounded least-squares fit of f(x, u) = 0", int(fit.nfev)
    zs = z0.copy()
    zs[free] = w_opt
    x, u = zs[:nx], zs[nx:]
    res = np.array(model.f(x, u)).ravel()
    p = model.params
    if not ok or np.max(np.abs(res)) > TRIM_RESIDUAL_TOL:
        i = int(np.argmax(np.abs(res)))
        name = model.state_names[i]
        what = _RESIDUAL_MEANING.get(name, f"d{name}/dt")
        k_medium = {"hover_water": 1.0, "hover_air": p.rho_air / p.rho_water}.get(condition.mode)
        hint = ""
        if k_medium is not None:
            net_up = p.rho_water * p.g * p.volume * k_medium - p.weight
            hint = (f"; net buoyancy B - W = {net_up:+.3f} N must be held by thrust with omega in "
                    f"[{omega_range[0]:g}, {omega_range[1]:g}] rad/s"
                    + ("" if condition.tilts is None else
                       " at the given tilts [" + ", ".join(f"{np.rad2deg(b):.1f}" for b in condition.tilts) + "] deg"))
        raise TrimError(f"no {condition.mode} trim: the {what} residual d{name}/dt = {res[i]:+.3g} could not be "
                        f"driven to zero ({status}){hint}")
    return Trim(condition=condition, x=x, u=u, state_names=model.state_names, input_names=model.input_names,
                residual=res, power=float(model.output("power")(x, u)), omega_range=omega_range,
                iterations=iters)


def symmetric_water_tilt(model: VehicleModel, omega: float | None = None) -> float:
    """The analytic tilt b of the symmetric underwater hover beta = (b, b, -b, -b) [rad].

    ``cos b = -(B - W) / (4 T(omega))`` with T the water thrust at ``omega`` (default omega_min).
    """
    p = model.params
    w = p.thruster_water.omega_min if omega is None else omega
    T = float(p.thruster_water.K_t[0] * w * abs(w) + p.thruster_water.K_t[1] * w + p.thruster_water.K_t[2])
    return float(np.arccos(-(p.buoyancy_full - p.weight) / (4 * T)))


def tilts_from_deg(values: Sequence[float] | None) -> tuple[float, float, float, float] | None:
    """Degrees (YAML edge) to a radian 4-tuple, passing None through."""
    if values is None:
        return None
    v = np.deg2rad(np.asarray(values, float))
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))
