"""The stage-wise layout for FATROP (the engine's tjff_ocp.ocp.stagewise, wrapped by
benchmarks/peers/stagewise_radau.py for compare_peers) is our NLP, re-ordered.

On a single-phase minimum-time double integrator with effort and control smoothness (a unique
optimum): IPOPT on the stage-wise NLP and FATROP (shipped in the casadi wheel; its structure
detection must accept the layout) reach our engine's objective to 1e-6 relative, and the stage-wise
solution unpacks to our node layout and meets the boundary values. Timings are not asserted.
"""
from __future__ import annotations

import copy
import importlib.util
from pathlib import Path

import casadi as ca
import numpy as np

from tjff_ocp.ocp import Duration, OcpProblem, Radau, clear_cache, solve, transcribe
from tjff_ocp.ocp.guess import interpolated_guess

# tests/benchmarks shadows the top-level ``benchmarks`` package under pytest: load the module by path
_PATH = Path(__file__).resolve().parents[2] / "benchmarks" / "peers" / "stagewise_radau.py"
_spec = importlib.util.spec_from_file_location("stagewise_radau", _PATH)
_mod = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_mod)
StagewiseRadau = _mod.StagewiseRadau


def _problem() -> OcpProblem:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], u)])
    ocp = OcpProblem()
    ph = ocp.add_phase("move", f, ["pos", "vel"], ["acc"], duration=Duration(min=0.1, max=10, guess=1.0))
    ph.bound_input("acc", -1, 1)
    ph.initial(pos=0, vel=0)
    ph.final(pos=1, vel=0)
    ph.add_lagrange("effort", ca.Function("L", [x, u], [0.1 * u**2]))
    ph.add_control_smoothness(0.01)
    ocp.minimize_time()
    return ocp


def test_stagewise_layout_reaches_our_optimum_with_ipopt_and_fatrop() -> None:
    method = Radau(N=10, degree=3)
    clear_cache()
    ours = solve(_problem(), method, refine=False, verbose=False)
    assert ours.ipopt_status == "Solve_Succeeded"
    problem = _problem()
    tr = transcribe(copy.deepcopy(problem), method, cache=False)
    lay = tr.layouts[0]
    sw = StagewiseRadau(problem, method, interpolated_guess(tr)[0], lay.x_scale, lay.u_scale, lay.T_scale)
    # stage layout: (N + 1) states [x, T, u_prev] and N controls [d collocation states, d controls]
    assert sw.n_w == 11 * (2 + 1 + 1) + 10 * 3 * (2 + 1)
    for name in ("ipopt", "fatrop"):
        r = sw.solve(name)
        assert r["success"], (name, r["status"], r["iterations"])
        rel = abs(r["objective"] - ours.objective) / abs(ours.objective)
        assert rel <= 1e-6, (name, r["objective"], ours.objective)
        T, X, U = sw.unpack(r["w"])
        assert abs(T - ours.phases[0].duration) <= 1e-4 * T
        np.testing.assert_allclose(X[:, 0], [0.0, 0.0], atol=1e-8)
        np.testing.assert_allclose(X[:, -1], [1.0, 0.0], atol=1e-6)
        assert np.all(np.abs(U) <= 1.0 + 1e-6)


def test_bench_fatrop_runs_at_tiny_size(tmp_path) -> None:
    """benchmarks/bench_fatrop.py at the CI size: the four solvers run on the same problem; the
    stage-wise stage is 25 + 72 wide, the condensed one 25 + 24."""
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_fatrop.py"
    spec = importlib.util.spec_from_file_location("bench_fatrop", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--tiny", "--out", str(tmp_path)]) == 0
    import json

    data = json.loads((tmp_path / "fatrop_vs_ipopt.json").read_text())
    row = data["results"][0]
    assert row["N"] == 3 and row["stages"] == 4 and row["stage_nx"] == 25 and row["stage_nu_max"] == 72
    assert row["condensed_stage_nu_max"] == 24  # the collocation states condensed out of the stage
    assert row["condensed_n_w"] == 4 * 25 + 3 * 24  # 3 interval stages and the end stage
    for solver in ("fatrop", "fatrop_condensed", "ipopt_stagewise", "ipopt_engine"):
        assert row[solver]["iterations"] >= 1 and np.isfinite(row[solver]["objective"])
        assert row[solver]["cpu_per_iter_ms"] > 0
    assert (tmp_path / "fatrop_vs_ipopt.md").read_text().count("| underwater_transit |") == 4
