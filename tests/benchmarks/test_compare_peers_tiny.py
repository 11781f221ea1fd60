"""The peer benchmark (benchmarks/compare_peers.py) runs at a tiny size and the formulations agree.

Timings are not asserted (speed is measured in the benchmark, not in tests). What is asserted:
the hand-written CasADi Opti formulation, derived from the same parsed problem, is the same NLP as
ours (same number of variables, constraints, equalities and degrees of freedom), both converge,
and they reach the same objective to 1e-6 relative; every number the table needs is present.
rockit (a benchmark-only dependency) is compared in the slow test here and, both ways (each tool's
point in the other's NLP), in test_rockit_same_nlp.py.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _run(tmp_path: Path, *args: str) -> dict:
    cmd = [sys.executable, "-m", "benchmarks.compare_peers", "--out", str(tmp_path), *args]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads((tmp_path / "compare_peers.json").read_text())


def _check_pair(comp: dict, peer: str) -> None:
    ours, other = comp["tools"]["tjff-ocp"], comp["tools"][peer]
    assert ours["converged"] and other["converged"], (ours["status"], other["status"])
    rel = abs(ours["objective"] - other["objective"]) / abs(ours["objective"])
    assert rel <= 1e-6, f"{comp['problem']}: objectives {ours['objective']} vs {other['objective']} ({peer})"
    assert comp["objective_agreement"][peer]["agree"] is True
    # the same constraints: the peer's point satisfies every row and bound of our NLP
    v = comp["objective_agreement"][peer]["peer_point_violation_in_our_nlp"]
    assert v["rows"] <= 1e-6 and v["bounds"] <= 1e-6, v
    assert comp["void"] == []
    for tool in (ours, other):
        assert tool["build_s"] > 0 and tool["solve_s"] > 0 and tool["iterations"] > 0
        assert tool["resim_error"] >= 0
    r = comp["ratios"][peer]
    assert r["total_s"] > 0 and r["build_s"] > 0 and r["solve_s"] > 0


def test_tiny_benchmark_ours_vs_opti(tmp_path: Path) -> None:
    """Two-phase problem with a unique optimum: Opti is the same NLP and reaches the same objective."""
    res = _run(tmp_path, "--tiny", "--peers", "opti", "--problems", "double_integrator")
    (comp,) = res["comparisons"]
    assert comp["N"] == 4 and comp["degree"] == 3
    _check_pair(comp, "casadi.Opti")
    ours, opti = comp["tools"]["tjff-ocp"], comp["tools"]["casadi.Opti"]
    for key in ("n_x", "n_g", "n_eq", "dof"):
        assert ours[key] == opti[key], (key, ours[key], opti[key])
    md = (tmp_path / "compare_peers.md").read_text()
    assert "tjff-ocp" in md and "casadi.Opti" in md and "| valid |" in md
    assert int(res["machine"]["nproc"]) >= 1


@pytest.mark.slow
def test_rockit_reaches_the_same_optimum(tmp_path: Path) -> None:
    """rockit, on a two-phase problem with a unique optimum that exercises every translated feature
    (linkage, event, path and boundary constraints, Lagrange term, free durations): same objective
    to 1e-6 and the same degrees of freedom (rockit's NLP keeps extra mesh-point states tied by
    continuity equalities, so n_x and n_g differ)."""
    import rockit  # noqa: F401  (declared in the bench extra; its absence is a failure, not a skip)

    res = _run(tmp_path, "--runs", "1", "--no-extras", "--N", "5", "--peers", "rockit", "opti",
               "--problems", "double_integrator")
    (comp,) = res["comparisons"]
    _check_pair(comp, "rockit")
    _check_pair(comp, "casadi.Opti")
    assert comp["tools"]["tjff-ocp"]["dof"] == comp["tools"]["rockit"]["dof"]
    assert comp["tools"]["tjff-ocp"]["n_x"] < comp["tools"]["rockit"]["n_x"]


def test_basin_start_on_the_water_exit(tmp_path: Path) -> None:
    """``--basin NOISE``: every tool starts from our converged solution plus small noise, and on the
    water exit (several local minima within 2 %) ours and Opti then reach the same optimum to 1e-6;
    the start is recorded next to the table."""
    cmd = [sys.executable, "-m", "benchmarks.compare_peers", "--out", str(tmp_path), "--tiny", "--peers", "opti",
           "--problems", "water_exit", "--basin", "1e-3"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.loads((tmp_path / "compare_peers_basin.json").read_text())
    (comp,) = res["comparisons"]
    _check_pair(comp, "casadi.Opti")
    assert comp["start"].startswith("basin start") and comp["basin"]["noise"] == 1e-3
    base = comp["basin"]["base_objective"]
    assert abs(comp["tools"]["tjff-ocp"]["objective"] - base) <= 1e-6 * abs(base)
    assert "basin start" in (tmp_path / "compare_peers_basin.md").read_text()
