"""Records for the identification tests made outside the candidate library's forms.

The truth is the nominal model's own state derivative (``build_model(params).f``) plus an external
generalized force written here (a tether, a hanging payload, a weak propeller), integrated with
fixed-step RK4 at 2.5 ms under random-phase step excitation and a depth/attitude LQR (the gain of
:func:`tjff_ocp.ident.synth._lqr_gain`: only the stabilizing controller is shared, not the effect
forms or the excitation). Commands are logged at the record rate: rotor speeds held over each
row, tilts ramping row to row (the CSV convention).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from tjff_ocp.ident.data import FULL_STATE, IMU_DEPTH, Dataset
from tjff_ocp.ident.synth import _lqr_gain, trim_inputs
from tjff_ocp.model import build_model
from tjff_ocp.model.kinematics import Rzyx
from tjff_ocp.model.propulsion import tau_p
from tjff_ocp.params import VehicleParams

NOISE = {"x": 0.01, "y": 0.01, "z": 0.004, "phi": 0.004, "theta": 0.004, "psi": 0.004, "u": 0.01, "v": 0.01,
         "w": 0.01, "p": 0.01, "q": 0.01, "r": 0.01, "ax": 0.05, "ay": 0.05, "az": 0.05}

Wrench = Callable[[ca.SX, ca.SX, object], ca.SX]     # (x, u, model) -> (6,) body-frame wrench [N, N m]


def tether(k: float = 1.0, c: float = 0.5, anchor_n=(1.0, 0.0, 1.0)) -> Wrench:
    """Spring-damper force toward an NED anchor, applied at the body origin: F_n = -k (p - a) - c p_dot."""
    def w(x, u, model):
        R = Rzyx(x[3], x[4], x[5])
        v_n = R @ x[6:9]
        F_n = -k * (x[0:3] - ca.DM(anchor_n)) - c * v_n
        return ca.vertcat(R.T @ F_n, 0, 0, 0)
    return w


def payload(mass: float = 0.15, below_cg: float = 0.03) -> Wrench:
    """Weight of a point mass hanging ``below_cg`` under the CG (gravity force and its moment only)."""
    def w(x, u, model):
        p = model.params
        R = Rzyx(x[3], x[4], x[5])
        F_b = R.T @ ca.vertcat(0, 0, mass * p.g)
        r = ca.DM(p.r_g) + ca.DM([0.0, 0.0, below_cg])
        return ca.vertcat(F_b, ca.cross(r, F_b))
    return w


def weak_rotor(rotor: int = 3, efficiency: float = 0.75) -> Wrench:
    """Rotor ``rotor`` (1-based) gives ``efficiency`` of its thrust and torque: the missing part removed."""
    def w(x, u, model):
        T = model.output("thrust")(x, u)
        Q = model.output("rotor_torque")(x, u)
        mask = ca.DM([1.0 if i == rotor - 1 else 0.0 for i in range(4)])
        p = model.params
        return -(1 - efficiency) * tau_p(T * mask, Q * mask, x[12:16], p.arm_length, p.spin)
    return w


@dataclass
class Record:
    data: Dataset
    X: np.ndarray
    sigma: np.ndarray


def record(params: VehicleParams, duration: float = 60.0, rate: float = 100.0, wrench: Wrench | None = None,
           sensors: str = "full_state", seed: int = 0, tilt_hold: float = 0.4, rotor_hold: float = 0.3,
           tilt_amp: float = 0.25, rotor_amp: float = 6.0, truth: VehicleParams | None = None) -> Record:
    """A noisy record of the truth (``truth`` params, default ``params``, plus ``wrench``).

    Excitation: random steps held a random 0.5-2 x ``*_hold`` seconds on each rotor speed and tilt
    (``tilt_hold`` <= 1 / rate: a new tilt every sample).
    """
    rng = np.random.default_rng(seed)
    tp = params if truth is None else truth
    model = build_model(tp)
    nx = model.nx
    dt = 1.0 / rate
    N = int(round(duration * rate)) + 1
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", 8)
    xdot = model.f(x, u)
    if wrench is not None:
        M = model.terms["M"](x)
        xdot = ca.vertcat(xdot[:6], xdot[6:12] + ca.solve(M, wrench(x, u, model)), xdot[12:])
    f = ca.Function("f", [x, u], [xdot])
    n_sub = max(1, int(np.ceil(dt / 0.0025)))
    h = dt / n_sub
    X = x
    for _ in range(n_sub):
        k1 = f(X, u)
        k2 = f(X + h / 2 * k1, u)
        k3 = f(X + h / 2 * k2, u)
        k4 = f(X + h * k3, u)
        X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("step", [x, u], [X, xdot[6:12]])
    omega0, beta0 = trim_inputs(params)
    K = _lqr_gain(build_model(params), omega0, beta0, 1.0)

    def steps(n_sig: int, hold: float, amp: float) -> np.ndarray:
        out = np.zeros((n_sig, N))
        for i in range(n_sig):
            k = 0
            while k < N:
                L = max(1, int(round(hold * rng.uniform(0.5, 2.0) * rate)))
                out[i, k:k + L] = amp * rng.uniform(-1, 1)
                k += L
        return out

    exc_w = steps(4, rotor_hold, rotor_amp)
    exc_b = steps(4, tilt_hold, tilt_amp)
    xt = np.zeros(nx)
    xt[2] = 1.0
    xt[12:16] = beta0
    if tp.rotor_lag is not None:
        xt[16:20] = omega0
    tw = params.thruster_water
    Xs, U, NUD = np.zeros((nx, N)), np.zeros((8, N)), np.zeros((6, N))
    beta_cmd = beta0.copy()
    for k in range(N):
        err = xt[:16].copy() - model.state_vector(z_n=1.0)[:16]
        err[[0, 1, 5]] = 0.0
        err[12:] = 0.0
        du = -K @ err
        omega = np.clip(omega0 + du[:4] + exc_w[:, k], tw.omega_min, tw.omega_max)
        tgt = beta0 + np.clip(du[4:], -0.5, 0.5) + exc_b[:, min(k + 1, N - 1)]
        dbeta = np.clip(tgt - beta_cmd, -params.tilt_rate_max * dt, params.tilt_rate_max * dt)
        U[:, k] = np.concatenate([omega, beta_cmd])
        Xs[:, k] = xt
        xn, nud = step(xt, np.concatenate([omega, dbeta / dt]))
        NUD[:, k] = np.array(nud).ravel()
        xt = np.array(xn).ravel()
        beta_cmd = beta_cmd + dbeta
        assert np.all(np.isfinite(xt)), f"truth diverged at t = {k * dt:.2f} s"
    idx = {"x": 0, "y": 1, "z": 2, "phi": 3, "theta": 4, "psi": 5, "u": 6, "v": 7, "w": 8, "p": 9, "q": 10, "r": 11}
    g = params.g
    phi, th = Xs[3], Xs[4]
    gb = np.vstack([-np.sin(th) * g, np.cos(th) * np.sin(phi) * g, np.cos(th) * np.cos(phi) * g])
    fs = NUD[0:3] + np.cross(Xs[9:12].T, Xs[6:9].T).T - gb
    Y = {c: Xs[i] for c, i in idx.items()}
    Y.update({"ax": fs[0], "ay": fs[1], "az": fs[2]})
    chans = FULL_STATE if sensors == "full_state" else IMU_DEPTH
    sig = np.array([NOISE[c] for c in chans])
    t = np.arange(N) * dt
    outs = np.array([Y[c] + s * rng.standard_normal(N) for c, s in zip(chans, sig)])
    return Record(Dataset(t, U, outs, tuple(chans), source="wrench_truth"), Xs, sig)
