"""Simulation of a model under given controls with an accurate adaptive integrator.

Integration lives here, never in the model. Controls are either samples on the time grid (held
constant over each interval, ``interp='zoh'``, or linearly interpolated, ``interp='linear'``) or a
feedback law ``u(t, x)``. The integrator is SciPy's DOP853 (8th-order Dormand-Prince) with tight
tolerances, restarted at every control sample for zero-order hold so that no step straddles a
discontinuity.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from tjff_ocp.errors import SimulationError
from tjff_ocp.limits import check_samples
from tjff_ocp.model.vehicle import VehicleModel
from tjff_ocp.results import write_csv

__all__ = ["simulate", "SimulationResult"]

ControlLaw = Callable[[float, np.ndarray], np.ndarray]


@dataclass
class SimulationResult:
    """Named time series of a simulation.

    Attributes
    ----------
    t : (N,) time [s]
    x : (nx, N) states at ``t``
    u : (nu, N) inputs applied at ``t``
    state_names, state_units, input_names, input_units : signal names and units
    success : whether the integration reached the final time with finite states
    message : the integrator's message, or what went wrong
    nfev : number of right-hand-side evaluations
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    success: bool
    message: str
    nfev: int = 0
    outputs: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        """A state, input or stored output series by name."""
        if name in self.state_names:
            return self.x[self.state_names.index(name)]
        if name in self.input_names:
            return self.u[self.input_names.index(name)]
        if name in self.outputs:
            return self.outputs[name]
        raise KeyError(f"unknown series '{name}'")

    def to_csv(self, path: str | Path) -> Path:
        """Write ``t``, all states and inputs to CSV with units in the header."""
        cols: dict[str, tuple[str, np.ndarray]] = {"t": ("s", self.t)}
        for n, un, row in zip(self.state_names, self.state_units, self.x):
            cols[n] = (un, row)
        for n, un, row in zip(self.input_names, self.input_units, self.u):
            cols[n] = (un, row)
        return write_csv(path, cols)


def simulate(model: VehicleModel, x0: np.ndarray, controls: np.ndarray | ControlLaw, t_grid: np.ndarray,
             interp: str = "zoh", rtol: float = 1e-9, atol: float = 1e-11, p: np.ndarray | None = None,
             outputs: tuple[str, ...] = (), max_nfev: int | None = None) -> SimulationResult:
    """Integrate ``x_dot = f(x, u)`` from ``x0`` over ``t_grid``.

    Parameters
    ----------
    model : the vehicle model (its ``f`` or, with ``p``, ``f_p``)
    x0 : (nx,) initial state
    controls : (nu, N) samples on ``t_grid`` (``interp`` 'zoh' or 'linear'), or a callable
        ``u(t, x) -> (nu,)`` evaluated continuously (feedback)
    t_grid : (N,) strictly increasing output times [s]
    rtol, atol : integrator tolerances
    p : optional parameter vector for ``model.f_p``
    outputs : names of model outputs to evaluate along the solution (stored in ``.outputs``)
    max_nfev : most right-hand-side evaluations before the run stops unsuccessfully (default
        ``max(200000, 4000 * N)``): absurd inputs end with a named message instead of a hang

    Returns
    -------
    SimulationResult
        ``success`` is False (with ``message``) if the integrator failed or the state became
        non-finite; the series then stop at the last good time.
    """
    t_grid = np.asarray(t_grid, dtype=float)
    x0 = np.asarray(x0, dtype=float).ravel()
    if x0.size != model.nx:
        raise ValueError(f"x0 has {x0.size} entries, the model has {model.nx} states")
    if t_grid.ndim != 1 or t_grid.size < 2 or np.any(np.diff(t_grid) <= 0):
        raise ValueError("t_grid must be a strictly increasing 1-D array of at least 2 times")
    # input guards: stop at once with a named error instead of integrating NaN or for hours
    if not np.all(np.isfinite(x0)):
        bad = int(np.flatnonzero(~np.isfinite(x0))[0])
        raise SimulationError(f"initial state {model.state_names[bad]} = {x0[bad]} is not finite")
    if not np.all(np.isfinite(t_grid)):
        raise SimulationError("the time grid is not finite")
    too_long = check_samples(t_grid.size, f"a time grid of {t_grid.size} points")
    if too_long:
        raise SimulationError(too_long)
    if not callable(controls):
        Uc0 = np.asarray(controls, dtype=float)
        if Uc0.size and not np.all(np.isfinite(Uc0)):
            row, col = (int(v[0]) for v in np.nonzero(~np.isfinite(Uc0)))
            name = model.input_names[row] if row < len(model.input_names) else f"input {row}"
            raise SimulationError(f"control {name} = {Uc0[row, col]} at t = {t_grid[min(col, t_grid.size - 1)]:g} s "
                                  "is not finite")
    budget = max_nfev if max_nfev is not None else max(200_000, 4_000 * t_grid.size)
    calls = [0]
    raw = model.f if p is None else ca.Function("f_fixed", [model.x_sym, model.u_sym],
                                                [model.f_p(model.x_sym, model.u_sym, np.asarray(p, float))])

    def fun(x, u):  # counts evaluations: a stiff or absurd input stops instead of hanging
        calls[0] += 1
        if calls[0] > budget:
            raise _TooManyEvaluations()
        return raw(x, u)

    N = t_grid.size
    X = np.full((model.nx, N), np.nan)
    U = np.full((model.nu, N), np.nan)
    X[:, 0] = x0
    nfev = 0
    success, message = True, "reached final time"

    try:
        X, U, nfev, success, message = _integrate(fun, model, x0, controls, t_grid, interp, rtol, atol, X, U)
    except _TooManyEvaluations:
        k = int(np.flatnonzero(np.all(np.isfinite(X), axis=0))[-1])
        success, message = False, (f"stopped after {budget} model evaluations at t = {t_grid[k]:.4g} s (the dynamics "
                                   "are too stiff for these inputs: absurd rotor speeds or states?)")
        nfev = calls[0]
    if success and not np.all(np.isfinite(X)):
        success, message = False, "state became non-finite"
    res = SimulationResult(t_grid, X, U, model.state_names, model.state_units, model.input_names,
                           model.input_units, success, message, nfev)
    for name in outputs:
        fo = model.output(name)
        vals = [np.asarray(fo(X[:, i], U[:, i])).ravel() for i in range(N)]
        res.outputs[name] = np.array(vals).T
    return res


class _TooManyEvaluations(Exception):
    """The right-hand-side evaluation budget of :func:`simulate` ran out."""


def _integrate(fun, model, x0, controls, t_grid, interp, rtol, atol, X, U):  # type: ignore[no-untyped-def]
    """The integration loops of :func:`simulate` (fills ``X`` and ``U`` in place)."""
    N = t_grid.size
    nfev = 0
    success, message = True, "reached final time"
    if callable(controls):
        law = controls

        def rhs(t, x):
            return np.asarray(fun(x, law(t, x))).ravel()

        sol = solve_ivp(rhs, (t_grid[0], t_grid[-1]), x0, method="DOP853", t_eval=t_grid, rtol=rtol, atol=atol)
        nfev = sol.nfev
        k = sol.y.shape[1]
        X[:, :k] = sol.y
        for i in range(k):
            U[:, i] = np.asarray(law(t_grid[i], X[:, i])).ravel()
        if not sol.success or k < N:
            success, message = False, f"integrator stopped at t = {sol.t[-1] if k else t_grid[0]:.4g} s: {sol.message}"
    else:
        Uc = np.asarray(controls, dtype=float)
        if Uc.shape != (model.nu, N):
            raise ValueError(f"controls must have shape ({model.nu}, {N}) (n_inputs, n_times), got {Uc.shape}")
        if interp not in ("zoh", "linear"):
            raise ValueError("interp must be 'zoh' or 'linear'")
        U[:] = Uc
        x = x0
        for i in range(N - 1):
            t0, t1 = t_grid[i], t_grid[i + 1]
            if interp == "zoh":
                ui = Uc[:, i]

                def rhs(t, x, ui=ui):
                    return np.asarray(fun(x, ui)).ravel()
            else:
                ua, ub = Uc[:, i], Uc[:, i + 1]

                def rhs(t, x, ua=ua, ub=ub, t0=t0, t1=t1):
                    s = (t - t0) / (t1 - t0)
                    return np.asarray(fun(x, (1 - s) * ua + s * ub)).ravel()
            sol = solve_ivp(rhs, (t0, t1), x, method="DOP853", rtol=rtol, atol=atol)
            nfev += sol.nfev
            if not sol.success:
                success, message = False, f"integrator failed at t = {t0:.4g} s: {sol.message}"
                break
            x = sol.y[:, -1]
            if not np.all(np.isfinite(x)):
                success, message = False, f"state became non-finite at t = {t1:.4g} s"
                break
            X[:, i + 1] = x
    return X, U, nfev, success, message
