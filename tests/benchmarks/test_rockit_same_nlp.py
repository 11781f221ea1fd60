"""The rockit peer solves the same NLP as the engine (quick: the two-phase double integrator, N = 4).

"Same NLP" is checked both ways: rockit's converged point evaluated in our NLP (every row and bound,
the Bernstein rows that bound the control polynomial between the nodes and the phase-start path
rows included) and our converged point evaluated in rockit's NLP (every row rockit hands to
IPOPT), each feasible to IPOPT's tolerance and with the same objective there to 1e-6. A peer
missing the between-node control rows fails here: its optimum sits 6e-4 lower in J and violates
our ``control_hull_bound`` rows by 0.23 (measured before the rows were added). The second phase
bounds a state (vel <= 1.1, active through its ``state_hull_bound`` rows while the nodes stay below
1.096): a peer without the state rows (interior collocation states box-bounded instead) fails too,
its optimum 2.7e-4 lower in J and violating our ``state_hull_bound[vel]`` rows by 0.013 (measured
with the rockit peer before the state rows were added). No timing is asserted.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def test_rockit_peer_is_the_same_nlp_on_a_small_case(tmp_path: Path) -> None:
    import rockit  # noqa: F401  (benchmark dependency, pyproject's bench extra: its absence is a failure)

    # a subprocess: tests/benchmarks shadows the top-level ``benchmarks`` package under pytest
    cmd = [sys.executable, "-m", "benchmarks.compare_peers", "--out", str(tmp_path), "--tiny", "--peers", "rockit",
           "--problems", "double_integrator"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (comp,) = json.loads((tmp_path / "compare_peers.json").read_text())["comparisons"]
    assert comp["N"] == 4 and comp["degree"] == 3
    ours, peer = comp["tools"]["tjff-ocp"], comp["tools"]["rockit"]
    assert ours["converged"] and peer["converged"], (ours["status"], peer["status"])
    a = comp["objective_agreement"]["rockit"]
    # rockit's point in our NLP: feasible, and our objective there is rockit's objective
    pv = a["peer_point_violation_in_our_nlp"]
    assert pv["rows"] <= 1e-6 and pv["bounds"] <= 1e-6, pv
    assert abs(pv["objective"] - peer["objective"]) <= 1e-6 * abs(peer["objective"])
    # our point in rockit's NLP: feasible, and rockit's objective there is ours
    ev = a["our_point_in_peer_nlp"]
    assert ev is not None and ev["n_rows"] > 0
    assert ev["rows"] <= 1e-6, ev  # relative to the bound where it exceeds 1
    assert abs(ev["objective"] - ours["objective"]) <= 1e-6 * abs(ours["objective"])
    assert a["same_nlp"] is True and a["same_nlp_checked_both_ways"] is True
    # one problem with a unique optimum: the same optimum
    assert a["rel_diff"] <= 1e-6 and a["agree"] is True and comp["void"] == []
    # same degrees of freedom (rockit keeps a state per mesh point tied by continuity equalities)
    assert ours["dof"] == peer["dof"] and ours["n_x"] < peer["n_x"]
    # the CPU split the benchmark reports is there and adds up
    cpu = peer["cpu"]
    parts = cpu["graph"] + cpu["transcription"] + cpu["guess"] + cpu["nlpsol"]
    assert np.isclose(parts, cpu["build"]) and cpu["solve"] > 0 and ours["cpu"]["solve"] > 0
