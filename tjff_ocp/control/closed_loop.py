"""Nonlinear closed-loop simulation of the LQR with actuator saturation, and the perturbation it
tolerates.

The controller is u = sat(u* - K (x - x*)) with the rotor speeds clipped to the gear's range and the
tilt rates to +-tilt_rate_max; the plant is the full nonlinear model, integrated by
:func:`tjff_ocp.simulate.simulate`. A run *converges* if it reaches the final time and every state
ends within ``settle_fraction`` of its maximum acceptable deviation from the trim. The tolerated
perturbation is found by bisection on the scale s of a perturbation direction d (x0 = x* + s d).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from tjff_ocp.control.trim import Trim
from tjff_ocp.model.vehicle import VehicleModel
from tjff_ocp.simulate import SimulationResult, simulate

__all__ = ["saturation_bounds", "LinearFeedback", "simulate_closed_loop", "converged", "ToleranceResult",
           "perturbation_tolerance"]


def saturation_bounds(model: VehicleModel, omega_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Input bounds (u_min, u_max): rotor speeds in ``omega_range``, tilt rates within +-tilt_rate_max."""
    r = model.params.tilt_rate_max
    lo = np.array([omega_range[0]] * 4 + [-r] * 4, float)
    hi = np.array([omega_range[1]] * 4 + [r] * 4, float)
    return lo, hi


@dataclass
class LinearFeedback:
    """Saturated linear state feedback about a (possibly time-varying) reference.

    ``u(t, x) = clip(u_ref(t) - K(t) (x - x_ref(t)), u_min, u_max)``; for a trim the reference and
    gain are constant. Counts its saturated evaluations.

    Attributes
    ----------
    x_ref, u_ref : callables t -> (nx,), (nu,)
    K : callable t -> (nu, nx)
    u_min, u_max : (nu,) bounds, or callables t -> (nu,)
    """

    x_ref: Callable[[float], np.ndarray]
    u_ref: Callable[[float], np.ndarray]
    K: Callable[[float], np.ndarray]
    u_min: np.ndarray | Callable[[float], np.ndarray]
    u_max: np.ndarray | Callable[[float], np.ndarray]
    n_calls: int = field(default=0, init=False)
    n_saturated: int = field(default=0, init=False)

    @classmethod
    def about_trim(cls, trim: Trim, K: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> "LinearFeedback":
        """The LQR law about a trim."""
        x0, u0, K = trim.x.copy(), trim.u.copy(), np.asarray(K, float)
        return cls(lambda t: x0, lambda t: u0, lambda t: K, u_min, u_max)

    def unsaturated(self, t: float, x: np.ndarray) -> np.ndarray:
        """The linear law without saturation."""
        return self.u_ref(t) - self.K(t) @ (np.asarray(x, float) - self.x_ref(t))

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        u = self.unsaturated(t, x)
        lo = self.u_min(t) if callable(self.u_min) else self.u_min
        hi = self.u_max(t) if callable(self.u_max) else self.u_max
        v = np.clip(u, lo, hi)
        self.n_calls += 1
        self.n_saturated += int(np.any(v != u))
        return v


def simulate_closed_loop(model: VehicleModel, law: Callable[[float, np.ndarray], np.ndarray], x0: np.ndarray,
                         duration: float, n_points: int = 201, rtol: float = 1e-7, atol: float = 1e-9,
                         t0: float = 0.0) -> SimulationResult:
    """Simulate the nonlinear model under a feedback law ``u(t, x)`` from ``x0`` for ``duration`` s.

    Returns the :class:`~tjff_ocp.simulate.SimulationResult` (``success`` False if the integrator
    failed or the state became non-finite).
    """
    t = np.linspace(t0, t0 + duration, n_points)
    return simulate(model, x0, law, t, rtol=rtol, atol=atol)


def converged(res: SimulationResult, x_star: np.ndarray, max_deviation: np.ndarray,
              settle_fraction: float) -> bool:
    """True if the run succeeded and every |x_i(T) - x*_i| <= settle_fraction * max_deviation_i,
    with pitch kept clear of the Euler singularity (|theta| < 80 deg) throughout."""
    if not res.success or not np.all(np.isfinite(res.x)):
        return False
    i_theta = res.state_names.index("theta")
    if np.max(np.abs(res.x[i_theta])) > np.deg2rad(80):
        return False
    err = np.abs(res.x[:, -1] - x_star)
    return bool(np.all(err <= settle_fraction * np.asarray(max_deviation)))


@dataclass(frozen=True)
class ToleranceResult:
    """The largest perturbation scale s (x0 = x* + s d) from which the closed loop still converged.

    Attributes
    ----------
    direction : (nx,) the perturbation direction d (SI)
    scale : largest converged scale found (0 if even the smallest tried failed)
    failed_scale : smallest scale found to fail (inf if max_scale converged)
    runs : (scale, converged) of each simulation
    """

    direction: np.ndarray
    scale: float
    failed_scale: float
    runs: tuple[tuple[float, bool], ...]

    @property
    def perturbation(self) -> np.ndarray:
        """The largest tolerated initial deviation s d (SI)."""
        return self.scale * self.direction


def perturbation_tolerance(model: VehicleModel, law: Callable[[float, np.ndarray], np.ndarray], x_star: np.ndarray,
                           direction: np.ndarray, max_deviation: np.ndarray, duration: float,
                           settle_fraction: float = 0.05, max_scale: float = 8.0, iterations: int = 7,
                           progress: Callable[[str], None] | None = None) -> ToleranceResult:
    """Bisection on the scale of a perturbation direction for the largest one the closed loop survives.

    Parameters
    ----------
    model : the plant (nonlinear)
    law : the feedback u(t, x)
    x_star : the trim state
    direction : perturbation direction d (scale 1 = as given)
    max_deviation : (nx,) acceptable deviations (for the convergence test)
    duration : simulated time per run [s]
    settle_fraction : see :func:`converged`
    max_scale : largest scale tried first (if it converges, the search stops there)
    iterations : bisection steps after bracketing
    progress : callback receiving one line per run

    Returns
    -------
    ToleranceResult
    """
    d = np.asarray(direction, float)
    runs: list[tuple[float, bool]] = []

    def ok(s: float) -> bool:
        res = simulate_closed_loop(model, law, x_star + s * d, duration, n_points=51)
        c = converged(res, x_star, max_deviation, settle_fraction)
        runs.append((s, c))
        if progress:
            progress(f"  perturbation scale {s:.4g}: {'converged' if c else 'did not converge'}")
        return c

    if ok(max_scale):
        return ToleranceResult(d, max_scale, float("inf"), tuple(runs))
    lo, hi = 0.0, max_scale
    if not ok(1.0):
        hi = 1.0
    else:
        lo = 1.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return ToleranceResult(d, lo, hi, tuple(runs))
