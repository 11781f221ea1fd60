"""Parameter estimation: equation-error least squares, then multiple-shooting output error.

The discrete model is the vehicle's ``f_p(x, u, p)`` integrated with fixed-step RK4 over each sample
interval (rotor speeds held, tilt commands ramped between samples, the logged convention of
:mod:`tjff_ocp.ident.data`). Output error (MATLAB ``nlgreyest``'s prediction error with K = inf) is
solved in the CasADi multiple-shooting pattern: node states every ``M`` samples and the free
parameters are decision variables, gaps between intervals are equality constraints, and IPOPT runs
with a Gauss-Newton Hessian ``J^T J`` of the whitened residual. Only the measured channels enter the
residual, so the same code serves full-state and IMU + depth data.

Uncertainty: at the optimum the trajectory is an ordinary simulation from each segment's initial
state, so the reduced Jacobian of the residual with respect to (initial states, parameters) follows
from forward sensitivities. The Gauss-Newton covariance ``s^2 (J^T J)^-1`` is reported together with
a Newey-West (HAC) sandwich that stays honest when the residual is coloured; the 95% intervals use
the larger of the two standard errors.
"""
from __future__ import annotations

import sys
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Sequence

import casadi as ca
import numpy as np

from tjff_ocp.errors import DataError, SolveError
from tjff_ocp.ident.data import CHANNEL_STATE, INPUT_COLUMNS, Dataset
from tjff_ocp.model import VehicleModel
from tjff_ocp.model.propulsion import SURFACE_TABLE_PARAMS

__all__ = ["DiscreteModel", "discrete_model", "FitResult", "fit_output_error", "fit_equation_error", "simulate_outputs",
           "estimate_initial_state", "smooth_states", "hac_covariance", "newey_west_bandwidth", "PARAM_SCALE",
           "wrap_output_error", "parallel_calls", "ParallelCalls", "single_blas_thread"]

#: Typical magnitude of parameters whose nominal value is zero (used for scaling and step sizes).
PARAM_SCALE = {"vc_n": 0.1, "vc_e": 0.1, "vc_d": 0.1, "x_G": 0.01, "y_G": 0.01, "z_G": 0.01, "x_B": 0.01,
               "y_B": 0.01, "z_B": 0.01, "dC_sway_roll": 0.03, "dC_surge_pitch": 0.03, "c_inflow": 0.03,
               "c_inflow2": 1.0, "c_surface": 0.3, "L_surface": 0.2,
               **{n: 0.1 for n in SURFACE_TABLE_PARAMS}, "tau_rotor": 0.1, "tau_servo": 0.05, "k_servo": 0.3, "V": 1e-4, "m": 0.05,
               **{f"eta_{i}": 0.1 for i in range(1, 5)}, **{f"domega_{i}": 5.0 for i in range(1, 5)}}

#: Physical bounds of parameters (SI): lags positive, losses non-negative, damping non-negative.
PARAM_BOUNDS = {"tau_rotor": (0.003, 2.0), "tau_servo": (0.003, 2.0), "k_servo": (1e-3, 10.0), "c_inflow": (0.0, 1.0),
                "c_inflow2": (0.0, 10.0), "c_surface": (0.0, 1.0), "L_surface": (0.03, 1.5),
                **{n: (0.0, 1.0) for n in SURFACE_TABLE_PARAMS}, "V": (1e-4, 1e-2), "m": (0.5, 5.0),
                **{f"eta_{i}": (0.05, 1.5) for i in range(1, 5)}, **{f"domega_{i}": (-100.0, 100.0) for i in range(1, 5)}}


def _bounds(name: str, nominal: float | None = None) -> tuple[float, float]:
    """Estimator bounds of a parameter. With its ``nominal`` value, a base parameter (damping, thruster
    coefficient, inertia, ...) is bounded to :func:`tjff_ocp.ident.acceptance.estimator_bounds` (a
    positive lower bound, as the vehicle schema demands K_t > 0)."""
    if name in PARAM_BOUNDS:
        return PARAM_BOUNDS[name]
    if nominal is not None:
        from tjff_ocp.ident.acceptance import estimator_bounds
        b = estimator_bounds(name, float(nominal))
        if b is not None:
            return b
    if name.startswith(("Kt_", "Kq_")):
        return (1e-12, np.inf)
    if name.startswith(("dL_", "dQ_", "I_")):
        return (0.0, np.inf)
    return (-np.inf, np.inf)


def _scale(name: str, p0: float) -> float:
    return PARAM_SCALE.get(name, abs(p0) if abs(p0) > 0 else 1.0)


#: Longest native command substep [s] integrated by Kutta's third-order rule instead of RK4 (see DiscreteModel).
SUBSTEP_RK3_MAX = 0.0125

#: Threads of the mapped per-sample and per-interval evaluations (the development and CI machines have 2 cores).
MAP_THREADS = 2
#: Shooting intervals per fit from which the intervals are compiled (:mod:`tjff_ocp.ident.ccode`): below,
#: the compile (about 1 s of CPU) would not pay back within the fit.
COMPILE_MIN_INTERVALS = 60

#: The model's first inputs are the rotor-speed commands (then the tilt rates): the columns of B_u that
#: :meth:`DiscreteModel.jacobians` computes (the trace's rotor-lag direction; the tilt lag shifts a state).
ROTOR_INPUTS = 4


def wrap_output_error(E: np.ndarray, channels: Sequence[str]) -> np.ndarray:
    """(ny, n) output errors with the yaw row (``psi``) wrapped to (-pi, pi]."""
    E = np.array(E, float)
    if "psi" in channels:
        i = list(channels).index("psi")
        E[i] = -np.remainder(-E[i] + np.pi, 2 * np.pi) + np.pi
    return E


def _mapped(fn: ca.Function, n: int) -> ca.Function:
    """``fn`` evaluated at ``n`` points: one mapped call, parallel over :data:`MAP_THREADS` threads."""
    return fn.map(n, "thread", MAP_THREADS) if MAP_THREADS > 1 and n > 1 else fn.map(n)


def np_call(fn: ca.Function, *args) -> list[np.ndarray]:
    """``fn(*args)`` with every result a numpy array, written by CasADi straight into it (``Function.buffer``)
    instead of converted from a DM: ``np.array(DM)`` goes through a Python list of every entry, about a fifth of
    a fit's CPU. The same evaluation, so the same numbers to the bit. Inputs and outputs must be dense and the
    inputs of the function's exact shapes (else: the ordinary call, whose broadcasting rules apply)."""
    ok = len(args) == fn.n_in()
    cols = []
    for i, a in enumerate(args if ok else ()):
        sp = fn.sparsity_in(i)
        a = np.asarray(a, float) if isinstance(a, (np.ndarray, float, int)) else None
        if a is None or not sp.is_dense() or sp.numel() == 0 or a.size != sp.numel() or \
                (a.ndim == 2 and a.shape != (sp.size1(), sp.size2())) or (a.ndim < 2 and sp.size2() != 1):
            ok = False
            break
        cols.append(np.ascontiguousarray(a.T))              # CasADi's column-major order
    if ok and all(fn.sparsity_out(j).is_dense() and fn.sparsity_out(j).numel() > 0 for j in range(fn.n_out())):
        buf, trigger = fn.buffer()
        for i, c in enumerate(cols):
            buf.set_arg(i, memoryview(c))
        out = []
        for j in range(fn.n_out()):
            sp = fn.sparsity_out(j)
            o = np.empty((sp.size2(), sp.size1()))
            buf.set_res(j, memoryview(o))
            out.append(o)
        trigger()
        return [np.ascontiguousarray(o.T) for o in out]     # C order, as np.array(DM) gives (sums run in memory order)
    res = fn(*args)
    return [np.array(v) for v in (res if isinstance(res, tuple) else (res,))]


class DiscreteModel:
    """The vehicle model sampled at the data's interval, with the outputs of a sensor set.

    Only the ``active`` parameters stay symbolic (input ``th`` of every function); the others are
    numbers from ``p_base``, so CasADi folds them and the functions are several times cheaper.

    Parameters
    ----------
    model : the symbolic vehicle model
    dt : sample interval [s]
    channels : measured output channels (see :data:`tjff_ocp.ident.data.OUTPUT_CHANNELS`)
    active : names of the parameters left symbolic
    p_base : full parameter vector for the others (default: the model's nominal)
    """

    def __init__(self, model: VehicleModel, dt: float, channels: Sequence[str], active: Sequence[str] = (),
                 p_base: np.ndarray | None = None, substeps: int = 1):
        self.model = model
        self.dt = float(dt)
        #: native command samples per interval: the step's input stacks ``substeps`` model inputs,
        #: each held over dt / substeps (:meth:`model_inputs`)
        self.q = max(1, int(substeps))
        self.channels = tuple(channels)
        self.active = tuple(active)
        self.p_base = np.asarray(model.p_nominal if p_base is None else p_base, float).copy()
        self.idx = [model.param_names.index(n) for n in self.active]
        self.nx, self.nu, self.np = model.nx, model.nu, len(self.active)
        x, u, th = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.nu), ca.SX.sym("th", self.np)
        us = ca.SX.sym("us", self.nu * self.q)      # the step's inputs: one model input per native sample
        plist = [ca.SX(float(v)) for v in self.p_base]
        for k, i in enumerate(self.idx):
            plist[i] = th[k]
        p = ca.vertcat(*plist)
        f = ca.Function("f", [x, u, th], [model.f_p(x, u, p)])
        h_q = self.dt / self.q
        n_sub = max(1, int(np.ceil(h_q / 0.0401)))
        h = h_q / n_sub
        X = x
        for j in range(self.q):
            uj = us[j * self.nu:(j + 1) * self.nu]
            for _ in range(n_sub):
                if self.q > 1 and h <= SUBSTEP_RK3_MAX:
                    # native command substeps of at most 12.5 ms: Kutta's third-order rule (three
                    # evaluations, local error O(h^4)) keeps the cost of a 100 Hz-commanded 25 Hz fit at
                    # three times that of one RK4 step per interval instead of four (the midpoint rule
                    # biased an exact 95 ms rotor lag by -0.1 %, outside its interval)
                    k1 = f(X, uj, th)
                    k2 = f(X + h / 2 * k1, uj, th)
                    k3 = f(X + h * (2 * k2 - k1), uj, th)
                    X = X + h / 6 * (k1 + 4 * k2 + k3)
                    continue
                k1 = f(X, uj, th)
                k2 = f(X + h / 2 * k1, uj, th)
                k3 = f(X + h / 2 * k2, uj, th)
                k4 = f(X + h * k3, uj, th)
                X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.F = ca.Function("F", [x, us, th], [X], ["x", "u", "th"], ["x_next"])
        # the substep plan, for the approximate-derivative interval (:meth:`interval_functions`)
        self._f, self._plan = f, (n_sub, h, self.q > 1 and h <= SUBSTEP_RK3_MAX)
        y = self._outputs(model, x, u, p)
        self.h = ca.Function("h", [x, u, th], [y], ["x", "u", "th"], ["y"])
        self._lin_expr = (x, us, th, X, y)
        self._u_out = u
        self._lin: ca.Function | None = None
        self.ny = len(self.channels)
        self.lag_rotor = model.params.rotor_lag is not None
        self.lag_servo = model.params.servo_lag is not None
        names = model.state_names
        self.i_beta = [names.index(f"beta_{i}") for i in range(1, 5)]
        self.i_omega = [names.index(f"omega_{i}") for i in range(1, 5)] if self.lag_rotor else []
        self.i_bcmd = [names.index(f"beta_cmd_{i}") for i in range(1, 5)] if self.lag_servo else []
        self._sim_cache: dict[int, ca.Function] = {}
        self._jac_fns: dict[str, ca.Function] = {}
        self._int_fns: dict[tuple, dict] = {}
        self._stage_fns: dict[str, ca.Function] = {}
        #: kinds of per-sample Jacobians compiled (with the intervals, :meth:`_compiled_intervals`)
        self._cc_tried: set[str] = set()

    def output_error(self, yhat, y):
        """Model minus measured output, the yaw channel wrapped to (-pi, pi] (a yaw crossing +-pi is
        no error)."""
        e = yhat - y
        if "psi" in self.channels:
            i = self.channels.index("psi")
            e = ca.vertcat(e[:i], ca.atan2(ca.sin(e[i]), ca.cos(e[i])), e[i + 1:])
        return e

    @property
    def lin(self) -> ca.Function:
        """Per-step Jacobians (A, B_th, B_u, C, D_th, D_u) of the step and the outputs (built lazily)."""
        if self._lin is None:
            x, u, th, X, y = self._lin_expr
            uo = self._u_out
            self._lin = ca.Function("lin", [x, u, uo, th], [ca.jacobian(X, x), ca.jacobian(X, th), ca.jacobian(X, u),
                                                            ca.jacobian(y, x), ca.jacobian(y, th), ca.jacobian(y, uo)])
        return self._lin

    def interval_functions(self, M: int, dirs_x: tuple[int, ...], n: int, n_term: int) -> dict:
        """Mapped functions of one shooting interval of ``M`` samples, built once per (M, directions)
        and mapped once per count (cached on the instance, so across fits of the same model).

        ``G(x, U, Uh, Y, th) -> (z, Jz)``: z = [state after M steps; raw output errors h - y at the
        M samples]; Jz its forward derivative along the state directions ``dirs_x`` (state indices)
        and all parameters ``th`` (dz/d[x_dirs, th], dense, one column per direction); ``G0`` the
        values only. ``T``/``T0``: the output error at a terminal node and its derivative.
        Whitening and parameter scaling are applied by the caller (numbers, not graph constants).
        """
        key = (M, dirs_x)
        tried = False
        if key not in self._int_fns and n >= COMPILE_MIN_INTERVALS:
            # a fit long enough for the compiled code: the SX functions are built only if it is not available
            # (their graphs cost about 0.25 s of CPU per discrete model, and a smoother or refit of every fitted
            # parameter vector is a new discrete model)
            cc, tried = self._compiled_intervals(M, dirs_x, {}), True
            if cc is not None:
                self._int_fns[key] = {**cc, "cc": cc, "maps": {}}
        if key not in self._int_fns:
            x, th, u = self._lin_expr[0], self._lin_expr[2], self._u_out
            Us = ca.SX.sym("U", self.nu * self.q, M)
            Uhs, Ym = ca.SX.sym("Uh", self.nu, M), ca.SX.sym("Y", self.ny, M)
            Xk = x
            es = []
            for j in range(M):
                es.append(self.output_error(self.h(Xk, Uhs[:, j], th), Ym[:, j]))
                Xk = self.F(Xk, Us[:, j], th)
            w = ca.vertcat(x, th)
            seed = np.zeros((self.nx + self.np, len(dirs_x) + self.np))
            seed[list(dirs_x), np.arange(len(dirs_x))] = 1.0
            seed[self.nx + np.arange(self.np), len(dirs_x) + np.arange(self.np)] = 1.0
            # the values as F; the derivative by the chain rule through every stage's sparse Jacobian
            # (:meth:`_tangent_step`): the same derivative as forward AD of the interval (jtimes along the
            # seed), at about a third of its instructions
            zt, Jt = self._tangent_interval(M, x, Us, Uhs, Ym, th, seed)
            seed = ca.DM(seed)
            yy = ca.SX.sym("y", self.ny)
            et = self.output_error(self.h(x, u, th), yy)
            self._int_fns[key] = {
                "G": ca.Function("G_int", [x, Us, Uhs, Ym, th], [zt, ca.densify(Jt)]),
                "G0": ca.Function("G0_int", [x, Us, Uhs, Ym, th], [Xk, ca.vertcat(*es)]),
                "T": ca.Function("G_term", [x, u, yy, th], [et, ca.densify(ca.jtimes(et, w, seed))]),
                "T0": ca.Function("G0_term", [x, u, yy, th], [et]), "maps": {}}
            if self._plan[2]:
                self._int_fns[key]["Gc"] = self._approx_interval(M, seed)
            if tried:
                self._int_fns[key]["cc"] = None            # compiling failed: not tried again
        fns = self._int_fns[key]
        if "cc" not in fns and n >= COMPILE_MIN_INTERVALS:
            # compiled C of the same intervals (:mod:`tjff_ocp.ident.ccode`), once a fit is long enough for
            # the compile (about 1 s of CPU) to pay back; from then on for every count of this model
            fns["cc"] = self._compiled_intervals(M, dirs_x, fns)
            if fns["cc"] is not None:
                fns.update(fns["cc"])
                fns["maps"] = {}
        mkey = (n, n_term)
        if mkey not in fns["maps"]:
            fns["maps"][mkey] = {"G": _mapped(fns["G"], n), "G0": _mapped(fns["G0"], n),
                                 "T": _mapped(fns["T"], n_term), "T0": _mapped(fns["T0"], n_term)}
            if "Gc" in fns:
                fns["maps"][mkey]["Gc"] = _mapped(fns["Gc"], n)
        return fns["maps"][mkey]

    def _outputs(self, model: Any, x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
        """The measured channels as expressions: states directly, accelerometer axes from the
        model's ``specific_force_b`` [m/s^2, FRD] (built once when any is measured)."""
        ys, f_spec = [], None
        for c in self.channels:
            if c in CHANNEL_STATE:
                ys.append(x[model.index(CHANNEL_STATE[c])])
            else:
                if f_spec is None:
                    f_spec = model.output_p("specific_force_b")(x, u, p)
                ys.append(f_spec["xyz".index(c[1])])
        return ca.vertcat(*ys) if ys else ca.SX(0, 1)

    def _cc_stages(self) -> dict:
        """The stage functions of the compiled code (:meth:`_compiled_intervals`), built once: as
        :attr:`h` and :meth:`_stage`, but with one more input ``hp``, the values of the fixed parameters that differ from the model's nominal ones (symbolic, not folded), so that one
        library serves every fit of the same model structure and free set whatever its start or fixed
        values (the smoothers of every fitted parameter vector, the starts of a refit, later runs)."""
        if "cc" in self._stage_fns:
            return self._stage_fns["cc"]
        model = self.model
        nom = np.asarray(model.p_nominal, float)
        hidden = [i for i in range(nom.size) if i not in self.idx and not self.p_base[i] == nom[i]]
        nx, nu = self.nx, self.nu
        x, u, th = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("th", self.np)
        hp = ca.SX.sym("hp", len(hidden))
        plist = [ca.SX(float(v)) for v in nom]
        for k, i in enumerate(self.idx):
            plist[i] = th[k]
        for k, i in enumerate(hidden):
            plist[i] = hp[k]
        pp = ca.vertcat(*plist)
        fx = model.f_p(x, u, pp)
        f = ca.Function("f_c", [x, u, th, hp], [fx])
        fJ = ca.Function("fJ_c", [x, u, th, hp], [fx, ca.jacobian(fx, x), ca.jacobian(fx, th)])
        y = self._outputs(model, x, u, pp)
        yy = ca.SX.sym("y", self.ny)
        ex = self.output_error(y, yy)
        st = {"f": f, "fJ": fJ,
              "e0": ca.Function("e0_c", [x, u, yy, th, hp], [ex]),
              "eJ": ca.Function("eJ_c", [x, u, yy, th, hp], [ex, ca.jacobian(ex, x), ca.jacobian(ex, th)]),
              "y": (x, u, th, hp, y, ex, yy), "hp": ca.DM(self.p_base[hidden])}
        self._stage_fns["cc"] = st
        return st

    def _cc_wrap(self, lib: dict[str, ca.Function], names: dict[str, str]) -> dict[str, ca.Function]:
        """The compiled functions with the original inputs (the fixed values ``hp`` given as numbers)."""
        hp = self._cc_stages()["hp"]
        out = {}
        for key, name in names.items():
            ext = lib[key]
            ins = [ca.MX.sym(ext.name_in(i), ext.sparsity_in(i)) for i in range(ext.n_in() - 1)]
            out[key] = ca.Function(name, ins, ext.call([*ins, hp]))
        return out

    def _compiled_intervals(self, M: int, dirs_x: tuple[int, ...], fns: dict) -> dict | None:
        """``G``, ``G0``, ``T``, ``T0`` (and ``Gc``) of :meth:`interval_functions` as compiled C
        (:func:`tjff_ocp.ident.ccode.compile_functions`), or ``None``; with them the per-sample step and
        output Jacobians of :meth:`jacobians` (without the input columns). The intervals are MX graphs
        calling the stage functions (:meth:`_cc_stages`) once per stage, in the order of
        :meth:`_tangent_step` and :attr:`F`: the same operations as the SX functions."""
        from tjff_ocp.ident import ccode

        if not ccode.enabled():
            return None
        nx, nu, npar, q = self.nx, self.nu, self.np, self.q
        st = self._cc_stages()
        fJ, eJ, e0 = st["fJ"], st["eJ"], st["e0"]
        hp = ca.MX.sym("hp", st["hp"].shape[0])
        x = ca.MX.sym("x", nx)
        Us, Uhs = ca.MX.sym("U", nu * q, M), ca.MX.sym("Uh", nu, M)
        Ym, th = ca.MX.sym("Y", self.ny, M), ca.MX.sym("th", npar)
        nd = len(dirs_x)
        seed = np.zeros((nx + npar, nd + npar))
        seed[list(dirs_x), np.arange(nd)] = 1.0
        seed[nx + np.arange(npar), nd + np.arange(npar)] = 1.0
        Eth = ca.sparsify(ca.DM(seed[nx:]))

        def tangent(euler: bool):
            X, Z = x, ca.MX(ca.sparsify(ca.DM(seed[:nx])))
            es, des = [], []
            for k in range(M):
                e_k, Jex, Jet = eJ(X, Uhs[:, k], Ym[:, k], th, hp)
                es.append(e_k)
                des.append(ca.mtimes(Jex, Z) + ca.mtimes(Jet, Eth))
                X, Z = self._mx_tangent_step(fJ, st["f"], hp, X, Z, Us[:, k], th, Eth, euler)
            return ca.vertcat(X, *es), ca.densify(ca.vertcat(Z, *des))

        Xk, es = x, []
        for k in range(M):
            es.append(e0(Xk, Uhs[:, k], Ym[:, k], th, hp))
            Xk = self._mx_step_values(st["f"], hp, Xk, Us[:, k], th)
        ins = [x, Us, Uhs, Ym, th, hp]
        xs, us, ths, hps, _, ex, yy = st["y"]
        w = ca.vertcat(xs, ths)
        funcs = {"G": ca.Function("G_int", ins, list(tangent(False))),
                 "G0": ca.Function("G0_int", ins, [Xk, ca.vertcat(*es)]),
                 "T": ca.Function("G_term", [xs, us, yy, ths, hps], [ex, ca.densify(ca.jtimes(ex, w, ca.DM(seed)))]),
                 "T0": ca.Function("G0_term", [xs, us, yy, ths, hps], [ex])}
        if self._plan[2]:
            funcs["Gc"] = ca.Function("Gc_int", ins, list(tangent(True)))
        funcs.update(self._jacobian_functions())
        lib = ccode.compile_functions(funcs)
        if lib is None:
            return None
        out = self._cc_wrap(lib, {k: funcs[k].name() for k in funcs})
        self._jac_fns["step"], self._jac_fns["out"] = out.pop("jac_step"), out.pop("jac_out")
        self._cc_tried.add("step")
        return out

    def _jacobian_functions(self) -> dict[str, ca.Function]:
        """``jac_step`` (x, us, th, hp -> A, B_th, B_u = 0: kind ``step`` of :meth:`_jac`) and ``jac_out``
        (x, u, th, hp -> C, D_th, D_u) on the stage functions of :meth:`_cc_stages`, for compiling."""
        nx, nu, npar, q = self.nx, self.nu, self.np, self.q
        st = self._cc_stages()
        xs, us, ths, hps, y, _, _ = st["y"]
        hp = ca.MX.sym("hp", st["hp"].shape[0])
        x, xq, th = ca.MX.sym("x", nx), ca.MX.sym("us", nu * q), ca.MX.sym("th", npar)
        Z0 = np.zeros((nx, nx + npar))
        Z0[:, :nx] = np.eye(nx)
        E0 = np.zeros((npar, nx + npar))
        E0[:, nx:] = np.eye(npar)
        _, Zs = self._mx_tangent_step(st["fJ"], st["f"], hp, x, ca.MX(ca.sparsify(ca.DM(Z0))), xq, th,
                                      ca.sparsify(ca.DM(E0)), False)
        return {"jac_step": ca.Function("jac_step", [x, xq, th, hp], [Zs[:, :nx], Zs[:, nx:], ca.DM.zeros(nx, 0)]),
                "jac_out": ca.Function("jac_out", [xs, us, ths, hps], [ca.jacobian(y, xs), ca.jacobian(y, ths),
                                                                    ca.jacobian(y, us)])}

    def _mx_step_values(self, f: ca.Function, hp, X, us, th):
        """One sample step of :attr:`F` on MX symbols as calls of one RK substep function on the stage
        function ``f`` (x, u, th, hp; :meth:`_cc_stages`): the same operations in the same order as
        :attr:`F`'s substeps."""
        sub = self._mx_substep("values", 0, None)
        nu = self.nu
        for j in range(self.q):
            for _ in range(self._plan[0]):
                X = sub(X, us[j * nu:(j + 1) * nu], th, hp)
        return X

    def _mx_tangent_step(self, fJ: ca.Function, f: ca.Function, hp, X, Z, us, th, Eth, euler: bool):
        """:meth:`_tangent_step` on MX symbols, one call of an RK substep function (:meth:`_mx_substep`, on
        the stage functions ``fJ``: x, u, th, hp -> f, df/dx, df/dth and ``f`` of :meth:`_cc_stages`) per
        substep: the same operations in the same order, as calls (the compiled code of
        :meth:`_compiled_intervals`: a substep's code once, not once per substep)."""
        sub = self._mx_substep("euler" if euler else "exact", Z.shape[1], Eth)
        nu = self.nu
        Z = ca.densify(Z)
        for j in range(self.q):
            for _ in range(self._plan[0]):
                X, Z = sub(X, Z, us[j * nu:(j + 1) * nu], th, hp)
        return X, Z

    def _mx_substep(self, kind: str, n_dir: int, Eth) -> ca.Function:
        """One RK substep of :attr:`F` (RK3 on native command substeps, else RK4) as an MX function of
        the stage functions of :meth:`_cc_stages`: ``values`` (x, u, th, hp -> x+), ``exact`` (x, Z, u, th,
        hp -> x+, Z+: the chain rule through every stage, as :meth:`_tangent_step`) or ``euler`` (the
        explicit-Euler substep derivative along the exact values, as :meth:`_approx_interval`). ``Eth``:
        (np, n_dir) parameter directions. Built once per kind and directions."""
        key = ("sub", kind, n_dir, None if Eth is None else np.array(ca.DM(Eth)).tobytes())
        if key in self._stage_fns:
            return self._stage_fns[key]
        st = self._cc_stages()
        f, fJ = st["f"], st["fJ"]
        n_sub, h, rk3 = self._plan
        X = ca.MX.sym("x", self.nx)
        u, th = ca.MX.sym("u", self.nu), ca.MX.sym("th", self.np)
        hp = ca.MX.sym("hp", st["hp"].shape[0])
        if kind == "values":
            Xn = _rk_state_step(f, X, f(X, u, th, hp), u, th, hp, h, rk3)
            fn = ca.Function("sub_v", [X, u, th, hp], [Xn])
            self._stage_fns[key] = fn
            return fn
        Z = ca.MX.sym("Z", self.nx, n_dir)
        k1, J1x, J1t = fJ(X, u, th, hp)
        dk1 = ca.mtimes(J1x, Z) + ca.mtimes(J1t, Eth)
        if kind == "euler":
            Xn = _rk_state_step(f, X, k1, u, th, hp, h, rk3)
            Zn = Z + h * dk1
        elif rk3:
            k2, J2x, J2t = fJ(X + h / 2 * k1, u, th, hp)
            k3, J3x, J3t = fJ(X + h * (2 * k2 - k1), u, th, hp)
            Xn = X + h / 6 * (k1 + 4 * k2 + k3)
            dk2 = ca.mtimes(J2x, Z + h / 2 * dk1) + ca.mtimes(J2t, Eth)
            dk3 = ca.mtimes(J3x, Z + h * (2 * dk2 - dk1)) + ca.mtimes(J3t, Eth)
            Zn = Z + h / 6 * (dk1 + 4 * dk2 + dk3)
        else:
            k2, J2x, J2t = fJ(X + h / 2 * k1, u, th, hp)
            k3, J3x, J3t = fJ(X + h / 2 * k2, u, th, hp)
            k4, J4x, J4t = fJ(X + h * k3, u, th, hp)
            Xn = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            dk2 = ca.mtimes(J2x, Z + h / 2 * dk1) + ca.mtimes(J2t, Eth)
            dk3 = ca.mtimes(J3x, Z + h / 2 * dk2) + ca.mtimes(J3t, Eth)
            dk4 = ca.mtimes(J4x, Z + h * dk3) + ca.mtimes(J4t, Eth)
            Zn = Z + h / 6 * (dk1 + 2 * dk2 + 2 * dk3 + dk4)
        fn = ca.Function(f"sub_{kind[0]}{n_dir}", [X, Z, u, th, hp], [Xn, ca.densify(Zn)])
        self._stage_fns[key] = fn
        return fn

    def _approx_interval(self, M: int, seed: ca.DM) -> ca.Function:
        """``Gc(x, U, Uh, Y, th) -> (z, Jz)`` as ``G`` of :meth:`interval_functions`: the same values
        (the exact third-order substeps), but the derivative of the explicit-Euler substep map along
        them (one directional evaluation of f per substep instead of three, about a third of ``G``'s
        cost). Only the Gauss-Newton direction uses it (:func:`_gauss_newton_ms`: the iterations
        before the final ones, which use the exact ``G``); values, line search, convergence test,
        covariance and sensitivities stay exact. Native command substeps of at most
        :data:`SUBSTEP_RK3_MAX` only (a 10 ms Euler step: the derivative is accurate to a few per
        cent even for a 40 ms lag)."""
        x, th = self._lin_expr[0], self._lin_expr[2]
        Us = ca.SX.sym("U", self.nu * self.q, M)
        Uhs, Ym = ca.SX.sym("Uh", self.nu, M), ca.SX.sym("Y", self.ny, M)
        z, J = self._tangent_interval(M, x, Us, Uhs, Ym, th, np.asarray(seed), euler=True)
        return ca.Function("Gc_int", [x, Us, Uhs, Ym, th], [z, ca.densify(J)])

    def _stage(self, kind: str = "f") -> ca.Function:
        """``f`` (kind ``f``: x, u, th -> f, df/dx, df/dth, df/du) or the output error (kind ``e``: x, u, y,
        th -> e, de/dx, de/dth) with its Jacobians, built once: the stage derivatives of
        :meth:`_tangent_step` (the Jacobian of f is sparse: 122 nonzeros of 16 x 22)."""
        if kind not in self._stage_fns:
            x, th, u = self._lin_expr[0], self._lin_expr[2], self._u_out
            if kind == "f":
                fx = self._f(x, u, th)
                self._stage_fns[kind] = ca.Function("fJ", [x, u, th], [fx, ca.jacobian(fx, x), ca.jacobian(fx, th),
                                                                      ca.jacobian(fx, u)])
            else:
                yy = ca.SX.sym("y", self.ny)
                ex = self.output_error(self.h(x, u, th), yy)
                self._stage_fns[kind] = ca.Function("eJ", [x, u, yy, th], [ex, ca.jacobian(ex, x), ca.jacobian(ex, th)])
        return self._stage_fns[kind]

    def _tangent_step(self, X, Z, us, th, Eth, Eu=None, euler: bool = False):
        """One sample step of :attr:`F` from ``X`` with the forward derivative ``Z`` = dX/dw along
        directions w (symbolic). The values are F's (the same stages in the same order); the
        derivative is the chain rule through each stage, J_x Z + J_th Eth (+ J_u Eu[j], the native
        input j's columns), with f's Jacobians evaluated at the stage points: exactly the derivative
        forward AD of F gives, with a sparse Jacobian product instead of every direction pushed
        through f's graph. ``euler``: the derivative of the explicit-Euler substep instead (one
        Jacobian per substep; the approximate interval of :meth:`_approx_interval`)."""
        fJ = self._stage("f")
        n_sub, h, rk3 = self._plan
        nu = self.nu

        def lin(Jx, Jt, Ju, Zs, j):
            d = ca.mtimes(Jx, Zs) + ca.mtimes(Jt, Eth)
            return d if Eu is None else d + ca.mtimes(Ju, Eu[j])

        for j in range(self.q):
            uj = us[j * nu:(j + 1) * nu]
            for _ in range(n_sub):
                k1, J1x, J1t, J1u = fJ(X, uj, th)
                dk1 = lin(J1x, J1t, J1u, Z, j)
                if rk3:
                    k2, J2x, J2t, J2u = fJ(X + h / 2 * k1, uj, th)
                    k3, J3x, J3t, J3u = fJ(X + h * (2 * k2 - k1), uj, th)
                    X = X + h / 6 * (k1 + 4 * k2 + k3)
                    if euler:
                        Z = Z + h * dk1
                        continue
                    dk2 = lin(J2x, J2t, J2u, Z + h / 2 * dk1, j)
                    dk3 = lin(J3x, J3t, J3u, Z + h * (2 * dk2 - dk1), j)
                    Z = Z + h / 6 * (dk1 + 4 * dk2 + dk3)
                    continue
                k2, J2x, J2t, J2u = fJ(X + h / 2 * k1, uj, th)
                k3, J3x, J3t, J3u = fJ(X + h / 2 * k2, uj, th)
                k4, J4x, J4t, J4u = fJ(X + h * k3, uj, th)
                X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                if euler:
                    Z = Z + h * dk1
                    continue
                dk2 = lin(J2x, J2t, J2u, Z + h / 2 * dk1, j)
                dk3 = lin(J3x, J3t, J3u, Z + h / 2 * dk2, j)
                dk4 = lin(J4x, J4t, J4u, Z + h * dk3, j)
                Z = Z + h / 6 * (dk1 + 2 * dk2 + 2 * dk3 + dk4)
        return X, Z

    def _tangent_interval(self, M: int, x, Us, Uhs, Ym, th, seed: np.ndarray, euler: bool = False):
        """(z, dz/dw) of one shooting interval of ``M`` samples (:meth:`interval_functions`) through
        :meth:`_tangent_step`; ``seed`` (nx + np, n_dir): d[x; th]/dw."""
        eJ = self._stage("e")
        Z = ca.SX(ca.sparsify(ca.DM(seed[:self.nx])))
        Eth = ca.sparsify(ca.DM(seed[self.nx:]))
        X = x
        es, des = [], []
        for k in range(M):
            e_k, Jex, Jet = eJ(X, Uhs[:, k], Ym[:, k], th)
            es.append(e_k)
            des.append(ca.mtimes(Jex, Z) + ca.mtimes(Jet, Eth))
            X, Z = self._tangent_step(X, Z, Us[:, k], th, Eth, euler=euler)
        return ca.vertcat(X, *es), ca.vertcat(Z, *des)

    def _jac(self, kind: str) -> ca.Function:
        """Per-step Jacobians of the step (``step``: A, B_th, B_u) or of the outputs (``out``: C, D_th,
        D_u), built once and mapped over the samples (two threads)."""
        if kind not in self._jac_fns and kind != "out":
            # the step's Jacobians by the chain rule through its stages (:meth:`_tangent_step`; the
            # same numbers as ``ca.jacobian`` of the step, at about a third of the instructions)
            x, us, th = self._lin_expr[0], self._lin_expr[1], self._lin_expr[2]
            # B_u only along the rotor-speed commands (the first ROTOR_INPUTS inputs of each substep): the only
            # columns the trace's lag directions use; every column of the chain rule is its own product, so the
            # others (A, B_th, these) are the same numbers as with every input, at a fifth fewer directions
            nr = ROTOR_INPUTS
            nx, npar, nuq = self.nx, self.np, (nr * self.q if kind == "step_u" else 0)
            nw = nx + npar + nuq
            Z0 = np.zeros((nx, nw))
            Z0[:, :nx] = np.eye(nx)
            Eth = np.zeros((npar, nw))
            Eth[:, nx:nx + npar] = np.eye(npar)
            Eu = None
            if nuq:
                Eu = []
                for j in range(self.q):
                    e = np.zeros((self.nu, nw))
                    e[np.arange(nr), nx + npar + j * nr + np.arange(nr)] = 1.0
                    Eu.append(ca.sparsify(ca.DM(e)))
            _, Z = self._tangent_step(x, ca.SX(ca.sparsify(ca.DM(Z0))), us, th, ca.sparsify(ca.DM(Eth)), Eu)
            self._jac_fns[kind] = ca.Function(f"jac_{kind}", [x, us, th], [Z[:, :nx], Z[:, nx:nx + npar],
                                                                        Z[:, nx + npar:] if nuq else ca.DM.zeros(nx, 0)])
        if kind not in self._jac_fns:
            x, us, th, X, y = self._lin_expr
            u = self._u_out if kind == "out" else us
            z = y if kind == "out" else X
            # without B_u (kind "step"; only the lag directions of the trace need it) the step Jacobian is
            # a quarter cheaper
            ju = ca.jacobian(z, u) if kind != "step" else ca.DM.zeros(z.shape[0], 0)
            self._jac_fns[kind] = ca.Function(f"jac_{kind}", [x, u, th], [ca.jacobian(z, x), ca.jacobian(z, th), ju])
        return self._jac_fns[kind]

    def jacobians(self, X: np.ndarray, U: np.ndarray, p: np.ndarray, Uh: np.ndarray | None = None,
                  with_u: bool = True) -> tuple:
        """Per-sample Jacobians along a trajectory, each (N, rows, cols): A = dF/dx, B_th = dF/dth,
        B_u = dF/du of the step (inputs ``U``; B_u zero unless ``with_u``, and then only its rotor-speed
        columns, :data:`ROTOR_INPUTS`, the others zero; with native command
        substeps summed over them: the derivative along an input change held over the whole interval)
        and C, D_th, D_u of the outputs (inputs ``Uh``)."""
        N = X.shape[1]
        P = np.tile(np.asarray(p, float)[:, None], (1, N))
        A, Bp, Bu = np_call(_mapped(self._jac("step_u" if with_u else "step"), N), X, U, P)
        if not with_u:
            Bu = np.zeros((self.nx, N * self.nu))
        else:
            # the rotor-speed columns (summed over the native command substeps), the other inputs' zero
            nr = ROTOR_INPUTS
            Bf = np.zeros((self.nx, N, self.nu))
            Bf[:, :, :nr] = Bu.reshape(self.nx, N, self.q, nr).sum(axis=2) if self.q > 1 else Bu.reshape(self.nx, N, nr)
            Bu = Bf.reshape(self.nx, N * self.nu)
        if Uh is None:
            Uh = self.output_inputs_from(U)
        C, Dp, Du = np_call(_mapped(self._jac("out"), N), X, Uh, P)

        def blocks(Mat: np.ndarray, cols: int) -> np.ndarray:
            """(rows, N*cols) horizontally stacked Jacobians -> (N, rows, cols)."""
            return Mat.reshape(Mat.shape[0], N, cols).transpose(1, 0, 2)

        return (blocks(A, self.nx), blocks(Bp, self.np), blocks(Bu, self.nu), blocks(C, self.nx),
                blocks(Dp, self.np), blocks(Du, self.nu))

    def param_jacobians(self, X: np.ndarray, U: np.ndarray, p: np.ndarray, Uh: np.ndarray,
                        cols: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Per-sample Jacobians of the step and of the outputs along a trajectory with respect to the
        active parameters ``cols`` only: (N, nx, k) and (N, ny, k), the B_th and D_th columns of
        :meth:`jacobians` at a fraction of its cost (no state Jacobian)."""
        cols = tuple(int(c) for c in cols)
        key = ("th", cols)
        if key not in self._jac_fns:
            x, us, th, X_, y = self._lin_expr
            ths = ca.vertcat(*[th[c] for c in cols]) if cols else ca.SX(0, 1)
            # the step's columns by the chain rule through its stages (:meth:`_tangent_step`, from a zero
            # state direction), the outputs' by CasADi's jacobian (cheap)
            E = np.zeros((self.np, len(cols)))
            E[list(cols), np.arange(len(cols))] = 1.0
            _, Z = self._tangent_step(x, ca.SX(self.nx, len(cols)), us, th, ca.sparsify(ca.DM(E)))
            self._jac_fns[key] = ca.Function("jac_th", [x, us, self._u_out, th], [Z, ca.jacobian(y, ths)])
        N = X.shape[1]
        P = np.tile(np.asarray(p, float)[:, None], (1, N))
        Bc, Dc = np_call(_mapped(self._jac_fns[key], N), X, U, Uh, P)
        k = len(cols)
        return (Bc.reshape(self.nx, N, k).transpose(1, 0, 2), Dc.reshape(self.ny, N, k).transpose(1, 0, 2))

    def theta(self, p: np.ndarray) -> np.ndarray:
        """Active parameter values taken from a full vector."""
        return np.asarray(p, float)[self.idx]

    def full_p(self, th: np.ndarray) -> np.ndarray:
        """Full parameter vector with the active entries set to ``th``."""
        p = self.p_base.copy()
        p[self.idx] = th
        return p

    # ---- signals -------------------------------------------------------------------------
    def model_inputs(self, data: Dataset) -> np.ndarray:
        """(nu q, N) model inputs of the dynamics: rotor-speed commands held over each interval, tilt
        rates that ramp the tilt between samples. With q native command samples per interval
        (``data.inputs_fine``, a decimated record) each interval stacks the q native inputs, each
        held over dt / q: the commands keep their own timing whatever the fit rate."""
        if self.q > 1:
            q, nu = self.q, self.nu
            if data.input_substeps != q:
                raise DataError(data.source, f"the record has {data.input_substeps} command samples per interval, "
                                             f"the model expects {q}")
            fine = data.inputs_fine
            n_f = fine.shape[1]
            Uf = np.zeros((nu, n_f))
            Uf[:4] = fine[:4]
            Uf[4:, :-1] = np.diff(fine[4:], axis=1) / (self.dt / q)
            U = np.zeros((nu * q, data.n))
            blocks = Uf[:, :n_f - 1].reshape(nu, data.n - 1, q)          # (nu, interval, substep)
            U[:, :-1] = blocks.transpose(2, 0, 1).reshape(q * nu, data.n - 1)
            U[:nu, -1] = Uf[:, -1]
            return U
        U = np.zeros((self.nu, data.n))
        U[:4] = data.inputs[:4] if data.omega_hold is None else data.omega_hold
        U[4:, :-1] = np.diff(data.inputs[4:], axis=1) / self.dt
        return U

    def output_inputs_from(self, U: np.ndarray) -> np.ndarray:
        """(nu, N) the first native input of each stacked step input (the input at the sample)."""
        return U[:self.nu]

    def output_inputs(self, data: Dataset) -> np.ndarray:
        """(nu, N) inputs seen by the outputs at the samples (the sampled rotor-speed commands)."""
        U = self.model_inputs(data)[:self.nu].copy()
        U[:4] = data.inputs[:4]
        return U

    def fixed_mask(self, data: Dataset) -> np.ndarray:
        """(nx,) states known from the commands (tilts without servo lag; servo commands)."""
        m = np.zeros(self.nx, bool)
        if self.lag_servo:
            m[self.i_bcmd] = True
        else:
            m[self.i_beta] = True
        return m

    def data_states(self, data: Dataset) -> np.ndarray:
        """(nx, N) states as far as the data gives them (unmeasured ones zero, actuators = command)."""
        X = np.zeros((self.nx, data.n))
        for c in data.output_names:
            if c in CHANNEL_STATE:
                # yaw continuous (the measured one wraps at +-pi; the model's state does not)
                X[self.model.index(CHANNEL_STATE[c])] = np.unwrap(data.channel(c)) if c == "psi" else data.channel(c)
        X[self.i_beta] = data.inputs[4:]
        if self.lag_servo:
            X[self.i_bcmd] = data.inputs[4:]
        if self.lag_rotor:
            X[self.i_omega] = data.inputs[:4]
        return X

    def measured_state_mask(self, data: Dataset) -> np.ndarray:
        """(nx,) states measured directly by a channel of ``data``."""
        m = np.zeros(self.nx, bool)
        for c in data.output_names:
            if c in CHANNEL_STATE:
                m[self.model.index(CHANNEL_STATE[c])] = True
        return m

    def simulate(self, x0: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Free-run simulation: (nx, N) states at the samples from ``x0``."""
        N = U.shape[1]
        if N not in self._sim_cache:
            self._sim_cache[N] = self.F.mapaccum(N - 1) if N > 1 else None
        X = np.zeros((self.nx, N))
        X[:, 0] = x0
        if N > 1:
            X[:, 1:] = np_call(self._sim_cache[N], x0, U[:, :-1], np.tile(np.asarray(p)[:, None], (1, N - 1)))[0]
        return X

    def outputs(self, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(ny, N) model outputs along a state trajectory."""
        N = X.shape[1]
        return np_call(self.h.map(N), X, U, np.tile(np.asarray(p)[:, None], (1, N)))[0]

    def sensitivities(self, X: np.ndarray, U: np.ndarray, p: np.ndarray, extra_x: np.ndarray | None = None,
                      extra_y: np.ndarray | None = None, reset: dict[int, np.ndarray] | None = None,
                      Uh: np.ndarray | None = None, extra_fn=None, lin: tuple | None = None):
        """Forward sensitivities of the outputs along a trajectory.

        Returns ``(Sy_x0, Sy_p, lin)``: output sensitivities (ny, N, nx) to the initial state and
        (ny, N, np + n_extra) to the parameters (plus extra directions given as per-step state
        increments ``extra_x`` (nx, N, n_extra) and output increments ``extra_y`` (ny, N, n_extra)),
        and the per-step Jacobians. ``reset`` overwrites state-sensitivity rows per extra column
        (used for the servo-lag direction, which shifts the tilt without accumulating). ``lin``:
        the per-step Jacobians of :meth:`jacobians` if already known (e.g. a window of a longer
        trajectory), else they are evaluated here.
        """
        N = X.shape[1]
        nx, npar, ny = self.nx, self.np, self.ny
        if lin is None:
            lin = self.jacobians(X, U, p, Uh, with_u=extra_fn is not None)
        Ab, Bpb, Bub, Cb, Dpb, Dub = lin
        if extra_fn is not None:
            extra_x, extra_y, reset = extra_fn(Bub, Dub)
        ne = 0 if extra_x is None else extra_x.shape[2]
        Z = np.zeros((nx, nx + npar + ne))
        Z[:, :nx] = np.eye(nx)
        Sy = np.zeros((ny, N, nx + npar + ne))
        Ex = None if extra_x is None else (extra_x if reset is None else _mask_reset_all(extra_x, reset))
        for k in range(N):
            if reset is not None:
                for j, rows in reset.items():
                    Z[rows, nx + npar + j] = extra_x[rows, k, j]
            Sy[:, k, :] = Cb[k] @ Z
            Sy[:, k, nx:nx + npar] += Dpb[k]
            if extra_y is not None:
                Sy[:, k, nx + npar:] += extra_y[:, k, :]
            if k < N - 1:
                Zn = Ab[k] @ Z
                Zn[:, nx:nx + npar] += Bpb[k]
                if Ex is not None:
                    Zn[:, nx + npar:] += Ex[:, k, :]
                Z = Zn
        return Sy[:, :, :nx], Sy[:, :, nx:], (Ab, Bpb, Bub, Cb, Dpb, Dub)


#: Discrete models (with their interval and Jacobian functions) kept for reuse across fits.
_DM_CACHE: "OrderedDict[tuple, tuple[VehicleModel, DiscreteModel]]" = OrderedDict()
_DM_CACHE_SIZE = 32


def discrete_model(model: VehicleModel, dt: float, channels: Sequence[str], active: Sequence[str] = (),
                   p_base: np.ndarray | None = None, substeps: int = 1) -> DiscreteModel:
    """A :class:`DiscreteModel`, built once per (model, dt, channels, active parameters, values of
    the other parameters) and reused: fits of the same model structure and free set (the base
    fit, its refits, the initial-state and smoother fits of one parameter vector, the trace's
    sensitivities on every window) share the CasADi functions and their derivatives instead of
    rebuilding the symbolic graphs."""
    active = tuple(active)
    pb = np.asarray(model.p_nominal if p_base is None else p_base, float).copy()
    pb[[model.param_names.index(n) for n in active]] = 0.0      # symbolic there: the value is not used
    key = (id(model), round(float(dt), 12), tuple(channels), active, pb.tobytes(), int(substeps))
    hit = _DM_CACHE.get(key)
    if hit is not None and hit[0] is model:
        _DM_CACHE.move_to_end(key)
        return hit[1]
    dm = DiscreteModel(model, dt, channels, active, pb, substeps)
    _DM_CACHE[key] = (model, dm)
    while len(_DM_CACHE) > _DM_CACHE_SIZE:
        _DM_CACHE.popitem(last=False)
    return dm


def _mask_reset_all(E: np.ndarray, reset: dict[int, np.ndarray]) -> np.ndarray:
    E = E.copy()
    for j, rows in reset.items():
        E[rows, :, j] = 0.0
    return E


# ------------------------------------------------------------------------------------------------
@dataclass
class FitResult:
    """Result of an output-error fit.

    Attributes
    ----------
    p : full parameter vector (physical units) at the estimate
    free : names of the estimated parameters
    estimate, se_gn, se_hac, ci_low, ci_high : per free parameter (95% CI from max(se_gn, se_hac))
    success, status : solver outcome (IPOPT return status)
    cost : whitened sum of squared residuals; n_res : number of residuals
    X : per segment (nx, n) fitted states; residual : per segment (ny, n) whitened residual
    """

    p: np.ndarray
    free: tuple[str, ...]
    estimate: np.ndarray
    se_gn: np.ndarray
    se_hac: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    success: bool
    status: str
    iterations: int
    cost: float
    n_res: int
    X: list[np.ndarray]
    residual: list[np.ndarray]
    segments: list[tuple[int, int]]
    sigma: np.ndarray
    wall_time: float = 0.0
    correlation: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    x0_cols: list[np.ndarray] = field(default_factory=list)

    def as_dict(self) -> dict:
        """JSON-ready summary of the estimates."""
        return {"success": self.success, "status": self.status, "iterations": self.iterations,
                "cost_whitened": self.cost, "n_residuals": self.n_res, "wall_time_s": self.wall_time,
                "parameters": [{"name": n, "estimate": float(e), "se_gauss_newton": float(s1), "se_hac": float(s2),
                                "ci95": [float(lo), float(hi)]}
                               for n, e, s1, s2, lo, hi in zip(self.free, self.estimate, self.se_gn, self.se_hac,
                                                               self.ci_low, self.ci_high)]}


def _intervals(segments: Sequence[tuple[int, int]], M: int) -> tuple[list[tuple[int, int, int]], list[int]]:
    """Split segments into shooting intervals; returns (start sample, node, next node) and node samples."""
    ints, nodes = [], []
    for i0, i1 in segments:
        n = i1 - i0
        n_int = max(1, (n - 1) // M)
        base = len(nodes)
        for j in range(n_int + 1):
            nodes.append(i0 + j * M)
        for j in range(n_int):
            ints.append((i0 + j * M, base + j, base + j + 1))
    return ints, nodes


def _nodes_per_interval(dt: float, n_total: int) -> int:
    return max(2, int(round(0.1 / dt)))


def fit_output_error(model: VehicleModel, data: Dataset, free: Sequence[str], p0: np.ndarray,
                     segments: Sequence[tuple[int, int]], sigma: np.ndarray, X_init: list[np.ndarray] | None = None,
                     max_iter: int = 60, verbose: bool = False, label: str = "fit",
                     soft_gaps: np.ndarray | None = None, covariance: bool = True, solver: str = "gn",
                     stop_above: tuple[int, float] | None = None,
                     bounds: dict[str, tuple[float, float]] | None = None) -> FitResult:
    """Multiple-shooting output-error estimate of ``free`` parameters (and the states).

    Parameters
    ----------
    model : the vehicle model (its structure: lags or not)
    data : the record (all samples; ``segments`` selects the ones fitted)
    free : names of the parameters to estimate (may be empty: then only the states are fitted)
    p0 : initial full parameter vector (the others stay at these values)
    segments : list of (i0, i1) sample ranges fitted (training segments)
    sigma : (ny,) noise standard deviation of each channel (whitening)
    X_init : per segment initial state guesses (nx, n); default from the data. Rows that are NaN
        (states the guess does not know, e.g. a lag state new in an augmented model) are taken from
        the default guess
    soft_gaps : if given, (nx,) standard deviations of a process noise per interval; gaps become
        penalties instead of constraints (a smoother) and no covariance is computed
    max_iter : iteration limit
    verbose : iterations and a summary line on stderr
    solver : ``gn`` (default: sparse Gauss-Newton SQP on the multiple-shooting problem, one
        Jacobian per iteration) or ``ipopt`` (CasADi nlpsol with the Gauss-Newton Hessian as
        ``hess_lag``; same solution, about three times slower)
    stop_above : ``(k, cost)``: stop (status ``Not_Competitive``, not a success) once the fit has run
        ``k`` iterations and its whitened cost is still above ``cost`` (``gn`` only): a fit that only
        matters if it comes near another one's cost (the rival of a screened candidate, see
        ``ident/pipeline.py``) is not run to its iteration limit
    bounds : ``{name: (low, high)}`` in place of the estimator's bounds (:func:`_bounds`) of those parameters (a
        screen held in the plausible range of the base parameters, ``ident/triple.py``)

    Returns
    -------
    FitResult
        ``success`` is False (with IPOPT's status) when the solver did not converge.
    """
    t_start = time.time()
    free = tuple(free)
    p0 = np.asarray(p0, float).copy()
    dm = discrete_model(model, data.dt, data.output_names, free, p0, data.input_substeps)
    idx = dm.idx
    th0 = p0[idx]
    scales = np.array([_scale(n, p0[i]) for n, i in zip(free, idx)])
    M = _nodes_per_interval(dm.dt, data.n)
    ints, nodes = _intervals(segments, M)
    n_nodes, n_int = len(nodes), len(ints)
    nx, ny, nu = dm.nx, dm.ny, dm.nu
    U = dm.model_inputs(data)
    Uh = dm.output_inputs(data)
    Ymeas = data.outputs
    sig = np.asarray(sigma, float)

    Xd = dm.data_states(data)
    if X_init is None:
        X_init = [initial_trajectory(dm, data, th0, s) for s in segments]
    elif any(np.isnan(Xi).any() for Xi in X_init):
        X_init = [np.where(np.isnan(Xi), initial_trajectory(dm, data, th0, s), Xi) if np.isnan(Xi).any() else Xi
                  for Xi, s in zip(X_init, segments)]
    Xfull = Xd.copy()
    for (i0, i1), Xi in zip(segments, X_init):
        Xfull[:, i0:i1] = Xi[:, :i1 - i0]
    W0 = Xfull[:, nodes]

    starts = [s for s, _, _ in ints]
    U_int = np.hstack([U[:, s:s + M] for s in starts])
    Uh_int = np.hstack([Uh[:, s:s + M] for s in starts])
    Y_int = np.hstack([Ymeas[:, s:s + M] for s in starts])
    a_nodes = [a for _, a, _ in ints]
    b_nodes = [b for _, _, b in ints]
    term = [b for b in b_nodes if b not in set(a_nodes)]
    term_samples = [nodes[b] for b in term]
    fixed = dm.fixed_mask(data)
    meas = dm.measured_state_mask(data)
    seg_first = [nodes.index(i0) for i0, _ in segments]
    lbw = -np.inf * np.ones((nx, n_nodes))
    ubw = np.inf * np.ones((nx, n_nodes))
    lbw[fixed] = Xd[fixed][:, nodes]
    ubw[fixed] = Xd[fixed][:, nodes]
    W0[fixed] = Xd[fixed][:, nodes]
    for i in (model.index("x_n"), model.index("y_n")):
        if not meas[i]:
            lbw[i, seg_first] = ubw[i, seg_first] = W0[i, seg_first]
    lbt, ubt = np.zeros(len(free)), np.zeros(len(free))
    for k, (n, i) in enumerate(zip(free, idx)):
        lo, hi = bounds[n] if bounds and n in bounds else _bounds(n, model.p_nominal[i])
        p0[i] = min(max(p0[i], lo), hi)
        th0[k] = p0[i]
        lbt[k] = (lo - p0[i]) / scales[k] if np.isfinite(lo) else -np.inf
        ubt[k] = (hi - p0[i]) / scales[k] if np.isfinite(hi) else np.inf
    if verbose:
        print(f"{label}: output error, {len(free)} parameter(s) {', '.join(free) or '-'}; {n_nodes} nodes x {nx} "
              f"states, {n_int} intervals of {M} samples; "
              f"{'IPOPT (Gauss-Newton Hessian)' if solver == 'ipopt' else 'Gauss-Newton SQP'}", file=sys.stderr)
    if solver == "gn":
        # derivative directions: the states that are not fixed by the commands, and the parameters
        dirs = tuple(int(i) for i in np.nonzero(~fixed)[0])
        fns = dm.interval_functions(M, dirs, n_int, len(term))
        nd = len(dirs)
        sig_int = np.tile(sig, M)[:, None]
        sig_t = sig[:, None]
        if data.mask is not None:
            # each channel is compared at its own (native) samples only: a grid point without a measurement
            # of a channel gets an infinite standard deviation, so its residual and Jacobian rows are zero
            sw = np.where(data.mask, sig[:, None], np.inf)
            sig_int = np.column_stack([sw[:, s:s + M].ravel(order="F") for s in starts])
            sig_t = sw[:, term_samples]
        U_t, Uh_t, Y_t = U[:, term_samples], Uh[:, term_samples], Ymeas[:, term_samples]

        def th_cols(t, n):
            return np.tile((th0 + scales * t)[:, None], (1, n))

        def scale_jac(J, rows, n, w_rows):
            """(rows, n * n_dir) dz/d[x_dirs, th] -> (rows, n, n_dir) whitened, in scaled parameters."""
            J = np.array(J).reshape(rows, n, nd + len(free))
            J[w_rows:] /= (sig_int if w_rows else sig_t)[:, :, None]
            J[:, :, nd:] *= scales
            return J

        def G_eval(Wa, t, approx=False):
            z, J = np_call(fns["Gc" if approx else "G"], Wa, U_int, Uh_int, Y_int, th_cols(t, n_int))
            return z[:nx], z[nx:] / sig_int, scale_jac(J, z.shape[0], n_int, nx)

        def G_val(Wa, t):
            Xe, E = np_call(fns["G0"], Wa, U_int, Uh_int, Y_int, th_cols(t, n_int))
            return Xe, E / sig_int

        def T_eval(Wt, t):
            e, J = np_call(fns["T"], Wt, Uh_t, Y_t, th_cols(t, len(term)))
            return e / sig_t, scale_jac(J, ny, len(term), 0)

        def T_val(Wt, t):
            return np_call(fns["T0"], Wt, Uh_t, Y_t, th_cols(t, len(term)))[0] / sig_t

        sol_W, sol_t, status, success, n_it = _gauss_newton_ms(
            (G_eval, G_val), (T_eval, T_val), dirs, W0, lbw, ubw, lbt, ubt, a_nodes, b_nodes, term, soft_gaps,
            max_iter, verbose, label, model.state_names, approx="Gc" in fns and APPROX_JACOBIAN, stop_above=stop_above)
        return _finish(dm, data, free, idx, th0, scales, sol_W, sol_t, status, success, n_it, nodes, segments,
                       seg_first, U, Uh, Ymeas, sig, soft_gaps, covariance, fixed, t_start, verbose, label)
    if data.mask is not None:
        raise DataError(data.source, "solver 'ipopt' does not take per-channel native samples; use solver 'gn'")
    # IPOPT: one shooting interval as an SX function of (node state, inputs, measurements, scaled params)
    xs, ts = ca.SX.sym("x", nx), ca.SX.sym("t", len(free))
    ths = th0 + scales * ts
    Us, Uhs, Ym = ca.SX.sym("U", nu * dm.q, M), ca.SX.sym("Uh", nu, M), ca.SX.sym("Y", ny, M)
    Xk = xs
    es = []
    for j in range(M):
        es.append(dm.output_error(dm.h(Xk, Uhs[:, j], ths), Ym[:, j]) / sig)
        Xk = dm.F(Xk, Us[:, j], ths)
    e_int = ca.vertcat(*es)
    uu, yy = ca.SX.sym("u", nu), ca.SX.sym("y", ny)
    e_term = (dm.h(xs, uu, ths) - yy) / sig
    F_int = ca.Function("F_int", [xs, Us, Uhs, Ym, ts], [Xk, e_int])
    h_w = ca.Function("h_w", [xs, uu, yy, ts], [e_term])

    Wn = ca.MX.sym("W", nx, n_nodes)
    th = ca.MX.sym("th", len(free))
    Xend, E = F_int.map(n_int)(Wn[:, a_nodes], U_int, Uh_int, Y_int, ca.repmat(th, 1, n_int))
    E_term = ca.vec(h_w.map(len(term))(Wn[:, term], Uh[:, term_samples], Ymeas[:, term_samples],
                                        ca.repmat(th, 1, len(term))))
    gaps = Xend - Wn[:, b_nodes]
    e = ca.vertcat(ca.vec(E), E_term)
    if soft_gaps is not None:
        sg = np.asarray(soft_gaps, float)
        e = ca.vertcat(e, ca.vec(gaps / ca.repmat(ca.DM(sg), 1, n_int)))
        g = ca.MX(0, 1)
    else:
        g = ca.vec(gaps)
    w = ca.vertcat(ca.vec(Wn), th)
    f = 0.5 * ca.dot(e, e)
    J = ca.jacobian(e, w)
    sigma_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", g.shape[0])
    H = sigma_f * ca.triu(ca.mtimes(J.T, J))
    hess = ca.Function("nlp_hess_l", [w, ca.MX(0, 1), sigma_f, lam_g], [H],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    opts = {"hess_lag": hess, "print_time": False,
            "ipopt": {"max_iter": max_iter, "print_level": 5 if verbose else 0, "sb": "yes", "tol": 1e-8,
                      "acceptable_tol": 1e-5, "acceptable_iter": 5, "mu_strategy": "adaptive"}}
    nlp = ca.nlpsol("oe", "ipopt", {"x": w, "f": f, "g": g}, opts)
    lbx = np.concatenate([lbw.ravel(order="F"), lbt])
    ubx = np.concatenate([ubw.ravel(order="F"), ubt])
    x0v = np.clip(np.concatenate([W0.ravel(order="F"), np.zeros(len(free))]), lbx, ubx)
    sol = nlp(x0=x0v, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
    stats = nlp.stats()
    if verbose:
        print(f"{label}: IPOPT time split " + ", ".join(f"{k[7:]} {v:.2f} s" for k, v in stats.items()
                                                      if k.startswith("t_wall_nlp")), file=sys.stderr)
    status = str(stats.get("return_status", "unknown"))
    success = bool(stats.get("success", False)) or status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    wopt = np.array(sol["x"]).ravel()
    Wopt = wopt[:nx * n_nodes].reshape((nx, n_nodes), order="F")
    return _finish(dm, data, free, idx, th0, scales, Wopt, wopt[nx * n_nodes:], status, success,
                   int(stats.get("iter_count", -1)), nodes, segments, seg_first, U, Uh, Ymeas, sig, soft_gaps,
                   covariance, fixed, t_start, verbose, label)


def _finish(dm, data, free, idx, th0, scales, Wopt, t_opt, status, success, n_it, nodes, segments, seg_first,
            U, Uh, Ymeas, sig, soft_gaps, covariance, fixed, t_start, verbose, label) -> FitResult:
    """Trajectories, residuals and covariances at the solution."""
    th_opt = th0 + scales * np.asarray(t_opt)
    p = dm.full_p(th_opt)
    Xs, Rs = [], []
    for (i0, i1), fi in zip(segments, seg_first):
        if soft_gaps is None:
            with np.errstate(all="ignore"):
                Xseg = dm.simulate(Wopt[:, fi], U[:, i0:i1], th_opt)
        else:
            Xseg = _interp_nodes(dm, Wopt, nodes, i0, i1, U, th_opt)
        Xs.append(Xseg)
        Rs.append(wrap_output_error(dm.outputs(Xseg, Uh[:, i0:i1], th_opt) - Ymeas[:, i0:i1], data.output_names)
                  / sig[:, None])
        if data.mask is not None:       # only the measured samples of each channel are residuals
            Rs[-1] = np.where(data.mask[:, i0:i1], Rs[-1], 0.0)
    cost = float(sum(np.sum(r * r) for r in Rs))
    n_res = int(sum(r.size for r in Rs)) if data.mask is None else int(sum(data.mask[:, a:b].sum() for a, b in segments))
    nf = len(free)
    se_gn = np.full(nf, np.nan)
    se_hac = np.full(nf, np.nan)
    corr = np.eye(nf)
    if covariance and soft_gaps is None and nf:
        Jr, rr = [], []
        free_x0 = ~fixed & _affects_outputs(dm, data)
        for (i0, i1), Xseg, R in zip(segments, Xs, Rs):
            with np.errstate(all="ignore"):
                Sx, Sp, _ = dm.sensitivities(Xseg, U[:, i0:i1], th_opt, Uh=Uh[:, i0:i1])
            if data.mask is not None:
                Sx, Sp = Sx * data.mask[:, i0:i1, None], Sp * data.mask[:, i0:i1, None]
            Jr.append((Sx[:, :, free_x0], Sp))
            rr.append(R)
        finite = all(np.all(np.isfinite(a)) for J in Jr for a in J) and all(np.all(np.isfinite(R)) for R in rr)
        if finite:
            try:
                cov_gn, cov_hac = _covariances(Jr, rr, sig, nf, n_res)
            except np.linalg.LinAlgError:
                finite = False
        if finite:
            se_gn = np.sqrt(np.abs(np.diag(cov_gn)))
            se_hac = np.sqrt(np.abs(np.diag(cov_hac)))
            d = se_gn + 1e-300
            corr = cov_gn / np.outer(d, d)
        else:
            # the free run from the fitted initial state diverges: no covariance, and not a success
            success, status = False, "Free_Run_Diverged"
    se = np.fmax(se_gn, se_hac)
    res = FitResult(p=p, free=tuple(free), estimate=th_opt, se_gn=se_gn, se_hac=se_hac, ci_low=th_opt - 1.96 * se,
                    ci_high=th_opt + 1.96 * se, success=success, status=status, iterations=n_it, cost=cost,
                    n_res=n_res, X=Xs, residual=Rs, segments=list(segments), sigma=sig,
                    wall_time=time.time() - t_start, correlation=corr)
    if verbose:
        txt = ", ".join(f"{n} = {v:.4g} +- {1.96 * s:.2g}" for n, v, s in zip(free, th_opt, se))
        print(f"{label}: {status} after {n_it} iterations, whitened cost {cost:.1f} / {n_res} residuals "
              f"({res.wall_time:.1f} s){'; ' + txt if txt else ''}", file=sys.stderr)
    return res


#: Widest band (lower + upper) the banded KKT solve accepts; wider systems go to SuperLU.
_MAX_BAND = 400


def _banded_solve(K, rhs: np.ndarray, order: np.ndarray, n_border: int) -> np.ndarray | None:
    """Exact solve of a sparse system that is banded in ``order`` except for its last ``n_border``
    rows/columns (the parameters): LAPACK banded LU with partial pivoting (``gbsv``) on the banded
    part and a dense Schur complement for the border.

    In the multiple-shooting elimination order (node states in time, each gap right after its
    start node) the KKT matrix of a Gauss-Newton step has a band of about twice the state
    dimension, so the factorization costs O(n band^2): far cheaper than a general sparse LU, and
    exact (partial pivoting, no static-pivot perturbation). Returns None when the system is not
    banded, singular, or the solution's residual is not small (the caller then falls back).
    """
    from scipy.linalg import LinAlgError, solve_banded

    n = K.shape[0]
    n1 = n - n_border
    Kp = K.tocsr()[order][:, order].tocoo()
    Kp.sum_duplicates()
    i, j, v = Kp.row, Kp.col, Kp.data
    a = (i < n1) & (j < n1)
    ia, ja = i[a], j[a]
    if ia.size == 0:
        return None
    kl, ku = int(max(0, np.max(ia - ja))), int(max(0, np.max(ja - ia)))
    if kl + ku > _MAX_BAND:
        return None
    ab = np.zeros((kl + ku + 1, n1))
    ab[ku + ia - ja, ja] = v[a]
    bm = (i < n1) & (j >= n1)
    Bm = np.zeros((n1, n_border))
    Bm[i[bm], j[bm] - n1] = v[bm]
    btm = (i >= n1) & (j < n1)
    Bt = np.zeros((n_border, n1))
    Bt[i[btm] - n1, j[btm]] = v[btm]
    cm = (i >= n1) & (j >= n1)
    Cm = np.zeros((n_border, n_border))
    Cm[i[cm] - n1, j[cm] - n1] = v[cm]
    rp = rhs[order]
    try:
        with np.errstate(all="ignore"):
            Z = solve_banded((kl, ku), ab, np.column_stack([rp[:n1], Bm]), overwrite_ab=True, check_finite=False)
            z1, ZB = Z[:, 0], Z[:, 1:]
            x2 = np.linalg.solve(Cm - Bt @ ZB, rp[n1:] - Bt @ z1) if n_border else np.zeros(0)
            x1 = z1 - ZB @ x2
    except (LinAlgError, ValueError):
        return None
    y = np.empty(n)
    y[order] = np.concatenate([x1, x2])
    if not np.all(np.isfinite(y)):
        return None
    nr = np.linalg.norm(rhs) + 1e-300
    if np.linalg.norm(K @ y - rhs) > 1e-8 * nr:
        return None
    return y


class _BandedKKT:
    """:func:`_banded_solve` for a sequence of systems with the same sparsity (the Gauss-Newton
    iterations of one fit): the scatter of the CSR entries into the banded storage and the border
    blocks is computed once per sparsity pattern, later systems only copy their values."""

    def __init__(self, order: np.ndarray, n_border: int):
        self.order = np.asarray(order)
        self.n = self.order.size
        self.n1 = self.n - n_border
        self.nb = n_border
        self.pos = np.empty(self.n, np.int64)
        self.pos[self.order] = np.arange(self.n)
        self.pattern: tuple | None = None
        self.maps: dict = {}

    def _build(self, K) -> None:
        rows = np.repeat(np.arange(self.n), np.diff(K.indptr))
        Pi, Pj = self.pos[rows], self.pos[K.indices]
        n1 = self.n1
        a = (Pi < n1) & (Pj < n1)
        kl = int(max(0, np.max(Pi[a] - Pj[a]))) if a.any() else 0
        ku = int(max(0, np.max(Pj[a] - Pi[a]))) if a.any() else 0
        self.kl, self.ku = kl, ku
        b = (Pi < n1) & (Pj >= n1)
        bt = (Pi >= n1) & (Pj < n1)
        c = (Pi >= n1) & (Pj >= n1)
        self.maps = {"a": (np.nonzero(a)[0], (ku + Pi[a] - Pj[a]) * n1 + Pj[a]),
                     "b": (np.nonzero(b)[0], Pi[b] * self.nb + (Pj[b] - n1)),
                     "bt": (np.nonzero(bt)[0], (Pi[bt] - n1) * n1 + Pj[bt]),
                     "c": (np.nonzero(c)[0], (Pi[c] - n1) * self.nb + (Pj[c] - n1))}
        self.pattern = (K.indptr.copy(), K.indices.copy())

    def solve(self, K, rhs: np.ndarray) -> np.ndarray | None:
        from scipy.linalg import LinAlgError, solve_banded

        K = K.tocsr()
        if self.pattern is None or not (np.array_equal(self.pattern[0], K.indptr)
                                        and np.array_equal(self.pattern[1], K.indices)):
            self._build(K)
        if self.kl + self.ku > _MAX_BAND:
            return None
        n1, nb = self.n1, self.nb
        ab = np.zeros((self.kl + self.ku + 1) * n1)
        Bm, Bt, Cm = np.zeros(n1 * nb), np.zeros(nb * n1), np.zeros(nb * nb)
        for arr, key in ((ab, "a"), (Bm, "b"), (Bt, "bt"), (Cm, "c")):
            src, dst = self.maps[key]
            arr[dst] = K.data[src]
        ab = ab.reshape(self.kl + self.ku + 1, n1)
        Bm, Bt, Cm = Bm.reshape(n1, nb), Bt.reshape(nb, n1), Cm.reshape(nb, nb)
        rp = rhs[self.order]
        try:
            with np.errstate(all="ignore"):
                Z = solve_banded((self.kl, self.ku), ab, np.column_stack([rp[:n1], Bm]), overwrite_ab=True,
                                 overwrite_b=True, check_finite=False)
                z1, ZB = Z[:, 0], Z[:, 1:]
                x2 = np.linalg.solve(Cm - Bt @ ZB, rp[n1:] - Bt @ z1) if nb else np.zeros(0)
                x1 = z1 - ZB @ x2
        except (LinAlgError, ValueError):
            return None
        y = np.empty(self.n)
        y[self.order] = np.concatenate([x1, x2])
        if not np.all(np.isfinite(y)) or np.linalg.norm(K @ y - rhs) > 1e-8 * (np.linalg.norm(rhs) + 1e-300):
            return None
        return y


def _kkt_solve(K, rhs: np.ndarray, n_primal: int, order: np.ndarray | None = None, tol: float = 1e-6,
               n_border: int | None = None, info: dict | None = None, banded: _BandedKKT | None = None) -> np.ndarray:
    """Solve the sparse KKT system [[H, J^T], [J, 0]] x = rhs.

    With ``order`` and ``n_border`` (the number of trailing entries of ``order`` outside the band:
    the parameters), the exact banded solve :func:`_banded_solve` is tried first; the SuperLU
    paths below are the fallback.

    With ``order`` (a symmetric permutation that puts every gap constraint right after the node
    states it starts from, the parameters last), SuperLU factorizes with static (diagonal) pivots in
    that order: the elimination is the Riccati-like block recursion of multiple shooting, every
    constraint pivot is a negative definite Schur complement, the block-banded sparsity is kept and
    the solve is 10-20x faster than ``spsolve`` with partial pivoting (which fills the band). A
    tiny negative diagonal on the constraint block keeps the static pivots non-zero; iterative
    refinement against the exact matrix brings the relative residual below ``tol`` (else, or with
    ``tol = 0``, ``spsolve`` with partial pivoting: the Gauss-Newton loop asks for that exact solve
    when an inexact step fails the line search near convergence).
    """
    if order is not None and n_border is not None:
        y = banded.solve(K, rhs) if banded is not None else _banded_solve(K, rhs, order, n_border)
        if info is not None:
            info["exact"] = y is not None
        if y is not None:
            return y
    if tol <= 0 and order is not None:
        # exact: threshold pivoting that prefers the diagonal, in the same banded order
        from scipy.sparse.linalg import splu
        try:
            Kp = K.tocsr()[order][:, order].tocsc()
            lu = splu(Kp, permc_spec="NATURAL", diag_pivot_thresh=0.1, options={"SymmetricMode": True})
            y = np.empty_like(rhs)
            y[order] = lu.solve(rhs[order])
            if np.all(np.isfinite(y)) and np.linalg.norm(K @ y - rhs) <= 1e-10 * (np.linalg.norm(rhs) + 1e-300):
                return y
        except RuntimeError:
            pass
    if tol <= 0:
        from scipy.sparse.linalg import spsolve
        return spsolve(K.tocsc(), rhs)
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu, spsolve

    n = K.shape[0]
    scale = float(np.max(np.abs(K.diagonal()[:n_primal]))) if n_primal else 1.0
    reg = np.zeros(n)
    reg[n_primal:] = -1e-14 * max(scale, 1.0)
    try:
        perm = np.arange(n) if order is None else order
        Kp = (K + sp.diags(reg)).tocsr()[perm][:, perm].tocsc()
        lu = splu(Kp, permc_spec="NATURAL" if order is not None else "COLAMD", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})
        Kc = K.tocsr()

        def sol(b):
            y = np.empty_like(b)
            y[perm] = lu.solve(b[perm])
            return y

        x = sol(rhs)
        nr = np.linalg.norm(rhs) + 1e-300
        for _ in range(4):
            res = rhs - Kc @ x
            if not np.all(np.isfinite(res)) or np.linalg.norm(res) <= 1e-11 * nr:
                break
            x = x + sol(res)
        if np.all(np.isfinite(x)) and np.linalg.norm(Kc @ x - rhs) <= tol * nr:
            return x
    except RuntimeError:
        pass
    return spsolve(K.tocsc(), rhs)


#: Wall-clock time (``time.time()``) after which every Gauss-Newton fit stops (status
#: ``Time_Budget_Reached``, not a success); set by :func:`fit_deadline`.
_DEADLINE: list[float | None] = [None]


class fit_deadline:
    """Context manager: fits started inside stop at ``deadline`` (``time.time()`` seconds; None: never)."""

    def __init__(self, deadline: float | None):
        self.deadline, self.prev = deadline, None

    def __enter__(self):
        self.prev = _DEADLINE[0]
        _DEADLINE[0] = self.deadline
        return self

    def __exit__(self, *exc):
        _DEADLINE[0] = self.prev
        return False


class single_blas_thread:
    """Context manager: BLAS/LAPACK (numpy's and scipy's OpenBLAS) on one thread inside (``threadpoolctl``).

    The fits' linear algebra is small (banded KKT solves, 16 x 16 blocks, projections of a few columns): a
    second BLAS thread only spins between calls, and on a 2-core machine it takes the core the mapped CasADi
    evaluations and the fit processes need (base fit of a 60 s record: 13.8-14.1 -> 12.6-12.7 s CPU, the same
    iterations and cost to the last digit). Processes forked inside inherit the setting."""

    def __enter__(self):
        try:
            from threadpoolctl import threadpool_limits
            self._lim = threadpool_limits(limits=1, user_api="blas")
        except ImportError:         # pragma: no cover - a dependency of scikit-learn, declared in pyproject
            self._lim = None
        return self

    def __exit__(self, *exc):
        if self._lim is not None:
            self._lim.restore_original_limits()
        return False


#: Independent fits (the cross-validation folds, the two starts of a refit) run in this many forked
#: processes at once (:func:`parallel_calls`); 1: one after the other in this process.
FIT_WORKERS = 2
_PAR_JOBS: dict = {}
_IN_WORKER = [False]


def _par_child(key: int, i: int):
    _IN_WORKER[0] = True
    fn, args, kw = _PAR_JOBS[key][i]
    c0 = time.process_time()
    out = fn(*args, **kw)
    return out, time.process_time() - c0


class ParallelCalls:
    """:func:`parallel_calls` started now and collected by :meth:`result`, so that the caller can do
    independent work meanwhile (the ranking beside the first screens, ident/pipeline.py). The processes
    are forked here, at once. Serial (the calls run in :meth:`result`) in the cases where
    :func:`parallel_calls` is serial; a pool that cannot start or breaks falls back to serial calls."""

    def __init__(self, jobs: Sequence[tuple], label: str = "", verbose: bool = False, workers: int | None = None,
                 background: bool = False):
        import os

        self.jobs, self.label, self.verbose = list(jobs), label, verbose
        self.ex, self.futs, self.key = None, None, id(self)
        self.t0, self.c0 = time.time(), time.process_time()
        # ``background``: even a single job runs in a process (the caller works meanwhile)
        if FIT_WORKERS < 2 or len(self.jobs) < (1 if background else 2) or _IN_WORKER[0] or not hasattr(os, "fork"):
            return
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.n_proc = min(max(2, FIT_WORKERS if workers is None else int(workers)), len(self.jobs))
        _PAR_JOBS[self.key] = self.jobs
        try:
            self.ex = ProcessPoolExecutor(max_workers=self.n_proc, mp_context=multiprocessing.get_context("fork"))
            self.futs = [self.ex.submit(_par_child, self.key, i) for i in range(len(self.jobs))]
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        if self.verbose:
            print(f"{self.label}: parallel fits failed to run ({exc}); one after the other", file=sys.stderr)
        if self.ex is not None:
            self.ex.shutdown(wait=True, cancel_futures=True)
        self.ex, self.futs = None, None
        _PAR_JOBS.pop(self.key, None)

    def result(self) -> list:
        """The calls' results, in order (waits for the processes)."""
        from concurrent.futures.process import BrokenProcessPool

        if self.futs is not None:
            try:
                got = [f.result() for f in self.futs]
            except (BrokenProcessPool, OSError) as exc:
                self._fail(exc)
            else:
                self.ex.shutdown(wait=True)
                _PAR_JOBS.pop(self.key, None)
                if self.verbose:
                    print(f"{self.label}: {len(self.jobs)} independent fits in {self.n_proc} processes: "
                          f"{time.time() - self.t0:.1f} s wall, CPU per fit " + ", ".join(f"{c:.1f}" for _, c in got)
                          + f" s (this process {time.process_time() - self.c0:.1f} s)", file=sys.stderr)
                return [r for r, _ in got]
        return [fn(*a, **k) for fn, a, k in self.jobs]


def parallel_calls(jobs: Sequence[tuple], label: str = "", verbose: bool = False, workers: int | None = None) -> list:
    """``[fn(*args, **kwargs) for fn, args, kwargs in jobs]``, the calls run at once in up to
    :data:`FIT_WORKERS` forked processes (they inherit every built CasADi function and cache; each
    returns its result by pickling). The calls must be independent and free of side effects the
    caller needs (a worker's caches are not sent back). Serial when there is one job, one worker,
    no ``fork`` on this platform, or inside a worker; a pool that cannot start or breaks falls back
    to serial calls (the same results: the same calls). ``workers``: processes at once instead of
    :data:`FIT_WORKERS` (still serial when that is 1)."""
    return ParallelCalls(jobs, label, verbose, workers).result()


#: Statistical stopping rule of :func:`_gauss_newton_ms`: largest gap [state units] and the cost change,
#: as a fraction of the residual variance per sample, below which the fit has converged.
STOP_GAP = 1e-6
STOP_COST = 1e-3

#: Gauss-Newton directions from the approximate-derivative interval (``DiscreteModel._approx_interval``)
#: until the iterations settle (:data:`APPROX_SWITCH`), then from the exact one to convergence.
APPROX_JACOBIAN = True
#: The approximate phase ends when a step changes the merit by less than this fraction and the gaps
#: are below :data:`APPROX_GAP`, when its line search fails, or after half the iterations.
APPROX_SWITCH = 1e-4
APPROX_GAP = np.inf


def _gauss_newton_ms(G, Gt, dirs, W0, lbw, ubw, lbt, ubt, a_nodes, b_nodes, term, soft_gaps, max_iter, verbose,
                     label, state_names=None, approx: bool = False, stop_above: tuple[int, float] | None = None):
    """Sparse Gauss-Newton SQP for the multiple-shooting least-squares problem.

    min 0.5 ||e(W, t)||^2  s.t.  gaps(W, t) = 0  (or gaps/soft_gaps added to e), fixed states and
    parameter bounds respected. Each iteration solves the equality-constrained linear least-squares
    step through its sparse KKT system, with Levenberg-Marquardt damping and a merit line search.
    ``G = (G_eval, G_val)``: the intervals from their start nodes, with the (whitened) Jacobian
    along the state directions ``dirs`` and the scaled parameters / values only (line search);
    ``Gt``: the same for the terminal nodes' output errors. With ``approx``, ``G(W, t, True)`` gives
    an approximate Jacobian (same values), used for the steps until they settle; the last steps,
    and so the solution, use the exact one (an inexact Jacobian alone would converge to a biased
    point on a large-residual problem: its fixed point solves J_approx^T e = 0).
    """
    import scipy.sparse as sp

    (G, G0), (Gt, Gt0) = G, Gt         # with Jacobians / values only (line search)
    nx, n_nodes = W0.shape
    nt = lbt.size
    n_int = len(a_nodes)
    W = W0.copy()
    t = np.clip(np.zeros(nt), lbt, ubt)
    freeW = ~(lbw == ubw)
    assert not np.any(freeW[np.setdiff1d(np.arange(nx), dirs)]), "a free state without a derivative direction"
    # variable numbering: free node states (column-major), then t
    vid = -np.ones((nx, n_nodes), int)
    vid.T[freeW.T] = np.arange(int(freeW.sum()))
    nw = int(freeW.sum())
    nv = nw + nt
    tcols = np.arange(nw, nv)
    dirs = np.asarray(dirs, int)
    nd = dirs.size

    mode = {"approx": bool(approx)}

    def evaluate(W, t):
        Xe, E, J = G(W[:, a_nodes], t, True) if mode["approx"] else G(W[:, a_nodes], t)
        gaps = Xe - W[:, b_nodes]
        et, Jt = Gt(W[:, term], t)
        return E, J, gaps, et, Jt

    struct: dict = {}

    def _pattern(rows, cols, shape):
        """CSR structure of a Jacobian from its (row, col) entries, once: later iterations only gather
        the values (``perm`` maps the concatenated raw values onto the CSR data array)."""
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        Mx = sp.csr_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)), shape=shape)
        assert Mx.nnz == rows.size        # no duplicate entries
        return (Mx.data.astype(np.int64) - 1), Mx.indices, Mx.indptr, shape

    def _entries(Vn, r_lo, r_hi, row_stride, row_off, k_off, n_blk, n_rows_all):
        """(row, col, flat source index) of the Jacobian entries in rows r_lo..r_hi of a
        (n_rows_all, n_blk, nd + nt) derivative array whose direction k_off + k of block j is the
        variable ``Vn[j, k]`` (-1: fixed, left out); rows numbered row_off + j * row_stride + r."""
        ncol = Vn.shape[1]
        r, j, k = np.nonzero(np.broadcast_to(Vn[None] >= 0, (r_hi - r_lo, n_blk, ncol)))
        src = (r + r_lo) * (n_blk * (nd + nt)) + j * (nd + nt) + k_off + k
        return row_off + j * row_stride + r, Vn[j, k], src

    def _structure(ne_i, ny_t):
        n_term = len(term)
        VA = vid[dirs][:, a_nodes].T                # (n_int, nd) variable of each direction at the start node
        VT = vid[dirs][:, term].T if n_term else np.zeros((0, nd), int)
        VB = vid[:, b_nodes].T
        PT = np.broadcast_to(tcols[None], (n_int, nt))
        PTt = np.broadcast_to(tcols[None], (n_term, nt))
        off = n_int * ne_i
        nr = nx + ne_i
        ex = [_entries(VA, nx, nr, ne_i, 0, 0, n_int, nr), _entries(PT, nx, nr, ne_i, 0, nd, n_int, nr)]
        et_ = [_entries(VT, 0, ny_t, ny_t, off, 0, n_term, ny_t), _entries(PTt, 0, ny_t, ny_t, off, nd, n_term, ny_t)]
        struct["src_e"] = [a[2] for a in ex] + [a[2] for a in et_]
        struct["n_ex"] = len(ex)
        struct["Je"] = _pattern([a[0] for a in ex + et_], [a[1] for a in ex + et_], (off + n_term * ny_t, nv))
        # gap Jacobian: d(Xe_j - W_b)/d(W_a, t); only the kept gap rows, renumbered
        newrow = np.cumsum(keep) - 1
        gx = [_entries(VA, 0, nx, nx, 0, 0, n_int, nr), _entries(PT, 0, nx, nx, 0, nd, n_int, nr)]
        jb, rb = np.nonzero(VB >= 0)
        gm = (jb * nx + rb, VB[jb, rb])
        sel = [keep[a[0]] for a in gx]
        struct["src_g"] = [a[2][m_] for a, m_ in zip(gx, sel)]
        mk = keep[gm[0]]
        struct["n_minus"] = int(mk.sum())
        struct["Jg"] = _pattern([newrow[a[0][m_]] for a, m_ in zip(gx, sel)] + [newrow[gm[0][mk]]],
                                [a[1][m_] for a, m_ in zip(gx, sel)] + [gm[1][mk]], (int(keep.sum()), nv))

    def assemble(ev):
        E, J, gaps, et, Jt = ev
        if not struct:
            _structure(E.shape[0], et.shape[0])
        Jf, Jtf = J.ravel(), Jt.ravel()
        ne = struct["n_ex"]
        ve = np.concatenate([Jf[s_] for s_ in struct["src_e"][:ne]] + [Jtf[s_] for s_ in struct["src_e"][ne:]])
        vg = np.concatenate([Jf[s_] for s_ in struct["src_g"]] + [-np.ones(struct["n_minus"])])
        pe, ie, ptre, she = struct["Je"]
        pg, ig, ptrg, shg = struct["Jg"]
        Je = sp.csr_matrix((ve[pe], ie, ptre), shape=she)
        Jg = sp.csr_matrix((vg[pg], ig, ptrg), shape=shg)
        e = np.concatenate([E.ravel(order="F"), et.ravel(order="F")])
        c = gaps.ravel(order="F")
        return Je, Jg, e, c[keep]

    # gaps of states fixed at the next node (commanded tilts) hold by construction: no constraint
    keep = freeW[:, b_nodes].ravel(order="F")
    # KKT elimination order: node states in time, each gap right after its start node, parameters last
    node_of_var = np.empty(nw)
    node_of_var[vid[freeW]] = np.nonzero(freeW)[1]
    gap_node = np.repeat(np.asarray(a_nodes, float), nx)[keep]
    kkt_order = np.argsort(np.concatenate([2 * node_of_var, np.full(nt, np.inf), 2 * gap_node + 1]), kind="stable")
    sg = None if soft_gaps is None else np.tile(np.asarray(soft_gaps, float), n_int)[keep]
    band = _BandedKKT(kkt_order, nt)
    band_s = _BandedKKT(kkt_order[kkt_order < nv], nt)

    def merit_parts(W, t):
        """Merit terms from a value-only evaluation (no Jacobians: cheap line-search trials).

        A trial step whose states run away gives residuals whose squares overflow: the merit is then
        inf (or nan), which the line search rejects (``np.isfinite``), so the overflow is expected
        here and not reported as a warning."""
        Xe, E = G0(W[:, a_nodes], t)
        gaps = Xe - W[:, b_nodes]
        et = Gt0(W[:, term], t)
        e = np.concatenate([E.ravel(order="F"), et.ravel(order="F")])
        c = gaps.ravel(order="F")[keep]
        with np.errstate(over="ignore", invalid="ignore"):
            if sg is not None:
                return 0.5 * float(e @ e + np.sum((c / sg) ** 2)), 0.0, gaps
            return 0.5 * float(e @ e), float(np.abs(c).sum()), gaps

    f, cv, gaps_now = merit_parts(W, t)
    ev = None
    mu = 1e-6
    rho = 1.0
    status, success = "Maximum_Iterations_Exceeded", False
    it = 0
    exact = False
    info: dict = {}
    dv_prev = None
    for it in range(1, max_iter + 1):
        if _DEADLINE[0] is not None and time.time() > _DEADLINE[0]:
            status = "Time_Budget_Reached"
            break
        kt = 0.0 if exact else 1e-4
        info["exact"] = False
        if ev is None:
            ev = evaluate(W, t)
        Je, Jg, e, c = assemble(ev)
        n_e = e.size
        if sg is not None:
            Jall = sp.vstack([Je, sp.diags(1 / sg) @ Jg]).tocsr()
            eall = np.concatenate([e, c / sg])
            H = (Jall.T @ Jall).tocsc()
            gvec = Jall.T @ eall
            D = H.diagonal() + 1e-12
            dv = _kkt_solve((H + mu * sp.diags(D)).tocsc(), -gvec, nv, kkt_order[kkt_order < nv], kt, nt, info,
                            band_s)
            lam = np.zeros(0)
        else:
            H = (Je.T @ Je).tocsc()
            gvec = Je.T @ e
            D = H.diagonal() + 1e-9 * (H.diagonal().max() + 1)
            K = sp.bmat([[H + mu * sp.diags(D), Jg.T], [Jg, None]], format="csr")
            sol = _kkt_solve(K, -np.concatenate([gvec, c]), nv, kkt_order, kt, nt, info, band)
            dv, lam = sol[:nv], sol[nv:]
            # active bounds: parameters at a bound whose step points outward are held there
            dt_ = dv[nw:]
            act = ((t <= lbt + 1e-12) & (dt_ < 0)) | ((t >= ubt - 1e-12) & (dt_ > 0))
            if np.any(act):
                Dh = D.copy()
                Dh[nw:][act] = 1e12 * (D.max() + 1)
                K = sp.bmat([[H + mu * sp.diags(D) + sp.diags(Dh - D), Jg.T], [Jg, None]], format="csr")
                sol = _kkt_solve(K, -np.concatenate([gvec, c]), nv, kkt_order, kt, nt, info, band)
                dv, lam = sol[:nv], sol[nv:]
            rho = max(rho, 1.5 * float(np.max(np.abs(lam))) if lam.size else 1.0)
        if not np.all(np.isfinite(dv)):
            status = "Linear_Solver_Failed"
            break
        alpha = 1.0
        if dv_prev is not None and dv.size:
            # a step that reverses the previous one (cosine < -0.7) is the oscillation of Gauss-Newton on
            # a large-residual problem (iteration matrix with an eigenvalue near -1): the line search
            # starts from a half step, which cancels that mode instead of bouncing across the valley
            cosang = float(dv @ dv_prev) / (np.linalg.norm(dv) * np.linalg.norm(dv_prev) + 1e-300)
            if cosang < -0.7:
                alpha = 0.5
        phi0 = f + rho * cv
        accepted = False
        for _ in range(12):
            Wn = W.copy()
            Wn[freeW] = W[freeW] + alpha * dv[:nw][vid[freeW]]
            tn = np.clip(t + alpha * dv[nw:], lbt, ubt)
            fn, cvn, evn = merit_parts(Wn, tn)
            if np.isfinite(fn) and fn + rho * cvn <= phi0 - 1e-4 * alpha * max(phi0 - f, 0) or \
                    (np.isfinite(fn) and fn + rho * cvn < phi0):
                accepted = True
                break
            alpha *= 0.5
        if not accepted and mode["approx"]:
            mode["approx"], ev = False, None       # retry this iteration with the exact Jacobian
            continue
        if not accepted and not exact and not info["exact"]:
            exact = True            # retry this iteration with an exact linear solve
            continue
        exact = False
        if not accepted:
            mu = mu * 10 + 1e-4
            if mu > 1e6:
                status = "Line_Search_Failed"
                break
            continue
        df = f - fn
        dv_prev = dv
        W, t, f, cv, gaps_now, ev = Wn, tn, fn, cvn, evn, None
        mu = max(mu / 3, 1e-9) if alpha == 1.0 else mu * 2
        step = float(np.max(np.abs(alpha * dv))) if dv.size else 0.0
        gap_max = float(np.max(np.abs(gaps_now))) if gaps_now.size else 0.0
        if verbose:
            worst = state_names[int(np.argmax(np.max(np.abs(gaps_now), axis=1)))] if state_names and gaps_now.size else ""
            print(f"{label}:   it {it:3d}  cost {2 * f:12.4f}  max gap {gap_max:8.2e} {worst:8s} step {step:8.2e}  "
                  f"alpha {alpha:.3g}{'  (approximate Jacobian)' if mode['approx'] else ''}", file=sys.stderr)
        if stop_above is not None and it >= stop_above[0] and 2 * f > stop_above[1]:
            if verbose:
                print(f"{label}: stopped: cost {2 * f:.1f} after {it} iterations is above {stop_above[1]:.1f}, the "
                      "level it would have to approach to matter", file=sys.stderr)
            status = "Not_Competitive"
            break
        if mode["approx"]:
            if ((sg is not None or gap_max < APPROX_GAP) and abs(df) < APPROX_SWITCH * max(f, 1)) \
                    or it >= max_iter // 2:
                mode["approx"] = False          # the next steps (and the convergence test) with the exact Jacobian
            continue
        if (sg is not None or gap_max < 1e-7) and (abs(df) < 1e-8 * max(f, 1) or step < 1e-9):
            status, success = "Solve_Succeeded", True
            break
        # the statistical stopping rule: gaps closed to well below any sensor noise, and the last step
        # changed the cost by less than STOP_COST x the residual variance per sample (s^2 = 2 f / n): a
        # parameter change below ~0.05 standard errors, which further iterations cannot make matter
        if (sg is not None or gap_max < STOP_GAP) and abs(df) <= STOP_COST * max(1.0, 2 * f / max(n_e, 1)):
            status, success = "Solve_Succeeded", True
            break
    return W, t, status, success, it


def _affects_outputs(dm: DiscreteModel, data: Dataset) -> np.ndarray:
    """States whose initial value influences the outputs (all except unmeasured horizontal position)."""
    m = np.ones(dm.nx, bool)
    meas = dm.measured_state_mask(data)
    for n in ("x_n", "y_n"):
        i = dm.model.index(n)
        m[i] = meas[i]
    return m


def _interp_nodes(dm: DiscreteModel, W: np.ndarray, nodes: list[int], i0: int, i1: int, U: np.ndarray, p: np.ndarray) -> np.ndarray:
    """States at every sample of a soft-gap (smoothed) solution: each interval simulated from its node."""
    X = np.zeros((dm.nx, i1 - i0))
    seg_nodes = [j for j, s in enumerate(nodes) if i0 <= s < i1]
    for a, j in enumerate(seg_nodes):
        s0 = nodes[j]
        s1 = nodes[seg_nodes[a + 1]] if a + 1 < len(seg_nodes) else i1
        s1 = min(s1, i1)
        X[:, s0 - i0:s1 - i0] = dm.simulate(W[:, j], U[:, s0:s1], p) if s1 - s0 > 1 else W[:, [j]]
    return X


def newey_west_bandwidth(g: np.ndarray) -> int:
    """Data-driven Newey-West bandwidth: twice the lag where the scores' autocorrelation falls below 0.1."""
    n = g.shape[0]
    if n < 10:
        return 1
    gc = g - g.mean(axis=0)
    var = np.sum(gc * gc) + 1e-300
    L = 1
    for lag in range(1, n // 4):
        rho = np.sum(gc[lag:] * gc[:-lag]) / var
        if rho < 0.1:
            L = lag
            break
    else:
        L = n // 4
    return int(min(max(2 * L, 3), n // 4))


def hac_covariance(g_list: Sequence[np.ndarray], L: int | None = None) -> np.ndarray:
    """Newey-West long-run covariance sum_k sum_l w_l g_k g_{k-l}^T of score series (n_k, d)."""
    d = g_list[0].shape[1]
    S = np.zeros((d, d))
    for g in g_list:
        Lg = newey_west_bandwidth(g) if L is None else L
        S += g.T @ g
        for lag in range(1, Lg + 1):
            w = 1 - lag / (Lg + 1)
            G = g[lag:].T @ g[:-lag]
            S += w * (G + G.T)
    return S


def _covariances(Jr, rr, sig, n_p: int, n_res: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton and HAC covariance of the parameters with the initial states profiled out."""
    blocks_JTJ = []
    # assemble full J^T J over [x0 of each segment, parameters]
    nx0 = [J[0].shape[2] for J in Jr]
    nt = sum(nx0) + n_p
    JTJ = np.zeros((nt, nt))
    scores = []
    sse, nres = 0.0, 0
    off = 0
    for (Sx, Sp), R, k0 in zip(Jr, rr, nx0):
        ny, N, _ = Sx.shape
        Jseg = np.concatenate([Sx, Sp], axis=2) / sig[:, None, None]
        cols = list(range(off, off + k0)) + list(range(nt - n_p, nt))
        Jm = Jseg.reshape(ny * N, k0 + n_p)
        JTJ[np.ix_(cols, cols)] += Jm.T @ Jm
        gk = np.einsum("ink,in->nk", Jseg, R)      # (N, k0 + n_p) per-sample scores
        gfull = np.zeros((N, nt))
        gfull[:, cols] = gk
        scores.append(gfull)
        sse += float(np.sum(R * R))
        nres += R.size
        off += k0
    s2 = sse / max((nres if n_res is None else n_res) - nt, 1)     # n_res: the measured samples only
    Hinv = np.linalg.pinv(JTJ, rcond=1e-12)
    cov_gn = s2 * Hinv
    Om = hac_covariance(scores)
    cov_hac = Hinv @ Om @ Hinv
    return cov_gn[-n_p:, -n_p:], cov_hac[-n_p:, -n_p:]


def initial_trajectory(dm: DiscreteModel, data: Dataset, th: np.ndarray, seg: tuple[int, int], reset_every: int = 10) -> np.ndarray:
    """State guess for a segment: a simulation re-set to the measured states every ``reset_every`` samples."""
    i0, i1 = seg
    Xd = dm.data_states(data)[:, i0:i1]
    meas = dm.measured_state_mask(data) | dm.fixed_mask(data)
    U = dm.model_inputs(data)[:, i0:i1]
    X = np.zeros_like(Xd)
    x = Xd[:, 0].copy()
    n = i1 - i0
    for k0 in range(0, n, reset_every):
        x[meas] = Xd[meas, k0]
        k1 = min(k0 + reset_every + 1, n)
        Xi = dm.simulate(x, U[:, k0:k1], th)
        X[:, k0:k1] = Xi
        x = Xi[:, -1].copy()
    X[meas] = Xd[meas]
    return X


def simulate_outputs(model: VehicleModel, data: Dataset, p: np.ndarray, x0: np.ndarray,
                     seg: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Free-run states (nx, n) and outputs (ny, n) over a segment from ``x0`` with parameters ``p``."""
    dm = DiscreteModel(model, data.dt, data.output_names, (), p, data.input_substeps)
    i0, i1 = seg
    U = dm.model_inputs(data)[:, i0:i1]
    X = dm.simulate(x0, U, np.zeros(0))
    return X, dm.outputs(X, dm.output_inputs(data)[:, i0:i1], np.zeros(0))


def estimate_initial_state(model: VehicleModel, data: Dataset, p: np.ndarray, seg: tuple[int, int],
                           sigma: np.ndarray, window: float = 2.0) -> np.ndarray:
    """Initial state of a segment by output error on its first ``window`` seconds (parameters fixed)."""
    i0, i1 = seg
    n = min(i1 - i0, max(int(round(window / data.dt)), 20))
    r = fit_output_error(model, data, (), p, [(i0, i0 + n)], sigma, max_iter=40, covariance=False)
    return r.X[0][:, 0]


def smooth_states(model: VehicleModel, data: Dataset, p: np.ndarray, seg: tuple[int, int],
                  sigma: np.ndarray) -> np.ndarray:
    """State estimate at every sample of a segment that follows the data (a smoother).

    Gaps between shooting intervals are penalized with a process noise (not enforced), so the
    states track the measurements even where the model is wrong; used as starting points of
    k-step predictions.

    The process noise (the gap allowed per interval) is what the model's one-interval prediction
    may miss. It is small on position and attitude (0.3 mm, 0.3 mrad), which follow from the
    velocities and rates by exact kinematics whatever the model lacks, and on the body velocities
    (1 mm/s), a tenth of their sensor noise, so that the smoother averages the measurements instead
    of following their noise; the rates get 0.01 rad/s (was 0.03), where a misspecified model's error shows
    first (with 1 or 3 mrad/s the nominal model's k-step error on the surface-loss record rose from
    35 to 40-58 x noise: the states could no longer follow the data). Sized on the exact model's
    0.5 s predictions (no effect injected) over the three depth profiles, where a start-state error
    is all there is (largest channel, the yaw rate; seed 1, 16 s at 25 Hz, held-out part, nominal
    parameters): with the former 3 mm, 3 mrad, 0.01 m/s, 0.03 rad/s it was 1.37 x noise in deep
    water, 5.03 x near the surface (there a rotor's thrust depends on its depth through its
    medium, and the start depth was 1.4 mm off) and 6.88 x through the surface (the start
    velocity); with these 1.16, 1.16 and 1.56 x (IMU + depth: 1.57, 3.41, 9.77 -> 1.11, 1.26, 1.92).
    """
    sg = np.full(model.nx, 1e-3)
    for i, n in enumerate(model.state_names):
        if n in ("x_n", "y_n", "z_n", "phi", "theta", "psi"):
            sg[i] = 3e-4
        elif n in ("u", "v", "w"):
            sg[i] = 1e-3
        elif n in ("p", "q", "r"):
            sg[i] = 0.01
        elif n.startswith("omega_"):
            # rotor speeds follow their commands through the lag; a large process noise here lets the
            # smoother trade yaw-rate noise for rotor-speed jumps (the tangential thrust of the tilted
            # rotors makes yaw very sensitive to them): with 1 rad/s per interval the exact first-order
            # model's k-step error was 2.8 x noise instead of 1.6
            sg[i] = 0.05
    key = _smooth_key(data, seg)
    prev = _SMOOTH_CACHE.get(key)
    X_init = None
    if prev is not None:
        names, Xp = prev
        X_init = np.full((model.nx, Xp.shape[1]), np.nan)
        for i, n in enumerate(model.state_names):
            if n in names:
                X_init[i] = Xp[list(names).index(n)]
    r = fit_output_error(model, data, (), p, [seg], sigma, max_iter=40, covariance=False, soft_gaps=sg,
                         X_init=None if X_init is None else [X_init])
    if np.all(np.isfinite(r.X[0])):
        _SMOOTH_CACHE[key] = (tuple(model.state_names), r.X[0])
        while len(_SMOOTH_CACHE) > 16:
            _SMOOTH_CACHE.pop(next(iter(_SMOOTH_CACHE)))
    return r.X[0]


#: The last smoothed states per record segment ({key: (state names, (nx, n) states)}): the next
#: smoother of the same segment (another model or parameter vector: the error table of each refit,
#: discovery's regression) starts there instead of at a guess from the data. Only the start of the
#: iterations depends on it (the soft-gap problem is solved to the same tolerance); it saves most of
#: the smoother's Gauss-Newton iterations.
_SMOOTH_CACHE: dict = {}


def _smooth_key(data: Dataset, seg: tuple[int, int]) -> tuple:
    """Key of a record segment by content (a hash of its samples, not the object's identity)."""
    import hashlib

    i0, i1 = seg
    h = hashlib.blake2b(np.ascontiguousarray(data.outputs[:, i0:i1]).tobytes(), digest_size=16)
    h.update(np.ascontiguousarray(data.inputs[:, i0:i1]).tobytes())
    return (h.hexdigest(), int(i0), int(i1), tuple(data.output_names), round(float(data.dt), 12), data.input_substeps)


def fit_equation_error(model: VehicleModel, data: Dataset, free: Sequence[str], p0: np.ndarray,
                       segments: Sequence[tuple[int, int]], iters: int = 5) -> np.ndarray:
    """Equation-error least squares on full-state data: accelerations from smoothed derivatives.

    Regresses Savitzky-Golay derivatives of the measured body velocities and rates on the
    parametric model (Gauss-Newton on ``M (nu_dot_meas - f_nu(x, u, p))``). Only for full-state
    data; returns the updated full parameter vector (a starting point for output error).
    """
    from scipy.signal import savgol_filter

    if data.sensor_set != "full_state":
        return np.asarray(p0, float).copy()
    dm = DiscreteModel(model, data.dt, ())
    p = np.asarray(p0, float).copy()
    if dm.lag_rotor or dm.lag_servo:
        return p
    idx = [model.param_names.index(n) for n in free]
    if not idx:
        return p
    xs, us, ps = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("p", model.np)
    nud = model.f_p(xs, us, ps)[6:12]
    Fn = ca.Function("EE", [xs, us, ps], [nud, ca.jacobian(nud, ps)[:, idx]])
    rows_r, rows_J = [], []
    Mdiag = np.sqrt(np.diag(np.array(model.terms["M"](model.state_vector(z_n=1.0)))))
    segs_data = []
    for i0, i1 in segments:
        n = i1 - i0
        win = min(max(2 * (int(0.15 / data.dt) // 2) + 1, 7), n - (1 - n % 2))
        if win < 5:
            continue
        X = dm.data_states(data)[:, i0:i1]
        X[6:12] = savgol_filter(X[6:12], win, 3, axis=1)
        NUD = savgol_filter(dm.data_states(data)[6:12, i0:i1], win, 3, deriv=1, delta=data.dt, axis=1)
        U = dm.model_inputs(data)[:, i0:i1]
        segs_data.append((X, U, NUD))
    if not segs_data:
        return p
    for _ in range(iters):
        rows_r, rows_J = [], []
        for X, U, NUD in segs_data:
            N = X.shape[1]
            r, J = Fn.map(N)(X, U, np.tile(p[:, None], (1, N)))
            r = (np.array(r) - NUD) * Mdiag[:, None]
            J = np.array(J).reshape(6, N, len(idx)) * Mdiag[:, None, None]
            rows_r.append(r.ravel())
            rows_J.append(J.reshape(6 * N, len(idx)))
        Jm, rv = np.vstack(rows_J), np.concatenate(rows_r)
        colscale = np.linalg.norm(Jm, axis=0) + 1e-300
        step = np.linalg.lstsq(Jm / colscale, -rv, rcond=1e-10)[0] / colscale
        p[idx] += step
        for k, (n, i) in enumerate(zip(free, idx)):
            lo, hi = _bounds(n, model.p_nominal[i])
            p[i] = min(max(p[i], lo), hi)
        if np.max(np.abs(step)) < 1e-10:
            break
    return p


def _rk_state_step(f: ca.Function, X: ca.MX, k1: ca.MX, u: ca.MX, th: ca.MX, hp: ca.MX, h: float,
                   rk3: bool) -> ca.MX:
    """One explicit Runge-Kutta substep of the state alone (Kutta's RK3 or the classic RK4) from the
    first stage ``k1 = f(X, u, th, hp)``: the compiled intervals' values and Euler-sensitivity forms."""
    if rk3:
        k2 = f(X + h / 2 * k1, u, th, hp)
        k3 = f(X + h * (2 * k2 - k1), u, th, hp)
        return X + h / 6 * (k1 + 4 * k2 + k3)
    k2 = f(X + h / 2 * k1, u, th, hp)
    k3 = f(X + h / 2 * k2, u, th, hp)
    k4 = f(X + h * k3, u, th, hp)
    return X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
