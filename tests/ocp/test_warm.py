"""A warm start moved onto changed boundary values (tjff_ocp.ocp.warm, issue 14 item 4)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.model import build_model
from tjff_ocp.ocp import Radau, clear_cache, solve, transcribe
from tjff_ocp.ocp.maneuver import build_problem
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.ocp.warm import _csc, homotopy_predictor, qp_homotopy, shift_onto_boundaries, tangent_predictor
from tjff_ocp.params import load_vehicle


def _scaled(make, switch: float | None = None):
    """The problem with fixed nominal magnitudes (the default ones follow the bounds, and a warm start
    with duals needs the same scaled layout), its switch moved to ``switch``."""
    ocp = make()
    for ph in ocp.phases:
        ph.scale(pos=2.0, vel=2.0, acc=2.0)
    if switch is not None:
        ocp.phases[0].final(pos=switch)
    return ocp


def test_unchanged_bounds_leave_the_warm_point_as_it_is(two_phase):
    make, T_star, _ = two_phase
    clear_cache()
    ocp, m = _scaled(make), Radau(N=6, degree=3)
    cold = solve(ocp, m, verbose=False, refine=False)
    tr = transcribe(ocp, m)
    w = np.asarray(cold.nlp["w"])
    assert np.array_equal(shift_onto_boundaries(tr, w), w)


def test_a_moved_switch_stretches_both_linked_phases(two_phase):
    """The switch from |u| <= 1 to |u| <= 2 moved from pos = 1 to 1.2: the first phase's end and the
    second phase's (linked) start move there, the fixed ends stay, the trajectory stays monotone,
    and the warm re-solve lands on the new optimum."""
    make, T_star, _ = two_phase
    clear_cache()
    m = Radau(N=6, degree=3)
    cold = solve(_scaled(make), m, verbose=False, refine=False)
    ocp = _scaled(make, 1.2)
    tr = transcribe(ocp, m)
    assert tr.layout_key() == cold.nlp["layout_key"]
    (_, X1, _), (_, X2, _) = tr.unpack(shift_onto_boundaries(tr, np.asarray(cold.nlp["w"])))
    (_, X1o, _), (_, X2o, _) = tr.unpack(np.asarray(cold.nlp["w"]))
    assert abs(X1[0, -1] - 1.2) < 1e-12 and abs(X2[0, 0] - 1.2) < 1e-12
    assert abs(X1[0, 0]) < 1e-12 and abs(X2[0, -1] - 2.0) < 1e-12
    assert np.all(np.diff(X1[0]) >= -1e-12) and np.all(np.diff(X2[0]) >= -1e-12)
    assert np.allclose(X1[1], X1o[1]) and np.allclose(X2[1], X2o[1])  # the speed is not touched
    warm = solve(ocp, m, verbose=False, refine=False, warm_start=cold)
    ref = solve(_scaled(make, 1.2), m, verbose=False, refine=False)  # cold on the moved switch
    assert warm.success and abs(warm.objective - ref.objective) < 1e-6
    assert warm.iterations < ref.iterations



def test_the_predictor_moves_the_optimum_to_the_moved_switch(two_phase):
    """The tangential predictor from the optimum with the switch at pos = 1 to the switch at 1.2:
    the moved and the fixed boundary values hold exactly at the predicted point, and the warm
    re-solve from it reaches the cold optimum of the moved problem in fewer iterations. (On this
    minimum-time bang-bang problem the Hessian is nearly zero and the linearization is poor: the
    predicted point is no closer to the new optimum than the old one; 8 iterations against 7 for
    the stretch. The water exit's predictor gains are in tests/ocp/test_problems.py.)"""
    make, T_star, _ = two_phase
    clear_cache()
    m = Radau(N=6, degree=3)
    cold = solve(_scaled(make), m, verbose=False, refine=False)
    assert set(("lbx", "ubx", "lbg", "ubg")) <= set(cold.nlp)  # saved for the predictor
    ocp = _scaled(make, 1.2)
    tr = transcribe(ocp, m)
    new = tr.bounds()
    old = tuple(cold.nlp[k] for k in ("lbx", "ubx", "lbg", "ubg"))
    w, lx, lg = (np.asarray(cold.nlp[k]) for k in ("w", "lam_x", "lam_g"))
    assert tangent_predictor(tr, w, lx, lg, old, old) is None  # nothing changed: no predictor
    pr = tangent_predictor(tr, w, lx, lg, old, new)
    assert pr is not None and 1 <= pr["sweeps"] <= 8
    ref = solve(_scaled(make, 1.2), m, verbose=False, refine=False)  # cold on the moved switch
    w_ref = np.asarray(ref.nlp["w"])
    (_, X1, _), (_, X2, _) = tr.unpack(pr["w"])
    assert abs(X1[0, -1] - 1.2) < 1e-9 and abs(X1[0, 0]) < 1e-12 and abs(X1[1, 0]) < 1e-12
    assert abs(X2[0, -1] - 2.0) < 1e-9 and abs(X2[1, -1]) < 1e-9
    assert np.all(np.isfinite(pr["w"])) and w_ref.shape == pr["w"].shape
    warm = solve(ocp, m, verbose=False, refine=False, warm_start=cold, warm_predictor=True)
    assert warm.success and abs(warm.objective - ref.objective) < 1e-6
    assert warm.history[0]["predictor"]["sweeps"] == pr["sweeps"]
    assert warm.iterations < ref.iterations


def test_the_qp_homotopy_solves_the_linearized_qp_of_the_moved_switch(two_phase):
    """The parametric active-set homotopy from the optimum with the switch at pos = 1 to the switch
    at 1.2 ends at a KKT point of the QP linearized at the old optimum with the new bounds: the
    linearized constraints hold (equalities and bounds to 1e-8: the KKT solve's regularization is
    1e-9), stationarity to 1e-8, every multiplier has its bound's sign and is zero off its bound."""
    import scipy.sparse as sp

    make, T_star, _ = two_phase
    clear_cache()
    m = Radau(N=6, degree=3)
    cold = solve(_scaled(make), m, verbose=False, refine=False)
    tr = transcribe(_scaled(make, 1.2), m)
    lbx, ubx, lbg, ubg = tr.bounds()
    old = tuple(cold.nlp[k] for k in ("lbx", "ubx", "lbg", "ubg"))
    w, lx, lg = (np.asarray(cold.nlp[k]) for k in ("w", "lam_x", "lam_g"))
    h = qp_homotopy(tr, w, lx, lg, old, (lbx, ubx, lbg, ubg))
    assert h is not None and h["status"] == "solved" and h["t"] == 1.0 and h["breakpoints"] >= 1
    p, d = tr.parameters(), tr._derivatives
    gf = np.asarray(d["grad_f"](w, p)[1], dtype=float).ravel()
    g, Jc = d["jac_g"](w, p)
    g, J = np.asarray(g, dtype=float).ravel(), _csc(Jc)
    Hu = _csc(d["hess_lag"](w, p, 1.0, lg))
    H = Hu + sp.triu(Hu, 1).T
    dw = h["w"] - w
    gl = g + J @ dw
    eq = lbg == ubg
    assert np.max(np.abs(gl[eq] - lbg[eq])) < 1e-8
    assert np.all(gl >= lbg - 1e-8) and np.all(gl <= ubg + 1e-8)
    assert np.all(h["w"] >= lbx - 1e-8) and np.all(h["w"] <= ubx + 1e-8)
    assert np.max(np.abs(gf + H @ dw + J.T @ h["lam_g"] + h["lam_x"])) < 1e-8
    for lam, v, lo, hi, fix in ((h["lam_x"], h["w"], lbx, ubx, lbx == ubx), (h["lam_g"], gl, lbg, ubg, eq)):
        free = ~fix
        assert np.all(lam[free & (v > lo + 1e-7) & (v < hi - 1e-7)] == 0.0)  # off its bounds: no multiplier
        assert np.all(lam[free & (v <= lo + 1e-7)] <= 1e-12)  # at the lower bound: lam <= 0
        assert np.all(lam[free & (v >= hi - 1e-7)] >= -1e-12)  # at the upper: lam >= 0


def test_two_homotopy_steps_land_closer_to_the_moved_optimum(two_phase):
    """:func:`homotopy_predictor` (the default warm start): nothing when no bound changed; from the
    optimum with the switch at pos = 1 to the switch at 1.2, its second step (the QP re-linearized
    at the first QP's solution, followed from the problem that point solves) lands closer to the
    cold optimum of the moved problem than the first, the moved boundary value exact; the default
    warm re-solve starts there and reaches that optimum."""
    make, T_star, _ = two_phase
    clear_cache()
    m = Radau(N=6, degree=3)
    cold = solve(_scaled(make), m, verbose=False, refine=False)
    ocp = _scaled(make, 1.2)
    tr = transcribe(ocp, m)
    old = tuple(cold.nlp[k] for k in ("lbx", "ubx", "lbg", "ubg"))
    w, lx, lg = (np.asarray(cold.nlp[k]) for k in ("w", "lam_x", "lam_g"))
    assert homotopy_predictor(tr, w, lx, lg, old, old) is None
    one = homotopy_predictor(tr, w, lx, lg, old, tr.bounds(), steps=1)
    two = homotopy_predictor(tr, w, lx, lg, old, tr.bounds(), steps=2)
    assert one["steps"] == 1 and two["steps"] == 2 and two["status"] == ["solved", "solved"]
    assert two["breakpoints"][0] == one["breakpoints"][0] >= 1
    ref = solve(_scaled(make, 1.2), m, verbose=False, refine=False)  # cold on the moved switch
    w_ref = np.asarray(ref.nlp["w"])
    assert np.linalg.norm(two["w"] - w_ref) < np.linalg.norm(one["w"] - w_ref)
    (_, X1, _), _ = tr.unpack(two["w"])
    assert abs(X1[0, -1] - 1.2) < 1e-6
    warm = solve(ocp, m, verbose=False, refine=False, warm_start=cold)  # the default: the homotopy
    assert warm.success and abs(warm.objective - ref.objective) < 1e-6
    assert warm.history[0]["predictor"]["method"] == "homotopy"
    assert warm.history[0]["predictor"]["breakpoints"] == two["breakpoints"]


# --- the shipped maneuvers: a warm re-solve after a small change (issue 14, item 4) -------------------

_PROBLEMS = Path(__file__).resolve().parents[2] / "problems"


@pytest.fixture(scope="module")
def shipped():
    """``get(name, override=None, warm=None, predictor=None)``: the shipped maneuver solved as ``tjff-ocp
    solve`` solves it (cold, with its pre-solve), or with one ``--set`` override warm-started from
    ``warm`` (or cold without it; ``predictor`` overrides the file's ``solver.warm_predictor``); each
    once per module."""
    params = load_vehicle(_PROBLEMS / "vehicles" / "tjff.yaml")
    model = build_model(params)
    cache: dict = {}

    def get(name: str, override: str | None = None, warm=None, predictor: str | None = None):
        key = (name, override, warm is not None, predictor)
        if key not in cache:
            spec, _ = load_maneuver(_PROBLEMS / f"{name}.yaml", [override] if override else [])
            built = build_problem(spec, model, params)
            t = spec.transcription
            cache[key] = solve(built.problem, built.method, verbose=False, ipopt_options=dict(spec.solver.ipopt),
                               resim_tol=t.resim_tol, refine=t.refine, max_refinements=t.max_refinements,
                               presolve=None if warm is not None else t.presolve_intervals, warm_start=warm,
                               warm_predictor=predictor or spec.solver.warm_predictor)  # as the CLI re-solves it
        return cache[key]

    return get


def _warm(shipped, name: str, override: str):
    cold = shipped(name)
    assert cold.status == "solved", cold.message
    sol = shipped(name, override, warm=cold)
    assert sol.status == "solved", sol.message
    return cold, sol


@pytest.mark.parametrize("override", ["phases.submerged.start.depth=0.9", "phases.airborne.end.altitude=0.9",
                                      "phases.submerged.start.yaw_deg=3"])
def test_water_exit_warm_re_solve_within_ten_iterations(shipped, override):
    """The water exit re-solved from its cold optimum (primal and dual values, its mesh) after one
    small change, as ``tjff-ocp solve --warm-start`` does it (``solver.warm_predictor: homotopy`` in
    water_exit.yaml): at most 10 IPOPT iterations, no refinement, on the same mesh (measured from
    the homotopy: start depth -0.1 m 2, end altitude -0.1 m 1, yaw +3 deg 0; from the tangential
    predictor 7, 5, 3; from the stretch 14, 11, 3; BENCHMARKS.md, warm re-solve round 8)."""
    cold, sol = _warm(shipped, "water_exit", override)
    assert sol.refinements == 0 and sol.iterations <= 10, sol.history
    assert [p.N for p in sol.phases] == [p.N for p in cold.phases]
    if "depth" in override:
        assert sol.history[0]["predictor"]["method"] == "homotopy"  # the file's predictor was used
        assert sol.history[0]["predictor"]["steps"] == 2
        assert sol.phases[0].x_named("z_n")[0] == pytest.approx(cold.phases[0].x_named("z_n")[0] - 0.1, abs=1e-9)
    elif "yaw" in override:  # nothing in the problem depends on the yaw: the same optimum, turned by 3 deg
        assert sol.objective == pytest.approx(cold.objective, rel=1e-7)
        assert sol.phases[0].x_named("psi")[0] == pytest.approx(np.radians(3.0), abs=1e-9)
    else:
        z_end = cold.phases[-1].x_named("z_n")[-1] + 0.1  # 0.1 m lower (z down)
        assert sol.phases[-1].x_named("z_n")[-1] == pytest.approx(z_end, abs=1e-6)


@pytest.mark.parametrize("override", ["phases.submerged.end.x=0.1", "phases.airborne.start.yaw_deg=3"])
def test_dive_warm_re_solve_within_ten_iterations(shipped, override):
    """The dive re-solved from its cold optimum after one small change: at most 10 IPOPT iterations,
    no refinement (measured from the default homotopy: end offset +0.1 m 3, yaw +3 deg 2; from the
    stretch 9 and 4). The end depth: below."""
    cold, sol = _warm(shipped, "dive", override)
    assert sol.refinements == 0 and sol.iterations <= 10, sol.history
    assert [p.N for p in sol.phases] == [p.N for p in cold.phases]
    if "yaw" in override:
        assert sol.objective == pytest.approx(cold.objective, rel=1e-7)
    else:
        assert sol.phases[-1].x_named("x_n")[-1] == pytest.approx(0.1, abs=1e-9)
    assert sol.history[0]["short_steps"] <= sol.iterations


@pytest.mark.parametrize("name, override", [("dive", "phases.submerged.end.depth=1.1"),
                                            ("surface_dive", "phases.submerged.end.depth=0.9")])
def test_end_depth_warm_re_solve_within_ten_iterations_from_the_homotopy(shipped, name, override):
    """An end depth 0.1 m away, re-solved from the cold optimum as ``--warm-start`` does it (the
    default start: two QP steps solved by the active-set homotopy): at most 10 IPOPT iterations
    (measured 2 and 2), no refinement, the end depth exact; from the stretched previous optimum
    (``warm_predictor="stretch"``, the start before round 8) the same optimum (J to 1e-7 relative)
    takes more than 10 (measured 23 and 25: 22-76 hull rows change activity, each cutting IPOPT's
    steps; BENCHMARKS.md, warm re-solve round 8)."""
    cold, sol = _warm(shipped, name, override)
    assert sol.refinements == 0 and sol.iterations <= 10, sol.history
    pred = sol.history[0]["predictor"]
    assert pred["method"] == "homotopy" and pred["status"] == ["solved", "solved"] and not pred.get("fallback")
    depth = float(override.split("=")[1])
    assert sol.phases[-1].x_named("z_n")[-1] - cold.phases[-1].x_named("z_n")[-1] == \
        pytest.approx(depth - 1.0, abs=1e-6)  # z down: 0.1 m deeper or shallower
    stretch = shipped(name, override, warm=cold, predictor="stretch")
    assert stretch.status == "solved" and stretch.refinements == 0
    assert stretch.iterations > 10, stretch.history
    assert sol.objective == pytest.approx(stretch.objective, rel=1e-7)


def test_surface_dive_warm_re_solve_of_a_yaw_change_within_ten_iterations(shipped):
    """The surface dive with its start yaw +3 deg, re-solved from its cold optimum: nothing in the
    problem depends on the yaw (the dynamics, the water rules and the objective are yaw-invariant,
    its end yaw is free), so the optimum is the cold one turned by 3 deg: the same objective to 1e-7
    relative, within 10 IPOPT iterations (measured 2), no refinement, the same mesh."""
    cold, sol = _warm(shipped, "surface_dive", "phases.surface.start.yaw_deg=3")
    assert sol.refinements == 0 and sol.iterations <= 10, sol.history
    assert [p.N for p in sol.phases] == [p.N for p in cold.phases]
    assert sol.objective == pytest.approx(cold.objective, rel=1e-7)
    assert sol.phases[0].x_named("psi")[0] == pytest.approx(np.radians(3.0), abs=1e-9)
    psi_turn = sol.phases[-1].x_named("psi")[-1] - cold.phases[-1].x_named("psi")[-1]
    assert psi_turn == pytest.approx(np.radians(3.0), abs=1e-4)  # the whole trajectory turned


def test_transit_warm_re_solve_of_an_end_yaw_change_within_ten_iterations(shipped):
    """The underwater transit with its end yaw +3 deg (the end yaw is fixed, so the optimum does
    change: J 2.338337 -> 2.339589), re-solved from its cold optimum within 10 IPOPT iterations
    (measured 5), no refinement, the same mesh; the turn costs little (J within 1e-3 relative of
    the unchanged optimum). The cold solve of the changed file ends in another local minimum
    (2.338859, 3.1e-4 lower; BENCHMARKS.md, warm re-solve s14-warm5): the warm re-solve stays in
    the previous optimum's basin, it does not search for a better one."""
    cold, sol = _warm(shipped, "underwater_transit", "phases.transit.end.yaw_deg=3")
    assert sol.refinements == 0 and sol.iterations <= 10, sol.history
    assert [p.N for p in sol.phases] == [p.N for p in cold.phases]
    assert sol.phases[-1].x_named("psi")[-1] == pytest.approx(np.radians(3.0), abs=1e-9)
    assert cold.objective < sol.objective < cold.objective * (1.0 + 1e-3)


@pytest.mark.slow
@pytest.mark.parametrize("name, override", [("underwater_transit", "phases.transit.end.x=3.1"),
                                            ("water_exit", "phases.submerged.pitch_max_deg=28"),
                                            ("dive", "phases.airborne.start.yaw_deg=3")])
def test_warm_optimum_equals_the_cold_optimum_of_the_changed_file(shipped, name, override):
    """A change whose cold solve (as the CLI solves the changed file, its own pre-solve and mesh)
    reaches the same local minimum as the warm re-solve: within 10 iterations, no refinement, and J
    equal to the cold one to 1e-8 relative (measured 4e-10, 2e-10, 1e-11). Many changes do not
    end in the same minimum cold (BENCHMARKS.md, warm re-solve s14-warm5: 1e-6 to 19 % apart, either
    side); the warm re-solve stays in the previous optimum's basin."""
    cold, sol = _warm(shipped, name, override)
    assert sol.refinements == 0 and sol.iterations <= 10, sol.history
    ref = shipped(name, override)
    assert ref.status == "solved", ref.message
    assert sol.objective == pytest.approx(ref.objective, rel=1e-8)
