"""What the peer formulations share: the numbers read from our problem object, the result record,
and the verification of a peer's trajectory with our own re-simulation.

Everything a peer formulation needs (dynamics, bounds, boundary values, constraints, objective
terms, Radau coefficients, scaling, initial guess) is read from the parsed
:class:`tjff_ocp.ocp.OcpProblem`, the :class:`tjff_ocp.ocp.Radau` method and the engine's initial
guess, so the three formulations cannot drift apart.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tjff_ocp.ocp import OcpProblem, Radau
from tjff_ocp.ocp.solution import PhaseSolution
from tjff_ocp.ocp.verify import resimulate_phase

__all__ = ["PeerResult", "NlpSize", "resim_error", "ipopt_timing", "opti_point_check"]

#: IPOPT options every formulation (ours and the peers) is solved with.
IPOPT_COMMON: dict[str, Any] = {
    "linear_solver": "mumps",
    "tol": 1e-8,
    "acceptable_tol": 1e-6,
    "max_iter": 3000,
    "mu_strategy": "adaptive",
    "print_level": 0,
    "sb": "yes",
}


@dataclass
class NlpSize:
    """Size of an NLP as IPOPT sees it.

    Attributes
    ----------
    n_x
        Decision variables.
    n_g
        Constraint rows (simple bounds on one variable excluded: they are ``lbx``/``ubx``).
    n_eq
        Equality rows among ``n_g``.
    n_fixed
        Variables fixed by equal lower and upper bounds.
    """

    n_x: int
    n_g: int
    n_eq: int
    n_fixed: int = 0

    @property
    def dof(self) -> int:
        """Variables minus equality constraints and fixed variables."""
        return self.n_x - self.n_eq - self.n_fixed


@dataclass
class PeerResult:
    """One build-and-solve of one formulation."""

    tool: str
    build_time: float
    solve_time: float
    iterations: int
    objective: float
    status: str
    size: NlpSize
    #: per phase (T [s], X (nx, N d + 1), U (nu, N d)) on our node layout (unscaled)
    trajectory: list[tuple[float, np.ndarray, np.ndarray]]
    timing: dict[str, float] = field(default_factory=dict)
    #: CPU seconds (``time.process_time``; on a shared machine the measure to compare): ``build``
    #: (everything before IPOPT's first iteration: graph, transcription, guess, nlpsol construction),
    #: ``solve`` (IPOPT's own ``t_proc_total``), and for a peer where its build goes
    cpu: dict[str, float] = field(default_factory=dict)
    #: the formulation object that produced this result (its ``evaluate`` puts another tool's point
    #: into this tool's NLP); not serialized
    formulation: Any = field(default=None, repr=False, compare=False)

    @property
    def total_cpu(self) -> float:
        """Build plus solve CPU [s] (NaN when not measured)."""
        return float(self.cpu.get("build", np.nan) + self.cpu.get("solve", np.nan))

    @property
    def total_time(self) -> float:
        """Build plus solve [s]."""
        return self.build_time + self.solve_time

    @property
    def converged(self) -> bool:
        """IPOPT reported convergence."""
        return self.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def ipopt_timing(stats: dict[str, Any]) -> dict[str, float]:
    """Wall times [s] from ``solver.stats()``: total IPOPT time and the CasADi callbacks
    (objective, gradient, constraints, Jacobian, Hessian); the rest of IPOPT's time is its own
    (mostly the linear solver)."""
    out: dict[str, float] = {}
    total = float(stats.get("t_wall_total", np.nan))
    evals = 0.0
    for key in ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad"):
        v = stats.get(f"t_wall_{key}")
        if v is not None:
            out[key] = float(v)
            evals += float(v)
    out["total"] = total
    out["function_evals"] = evals
    out["ipopt_internal"] = total - evals
    cb = stats.get("t_wall_callback_fun")
    if cb is not None:
        out["iteration_callback"] = float(cb)
    return out


def resim_error(problem: OcpProblem, method: Radau, trajectory: list[tuple[float, np.ndarray, np.ndarray]],
                x_scales: list[np.ndarray], u_scales: list[np.ndarray]) -> float:
    """Max normalized re-simulation error over the phases of a trajectory given on our node layout,
    computed with the engine's own verification (CVODES under the interpolated controls)."""
    errs = []
    t0 = 0.0
    for (T, X, U), ph, xs, us in zip(trajectory, problem.phases, x_scales, u_scales):
        N = (X.shape[1] - 1) // method.degree
        ps = PhaseSolution(name=ph.name, t0=t0, duration=float(T), fractions=np.full(N, 1.0 / N), method=method,
                           x=X, xdot=np.zeros_like(X), u=U, state_names=ph.state_names,
                           input_names=ph.input_names, state_units=ph.state_units, input_units=ph.input_units,
                           x_scale=xs, u_scale=us, u_lb=ph.u_lb.copy(), u_ub=ph.u_ub.copy())
        errs.append(float(resimulate_phase(ps, ph.f, local=False)["error"]))
        t0 += float(T)
    return max(errs)


def opti_point_check(opti: Any) -> dict[str, float]:
    """Objective and row violations of an ``Opti`` problem at its initial values (the point another
    tool's solution was put into with ``set_initial``): the largest violation relative to the bound's
    magnitude where it exceeds 1 (a bound in physical units, e.g. a rotor speed of 950 rad/s met to
    IPOPT's 1e-8 on the scaled variable, is off by 1e-5 rad/s), the largest absolute one, the row count."""
    vals = opti.initial()
    g = np.array(opti.debug.value(opti.g, vals)).ravel()
    lbg = np.array(opti.debug.value(opti.lbg, vals)).ravel()
    ubg = np.array(opti.debug.value(opti.ubg, vals)).ravel()
    viol = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
    mag = np.maximum(1.0, np.maximum(np.where(np.isfinite(lbg), np.abs(lbg), 0.0),
                                     np.where(np.isfinite(ubg), np.abs(ubg), 0.0)))
    return {"objective": float(opti.debug.value(opti.f, vals)), "rows": float(np.max(viol / mag, initial=0.0)),
            "rows_abs": float(np.max(viol, initial=0.0)), "n_rows": int(g.size)}
