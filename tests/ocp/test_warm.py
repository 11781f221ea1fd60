"""A warm start moved onto changed boundary values (tjff_ocp.ocp.warm, issue 14 item 4)."""
from __future__ import annotations

import numpy as np

from tjff_ocp.ocp import Radau, clear_cache, solve, transcribe
from tjff_ocp.ocp.warm import shift_onto_boundaries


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

