"""A warm start moved onto changed boundary values (tjff_ocp.ocp.warm, issue 14 item 4)."""
from __future__ import annotations

import numpy as np

from tjff_ocp.ocp import Radau, clear_cache, solve, transcribe
from tjff_ocp.ocp.warm import shift_onto_boundaries, tangent_predictor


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
