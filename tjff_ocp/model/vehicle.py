"""The TJ-FlyingFish model: assembles the Fossen terms into x_dot = f(x, u) and f(x, u, p).

Equation of motion (errata 1; Fossen (2021) eq. 8.1 with a current):

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau_p + tau_generic

(tau_generic: identified generic terms, zero unless the vehicle file has effects.generic_terms; see generic.py)

with nu_r = nu - nu_c, nu_c = [R_nb^T v_c_n; 0] for a constant NED current v_c_n, so that
nu_c_dot = [-omega_b x v_c_b; 0]. Kinematics eta_dot = J(eta) nu (paper eq. 3). The tilt angles are
integrated from the commanded tilt rates; optional first-order actuator lags add states.

State x: eta = [x_n, y_n, z_n, phi, theta, psi] (NED position [m], zyx Euler angles [rad]),
nu = [u, v, w, p, q, r] (body FRD [m/s, rad/s]), beta_1..4 [rad]; then omega_1..4 [rad/s] if the
rotor lag is modelled and beta_cmd_1..4 [rad] if the servo lag is. Input u: omega_1..4 (propeller
speed command [rad/s]) and beta_dot_1..4 (tilt-rate command [rad/s]).

The model only provides expressions; integration lives in :mod:`tjff_ocp.simulate` and
controllers in :mod:`tjff_ocp.control`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from tjff_ocp.errors import ModelError
from tjff_ocp.model.generic import GenericContext, tau_generic
from tjff_ocp.model.hydrodynamics import C_A, D, M_A
from tjff_ocp.model.kinematics import J_eta, Rzyx
from tjff_ocp.model.parameters import param_entries, param_vector
from tjff_ocp.model.propulsion import (SURFACE_TABLE_PARAMS, rotor_positions, surface_loss_fraction, surface_loss_table,
                                       tau_p, thrust_directions, thruster_curve)
from tjff_ocp.model.restoring import g_vec
from tjff_ocp.model.rigid_body import C_RB, M_RB
from tjff_ocp.model.surface import fluid_scale, submerged_fraction
from tjff_ocp.params import VehicleParams

__all__ = ["VehicleModel", "build_model", "BASE_STATE_NAMES", "INPUT_NAMES"]

BASE_STATE_NAMES = ("x_n", "y_n", "z_n", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r",
                    "beta_1", "beta_2", "beta_3", "beta_4")
BASE_STATE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s",
                    "rad", "rad", "rad", "rad")
INPUT_NAMES = ("omega_1", "omega_2", "omega_3", "omega_4", "beta_dot_1", "beta_dot_2", "beta_dot_3", "beta_dot_4")
INPUT_UNITS = ("rad/s",) * 8

OUTPUT_SIZES = {"submerged_fraction": 1, "buoyancy": 1, "thrust": 4, "rotor_torque": 4, "rotor_medium": 4,
                "depth_rotors": 4, "tau_p": 6, "power": 1, "specific_force_b": 3, "nu_dot": 6, "tau_generic": 6}


#: The power of the servo rate limit's smooth knee (:func:`servo_rate`), read when a model is built; ``inf``: a hard
#: clip. The identification's model-form check (ident/modelform.py: knee_shift) builds its alternatives with 16 and
#: ``inf``; everything else uses 32.
SERVO_KNEE_POWER: float = 32


def servo_rate(err: ca.SX, tau: Any, k: Any | None) -> ca.SX:
    """Tilt rate of a first-order servo [rad/s]: ``err / tau`` (``err = beta_cmd - beta`` [rad], time constant
    ``tau`` [s]), with a rate limit ``1 / k`` [rad/s] if ``k`` [s/rad] is given, as a smooth saturation
    ``v / (1 + (k v)^32)^(1/32)``, ``v = err / tau``: exactly the first-order lag at ``k = 0`` and for small
    errors, ``sign(v) / k`` for large ones, smooth everywhere (the fit needs its sensitivities). The 32nd power
    makes the knee close to a hard clip (0.979 of the limit where the first-order rate equals it; the 16th power
    0.958, tanh 0.76). On a servo clipped at 2 rad/s (blind truth, 30 s of doublets) a 4th power fitted the limit
    at 2.03-2.21 rad/s, an 8th 2.008-2.044, the 16th 1.998-2.011 (95 % intervals); on 60 s of multisines with a
    0.11 s lag (blind seed 14 case 5), which keep the servo near its knee, the 16th power's model-form error left
    the pitch and yaw rates' residual coloured even at the true values (RMS autocorrelation 0.21 in q against
    the 0.20 band), the 32nd's is white (0.06) and the fit passes."""
    v = err / tau
    if k is None:
        return v
    pw = SERVO_KNEE_POWER
    if pw == float("inf"):
        return ca.fmin(ca.fmax(v, -1 / k), 1 / k)
    return v / (1 + (k * v) ** pw) ** (1.0 / pw)


def _expressions(x: ca.SX, u: ca.SX, P: dict[str, Any], params: VehicleParams) -> dict[str, ca.SX]:
    """All model expressions for state x, input u and parameter values P (symbols or numbers)."""
    eta, nu, beta = x[0:6], x[6:12], x[12:16]
    n = 16
    # the command each rotor's controller acts on: the logged command plus its offset (zero nominally)
    omega_cmd = u[0:4] + ca.vertcat(*[P[f"domega_{j + 1}"] for j in range(4)])
    if params.rotor_lag is not None:
        omega = x[n:n + 4]
        n += 4
    else:
        omega = omega_cmd
    if params.servo_lag is not None:
        beta_cmd = x[n:n + 4]
        n += 4
    phi, theta, psi = eta[3], eta[4], eta[5]
    R_nb = Rzyx(phi, theta, psi)

    g, rho_w, rho_a, z_w = params.g, params.rho_water, params.rho_air, params.z_surface
    r_g = ca.vertcat(P["x_G"], P["y_G"], P["z_G"])
    r_b = ca.vertcat(P["x_B"], P["y_B"], P["z_B"])
    I_cg = ca.vertcat(P["I_xx"], P["I_yy"], P["I_zz"])
    m = P["m"]

    # surface crossing: hull and per-rotor media
    sigma = submerged_fraction(eta[2] - z_w, params.hull_height)
    k = fluid_scale(sigma, rho_w, rho_a)
    W = m * g
    B = rho_w * g * P["V"] * k

    # current and relative velocity
    v_c_n = ca.vertcat(P["vc_n"], P["vc_e"], P["vc_d"])
    v_c_b = R_nb.T @ v_c_n
    nu_c = ca.vertcat(v_c_b, 0, 0, 0)
    nu_r = nu - nu_c
    nu_c_dot = ca.vertcat(-ca.cross(nu[3:6], v_c_b), 0, 0, 0)

    # rigid body and hydrodynamics
    Mrb = M_RB(m, I_cg, r_g)
    MA_full = ca.SX.zeros(6, 6)
    for i in range(6):
        MA_full[i, i] = P[f"MA_{i+1}{i+1}"]
    MA_full[0, 4] = MA_full[4, 0] = P["MA_15"]
    MA_full[1, 3] = MA_full[3, 1] = P["MA_24"]
    Ma = M_A(MA_full, k)
    dofs = ("surge", "sway", "heave", "roll", "pitch", "yaw")
    d_lin = [P[f"dL_{d}"] for d in dofs]
    d_quad = [P[f"dQ_{d}"] for d in dofs]
    air_k = sigma + (1 - sigma) * params.damping_air_scale
    Dm = D(d_lin, d_quad, [P["dC_sway_roll"], P["dC_surge_pitch"]], nu_r, air_k)
    Crb = C_RB(Mrb, nu)
    Ca = C_A(Ma, nu_r)
    gv = g_vec(R_nb, W, B, r_g, r_b)

    # propulsion: each rotor in the medium at its own depth
    L = params.arm_length
    r_i = rotor_positions(L)
    d_i = thrust_directions(beta)
    depth_i = ca.vertcat(*[eta[2] + (R_nb @ r)[2] - z_w for r in r_i])
    sig_i = ca.vertcat(*[submerged_fraction(depth_i[j], params.medium_band) for j in range(4)])
    tw, ta = params.thruster_water, params.thruster_air
    T_list, Q_list = [], []
    for j in range(4):
        s = sig_i[j]
        Kt = [s * P["Kt_water"] + (1 - s) * P["Kt_air"], s * tw.K_t[1] + (1 - s) * ta.K_t[1], s * tw.K_t[2] + (1 - s) * ta.K_t[2]]
        Kq = [s * P["Kq_water"] + (1 - s) * P["Kq_air"], s * tw.K_q[1] + (1 - s) * ta.K_q[1], s * tw.K_q[2] + (1 - s) * ta.K_q[2]]
        T = thruster_curve(Kt, omega[j])
        Qr = thruster_curve(Kq, omega[j])
        # axial inflow: hub velocity relative to the fluid along the thrust direction reduces thrust;
        # the open-water curve to second order in the advance ratio J = 2 pi V_a / (omega D):
        # K_T(J) = K_T0 - a J - b J^2, i.e. T -= c_inflow omega V_a + c_inflow2 V_a^2
        v_hub = nu_r[0:3] + ca.cross(nu[3:6], r_i[j])
        V_a = ca.dot(d_i[j], v_hub)
        T = T - (P["c_inflow"] * omega[j] * V_a + P["c_inflow2"] * V_a * V_a) * s
        # near-surface thrust loss (ventilation, loss of disc area), vanishing at the reach L_surface
        T = T * (1 - s * (surface_loss_fraction(depth_i[j], P["c_surface"], P["L_surface"])
                          + surface_loss_table(depth_i[j], [P[n] for n in SURFACE_TABLE_PARAMS])))
        # a damaged, fouled or mis-mounted propeller: thrust and torque scaled (1 nominally)
        T_list.append(P[f"eta_{j + 1}"] * T)
        Q_list.append(P[f"eta_{j + 1}"] * Qr)
    T_vec, Q_vec = ca.vertcat(*T_list), ca.vertcat(*Q_list)
    tau = tau_p(T_vec, Q_vec, beta, L, params.spin)
    n_gen = range(1, len(params.generic_terms) + 1)
    tau_gen = tau_generic(params.generic_terms, [P[f"gen_{k}"] for k in n_gen], [P[f"gen_{k}_x0"] for k in n_gen],
                          GenericContext(eta, nu, R_nb, omega, beta, T_vec, Q_vec, eta[2] - z_w, L, params.spin))

    # equation of motion, solved for nu_dot
    M = Mrb + Ma
    rhs = tau + tau_gen - Crb @ nu - Ca @ nu_r - Dm @ nu_r - gv + Ma @ nu_c_dot
    nu_dot = ca.solve(ca.sparsify(M), rhs)
    eta_dot = J_eta(eta) @ nu

    parts = [eta_dot, nu_dot]
    if params.servo_lag is not None:
        parts.append(servo_rate(beta_cmd - beta, P["tau_servo"],
                                P["k_servo"] if params.servo_rate_limit is not None else None))
    else:
        parts.append(u[4:8])
    if params.rotor_lag is not None:
        parts.append((omega_cmd - omega) / P["tau_rotor"])
    if params.servo_lag is not None:
        parts.append(u[4:8])
    xdot = ca.vertcat(*parts)

    # accelerometer at r_imu (body FRD): the body origin's specific force plus the lever-arm terms
    # omega_dot x r + omega x (omega x r) (Fossen 2021, eq. 14.6 with a lever arm; zero arm nominally)
    r_imu = ca.vertcat(P["r_imu_x"], P["r_imu_y"], P["r_imu_z"])
    w_b = nu[3:6]
    f_spec = (nu_dot[0:3] + ca.cross(w_b, nu[0:3]) - R_nb.T @ ca.vertcat(0, 0, g)
              + ca.cross(nu_dot[3:6], r_imu) + ca.cross(w_b, ca.cross(w_b, r_imu)))
    return {
        "xdot": xdot, "M": M, "C_RB": Crb, "C_A": Ca, "D": Dm, "g": gv, "tau_p": tau, "tau_generic": tau_gen,
        "submerged_fraction": sigma, "buoyancy": B, "thrust": T_vec, "rotor_torque": Q_vec,
        "rotor_medium": sig_i, "depth_rotors": depth_i,
        "power": ca.sum1(Q_vec * omega), "specific_force_b": f_spec, "nu_dot": nu_dot,
    }


@dataclass(frozen=True)
class VehicleModel:
    """Symbolic model of the vehicle: CasADi SX Functions built once from :class:`VehicleParams`.

    Attributes
    ----------
    params : the parameters it was built from
    state_names, state_units, input_names, input_units : named signals (see module docstring)
    param_names, param_units, p_nominal : the explicit parameter vector of ``f_p``
    f : ``ca.Function('f', [x, u], [xdot])`` with nominal parameters
    f_p : ``ca.Function('f_p', [x, u, p], [xdot])``
    terms : Functions of the Fossen terms: ``M(x)``, ``C_RB(x)``, ``C_A(x)``, ``D(x)``, ``g(x)``
        (6x6 matrices or 6-vectors, SI units, body frame), ``tau_p(x, u)`` and
        ``submerged_fraction(x)``
    x_sym, u_sym, p_sym : the SX symbols used to build every expression
    """

    params: VehicleParams
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    param_names: tuple[str, ...]
    param_units: tuple[str, ...]
    p_nominal: np.ndarray
    f: ca.Function
    f_p: ca.Function
    terms: dict[str, ca.Function]
    x_sym: ca.SX
    u_sym: ca.SX
    p_sym: ca.SX
    _outputs: dict[str, ca.Function] = field(repr=False)
    _outputs_p: dict[str, ca.Function] = field(repr=False)

    @property
    def nx(self) -> int:
        """Number of states."""
        return len(self.state_names)

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return len(self.input_names)

    @property
    def np(self) -> int:
        """Number of parameters in ``f_p``."""
        return len(self.param_names)

    @property
    def output_names(self) -> tuple[str, ...]:
        """Names accepted by :meth:`output`."""
        return tuple(self._outputs)

    def index(self, name: str) -> int:
        """Index of a state or input by name (states first searched)."""
        if name in self.state_names:
            return self.state_names.index(name)
        if name in self.input_names:
            return self.input_names.index(name)
        raise KeyError(f"unknown signal '{name}'; states: {', '.join(self.state_names)}; "
                       f"inputs: {', '.join(self.input_names)}")

    def output(self, name: str) -> ca.Function:
        """A model quantity as ``ca.Function(x, u) -> value`` (nominal parameters)."""
        try:
            return self._outputs[name]
        except KeyError:
            raise KeyError(f"unknown output '{name}'; known: {', '.join(self._outputs)}") from None

    def output_p(self, name: str) -> ca.Function:
        """A model quantity as ``ca.Function(x, u, p) -> value``."""
        try:
            return self._outputs_p[name]
        except KeyError:
            raise KeyError(f"unknown output '{name}'; known: {', '.join(self._outputs_p)}") from None

    def with_params(self, params: VehicleParams) -> "VehicleModel":
        """Build the model for other parameters."""
        return build_model(params)

    def state_vector(self, **values: float) -> np.ndarray:
        """A state vector from named values (others zero), e.g. ``state_vector(z_n=1.0)``."""
        x = np.zeros(self.nx)
        for k, v in values.items():
            x[self.state_names.index(k)] = v
        return x

    def input_vector(self, omega: Any, beta_dot: Any = 0.0) -> np.ndarray:
        """An input vector from rotor speeds and tilt rates (scalars broadcast to all four)."""
        return np.concatenate([np.broadcast_to(np.asarray(omega, float), 4), np.broadcast_to(np.asarray(beta_dot, float), 4)])


def build_model(params: VehicleParams) -> VehicleModel:
    """Build the symbolic model (SX, expanded) of the vehicle.

    Parameters
    ----------
    params : vehicle parameters (e.g. from :func:`tjff_ocp.params.load_vehicle`)

    Returns
    -------
    VehicleModel
        with ``f(x, u)`` (nominal), ``f_p(x, u, p)`` (explicit identifiable parameters), the Fossen
        terms and named outputs.
    """
    for lag in (params.rotor_lag, params.servo_lag):
        if lag is not None and lag <= 0:
            raise ModelError(f"actuator lag must be > 0 s (got {lag})")
    entries = param_entries(params)
    names = tuple(e.name for e in entries)
    p_nom = param_vector(params)
    state_names = list(BASE_STATE_NAMES)
    state_units = list(BASE_STATE_UNITS)
    if params.rotor_lag is not None:
        state_names += [f"omega_{i}" for i in range(1, 5)]
        state_units += ["rad/s"] * 4
    if params.servo_lag is not None:
        state_names += [f"beta_cmd_{i}" for i in range(1, 5)]
        state_units += ["rad"] * 4
    x = ca.SX.sym("x", len(state_names))
    u = ca.SX.sym("u", len(INPUT_NAMES))
    p = ca.SX.sym("p", len(names))

    ex_p = _expressions(x, u, {n: p[i] for i, n in enumerate(names)}, params)
    ex = _expressions(x, u, {n: float(p_nom[i]) for i, n in enumerate(names)}, params)

    f = ca.Function("f", [x, u], [ex["xdot"]], ["x", "u"], ["xdot"])
    f_p = ca.Function("f_p", [x, u, p], [ex_p["xdot"]], ["x", "u", "p"], ["xdot"])
    terms = {k: ca.Function(k, [x], [ex[k]], ["x"], [k]) for k in ("M", "C_RB", "C_A", "D", "g", "submerged_fraction")}
    terms["tau_p"] = ca.Function("tau_p", [x, u], [ex["tau_p"]], ["x", "u"], ["tau_p"])
    outputs = {k: ca.Function(k, [x, u], [ex[k]], ["x", "u"], [k]) for k in OUTPUT_SIZES}
    outputs_p = {k: ca.Function(k + "_p", [x, u, p], [ex_p[k]], ["x", "u", "p"], [k]) for k in OUTPUT_SIZES}
    return VehicleModel(
        params=params, state_names=tuple(state_names), state_units=tuple(state_units),
        input_names=INPUT_NAMES, input_units=INPUT_UNITS, param_names=names,
        param_units=tuple(e.unit for e in entries), p_nominal=p_nom, f=f, f_p=f_p, terms=terms,
        x_sym=x, u_sym=u, p_sym=p, _outputs=outputs, _outputs_p=outputs_p,
    )
