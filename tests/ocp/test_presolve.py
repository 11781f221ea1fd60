"""Start points carried from a coarse mesh to a fine one (primal and dual): the pre-solve and the
re-solve after mesh refinement reach the fine mesh's own optimum in a few iterations."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.ocp import solve, transcribe
from tjff_ocp.ocp.methods import Radau
from tjff_ocp.ocp.presolve import mapped_start


def test_mapped_duals_approximate_the_fine_optimum(lq):
    """The LQ problem's multipliers on 4 intervals, mapped onto 16, are close to the 16-interval
    optimum's own multipliers (defects: costate x weight; path/bounds: densities x h)."""
    ocp = lq.problem()
    coarse = solve(ocp, Radau(4, 3), verbose=False, refine=False)
    fine = solve(ocp, Radau(16, 3), verbose=False, refine=False)
    st = mapped_start(transcribe(ocp, Radau(16, 3)), transcribe(ocp, Radau(4, 3)), coarse)
    lam_ref = fine.nlp["lam_g"]
    assert st["lam_g"].shape == lam_ref.shape and st["w"].shape == fine.nlp["w"].shape
    # the defect multipliers (costate x quadrature weight) carry over to within 10 % (6.6 % measured:
    # linear interpolation of a costate sampled on 4 intervals; scaling them by h would be 75 % off)
    rel = np.linalg.norm(st["lam_g"] - lam_ref) / np.linalg.norm(lam_ref)
    assert rel < 0.1, rel
    # an unmapped (zero) dual start would be 100 % off
    assert np.linalg.norm(lam_ref) > 0


def test_presolve_reaches_the_fine_optimum_in_few_fine_iterations(min_time_problem):
    ocp = min_time_problem()
    cold = solve(ocp, Radau(16, 3), verbose=False, refine=False)
    pre = solve(ocp, Radau(16, 3), verbose=False, refine=False, presolve=4)
    info = pre.history[0]["presolve"]
    assert info["intervals"] == [4] and info["iterations"] >= 1
    fine_it = pre.history[0]["iterations"]
    assert pre.success and fine_it <= max(3, cold.iterations // 3), (fine_it, cold.iterations)
    assert pre.iterations == info["iterations"] + fine_it  # the coarse iterations are counted
    assert pre.objective == pytest.approx(2.0, abs=1e-6)  # T* = 2 sqrt(distance)
    assert pre.objective == pytest.approx(cold.objective, rel=1e-8)


def test_presolve_is_skipped_when_the_mesh_is_not_finer(min_time_problem):
    ocp = min_time_problem()
    sol = solve(ocp, Radau(6, 3), verbose=False, refine=False, presolve=8)
    assert "presolve" not in sol.history[0] and sol.success
    assert sol.objective == pytest.approx(2.0, abs=1e-6)


def test_refinement_resolve_is_warm_started_with_duals(min_time_problem):
    """A refinement round re-solves from the mapped primal-dual iterate: a few iterations, and the
    min-time optimum T* = 2 is kept."""
    ocp = min_time_problem()
    sol = solve(ocp, Radau(5, 3), verbose=False, resim_tol=1e-9, max_refinements=2)
    assert len(sol.history) >= 2
    assert all(h["iterations"] <= max(10, sol.history[0]["iterations"] // 2) for h in sol.history[1:])
    assert sol.objective == pytest.approx(2.0, abs=1e-6)


def test_first_mesh_sized_from_the_coarse_error_saves_the_refinement_round(lq):
    """The pre-solve's re-simulation predicts the first mesh's error (h^4 from 3 to 8 intervals:
    1.0e-5 predicted, 1.1e-5 measured); at resim_tol 1e-6 the first mesh is refined before it is
    solved (one mesh instead of 8 -> 15), the LQ optimum kept."""
    from tjff_ocp.ocp import presolve

    ocp = lq.problem()
    plain = solve(ocp, Radau(8, 3), verbose=False, refine=False, resim_tol=1e-6)
    pred = solve(ocp, Radau(8, 3), verbose=False, presolve=3, resim_tol=1e-6)
    info = pred.history[0]["presolve"]["predicted_mesh"]
    assert info["exponent"] == presolve.PREDICT_EXPONENT
    assert 0.5 < info["predicted_error"][0] / plain.resim_error < 2.0, (info, plain.resim_error)
    assert pred.success and len(pred.history) == 1 and pred.history[0]["intervals"][0] > 8
    assert pred.resim_error <= 1e-6 and info["predicted_after"][0] <= presolve.PREDICT_MARGIN * 1e-6
    assert pred.objective == pytest.approx(lq.J_star, abs=1e-7)
    # a first mesh predicted within the tolerance is kept as given
    loose = solve(ocp, Radau(8, 3), verbose=False, presolve=3, resim_tol=1e-4)
    assert loose.success and [h["intervals"] for h in loose.history] == [[8]]


class _TinyNlp:
    """The interface :func:`negative_curvature` reads (derivatives, bounds, parameters) for
    ``min x0^2 + c x1^2 + x2^2`` s.t. ``x0 + x2 = 1``, x1 in [-5, 5]: at the KKT point (0.5, 0, 0.5)
    the curvature on the tangent space {d0 + d2 = 0} is 2 c along x1 and 4 along (1, 0, -1)."""

    def __init__(self, c: float):
        import casadi as ca

        x, p, lf, lg = ca.SX.sym("x", 3), ca.SX.sym("p", 0), ca.SX.sym("lam_f"), ca.SX.sym("lam_g", 1)
        f = x[0] ** 2 + c * x[1] ** 2 + x[2] ** 2
        g = x[0] + x[2]
        hess = ca.hessian(lf * f + lg * g, x)[0]
        self._derivatives = {"hess_lag": ca.Function("h", [x, p, lf, lg], [ca.triu(hess)]),
                             "jac_g": ca.Function("j", [x, p], [g, ca.jacobian(g, x)])}

    def parameters(self) -> np.ndarray:
        return np.zeros(0)

    def bounds(self):
        return np.array([-np.inf, -5.0, -np.inf]), np.array([np.inf, 5.0, np.inf]), np.ones(1), np.ones(1)


@pytest.mark.parametrize("c, least", [(-1.0, -2.0), (0.5, 1.0)])
def test_negative_curvature_finds_the_saddle_direction(c, least):
    """At a saddle (c < 0) the check returns the eigenvalue 2 c and the direction +x1 (largest
    component +1); at a minimum (c > 0) no direction, and the least curvature 2 c."""
    from tjff_ocp.ocp.presolve import negative_curvature

    w = np.array([0.5, 0.0, 0.5])
    d, info = negative_curvature(_TinyNlp(c), w, np.zeros(3), np.array([-1.0]), np.array([1.0]))
    assert info["free"] == 3 and info["active_rows"] == 1
    assert min(info["eigenvalues"]) == pytest.approx(least, rel=1e-6)
    if c < 0:
        assert d is not None and d == pytest.approx([0.0, 1.0, 0.0], abs=1e-6)
    else:
        assert d is None


class _SaddleNlp:
    """``min (x0 - 1)^2 + (x1^2 - 1)^2`` s.t. ``x0 + x2 = 1``, ``x2`` in [-5, 5] (the interface of
    :class:`_TinyNlp`): from ``x1 = 0`` IPOPT never leaves the mirror plane (the gradient in x1 is
    0 there) and converges to the saddle (1, 0, 0), whose curvature along x1 is -4; the minima are
    at ``x1 = +-1``."""

    def __init__(self):
        import casadi as ca

        x, p, lf, lg = ca.SX.sym("x", 3), ca.SX.sym("p", 0), ca.SX.sym("lam_f"), ca.SX.sym("lam_g", 1)
        self.f = (x[0] - 1) ** 2 + (x[1] ** 2 - 1) ** 2
        self.g = x[0] + x[2]
        self.x = x
        hess = ca.hessian(lf * self.f + lg * self.g, x)[0]
        self._derivatives = {"hess_lag": ca.Function("h", [x, p, lf, lg], [ca.triu(hess)]),
                             "jac_g": ca.Function("j", [x, p], [self.g, ca.jacobian(self.g, x)])}

    def parameters(self) -> np.ndarray:
        return np.zeros(0)

    def bounds(self):
        return np.array([-np.inf, -np.inf, -5.0]), np.array([np.inf, np.inf, 5.0]), np.ones(1), np.ones(1)

    def solve(self, x0):  # type: ignore[no-untyped-def]
        import casadi as ca

        s = ca.nlpsol("s", "ipopt", {"x": self.x, "f": self.f, "g": self.g},
                      {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10}})
        lbx, ubx, lbg, ubg = self.bounds()
        r = s(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        reg = s.stats()["iterations"]["regularization_size"]
        return ([np.array(r[k]).ravel() for k in ("x", "lam_x", "lam_g", "g")], reg)


def test_saddle_check_trusts_ipopt_inertia_only_where_it_needed_no_shift():
    """IPOPT converges to the saddle of :class:`_SaddleNlp` with its Hessian shifted in its last
    iterations (the wrong inertia): the check still runs there and returns the direction +x1 with
    the eigenvalue -4. From beside the mirror plane IPOPT reaches a minimum with no shift in its
    last iterations: the check is skipped (no eigenvalue solve) and says so."""
    from tjff_ocp.ocp.presolve import INERTIA_ITERATIONS, ipopt_inertia_correct, negative_curvature

    nlp = _SaddleNlp()
    (w, lam_x, lam_g, g), reg = nlp.solve([3.0, 0.0, -2.0])
    assert w == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)  # the saddle
    assert max(reg[-INERTIA_ITERATIONS:]) > 3.9 and not ipopt_inertia_correct(reg)  # shifted by > 4
    d, info = negative_curvature(nlp, w, lam_x, lam_g, g, regularization=reg)
    assert "skipped" not in info and min(info["eigenvalues"]) == pytest.approx(-4.0, rel=1e-6)
    assert d is not None and d == pytest.approx([0.0, 1.0, 0.0], abs=1e-6)
    (w, lam_x, lam_g, g), reg = nlp.solve([3.0, 0.3, -2.0])
    assert w == pytest.approx([1.0, 1.0, 0.0], abs=1e-6)  # a minimum
    assert ipopt_inertia_correct(reg) and all(r == 0.0 for r in reg[-INERTIA_ITERATIONS:])
    d, info = negative_curvature(nlp, w, lam_x, lam_g, g, regularization=reg)
    assert d is None and "skipped" in info and "eigenvalues" not in info
    # without IPOPT's record the check runs: the curvature at the minimum is 8 along x1 and 1 along
    # (1, 0, -1) / sqrt(2) on the tangent space {d0 + d2 = 0}
    d, info = negative_curvature(nlp, w, lam_x, lam_g, g)
    assert d is None and sorted(info["eigenvalues"]) == pytest.approx([1.0, 8.0], rel=1e-6)
    # too short a record (entry 0 is the start point) is not trusted
    assert not ipopt_inertia_correct([0.0] * INERTIA_ITERATIONS) and not ipopt_inertia_correct(None)


_PREFETCH_CHILD = """
import sys
import casadi as ca
from tjff_ocp.ocp import Duration, OcpProblem, Radau, solve
x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
ocp = OcpProblem()
ph = ocp.add_phase("move", ca.Function("f", [x, u], [ca.vertcat(x[1], u)]), ["pos", "vel"], ["acc"],
                   duration=Duration(min=0.1, max=10.0, guess=1.0))
ph.bound_input("acc", -1, 1)
ph.initial(pos=0, vel=0)
ph.final(pos=1.0, vel=0)
ocp.minimize_time()
sol = solve(ocp, Radau(8, 3), verbose=False, refine=False, presolve=int(sys.argv[1]) or None)
import threading
for t in threading.enumerate():  # the background import, if one was started, has finished
    if t.name == "tjff-prefetch":
        t.join()
print(sol.status, round(sol.objective, 6), "scipy.sparse.linalg" in sys.modules)
"""


@pytest.mark.parametrize("presolve, imported", [(0, False), (4, True)])
def test_saddle_check_import_is_prefetched_only_for_a_presolve(presolve, imported):
    """scipy.sparse.linalg (0.3-0.45 s of CPU to import) is imported on a thread while a pre-solve's
    IPOPT iterates (its saddle check needs it); a solve without a pre-solve never imports it (a
    fresh interpreter; the minimum-time double integrator, T* = 2)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _PREFETCH_CHILD, str(presolve)], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out[0] == "solved" and float(out[1]) == pytest.approx(2.0, abs=1e-5)
    assert out[2] == str(imported)
