"""Problem factories with known analytic optima, crossed with the transcription methods."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tjff_ocp.ocp import Duration, HermiteSimpson, OcpProblem, Radau

METHODS = {
    "hs": lambda N: HermiteSimpson(N),
    "hs_compressed": lambda N: HermiteSimpson(N, compressed=True),
    "radau2": lambda N: Radau(N, degree=2),
    "radau3": lambda N: Radau(N, degree=3),
}


@pytest.fixture(params=list(METHODS))
def method_name(request) -> str:
    return request.param


def double_integrator() -> ca.Function:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ca.Function("f", [x, u], [ca.vertcat(x[1], u)])


def min_time_double_integrator(distance: float = 1.0, t_max: float = 10.0) -> OcpProblem:
    """x'' = u, |u| <= 1, rest to rest over ``distance``: T* = 2 sqrt(distance), bang-bang."""
    ocp = OcpProblem()
    ph = ocp.add_phase("move", double_integrator(), ["pos", "vel"], ["acc"],
                       duration=Duration(min=0.1, max=t_max, guess=1.0), state_units=["m", "m/s"],
                       input_units=["m/s^2"])
    ph.bound_input("acc", -1, 1)
    ph.initial(pos=0, vel=0)
    ph.final(pos=distance, vel=0)
    ocp.minimize_time()
    return ocp


class ScalarLQ:
    """x' = a x + b u, J = int_0^T (q x^2 + r u^2) dt, x(0) = x0, free end: J* = P(0) x0^2 with the
    closed-form solution P(t) of the scalar Riccati equation P' = (b^2/r) P^2 - 2 a P - q, P(T) = 0."""

    a, b, q, r, T, x0 = 1.0, 1.0, 1.0, 1.0, 2.0, 1.0

    def __init__(self) -> None:
        a, b, q, r = self.a, self.b, self.q, self.r
        disc = np.sqrt(a * a * r * r + b * b * q * r)
        self.p1, self.p2 = (a * r + disc) / b**2, (a * r - disc) / b**2
        self.lam = b * b / r * (self.p1 - self.p2)

    def P(self, t: np.ndarray) -> np.ndarray:
        K = (self.p1 / self.p2) * np.exp(-self.lam * self.T)
        e = K * np.exp(self.lam * np.asarray(t))
        return (self.p1 - self.p2 * e) / (1 - e)

    @property
    def J_star(self) -> float:
        return float(self.P(0.0) * self.x0**2)

    def x_star(self, t: np.ndarray) -> np.ndarray:
        from scipy.integrate import solve_ivp
        sol = solve_ivp(lambda tt, x: (self.a - self.b**2 / self.r * self.P(tt)) * x, (0, self.T), [self.x0],
                        rtol=1e-13, atol=1e-15, method="DOP853", dense_output=True)
        return sol.sol(np.asarray(t))[0]

    def problem(self) -> OcpProblem:
        x, u = ca.SX.sym("x"), ca.SX.sym("u")
        ocp = OcpProblem()
        ph = ocp.add_phase("lq", ca.Function("f", [x, u], [self.a * x + self.b * u]), ["x"], ["u"],
                           duration=Duration(fixed=self.T))
        ph.initial(x=self.x0)
        ph.add_lagrange("cost", ca.Function("L", [x, u], [self.q * x**2 + self.r * u**2]))
        return ocp


def two_phase_problem() -> OcpProblem:
    """Rest at 0 to rest at 2 in minimum time; |u| <= 1 until the switch at pos = 1, then |u| <= 2.

    Optimum: full acceleration to the switch (t_s = sqrt(2), v = sqrt(2)), then accelerate at 2 to
    v = sqrt(3) and brake at 2: T* = sqrt(3) + sqrt(2)/2.
    """
    f = double_integrator()
    ocp = OcpProblem()
    p1 = ocp.add_phase("slow", f, ["pos", "vel"], ["acc"], duration=Duration(min=0.1, max=10, guess=1))
    p1.bound_input("acc", -1, 1)
    p1.initial(pos=0, vel=0)
    p1.final(pos=1)
    p2 = ocp.add_phase("fast", f, ["pos", "vel"], ["acc"], duration=Duration(min=0.1, max=10, guess=1))
    p2.bound_input("acc", -2, 2)
    p2.final(pos=2, vel=0)
    ocp.minimize_time()
    return ocp


TWO_PHASE_T = np.sqrt(3.0) + np.sqrt(2.0) / 2
TWO_PHASE_SWITCH = np.sqrt(2.0)


@pytest.fixture
def methods() -> dict:
    """Method factories by name: ``methods["radau3"](N)``."""
    return METHODS


@pytest.fixture
def lq() -> ScalarLQ:
    return ScalarLQ()


@pytest.fixture
def min_time_problem():
    return min_time_double_integrator


@pytest.fixture
def two_phase():
    """(problem factory, T*, switching time)."""
    return two_phase_problem, TWO_PHASE_T, TWO_PHASE_SWITCH
