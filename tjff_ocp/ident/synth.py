"""Synthetic measured data: the model under rich excitation, with effects the nominal model lacks.

The truth is deliberately *not* the library's candidate term (otherwise tracing would pass by
construction). Each injected effect has a form that differs from the library's:

===================  ==========================================================================
effect               truth form (library form in brackets)
===================  ==========================================================================
``current``          slowly varying NED current, v_c(t) = v_0 (1 + 0.15 sin(2 pi t / 37 s)) plus a
                     slow 0.005 m/s vertical oscillation  [constant 3-D current]
``rotor_lag``        two poles in series: the mechanical spin-up lag (1 - f) tau of rotor and
                     propeller and the ESC speed filter / motor electrical pole f tau (default
                     tau = 0.12 s, f = 0.03: a 3.6 ms pole)  [first-order lag tau]
``servo_lag``        rate-limited (2.5 rad/s) first-order tilt servo  [first-order lag]
``cg_offset``        a 0.35 kg internal battery moved horizontally: CG shift *and* inertia change
                     [point CG offset x_G, y_G]
``buoyancy``         a trapped air bubble compressing with depth (Boyle)  [constant volume V]
``coupled_damping``  speed-dependent sway-roll and surge-pitch couplings c (1 + |v_r| / 0.4)
                     [constant linear couplings]
``inflow_loss``      blade-element momentum propeller with axial inflow (:func:`bemt_thrust`: a
                     square-root, non-polynomial open-water curve K_T(J), J = V_a / (n D), with
                     static thrust K_t omega^2 and slope -c omega at J = 0)  [the curve to second
                     order in J: c omega V_a + c2 V_a^2]
``surface_loss``     quadratic ramp (1 - d / 0.36 m)^2 of each rotor's depth d, vanishing at three
                     propeller radii  [ranked as the Minsaas profile c (1 - d / L)_+^1.258, refitted
                     as a piecewise-linear table over depth, nodes every 0.1 m, zero from 0.5 m]
``cg_height``        the battery moved down: z_G shift and inertia change (collinear with z_B)
``wave``             not in the library: periodic heave force and pitch moment (0.35 Hz)
===================  ==========================================================================

Why these forms. Each truth is a physically realistic variant that the library term approximates,
so that the tests can show both that the tracing generalizes and that the named term, once added,
brings the held-out error to the noise floor where the library form is adequate. The rotor: a BLDC
motor's electrical time constant (L/R, about 1 ms) and an ESC's speed filter (a few ms) are one to
two orders of magnitude below the mechanical spin-up lag in water (0.1-0.2 s), so the second pole
is small. With this vehicle's under-water trim (all four thrusts tangential, little yaw damping)
the yaw channel resolves sub-percent thrust errors: against the best first-order lag, a 3.6 ms
second pole leaves 3.6 x the noise floor in the held-out yaw rate over 0.5 s, a 6 ms pole 5.7 x,
and a 36 ms pole (f = 0.3, not what a motor does) 40 x (tests/ident/test_loop.py keeps that case
as an honest-residual check); with a current-limited acceleration (60 / 120 rad/s^2 spin-up /
braking) active at the largest command steps the loop accepted nothing (``unexplained_residual``).
The inflow: the library's c omega V_a + c2 V_a^2 is the open-water curve to second order in J
(Fossen's bilinear thruster model plus its curvature); momentum theory makes the real curve a
square root, not a polynomial, so the library term approximates it (the J^2 coefficient at hover
is 1.24 N s^2/m^2, the equation-error equivalent over the record about 0.9: the higher orders
flatten it). The first-order term alone could not take the curvature (with a truth
K_T0 - a J - b J^2, b / a = 0.3, it left 7.9 x noise in the held-out yaw rate). The surface loss: the
library ranks it with the Minsaas profile (exponent 1.258, from the literature; free magnitude and
reach), which misses the quadratic ramp by 3.7% of the loss (rms over the rotor depths of the
``near_surface`` record, ~4.3 x the noise left in yaw), and refits it as a depth table (nodes every
0.1 m: 1.0%, ~2.0 x; docs/notes/identification-history.md, "Synthetic truth"); with 50% loss at the surface (the former default)
the nominal model's base fit is too far off for the linearized ranking.

Depth profiles (:data:`PROFILES`): ``deep``, ``near_surface`` and ``through_surface``, whose
closed-loop depth reference crosses the surface so that the hull partly emerges and the rotors
leave and re-enter the water (the model's smooth surface crossing carries the truth there).

Where one true value of the library parameter exists (CG offset) it is reported. Otherwise
``truth`` holds the *equivalent value* computed from the noise-free truth: for the lags, the
first-order time constant that best reproduces the true actuator's output; for the others, the
constant library parameter that best reproduces the truth's accelerations along the true
trajectory (mass-weighted equation error). For a misspecified term the estimator converges to
neither exactly but to its *pseudo-true value*, the estimate on the noise-free record of the same
excitation: :func:`pseudo_true` computes it (an independent output-error fit on
``SynthResult.data_clean``, never a fit of the noisy data).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np
from scipy.linalg import solve_continuous_are

from tjff_ocp.errors import DataError, SimulationError
from tjff_ocp.ident.data import CHANNEL_STATE, FULL_STATE, IMU_DEPTH, INPUT_COLUMNS, Dataset
from tjff_ocp.ident.lag import first_order_lag
from tjff_ocp.model import build_model
from tjff_ocp.model.propulsion import SURFACE_TABLE_PARAMS, rotor_positions, tau_p, thrust_directions
from tjff_ocp.params import VehicleParams, load_vehicle

__all__ = ["EFFECTS", "DEFAULT_VALUES", "SynthConfig", "SynthResult", "synthesize", "parse_effect", "pseudo_true"]

#: Effects :func:`synthesize` can inject, with the library candidate each corresponds to.
EFFECTS = {
    "current": "current", "rotor_lag": "rotor_lag", "servo_lag": "servo_lag", "cg_offset": "cg_offset",
    "buoyancy": "buoyancy", "coupled_damping": "coupled_damping", "inflow_loss": "inflow_loss",
    "surface_loss": "surface_loss", "cg_height": "cg_height", "wave": None,
}
#: Default magnitude of each effect (SI).
DEFAULT_VALUES: dict[str, tuple[float, ...]] = {
    "current": (0.12, -0.08, 0.0),          # m/s NED mean
    "rotor_lag": (0.12, 0.03),              # s total, fraction of it in the ESC / electrical pole
    "servo_lag": (0.08,),                   # s
    "cg_offset": (0.002, -0.0015),          # m CG shift x, y
    "buoyancy": (4.0e-5,),                  # m^3 bubble volume at the surface
    # N s sway-roll, surge-pitch at zero speed (the truth grows as 1 + |v| / 0.4). Passive: the former (0.03, -0.02)
    # made the low-rate damping matrix indefinite (its symmetric part's smallest eigenvalue -0.0011 at zero speed,
    # -0.0115 at its constant equivalent (0.066, -0.052): 0.052^2 > dL_surge dL_pitch = 1.77e-4), a vehicle that
    # injects energy, which the verdict refuses (acceptance.passivity_violation); the constant equivalent of these
    # values, about (0.024, -0.0107), keeps a margin (0.0107^2 = 1.14e-4)
    "coupled_damping": (0.012, -0.004),
    "inflow_loss": (0.05,),                 # N s^2/m
    "surface_loss": (0.2,),                 # fraction lost at the surface
    "cg_height": (0.004,),                  # m downward CG shift
    "wave": (0.6,),                         # N heave force amplitude
}
#: Effects whose trailing values may be left out (the defaults fill them in).
_MIN_VALUES = {"rotor_lag": 1}
_BATTERY_MASS = 0.35   # kg, internal mass moved for the CG effects
_P_ATM = 101325.0      # Pa
_SERVO_RATE_MAX = 2.5  # rad/s, rate limit of the true tilt servo (active at the fastest tilt commands)
_PROP_DIAMETER = 0.239          # m, 9.4 in propeller (paper Table 1)
_SURFACE_RAMP_DEPTH = 0.36       # m, depth where the true surface loss vanishes (3 propeller radii)
#: Depth profiles: (mean depth reference z0 [m], amplitude [m], period [s]) of the closed-loop depth
#: reference z_ref = z0 + A sin(2 pi t / T + phase). ``through_surface`` oscillates across the surface:
#: the hull partly emerges and the rotors sweep from ~0.17 m deep into the air and back (the model's
#: smooth surface crossing: buoyancy, added mass, damping and each rotor's medium).
PROFILES = {"deep": (1.0, 0.25, 11.0), "near_surface": (0.17, 0.07, 11.0), "through_surface": (0.06, 0.11, 8.0)}


def _rotor_truth(vals: Sequence[float]) -> tuple[float, float]:
    """(total time constant [s], fraction of it in the second pole) of the true rotor response."""
    tau = float(vals[0])
    f2 = float(vals[1]) if len(vals) > 1 else DEFAULT_VALUES["rotor_lag"][1]
    if not (tau > 0 and 0 <= f2 < 1):
        raise DataError("--effect", f"rotor_lag needs tau > 0 s and a second-pole fraction in [0, 1), got {tau}, {f2}",
                        key="rotor_lag")
    return tau, f2


NOISE_SIGMA = {"x": 0.01, "y": 0.01, "z": 0.004, "phi": 0.004, "theta": 0.004, "psi": 0.004,
               "u": 0.01, "v": 0.01, "w": 0.01, "p": 0.01, "q": 0.01, "r": 0.01,
               "ax": 0.05, "ay": 0.05, "az": 0.05}


def parse_effect(text: str) -> tuple[str, tuple[float, ...]]:
    """Parse ``NAME`` or ``NAME=V1[,V2,...]`` (SI units) into (name, values)."""
    name, _, val = text.partition("=")
    name = name.strip()
    if name not in EFFECTS:
        raise DataError("--effect", f"unknown effect '{name}'; known: {', '.join(EFFECTS)}", key=name)
    if not val:
        return name, DEFAULT_VALUES[name]
    try:
        vals = tuple(float(v) for v in val.split(","))
    except ValueError:
        raise DataError("--effect", f"values must be numbers (SI units), got '{val}'", key=name) from None
    n_max = len(DEFAULT_VALUES[name])
    n_min = _MIN_VALUES.get(name, n_max)
    if not n_min <= len(vals) <= n_max:
        want = f"{n_max}" if n_min == n_max else f"{n_min} to {n_max}"
        raise DataError("--effect", f"'{name}' takes {want} value(s), got {len(vals)}", key=name)
    return name, vals + DEFAULT_VALUES[name][len(vals):]


@dataclass(frozen=True)
class SynthConfig:
    """What to simulate.

    Attributes
    ----------
    duration : record length [s]
    rate : sample rate [Hz]
    effects : injected effects ``{name: values}`` (see :data:`EFFECTS`)
    profile : ``deep`` (around 1 m depth), ``near_surface`` (rotors 0.05-0.3 m below the surface) or
        ``through_surface`` (depth reference oscillating across the surface: the hull partly emerges,
        the rotors leave and re-enter the water), see :data:`PROFILES`
    sensors : ``full_state`` or ``imu_depth`` (the latter keeps attitude, rates, specific force, z)
    noise_scale : multiplies the default sensor noise (0 for noise-free)
    seed : random seed for the excitation phases and the noise
    amplitude : multiplies the excitation amplitudes
    rotor_bandwidth, tilt_bandwidth : highest frequency [Hz] of the rotor-speed and tilt multisines
        (low values give quasi-static data, where restoring terms of the CG and CB are collinear)
    """

    duration: float = 20.0
    rate: float = 50.0
    effects: dict[str, tuple[float, ...]] = field(default_factory=dict)
    profile: str = "deep"
    sensors: str = "full_state"
    noise_scale: float = 1.0
    seed: int = 0
    amplitude: float = 1.0
    rotor_bandwidth: float = 2.5
    tilt_bandwidth: float = 1.5


@dataclass
class SynthResult:
    """A synthetic record and its ground truth.

    Attributes
    ----------
    data : the measured dataset (noisy outputs, commanded inputs)
    x_true : (nx, N) true model states at the samples
    truth : ``{effect: {param: equivalent value}}`` the library-equivalent values of each effect
    noise_sigma : standard deviation of the noise added to each output channel
    data_clean : the same record without sensor noise (for :func:`pseudo_true`)
    """

    data: Dataset
    x_true: np.ndarray
    truth: dict[str, dict[str, float]]
    noise_sigma: dict[str, float]
    config: SynthConfig
    data_clean: Dataset | None = None


# ----------------------------------------------------------------------------------------------
# Truth dynamics
# ----------------------------------------------------------------------------------------------
def _truth_params(params: VehicleParams, effects: dict[str, tuple[float, ...]]) -> VehicleParams:
    """Static parameter changes of the truth (distributed CG shifts move a mass: inertia changes)."""
    out = params
    shift = np.zeros(3)
    if "cg_offset" in effects:
        shift[:2] = effects["cg_offset"]
    if "cg_height" in effects:
        shift[2] = effects["cg_height"][0]
    if np.any(shift):
        m, mb = params.mass, _BATTERY_MASS
        d = m * shift / mb                      # battery displacement that gives this CG shift
        r0 = np.array([0.0, 0.0, 0.03])         # battery position before
        r_g0 = params.r_g
        r_g1 = r_g0 + shift

        def perp2(r: np.ndarray) -> np.ndarray:   # (y^2+z^2, x^2+z^2, x^2+y^2)
            return np.array([r[1] ** 2 + r[2] ** 2, r[0] ** 2 + r[2] ** 2, r[0] ** 2 + r[1] ** 2])

        I_o = params.inertia_cg + m * perp2(r_g0) + mb * (perp2(r0 + d) - perp2(r0))
        I_cg = I_o - m * perp2(r_g1)
        out = out.replace(r_g=r_g1, inertia_cg=I_cg)
    return out


def _build_truth(params: VehicleParams, cfg: SynthConfig, dt: float):
    """CasADi function of one sample step of the truth: (xt, u_cmd, t) -> (xt_next, nu_dot, omega_eff)."""
    eff = cfg.effects
    tparams = _truth_params(params, eff)
    model = build_model(tparams)
    names = model.param_names
    P = {n: float(v) for n, v in zip(names, model.p_nominal)}
    nx = model.nx                    # 16
    xt = ca.SX.sym("xt", nx + 12)    # + beta_cmd(4), rotor filter states(8)
    u = ca.SX.sym("u", 8)
    t = ca.SX.sym("t")
    x = xt[:nx]
    beta_cmd = xt[nx:nx + 4]
    w1, w2 = xt[nx + 4:nx + 8], xt[nx + 8:nx + 12]
    R_nb = _rzyx(x[3], x[4], x[5])
    pe = dict(P)
    if "current" in eff:
        v0 = np.asarray(eff["current"], float)
        s = 1 + 0.15 * ca.sin(2 * np.pi * t / 37.0)
        pe["vc_n"], pe["vc_e"] = v0[0] * s, v0[1] * s
        pe["vc_d"] = v0[2] + 0.005 * ca.sin(2 * np.pi * t / 23.0)
    if "buoyancy" in eff:
        Vb0 = eff["buoyancy"][0]
        depth = ca.fmax(x[2] - params.z_surface, 0)
        pe["V"] = P["V"] + Vb0 * _P_ATM / (_P_ATM + params.rho_water * params.g * depth)
    if "coupled_damping" in eff:
        c1, c2 = eff["coupled_damping"]
        pe["dC_sway_roll"] = c1 * (1 + ca.fabs(x[7]) / 0.4)
        pe["dC_surge_pitch"] = c2 * (1 + ca.fabs(x[6]) / 0.4)
    p_expr = ca.vertcat(*[pe[n] for n in names])

    # actuators
    if "rotor_lag" in eff:
        # two poles in series: the mechanical spin-up lag of rotor + propeller (1 - f) tau and the
        # ESC's speed filter / motor electrical pole f tau; the rotor speed is the second one's output
        tau, f2 = _rotor_truth(eff["rotor_lag"])
        w1_dot = (u[0:4] - w1) / ((1 - f2) * tau)
        if f2 > 0:
            w2_dot = (w1 - w2) / (f2 * tau)
            omega_eff = w2
        else:
            w2_dot = ca.SX.zeros(4)
            omega_eff = w1
    else:
        w1_dot, w2_dot = ca.SX.zeros(4), ca.SX.zeros(4)
        omega_eff = u[0:4]
    beta = x[12:16]
    if "servo_lag" in eff:
        tau_s = eff["servo_lag"][0]
        rmax = _SERVO_RATE_MAX
        beta_dot = ca.fmin(ca.fmax((beta_cmd - beta) / tau_s, -rmax), rmax)
    else:
        beta_dot = u[4:8]
    u_eff = ca.vertcat(omega_eff, beta_dot)
    xdot = model.f_p(x, u_eff, p_expr)

    # extra generalized forces (truth forms with no parameter in the model)
    tau_extra = ca.SX.zeros(6)
    if "surface_loss" in eff:
        c = eff["surface_loss"][0]
        T = model.output_p("thrust")(x, u_eff, p_expr)
        d = model.output_p("depth_rotors")(x, u_eff, p_expr)
        sig = model.output_p("rotor_medium")(x, u_eff, p_expr)
        ramp = ca.fmax(1 - ca.fmax(d, 0) / _SURFACE_RAMP_DEPTH, 0)
        dT = -c * sig * ramp ** 2 * T
        tau_extra += tau_p(dT, ca.SX.zeros(4), beta, params.arm_length, params.spin)
    if "inflow_loss" in eff:
        # blade-element momentum theory with axial inflow: the whole thrust change T(w, V_a) - T(w, 0)
        v_c_b = R_nb.T @ ca.vertcat(pe["vc_n"], pe["vc_e"], pe["vc_d"])
        v_r = x[6:9] - v_c_b
        sig_r = model.output_p("rotor_medium")(x, u_eff, p_expr)
        dT = []
        for j, (r_j, d_j) in enumerate(zip(rotor_positions(params.arm_length), thrust_directions(beta))):
            V_a = ca.dot(d_j, v_r + ca.cross(x[9:12], r_j))
            w_j = ca.fabs(omega_eff[j])
            dT.append(sig_r[j] * (bemt_thrust(w_j, V_a, params, eff["inflow_loss"][0])
                                  - bemt_thrust(w_j, 0.0, params, eff["inflow_loss"][0])))
        tau_extra += tau_p(ca.vertcat(*dT), ca.SX.zeros(4), beta, params.arm_length, params.spin)
    if "wave" in eff:
        A = eff["wave"][0]
        F_n = ca.vertcat(0, 0, A * ca.sin(2 * np.pi * 0.35 * t))
        tau_extra += ca.vertcat(R_nb.T @ F_n, 0, 0.4 * A * 0.05 * ca.sin(2 * np.pi * 0.35 * t + 1.0), 0)
    Mmat = model.terms["M"](x)
    nu_dot_extra = ca.solve(Mmat, tau_extra)
    xdot = ca.vertcat(xdot[:6], xdot[6:12] + nu_dot_extra, xdot[12:])
    xt_dot = ca.vertcat(xdot, u[4:8], w1_dot, w2_dot)
    rhs = ca.Function("truth_rhs", [xt, u, t], [xt_dot])
    # RK4 over one sample with substeps
    n_sub = max(1, int(np.ceil(dt / 0.004)))
    h = dt / n_sub
    X = xt
    for i in range(n_sub):
        ti = t + i * h
        k1 = rhs(X, u, ti)
        k2 = rhs(X + h / 2 * k1, u, ti + h / 2)
        k3 = rhs(X + h / 2 * k2, u, ti + h / 2)
        k4 = rhs(X + h * k3, u, ti + h)
        X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    xd0 = rhs(xt, u, t)
    step = ca.Function("truth_step", [xt, u, t], [X, xd0[6:12], omega_eff, beta_dot, p_expr])
    return model, tparams, step


def bemt_constants(params: VehicleParams, c_lin: float) -> tuple[float, float, float]:
    """(rho A, blade lift slope kappa [N s^2/m], effective pitch speed per rotor speed R theta [m]) of
    the blade-element momentum propeller whose static thrust is the model's K_t w^2 and whose thrust
    slope at zero inflow is -c_lin w (the library's linear coefficient)."""
    rho_A = params.rho_water * np.pi * (_PROP_DIAMETER / 2) ** 2
    K_t = float(params.thruster_water.K_t[0])
    lam = np.sqrt(K_t / (2 * rho_A))            # static induced velocity per rotor speed [m]
    if not 0 < c_lin < 2 * rho_A * lam:
        raise DataError("--effect", f"inflow_loss needs 0 < c < {2 * rho_A * lam:.3f} N s^2/m (momentum theory), "
                        f"got {c_lin}", key="inflow_loss")
    kappa = 4 * rho_A * lam * c_lin / (2 * rho_A * lam - c_lin)
    return rho_A, kappa, lam + K_t / kappa


def bemt_thrust(w, V_a, params: VehicleParams, c_lin: float):
    """Thrust [N] of a propeller at speed w [rad/s] with axial inflow V_a [m/s] by blade-element
    momentum theory (uniform inflow, linear lift, one effective blade station; e.g. Leishman,
    *Principles of Helicopter Aerodynamics*, ch. 3, axial climb):

    blade element  T = kappa w (w R theta - V_a - v_i)   (lift ~ angle of attack ~ pitch - inflow angle)
    momentum       T = 2 rho A v_i (V_a + v_i)

    solved for the induced velocity v_i (a quadratic; its positive root). T is homogeneous of degree 2
    in (w, V_a), T(w, 0) = K_t w^2, dT/dV_a(w, 0) = -c_lin w; its open-water curve K_T(J) is not a
    polynomial (a square root), so the library's second-order curve only approximates it."""
    rho_A, kappa, R_theta = bemt_constants(params, c_lin)
    b = 2 * rho_A * V_a + kappa * w
    disc = b * b + 8 * rho_A * kappa * w * (w * R_theta - V_a)
    v_i = (-b + (ca.sqrt(disc) if isinstance(disc, ca.SX) else np.sqrt(disc))) / (4 * rho_A)
    return kappa * w * (w * R_theta - V_a - v_i)


def _rzyx(phi, theta, psi) -> ca.SX:
    cphi, sphi, cth, sth, cpsi, spsi = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta), ca.cos(psi), ca.sin(psi)
    return ca.vertcat(
        ca.horzcat(cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth),
        ca.horzcat(spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi),
        ca.horzcat(-sth, cth * sphi, cth * cphi))


# ----------------------------------------------------------------------------------------------
# Excitation and the stabilizing controller
# ----------------------------------------------------------------------------------------------
def trim_inputs(params: VehicleParams, omega0: float = 22.0) -> tuple[np.ndarray, np.ndarray]:
    """Under-water hover trim: tilts (90 + d, 90 + d, -90 - d, -90 - d) deg cancel the horizontal
    forces and yaw moments, the small downward tilt d balances the net buoyancy."""
    T = params.thruster_water.K_t[0] * omega0 ** 2
    net_up = params.rho_water * params.g * params.volume - params.mass * params.g
    d = float(np.arcsin(np.clip(net_up / (4 * T), -1, 1)))
    beta = np.array([np.pi / 2 + d, np.pi / 2 + d, -np.pi / 2 - d, -np.pi / 2 - d])
    return np.full(4, omega0), beta


def _lqr_gain(model, omega0: np.ndarray, beta0: np.ndarray, z0: float) -> np.ndarray:
    """LQR on (z, phi, theta, u, v, w, p, q, r) with rotor speeds and tilt angles as inputs."""
    idx = [model.index(n) for n in ("z_n", "phi", "theta", "u", "v", "w", "p", "q", "r")]
    x = ca.SX.sym("x", model.nx)
    a = ca.SX.sym("a", 8)          # omega(4), beta(4)
    xx = ca.vertcat(x[:12], a[4:8], x[16:])
    xdot = model.f(xx, ca.vertcat(a[:4], ca.SX.zeros(4)))
    Jx = ca.Function("Jx", [x, a], [ca.jacobian(xdot, x), ca.jacobian(xdot, a)])
    x0 = model.state_vector(z_n=z0)
    x0[12:16] = beta0
    A_full, B_full = (np.array(M) for M in Jx(x0, np.concatenate([omega0, beta0])))
    A = A_full[np.ix_(idx, idx)]
    B = B_full[idx]
    Q = np.diag([40.0, 20.0, 20.0, 2.0, 2.0, 6.0, 1.0, 1.0, 2.0])
    R = np.diag([1.0 / 8.0 ** 2] * 4 + [1.0 / 0.25 ** 2] * 4) * 4.0
    S = solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ S)
    Kfull = np.zeros((8, model.nx))
    Kfull[:, idx] = K
    return Kfull


def _multisine(t: np.ndarray, n_sig: int, f_lo: float, f_hi: float, n_freq: int, rng: np.random.Generator) -> np.ndarray:
    """(n_sig, N) unit-RMS multisines with random phases and log-spaced frequencies."""
    f = np.geomspace(f_lo, f_hi, n_freq)
    out = np.zeros((n_sig, t.size))
    for i in range(n_sig):
        ph = rng.uniform(0, 2 * np.pi, n_freq)
        fi = f * rng.uniform(0.93, 1.07, n_freq)
        s = np.sum(np.sin(2 * np.pi * fi[:, None] * t[None, :] + ph[:, None]), axis=0)
        out[i] = s / max(np.std(s), 1e-12)
    return out


# ----------------------------------------------------------------------------------------------
def synthesize(cfg: SynthConfig, params: VehicleParams | None = None, verbose: bool = False) -> SynthResult:
    """Simulate the vehicle under closed-loop multisine excitation and return noisy measurements.

    Parameters
    ----------
    cfg : what to simulate (duration, rate, effects, profile, sensor set, noise, seed)
    params : the nominal vehicle (default: the shipped one); effects are injected on top
    verbose : progress lines on stderr

    Returns
    -------
    SynthResult
        the dataset, the true states, the equivalent library values of each effect and the noise.
    """
    params = load_vehicle() if params is None else params
    for e in cfg.effects:
        if e not in EFFECTS:
            raise DataError("synth", f"unknown effect '{e}'; known: {', '.join(EFFECTS)}", key=e)
    if cfg.profile not in PROFILES:
        raise DataError("synth", f"unknown profile '{cfg.profile}' ({', '.join(PROFILES)})", key="profile")
    rng = np.random.default_rng(cfg.seed)
    dt = 1.0 / cfg.rate
    N = int(round(cfg.duration * cfg.rate)) + 1
    t = np.arange(N) * dt
    model, tparams, step = _build_truth(params, cfg, dt)
    omega0, beta0 = trim_inputs(params)
    z0, z_amp, z_period = PROFILES[cfg.profile]
    K = _lqr_gain(build_model(params), omega0, beta0, z0)
    amp = cfg.amplitude
    exc_w = 5.0 * amp * _multisine(t, 4, 0.08, cfg.rotor_bandwidth, 12, rng)
    exc_b = 0.30 * amp * _multisine(t, 4, 0.05, cfg.tilt_bandwidth, 10, rng)
    z_ref = z0 + z_amp * np.sin(2 * np.pi * t / z_period + rng.uniform(0, 6))
    v_ref = 0.15 * amp * _multisine(t, 2, 0.03, 0.3, 4, rng)
    tw = params.thruster_water
    xt = np.zeros(model.nx + 12)
    xt[2] = z0
    xt[12:16] = beta0
    xt[16:20] = beta0
    xt[20:28] = np.tile(omega0, 2)
    X = np.zeros((model.nx, N))
    U = np.zeros((8, N))
    NUD = np.zeros((6, N))
    OMEGA_EFF = np.zeros((4, N))
    BETA_DOT = np.zeros((4, N))
    PTRUTH = np.zeros((model.np, N))
    beta_cmd = beta0.copy()
    for k in range(N):
        x = xt[:model.nx]
        xref = model.state_vector(z_n=z_ref[k], u=v_ref[0, k], v=v_ref[1, k])
        err = x - xref
        err[[0, 1, 5]] = 0.0
        err[12:16] = 0.0
        du = -K @ err
        omega = np.clip(omega0 + du[:4] + exc_w[:, k], tw.omega_min, tw.omega_max)
        # next tilt command (reached by a ramp during this interval), rate-limited to the servo's rating
        beta_tgt = beta0 + np.clip(du[4:], -0.6, 0.6) + exc_b[:, min(k + 1, N - 1)]
        dbeta = np.clip(beta_tgt - beta_cmd, -params.tilt_rate_max * dt, params.tilt_rate_max * dt)
        U[:, k] = np.concatenate([omega, beta_cmd])
        X[:, k] = x
        out = step(xt, np.concatenate([omega, dbeta / dt]), t[k])
        NUD[:, k] = np.array(out[1]).ravel()
        OMEGA_EFF[:, k] = np.array(out[2]).ravel()
        BETA_DOT[:, k] = np.array(out[3]).ravel()
        PTRUTH[:, k] = np.array(out[4]).ravel()
        xt = np.array(out[0]).ravel()
        beta_cmd = beta_cmd + dbeta
        if not np.all(np.isfinite(xt)):
            raise SimulationError(f"synthetic truth diverged at t = {t[k]:.2f} s")
        if verbose and k % int(5 * cfg.rate) == 0:
            print(f"synth: t = {t[k]:6.2f} s  depth {x[2]:.3f} m  speed {np.linalg.norm(x[6:9]):.3f} m/s",
                  file=sys.stderr)
    # outputs
    g = params.g
    Y = {}
    for c in FULL_STATE:
        Y[c] = X[model.index(CHANNEL_STATE[c])].copy()
    phi, th = X[3], X[4]
    nu = X[6:12]
    gb = np.vstack([-np.sin(th) * g, np.cos(th) * np.sin(phi) * g, np.cos(th) * np.cos(phi) * g])
    f_spec = NUD[0:3] + np.cross(nu[3:6].T, nu[0:3].T).T - gb
    Y["ax"], Y["ay"], Y["az"] = f_spec
    channels = FULL_STATE if cfg.sensors == "full_state" else IMU_DEPTH
    if cfg.sensors not in ("full_state", "imu_depth"):
        raise DataError("synth", f"unknown sensor set '{cfg.sensors}' (full_state, imu_depth)", key="sensors")
    sig = {c: NOISE_SIGMA[c] * cfg.noise_scale for c in channels}
    outs = np.array([Y[c] + sig[c] * rng.standard_normal(N) for c in channels])
    ds = Dataset(t, U, outs, tuple(channels), source=f"synth:{','.join(cfg.effects) or 'none'}")
    clean = Dataset(t, U, np.array([Y[c] for c in channels]), tuple(channels),
                    source=f"synth:{','.join(cfg.effects) or 'none'}:noise-free")
    truth = _equivalent_values(params, cfg, X, U, NUD, OMEGA_EFF, dt)
    return SynthResult(ds, X, truth, sig, cfg, clean)


# ----------------------------------------------------------------------------------------------
# Equivalent library values of the truth
# ----------------------------------------------------------------------------------------------
_EQUIV_PARAMS = {"current": ("vc_n", "vc_e", "vc_d"), "buoyancy": ("V",), "coupled_damping": ("dC_sway_roll", "dC_surge_pitch"),
                 "inflow_loss": ("c_inflow", "c_inflow2"), "surface_loss": ("c_surface", "L_surface"), "cg_offset": ("x_G", "y_G"),
                 "cg_height": ("z_G",)}


def _equivalent_values(params: VehicleParams, cfg: SynthConfig, X: np.ndarray, U: np.ndarray, NUD: np.ndarray,
                       OMEGA_EFF: np.ndarray, dt: float) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    model = build_model(params)
    N = X.shape[1]
    beta_rate = np.zeros((4, N))
    beta_rate[:, :-1] = np.diff(U[4:], axis=1) / dt
    u_model = np.vstack([U[:4], beta_rate])
    for eff, vals in cfg.effects.items():
        if eff == "rotor_lag":
            tau, f2 = _rotor_truth(vals)
            out[eff] = {"tau_rotor": _first_order_fit(U[:4], OMEGA_EFF, dt), "injected_total_tau": tau,
                        "second_pole_fraction": f2}
        elif eff == "servo_lag":
            out[eff] = {"tau_servo": _first_order_fit(U[4:], X[12:16], dt, ramp=True), "injected_tau": vals[0]}
        elif eff == "cg_offset":
            out[eff] = {"x_G": params.r_g[0] + vals[0], "y_G": params.r_g[1] + vals[1]}
        elif eff == "cg_height":
            out[eff] = {"z_G": params.r_g[2] + vals[0]}
        elif eff in _EQUIV_PARAMS:
            names = _EQUIV_PARAMS[eff]
            if eff == "surface_loss":
                out[eff] = _profiled_equivalent(model, X, u_model, NUD, names[:1], names[1], (0.03, 1.5))
                # the table the loop refits: its node values by equation error (linear in them)
                out[eff].update(_equation_error_equivalent(model, X, u_model, NUD, SURFACE_TABLE_PARAMS))
            else:
                out[eff] = _equation_error_equivalent(model, X, u_model, NUD, names)
        else:
            out[eff] = {}
    return out


def _profiled_equivalent(model, X, U, NUD, names: Sequence[str], shape: str,
                         bounds: tuple[float, float]) -> dict[str, float]:
    """:func:`_equation_error_equivalent` with a shape parameter (undefined at the others' null value):
    the others by Gauss-Newton at each shape value, the shape by a bounded scalar search."""
    from scipy.optimize import minimize_scalar
    i = model.param_names.index(shape)

    def cost(v: float) -> tuple[float, dict[str, float]]:
        p = model.p_nominal.copy()
        p[i] = v
        est, sse = _equation_error_equivalent(model, X, U, NUD, names, p0=p, return_cost=True)
        return sse, est

    res = minimize_scalar(lambda v: cost(v)[0], bounds=bounds, method="bounded", options={"xatol": 1e-5})
    out = cost(float(res.x))[1]
    out[shape] = float(res.x)
    return out


def _equation_error_equivalent(model, X, U, NUD, names: Sequence[str], iters: int = 8, p0: np.ndarray | None = None,
                               return_cost: bool = False):
    """Constant parameters minimizing the mass-weighted acceleration error along the true trajectory
    (from ``p0``, default the nominal values); with ``return_cost`` also the final squared error."""
    N = X.shape[1]
    idx = [model.param_names.index(n) for n in names]
    p = (model.p_nominal if p0 is None else p0).copy()
    xs, us, ps = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("p", model.np)
    nud = model.f_p(xs, us, ps)[6:12]
    Mdiag = np.sqrt(np.diag(np.array(model.terms["M"](X[:, 0]))))
    F = ca.Function("F", [xs, us, ps], [nud, ca.jacobian(nud, ps)[:, idx]]).map(N)
    for _ in range(iters):
        r, J = F(X, U, np.tile(p[:, None], (1, N)))
        r = (np.array(r) - NUD) * Mdiag[:, None]
        J = np.array(J).reshape(6, N, len(idx)) * Mdiag[:, None, None]
        Jm = J.reshape(6 * N, len(idx))
        step = np.linalg.lstsq(Jm, -r.reshape(6 * N), rcond=None)[0]
        p[idx] += step
        if np.max(np.abs(step) / (np.abs(p[idx]) + 1e-9)) < 1e-6:
            break
    est = {n: float(p[i]) for n, i in zip(names, idx)}
    if not return_cost:
        return est
    r = (np.array(F(X, U, np.tile(p[:, None], (1, N)))[0]) - NUD) * Mdiag[:, None]
    return est, float(np.sum(r * r))


def _first_order_fit(cmd: np.ndarray, out: np.ndarray, dt: float, ramp: bool = False) -> float:
    """Time constant of the first-order lag (ZOH or ramp input) that best reproduces ``out``."""
    from scipy.optimize import minimize_scalar

    def sim(tau: float) -> np.ndarray:
        return first_order_lag(cmd, dt, tau, out[:, 0], ramp)

    res = minimize_scalar(lambda tau: float(np.sum((sim(tau) - out) ** 2)), bounds=(0.002, 1.0), method="bounded",
                          options={"xatol": 1e-5})
    return float(res.x)


def pseudo_true(result: SynthResult, effect: str, free: Sequence[str] | None = None, holdout: float = 0.3,
                params: VehicleParams | None = None, verbose: bool = False) -> dict[str, float]:
    """Pseudo-true value of a library candidate's parameters on this record.

    When the truth is not the library term, the library parameter has no "true value"; what an
    estimator converges to is its *pseudo-true value*: the minimizer of the expected cost, i.e. the
    estimate on the noise-free record of the same excitation (White 1982). It is computed here with
    the loop's own estimator and setup, but independently of any fit on the noisy data: the
    nominal model plus the candidate, the nominal parameters ``free`` (default: the loop's) and the
    candidate's parameters freed, fitted by multiple-shooting output error on the noise-free outputs
    of the training part (the first ``1 - holdout`` of the record), weighted by the same noise sigma.

    Returns
    -------
    dict
        ``{param: value}`` of the candidate's parameters.
    """
    from tjff_ocp.ident.candidates import augment_params, candidate
    from tjff_ocp.ident.fit import fit_output_error
    from tjff_ocp.ident.pipeline import DEFAULT_FREE, split_segments

    if result.data_clean is None:
        raise DataError("synth", "the record has no noise-free copy", key="data_clean")
    params = load_vehicle() if params is None else params
    c = candidate(effect)
    model = build_model(augment_params(params, [effect]))
    p0 = model.p_nominal.copy()
    if c.structural:
        for n, v in zip(c.params, c.start):
            p0[model.param_names.index(n)] = v
    cand_params = list(c.table or c.params)
    if c.shape:
        # the shape's sensitivity vanishes at the null value (and a table's nodes are what the loop
        # refits): start at the equation-error equivalent
        for n, v in result.truth.get(effect, {}).items():
            if n in cand_params:
                p0[model.param_names.index(n)] = v
    names = list(DEFAULT_FREE if free is None else free) + cand_params
    data = result.data_clean
    train, _ = split_segments(data.n, holdout)
    sig = np.array([result.noise_sigma[ch] for ch in data.output_names])
    fit = fit_output_error(model, data, names, p0, train, sig, verbose=verbose, label=f"pseudo-true[{effect}]",
                           covariance=False)
    if not fit.success:
        raise SimulationError(f"pseudo-true fit of '{effect}' on the noise-free record did not converge ({fit.status})")
    return {n: float(fit.estimate[fit.free.index(n)]) for n in cand_params}
