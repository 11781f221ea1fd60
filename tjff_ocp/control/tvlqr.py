"""Time-varying LQR along a planned trajectory (finite-horizon Riccati on the linearization).

Given a reference (t, x_ref(t), u_ref(t)) that satisfies x_ref' = f(x_ref, u_ref), the deviation
dynamics are linearized along it, d(dx)/dt = A(t) dx + B(t) du with A, B the exact CasADi Jacobians,
and the finite-horizon cost

    dx(T)' Q_f dx(T) + integral_0^T (dx' Q dx + du' R du) dt

is minimised by du = -K(t) dx, K = R^-1 B' P, with P from the Riccati differential equation
integrated backward from P(T) = Q_f::

    -dP/dt = A' P + P A - P B R^-1 B' P + Q

(Anderson and Moore, *Optimal Control: Linear Quadratic Methods*, ch. 3; Drake's
``FiniteHorizonLinearQuadraticRegulator`` does the same). python-control has no time-varying LQR.
The reference is taken as arrays (or callables sampled on a grid) so that any planner's solution
can be tracked, e.g. ``Reference(sol.t, sol.x, sol.u)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp

from tjff_ocp.control.closed_loop import LinearFeedback
from tjff_ocp.control.linearize import jacobian_functions, linearize
from tjff_ocp.control.lqr import design_lqr
from tjff_ocp.errors import SolveError
from tjff_ocp.model.vehicle import VehicleModel

__all__ = ["Reference", "TvlqrGains", "tvlqr", "tracking_law", "smooth_move_reference", "reference_from_solution"]


def _interp_rows(t_grid: np.ndarray, values: np.ndarray, t: float) -> np.ndarray:
    """Linear interpolation of each row of ``values`` (n, N) at time t (held beyond the ends)."""
    t = min(max(t, t_grid[0]), t_grid[-1])
    k = int(np.clip(np.searchsorted(t_grid, t) - 1, 0, t_grid.size - 2))
    s = (t - t_grid[k]) / (t_grid[k + 1] - t_grid[k])
    return (1 - s) * values[..., k] + s * values[..., k + 1]


@dataclass(frozen=True)
class Reference:
    """A planned trajectory sampled on a time grid.

    Attributes
    ----------
    t : (N,) strictly increasing times [s]
    x : (nx, N) states
    u : (nu, N) inputs
    u_lb, u_ub : optional (nu, N) input bounds along the trajectory (e.g. each phase's gear range),
        held from each sample to the next; used as the tracking law's saturation by default
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_lb: np.ndarray | None = None
    u_ub: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, float)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("reference times must be a strictly increasing 1-D array of >= 2 samples")
        if np.asarray(self.x).shape[1] != t.size or np.asarray(self.u).shape[1] != t.size:
            raise ValueError(f"reference x and u must be (n, {t.size}) arrays (signals by samples)")

    @classmethod
    def from_callables(cls, t: np.ndarray, x_fun: Callable[[float], np.ndarray],
                       u_fun: Callable[[float], np.ndarray]) -> "Reference":
        """Sample callables ``x(t)``, ``u(t)`` (e.g. a collocation solution's interpolants) on ``t``."""
        t = np.asarray(t, float)
        return cls(t, np.array([np.ravel(x_fun(ti)) for ti in t]).T, np.array([np.ravel(u_fun(ti)) for ti in t]).T)

    def x_at(self, t: float) -> np.ndarray:
        """Reference state at t (linear interpolation, held beyond the ends)."""
        return _interp_rows(self.t, self.x, t)

    def u_at(self, t: float) -> np.ndarray:
        """Reference input at t (linear interpolation, held beyond the ends)."""
        return _interp_rows(self.t, self.u, t)

    def _held(self, values: np.ndarray, t: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 1))
        return values[:, k]

    def lower_bound_at(self, t: float) -> np.ndarray:
        """Input lower bound at t (sample-and-hold of ``u_lb``)."""
        if self.u_lb is None:
            raise ValueError("this reference carries no input bounds")
        return self._held(self.u_lb, t)

    def upper_bound_at(self, t: float) -> np.ndarray:
        """Input upper bound at t (sample-and-hold of ``u_ub``)."""
        if self.u_ub is None:
            raise ValueError("this reference carries no input bounds")
        return self._held(self.u_ub, t)


@dataclass(frozen=True)
class TvlqrGains:
    """Time-varying gains on the reference grid.

    Attributes
    ----------
    t : (N,) times [s]
    K : (nu, nx, N) gains, du = -K(t) dx
    P : (nx, nx, N) Riccati solution
    A, B : (nx, nx, N), (nx, nu, N) linearization along the reference
    n_steps : integrator steps of the backward Riccati solve
    """

    t: np.ndarray
    K: np.ndarray
    P: np.ndarray
    A: np.ndarray
    B: np.ndarray
    n_steps: int

    def K_at(self, t: float) -> np.ndarray:
        """Gain at time t (linear interpolation, held beyond the ends)."""
        return _interp_rows(self.t, self.K, t)


def tvlqr(model: VehicleModel, ref: Reference, Q: np.ndarray, R: np.ndarray, Qf: np.ndarray | None = None,
          rtol: float = 1e-6, atol: float = 1e-9) -> TvlqrGains:
    """Finite-horizon LQR gains along a reference trajectory.

    Parameters
    ----------
    model : the (nominal) model the reference was planned with
    ref : the reference trajectory
    Q : (nx, nx) PSD state weight, R : (nu, nu) PD input weight
    Qf : (nx, nx) terminal weight; default: the infinite-horizon LQR cost-to-go at the final
        reference point if it is stabilizable there, else ``Q``
    rtol, atol : tolerances of the backward Riccati integration (relative to max |Qf|)

    Returns
    -------
    TvlqrGains

    Raises
    ------
    SolveError
        if the Riccati integration fails or P becomes non-finite.
    """
    nx, nu = model.nx, model.nu
    Q, R = np.asarray(Q, float), np.asarray(R, float)
    t = np.asarray(ref.t, float)
    N = t.size
    jac = jacobian_functions(model)
    AB = jac.map(N)(ref.x, ref.u)
    A = np.array(AB[0]).reshape(nx, N, nx).transpose(0, 2, 1)   # (nx, nx, N)
    B = np.array(AB[1]).reshape(nx, N, nu).transpose(0, 2, 1)   # (nx, nu, N)
    if Qf is None:
        try:
            Qf = design_lqr(linearize(model, ref.x[:, -1], ref.u[:, -1], jac), Q, R).S
        except SolveError:
            Qf = Q
    Qf = np.asarray(Qf, float)
    Rinv = np.linalg.inv(R)
    scale = max(np.abs(Qf).max(), np.abs(Q).max(), 1e-12)

    def rhs(s: float, p: np.ndarray) -> np.ndarray:
        # s = T - t: integrate dP/ds = A'P + PA - P B R^-1 B' P + Q forward in s
        tt = t[-1] - s
        Ak, Bk = _interp_rows(t, A, tt), _interp_rows(t, B, tt)
        P = p.reshape(nx, nx)
        PB = P @ Bk
        dP = Ak.T @ P + P @ Ak - PB @ Rinv @ PB.T + Q
        return ((dP + dP.T) / 2).ravel()

    sol = solve_ivp(rhs, (0.0, t[-1] - t[0]), Qf.ravel(), method="RK45", t_eval=(t[-1] - t)[::-1],
                    rtol=rtol, atol=atol * scale)
    if not sol.success or sol.y.shape[1] != N or not np.all(np.isfinite(sol.y)):
        raise SolveError(f"TVLQR backward Riccati integration failed: {sol.message}")
    P = sol.y[:, ::-1].reshape(nx, nx, N)
    K = np.einsum("ij,kjn,kln->iln", Rinv, B, P)   # R^-1 B' P for each sample
    return TvlqrGains(t=t, K=K, P=P, A=A, B=B, n_steps=int(sol.nfev))


def tracking_law(ref: Reference, gains: TvlqrGains, u_min: np.ndarray | Callable[[float], np.ndarray] | None = None,
                 u_max: np.ndarray | Callable[[float], np.ndarray] | None = None) -> LinearFeedback:
    """The saturated TVLQR tracking law u = sat(u_ref(t) - K(t) (x - x_ref(t))).

    ``u_min``, ``u_max``: constant (nu,) bounds or callables of t; default the reference's own
    bounds (``ref.u_lb``, ``ref.u_ub``).
    """
    lo = ref.lower_bound_at if u_min is None else u_min
    hi = ref.upper_bound_at if u_max is None else u_max
    return LinearFeedback(ref.x_at, ref.u_at, gains.K_at, lo, hi)


def smooth_move_reference(model: VehicleModel, x_trim: np.ndarray, u_trim: np.ndarray, K: np.ndarray,
                          move: dict[str, float], duration: float, u_min: np.ndarray, u_max: np.ndarray,
                          n_points: int = 401) -> Reference:
    """A dynamically consistent reference maneuver: the nominal closed loop following a smooth
    (quintic, zero end velocity and acceleration) set-point move from the trim.

    The recorded (x(t), u(t)) satisfies the nominal dynamics, so replaying u(t) open loop on the
    nominal model reproduces x(t); it stands in for a planner's solution when none is at hand.

    Parameters
    ----------
    model : the nominal model
    x_trim, u_trim, K : a trim and an LQR gain about it
    move : set-point change per state name (SI), e.g. ``{"x_n": 1.0, "z_n": 0.5}``
    duration : length of the move [s] (the reference lasts 1.5 x duration, ending near the new trim)
    u_min, u_max : input saturation
    n_points : samples of the reference

    Returns
    -------
    Reference
    """
    from tjff_ocp.simulate import simulate   # local: simulate is only needed for this helper

    dx = np.zeros(model.nx)
    for name, v in move.items():
        dx[model.state_names.index(name)] = v

    def setpoint(t: float) -> np.ndarray:
        s = min(max(t / duration, 0.0), 1.0)
        return x_trim + (10 * s**3 - 15 * s**4 + 6 * s**5) * dx

    def law(t: float, x: np.ndarray) -> np.ndarray:
        return np.clip(u_trim - K @ (x - setpoint(t)), u_min, u_max)

    tg = np.linspace(0.0, 1.5 * duration, n_points)
    res = simulate(model, x_trim, law, tg)
    if not res.success:
        raise SolveError(f"reference maneuver simulation failed: {res.message}")
    return Reference(res.t, res.x, res.u)


def reference_from_solution(sol, params, points_per_interval: int = 4) -> Reference:
    """A TVLQR reference from an OCP solution.

    Every phase is sampled on a uniform sub-grid (a phase joint once, as the previous phase's end)
    with the model's own interpolation (``PhaseSolution.sample``); the saturation is each phase
    gear's full rotor-speed range (the plan itself keeps a margin) and the phase's other input bounds.

    Parameters
    ----------
    sol : a :class:`tjff_ocp.ocp.Solution`
    params : the vehicle parameters (their gears' ranges)
    points_per_interval : samples per collocation interval
    """
    ts, xs, us, lbs, ubs = [], [], [], [], []
    for k, ph in enumerate(sol.phases):
        t, xu = ph.sample(None, grid="uniform", refine=points_per_interval)
        if k > 0:                       # the joint belongs to the previous phase's end
            t, xu = t[1:], xu[:, 1:]
        nx = len(ph.state_names)
        ts.append(t)
        xs.append(xu[:nx])
        us.append(xu[nx:])
        gear = params.thruster_air if ph.u_ub[0] > params.thruster_water.omega_max else params.thruster_water
        lb, ub = ph.u_lb.copy(), ph.u_ub.copy()
        lb[:4], ub[:4] = gear.omega_min, gear.omega_max
        lbs.append(np.repeat(lb[:, None], t.size, 1))
        ubs.append(np.repeat(ub[:, None], t.size, 1))
    return Reference(np.concatenate(ts), np.hstack(xs), np.hstack(us), np.hstack(lbs), np.hstack(ubs))
