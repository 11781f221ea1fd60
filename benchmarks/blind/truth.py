"""An independent truth simulator for the blind evaluation of ``tjff-ocp identify`` (issue 12, item 6).

Nothing here imports :mod:`tjff_ocp.ident`: the records are made the way a user's own simulator (or
the vehicle) would make them, so the estimator cannot pass by sharing assumptions with its generator.

- **Integration**: fixed-step classical Runge-Kutta (RK4) at 1 kHz of the vehicle model's state
  derivative ``model.f`` (the shared physics), with the commands held (rotor speed) or ramped (tilt)
  between log samples exactly as the CSV format documents them.
- **External-wrench hook**: every effect may add a body-frame wrench ``w_b = [F_b; M_b]`` (N, N m);
  it enters the equation of motion as ``nu_dot = nu_dot_model + M(x)^-1 w_b`` with the model's own
  mass matrix ``M = M_RB + M_A`` (submerged-fraction mixed).
- **Effect forms** are written here, from the physics of each effect, not from the library's
  candidate terms (see :data:`EFFECTS`). Some are in the library (rotor lag, servo lag, current,
  CG shift, buoyancy, damaged propeller, payload), others are not (tether, drifting force, a hull
  compressed with depth, a twisting cable).
- **Actuators** of the truth: first-order rotor spin-up with an optional lag, a rate-limited tilt
  servo with an optional lag; both are own states of this simulator.
- **Sensors**: full state, or IMU + depth (attitude, rates, specific force at the IMU, depth), with
  white Gaussian noise of fixed standard deviations.

Arrays are shaped (n_signals, n_points); SI units and radians.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from tjff_ocp.control import TrimCondition, design_lqr, find_trim, linearize, weights
from tjff_ocp.model import build_model
from tjff_ocp.params import VehicleParams, load_vehicle

__all__ = ["Effect", "EFFECTS", "TruthConfig", "Record", "simulate_record", "truth_rhs", "NOISE", "FULL_STATE", "IMU_DEPTH"]

FULL_STATE = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
IMU_DEPTH = ("z", "phi", "theta", "psi", "p", "q", "r", "ax", "ay", "az")
#: Sensor noise standard deviations (SI), a typical small-vehicle set (USBL/DVL-grade position and
#: velocity, a MEMS IMU): chosen here, not copied from the project's synthetic generator.
NOISE = {"x": 0.008, "y": 0.008, "z": 0.003, "phi": 0.003, "theta": 0.003, "psi": 0.005,
         "u": 0.008, "v": 0.008, "w": 0.008, "p": 0.008, "q": 0.008, "r": 0.008,
         "ax": 0.04, "ay": 0.04, "az": 0.04}
G = 9.81


def _rzyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body-to-NED rotation R_nb (zyx Euler angles), written out (Fossen 2021 eq. 2.18)."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array([[cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
                     [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
                     [-st, ct * sf, ct * cf]])


def _rzyx_sx(phi, theta, psi) -> ca.SX:
    """:func:`_rzyx` for CasADi symbols."""
    cf, sf, ct, st, cp, sp = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta), ca.cos(psi), ca.sin(psi)
    return ca.vertcat(ca.horzcat(cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st),
                      ca.horzcat(sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf),
                      ca.horzcat(-st, ct * sf, ct * cf))


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


@dataclass(frozen=True)
class Effect:
    """One effect of the truth.

    Attributes
    ----------
    name : short name (``tether``, ``damaged_prop``, ...)
    values : its magnitudes (SI), meaning per effect (see :data:`EFFECTS`)
    in_library : whether a library candidate describes this physics
    accept : names (substrings) of verdict effects that count as the right explanation
    """

    name: str
    values: dict[str, float] = field(default_factory=dict)
    in_library: bool = True
    accept: tuple[str, ...] = ()


def _describe() -> dict[str, str]:
    return {
        "none": "no effect (negative control)",
        "tether": "spring-damper from the body origin to a fixed anchor (k [N/m], c [N s/m], anchor offset dx [m] north)",
        "damaged_prop": "rotor j delivers a fraction eta of its thrust and torque (a damaged or fouled propeller)",
        "payload": "point mass m_p [kg] hanging dz [m] below the CG: weight, moment and inertia (exact point-mass rigid body)",
        "rotor_lag": "first-order spin-up of every rotor, time constant tau [s]; an optional ``tau_esc`` [s] adds the "
                     "ESC's own first-order pole before it (two poles: a form the library's one-pole lag lacks)",
        "servo_lag": "tilt servo: first-order, time constant tau [s], rate limit 2 rad/s",
        "current": "horizontal water current of speed V [m/s] from heading chi, slowly varying by +-20 % (period 45 s; "
                   "an optional ``vary`` sets that fraction, 0: constant)",
        "cg_shift": "CG moved by (dx, dy) [m] (a shifted battery), weight moment and rigid-body mass matrix",
        "buoyancy": "displaced volume changed by dV [m^3] (a flooded or extra float)",
        "drift_force": "a slowly rising horizontal force F(t) = F1 t / T along a fixed NED direction (a paying-out cable)",
        "hull_compression": "displaced volume shrinking with depth, V(z) = V (1 - kappa (z - z_ref)) [kappa 1/m] "
                            "(a compressible foam hull): less buoyancy deeper, acting at the CB",
        "yaw_cable": "a twisting cable: yaw moment about the NED vertical -k (psi - psi0) [k N m/rad]",
    }


#: The effects and what each does (see :func:`_describe`).
EFFECTS = _describe()


@dataclass(frozen=True)
class TruthConfig:
    """One record to make.

    Attributes
    ----------
    effects : the effects present
    duration, rate : record length [s] and log rate [Hz]
    sensors : ``full_state`` or ``imu_depth``
    excitation : ``multisine``, ``steps`` (random steps) or ``doublets`` (pilot-like)
    amplitude : excitation scale
    seed : excitation and noise seed
    depth : hover depth of the body origin [m]
    noise_scale : multiplies :data:`NOISE`
    """

    effects: tuple[Effect, ...] = ()
    duration: float = 60.0
    rate: float = 100.0
    sensors: str = "full_state"
    excitation: str = "multisine"
    amplitude: float = 1.0
    seed: int = 0
    depth: float = 1.0
    noise_scale: float = 1.0


@dataclass
class Record:
    """A record and its truth.

    Attributes
    ----------
    t : (N,) sample times [s]
    columns : CSV columns {name: (N,) values} in the project's documented format
    x_true : (16, N) true model states at the samples
    omega_true, beta_true : (4, N) true actuator outputs
    config : what was simulated
    """

    t: np.ndarray
    columns: dict[str, np.ndarray]
    x_true: np.ndarray
    omega_true: np.ndarray
    beta_true: np.ndarray
    config: TruthConfig

    def write_csv(self, path) -> None:
        """Write the record in the documented CSV format (units in the header)."""
        units = {"t": "s", "x": "m", "y": "m", "z": "m", "phi": "rad", "theta": "rad", "psi": "rad",
                 "u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s",
                 "ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2"}
        names = list(self.columns)
        header = ",".join(f"{n} [{units.get(n, 'rad/s' if n.startswith('omega') else 'rad')}]" for n in names)
        body = np.column_stack([self.columns[n] for n in names])
        with open(path, "w") as fh:
            fh.write(header + "\n")
            for row in body:
                fh.write(",".join(f"{v:.9g}" for v in row) + "\n")


# ------------------------------------------------------------------------------------------------
# Excitation
# ------------------------------------------------------------------------------------------------
def _excitation(kind: str, t: np.ndarray, n: int, rng: np.random.Generator, f_hi: float) -> np.ndarray:
    """(n, N) unit-scale excitation signals of one family."""
    out = np.zeros((n, t.size))
    T = t[-1] if t.size > 1 else 1.0
    if kind == "multisine":
        for i in range(n):
            f = np.geomspace(0.06, f_hi, 9) * rng.uniform(0.9, 1.1, 9)
            ph = rng.uniform(0, 2 * np.pi, 9)
            s = np.sin(2 * np.pi * f[:, None] * t[None, :] + ph[:, None]).sum(0)
            out[i] = s / np.std(s)
    elif kind == "steps":
        for i in range(n):
            k, val = 0.0, 0.0
            edges = []
            while k < T:
                edges.append(k)
                k += rng.uniform(0.3, 2.0)
            levels = rng.uniform(-1.6, 1.6, len(edges))
            idx = np.searchsorted(np.array(edges), t, side="right") - 1
            out[i] = levels[idx]
    elif kind == "doublets":
        # one channel at a time: +A for d, -A for d, then rest, like a pilot's stick doublet
        tk = 0.5
        while tk < T:
            i = rng.integers(n)
            d = rng.uniform(0.4, 1.5)
            a = rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 2.0)
            out[i, (t >= tk) & (t < tk + d)] += a
            out[i, (t >= tk + d) & (t < tk + 2 * d)] -= a
            tk += 2 * d + rng.uniform(0.3, 1.5)
    else:
        raise ValueError(f"unknown excitation '{kind}' (multisine, steps, doublets)")
    return out


# ------------------------------------------------------------------------------------------------
# Truth
# ------------------------------------------------------------------------------------------------
def _truth_params(params: VehicleParams, effects: tuple[Effect, ...]) -> VehicleParams:
    """Effects that are a change of the vehicle's own physical data (CG, volume)."""
    changes = {}
    for e in effects:
        if e.name == "cg_shift":
            changes["r_g"] = np.asarray(params.r_g, float) + np.array([e.values["dx"], e.values["dy"], 0.0])
        elif e.name == "buoyancy":
            changes["volume"] = params.volume + e.values["dV"]
    return dataclasses.replace(params, **changes) if changes else params


def truth_rhs(model, nominal: VehicleParams, cfg: TruthConfig, eff: dict[str, Effect], dt: float) -> ca.Function:
    """The truth's state derivative as a CasADi Function
    ``(t, z, omega_cmd, beta_cmd0, beta_cmd1, frac) -> z_dot`` with z = [x (16); omega_act (4)]:
    the model's f with the actuators' actual outputs, plus ``M^-1 w_b`` of the external wrench
    ``w_b`` of the effects (written here in CasADi SX), ``frac`` the position in the log interval
    ``dt`` (the tilt command ramps from beta_cmd0 to beta_cmd1)."""
    tau_esc = eff["rotor_lag"].values.get("tau_esc", 0.0) if "rotor_lag" in eff else 0.0
    nz = 24 if tau_esc > 0 else 20
    z = ca.SX.sym("z", nz)
    tt_s = ca.SX.sym("t")
    fr_s = ca.SX.sym("frac")
    wc = ca.SX.sym("wc", 4)
    bc0 = ca.SX.sym("bc0", 4)
    bc1 = ca.SX.sym("bc1", 4)
    M_fun, tau_fun = model.terms["M"], model.terms["tau_p"]
    p_idx = {n: i for i, n in enumerate(model.param_names)}
    tau_rotor = eff["rotor_lag"].values["tau"] if "rotor_lag" in eff else 0.0
    tau_servo = eff["servo_lag"].values["tau"] if "servo_lag" in eff else 0.0
    servo_rate = 2.0
    m_p = eff["payload"].values["m"] if "payload" in eff else 0.0
    r_p = np.asarray(nominal.r_g, float) + np.array([0.0, 0.0, eff["payload"].values["dz"] if m_p else 0.0])
    M_p = np.zeros((6, 6))
    if m_p:
        S = _skew(r_p)
        # a point mass about the body origin (Fossen 2021 eq. 3.44 with I_g = 0)
        M_p = m_p * np.block([[np.eye(3), -S], [S, -S @ S]])

    def wrench(tt, x, omega):
        """External body wrench [N, N m] of the effects that act as forces."""
        w = ca.SX.zeros(6)
        R_nb = _rzyx_sx(x[3], x[4], x[5])
        if "tether" in eff:
            e = eff["tether"].values
            anchor = ca.DM([e["dx"], 0.0, cfg.depth])
            F_n = -e["k"] * (x[0:3] - anchor) - e["c"] * (R_nb @ x[6:9])
            w[0:3] += R_nb.T @ F_n
        if "drift_force" in eff:
            e = eff["drift_force"].values
            d_n = ca.DM([np.cos(e["dir"]), np.sin(e["dir"]), 0.0])
            w[0:3] += R_nb.T @ (e["F1"] * tt / cfg.duration * d_n)
        if "hull_compression" in eff:
            # buoyancy lost with depth: rho g V kappa (z - z_ref) more downward force (NED), at the centre of buoyancy
            e = eff["hull_compression"].values
            dB = nominal.rho_water * G * nominal.volume * e["kappa"] * (x[2] - cfg.depth)
            F_b = R_nb.T @ ca.vertcat(0.0, 0.0, dB)
            w[0:3] += F_b
            w[3:6] += ca.cross(ca.DM(np.asarray(nominal.r_b, float)), F_b)
        if "yaw_cable" in eff:
            e = eff["yaw_cable"].values
            dpsi = ca.atan2(ca.sin(x[5] - e["psi0"]), ca.cos(x[5] - e["psi0"]))
            w[3:6] += R_nb.T @ ca.vertcat(0.0, 0.0, -e["k"] * dpsi)
        if "damaged_prop" in eff:
            e = eff["damaged_prop"].values
            j = int(e["rotor"]) - 1
            u_on = ca.vertcat(omega, ca.SX.zeros(4))
            u_off = ca.vertcat(*[0 if i == j else omega[i] for i in range(4)], ca.SX.zeros(4))
            w -= (1.0 - e["eta"]) * (tau_fun(x, u_on) - tau_fun(x, u_off))
        if m_p:
            W_b = R_nb.T @ ca.DM([0.0, 0.0, m_p * G])
            om, v = x[9:12], x[6:9]
            # weight, and the point mass's centripetal and Coriolis force, about the origin
            F = W_b - m_p * (ca.cross(om, v) + ca.cross(om, ca.cross(om, ca.DM(r_p))))
            w[0:3] += F
            w[3:6] += ca.cross(ca.DM(r_p), F)
        return w

    def full(tt, zz, frac):
        x, om = zz[:16], zz[16:20]
        bc = bc0 + (bc1 - bc0) * frac                     # the commanded ramp
        if tau_servo > 0:
            brate = ca.fmin(ca.fmax((bc - x[12:16]) / tau_servo, -servo_rate), servo_rate)
        else:
            brate = (bc1 - bc0) / dt
        if tau_rotor > 0 and tau_esc > 0:
            # the ESC's pole: the motor's spin-up follows the ESC's output, not the command
            dom, om_use = ca.vertcat((zz[20:24] - om) / tau_rotor, (wc - zz[20:24]) / tau_esc), om
        elif tau_rotor > 0:
            dom, om_use = (wc - om) / tau_rotor, om
        else:
            dom, om_use = ca.SX.zeros(4), wc
        uu = ca.vertcat(om_use, brate)
        if "current" in eff:
            e = eff["current"].values
            # the +-20 % slow variation (``vary``, default 0.2; 0: a constant current, as the library's)
            V = e["V"] * (1.0 + e.get("vary", 0.2) * ca.sin(2 * np.pi * tt / 45.0))
            p = [float(v) for v in model.p_nominal]
            p[p_idx["vc_n"]], p[p_idx["vc_e"]] = V * np.cos(e["chi"]), V * np.sin(e["chi"])
            d = model.f_p(x, uu, ca.vertcat(*p))
        else:
            d = model.f(x, uu)
        if any(k in eff for k in ("tether", "drift_force", "damaged_prop", "hull_compression", "yaw_cable")) or m_p:
            M = M_fun(x)
            nud = ca.solve(M + ca.DM(M_p), M @ d[6:12] + wrench(tt, x, om_use))
            d = ca.vertcat(d[0:6], nud, d[12:16])
        return ca.vertcat(d, dom)

    return ca.Function("truth_rhs", [tt_s, z, wc, bc0, bc1, fr_s], [full(tt_s, z, fr_s)])


def _truth_step(model, nominal: VehicleParams, cfg: TruthConfig, eff: dict[str, Effect], dt: float,
                substeps: int) -> ca.Function:
    """One log interval of the truth (classical RK4, ``substeps`` steps) as a CasADi Function
    ``(z, t0, omega_cmd, beta_cmd0, beta_cmd1) -> (z_next, nu_dot at t0)``."""
    rhs = truth_rhs(model, nominal, cfg, eff, dt)
    n_esc = 4 if "rotor_lag" in eff and eff["rotor_lag"].values.get("tau_esc", 0.0) > 0 else 0
    z = ca.SX.sym("z", 20 + n_esc)
    t0 = ca.SX.sym("t0")
    wc = ca.SX.sym("wc", 4)
    bc0 = ca.SX.sym("bc0", 4)
    bc1 = ca.SX.sym("bc1", 4)
    tau_rotor = eff["rotor_lag"].values["tau"] if "rotor_lag" in eff else 0.0
    tau_servo = eff["servo_lag"].values["tau"] if "servo_lag" in eff else 0.0

    def full(tt, zz, frac):
        return rhs(tt, zz, wc, bc0, bc1, frac)

    h = dt / substeps
    zz = z
    nud0 = full(t0, z, 0.0)[6:12]
    for s in range(substeps):
        ts, fr = t0 + s * h, s / substeps
        k1 = full(ts, zz, fr)
        k2 = full(ts + h / 2, zz + h / 2 * k1, fr + 0.5 / substeps)
        k3 = full(ts + h / 2, zz + h / 2 * k2, fr + 0.5 / substeps)
        k4 = full(ts + h, zz + h * k3, fr + 1.0 / substeps)
        zz = zz + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if tau_servo == 0:   # the tilts follow the commanded ramp exactly
        zz = ca.vertcat(zz[0:12], bc1, zz[16:])
    if tau_rotor == 0:
        zz = ca.vertcat(zz[0:16], wc)
    return ca.Function("truth_step", [z, t0, wc, bc0, bc1], [zz, nud0])


def simulate_record(cfg: TruthConfig, params: VehicleParams | None = None, substeps: int = 10,
                    progress: Callable[[str], None] | None = None) -> Record:
    """Simulate one closed-loop record of the vehicle with the configured effects.

    The vehicle is held near an under-water hover by an LQR designed on the *nominal* model (as a
    user's autopilot would be), and excited on top of it: rotor-speed and tilt offsets, plus slow
    position and heading setpoint moves.

    Parameters
    ----------
    cfg : what to simulate
    params : nominal vehicle (default: the shipped file)
    substeps : RK4 steps per log interval
    progress : callback for progress lines

    Returns
    -------
    Record
    """
    nominal = load_vehicle() if params is None else params
    tparams = _truth_params(nominal, cfg.effects)
    model_nom = build_model(nominal)
    model = build_model(tparams)
    eff = {e.name: e for e in cfg.effects}
    rng = np.random.default_rng(cfg.seed)

    # autopilot on the nominal model: hover trim and LQR over the 16 states
    tw = nominal.thruster_water
    omega_lo, omega_hi = tw.omega_min, tw.omega_max
    # hover trim at a rotor speed well inside the gear's range, so commands move both ways
    omega_trim = omega_lo + 0.25 * (omega_hi - omega_lo)
    trim = find_trim(model_nom, TrimCondition("hover_water", z_n=cfg.depth, omega_range=(omega_trim, omega_hi)))
    Q, R = weights(model_nom, omega_range=(omega_lo, omega_hi))
    # a gentle autopilot (R x 20 of Bryson's): it stays stable with actuator lags up to ~0.2 s
    K = design_lqr(linearize(model_nom, trim), Q, 20.0 * R).K
    x_star, u_star = trim.x.copy(), trim.u.copy()

    dt = 1.0 / cfg.rate
    N = int(round(cfg.duration * cfg.rate)) + 1
    t = np.arange(N) * dt
    h = dt / substeps
    a = cfg.amplitude
    exc_w = 4.0 * a * _excitation(cfg.excitation, t, 4, rng, 2.0)
    exc_b = 0.25 * a * _excitation(cfg.excitation, t, 4, rng, 1.2)
    ref_xy = 0.3 * a * _excitation("multisine", t, 3, rng, 0.15)

    truth_step = _truth_step(model, nominal, cfg, eff, dt, substeps)
    # state of the truth: model states x (16) and actual rotor speeds (4)
    x = x_star.copy()
    omega_act = u_star[:4].copy()
    # the ESC pole's states (rotor_lag with tau_esc): start at the trim command
    esc = u_star[:4].copy() if eff.get("rotor_lag") and eff["rotor_lag"].values.get("tau_esc", 0.0) > 0 else np.zeros(0)
    beta_cmd = x_star[12:16].copy()
    X = np.zeros((16, N))
    OM = np.zeros((4, N))
    U = np.zeros((8, N))          # logged: omega command, tilt command
    NUD = np.zeros((6, N))
    for k in range(N):
        tk = t[k]
        xref = x_star.copy()
        xref[0], xref[1] = ref_xy[0, k], ref_xy[1, k]
        xref[5] = 0.5 * ref_xy[2, k]
        err = x - xref
        err[5] = (err[5] + np.pi) % (2 * np.pi) - np.pi
        du = -K @ err
        omega_cmd = np.clip(u_star[:4] + du[:4] + exc_w[:, k], omega_lo, omega_hi)
        # tilt command for the next sample: LQR tilt rate plus the excitation, within the tilt range
        beta_next = np.clip(beta_cmd + du[4:8] * dt + (exc_b[:, min(k + 1, N - 1)] - exc_b[:, k]),
                            nominal.tilt_min, nominal.tilt_max)
        U[:, k] = np.concatenate([omega_cmd, beta_cmd])
        X[:, k] = x
        OM[:, k] = omega_act
        z_next, nud = truth_step(np.concatenate([x, omega_act, esc]), tk, omega_cmd, beta_cmd, beta_next)
        NUD[:, k] = np.array(nud).ravel()
        z_next = np.array(z_next).ravel()
        x, omega_act, esc = z_next[:16], z_next[16:20], z_next[20:]
        beta_cmd = beta_next
        if not np.all(np.isfinite(x)) or abs(x[4]) > 1.2 or abs(x[3]) > 1.2:
            raise RuntimeError(f"truth left the envelope at t = {tk:.2f} s (attitude {x[3]:.2f}, {x[4]:.2f} rad)")
        if progress and k % int(10 * cfg.rate) == 0:
            progress(f"truth: t = {tk:5.1f} s, depth {x[2]:.3f} m")
    # sensors
    nu = X[6:12]
    phi, th = X[3], X[4]
    g_b = np.vstack([-np.sin(th) * G, np.cos(th) * np.sin(phi) * G, np.cos(th) * np.cos(phi) * G])
    f_b = NUD[0:3] + np.cross(nu[3:6].T, nu[0:3].T).T - g_b
    truth_out = {"x": X[0], "y": X[1], "z": X[2], "phi": X[3], "theta": X[4], "psi": X[5],
                 "u": X[6], "v": X[7], "w": X[8], "p": X[9], "q": X[10], "r": X[11],
                 "ax": f_b[0], "ay": f_b[1], "az": f_b[2]}
    chans = FULL_STATE if cfg.sensors == "full_state" else IMU_DEPTH
    cols = {"t": t}
    for c in chans:
        y = truth_out[c] + NOISE[c] * cfg.noise_scale * rng.standard_normal(N)
        if c == "psi":
            y = (y + np.pi) % (2 * np.pi) - np.pi
        cols[c] = y
    for i in range(4):
        cols[f"omega_{i + 1}"] = U[i]
    for i in range(4):
        cols[f"beta_{i + 1}"] = U[4 + i]
    return Record(t=t, columns=cols, x_true=X, omega_true=OM, beta_true=X[12:16].copy(), config=cfg)
