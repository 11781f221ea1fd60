"""The re-simulation check: one chained call and a threaded map give the numbers of separate
per-interval integrations, at the accuracy of a tight reference."""
from __future__ import annotations

import numpy as np

from tjff_ocp.ocp import Radau, solve
from tjff_ocp.ocp import verify
from tjff_ocp.ocp.verify import check_tau, resimulate_phase


def _per_interval(ph, f):  # type: ignore[no-untyped-def]
    """The re-simulation as separate CVODES calls, interval by interval (what verify did before)."""
    m = ph.method
    tau_out = check_tau(m)
    F = verify._integrator(f, m, np.asarray(ph.x_scale, float), np.asarray(ph.u_lb, float),
                           np.asarray(ph.u_ub, float), tau_out, 1e-10)
    sc = np.asarray(ph.x_scale, float)[:, None]
    h = ph.duration * ph.fractions
    P = np.vstack([np.column_stack([ph.u[:, m.u_block(i)].ravel(order="F") for i in range(ph.N)]), h[None, :]])
    x0, chained, local = ph.x[:, 0] / sc[:, 0], [], []
    for i in range(ph.N):
        xf = np.array(F(x0=np.append(x0, 0.0), p=P[:, i])["xf"])[:-1, :]
        chained.append(xf * sc)
        x0 = xf[:, -1]
        start = ph.x[:, m.x_block(i)][:, 0] / sc[:, 0]
        local.append(np.array(F(x0=np.append(start, 0.0), p=P[:, i])["xf"])[:-1, :] * sc)
    return np.hstack(chained), local


def test_chained_and_threaded_equal_separate_calls(lq):
    prob = lq.problem()
    sol = solve(prob, Radau(N=6, degree=3), verbose=False, refine=False)
    ph, f = sol.phases[0], prob.phases[0].f
    r = resimulate_phase(ph, f)
    x_sim, local = _per_interval(ph, f)
    np.testing.assert_array_equal(r["x_sim"], x_sim)  # to the bit
    n_out = check_tau(ph.method).size
    x_col = r["x_col"].reshape(ph.x.shape[0], ph.N, n_out)
    e_loc = [np.max(np.abs(local[i] - x_col[:, i, :]) / np.asarray(ph.x_scale)[:, None]) for i in range(ph.N)]
    np.testing.assert_array_equal(r["interval_errors"], e_loc)
    # and the error is the true one: a BDF reference at 1e-13 agrees to far below any tolerance
    ref = resimulate_phase(ph, f, tol=1e-13)
    assert 1e-7 < ref["error"] < 1e-2  # a coarse mesh: a real, measurable collocation error
    assert abs(r["error"] - ref["error"]) < 5e-9


def test_phases_on_two_threads_equal_one_at_a_time(two_phase):
    """``resimulate_phases`` integrates two phases at a time on two threads: each phase's error,
    re-simulated trajectory and local errors are those of ``resimulate_phase`` to the bit (the
    two-phase problem: different dynamics per phase; the same phase twice shares one integrator)."""
    from tjff_ocp.ocp.verify import resimulate_phases

    make, _, _ = two_phase
    prob = make()
    sol = solve(prob, Radau(N=5, degree=3), verbose=False, refine=False)
    phases, fs = list(sol.phases) * 2, [ph.f for ph in prob.phases] * 2
    both = resimulate_phases(phases, fs)
    assert len(both) == 4
    for ph, f, r in zip(phases, fs, both):
        one = resimulate_phase(ph, f)
        assert r["error"] == one["error"] and 0 < r["error"] < 1.0
        np.testing.assert_array_equal(r["x_sim"], one["x_sim"])
        np.testing.assert_array_equal(r["interval_errors"], one["interval_errors"])
    assert both[0]["error"] == both[2]["error"] and both[1]["error"] == both[3]["error"]
