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


_VARIANTS_SCRIPT = r"""
import copy, json
import casadi as ca
import numpy as np
from benchmarks.compare_peers import load_problems, _setup, _ipopt_opts
from benchmarks.peers.rockit_radau import RockitRadau

case = load_problems(["double_integrator"], 4, 3)["double_integrator"]
out = {}
for merge, handover in ((True, "opti"), (False, "public")):
    problem = copy.deepcopy(case.problem)
    _, guess, xs, us, Ts = _setup(case, problem)
    peer = RockitRadau(problem, case.method, guess, xs, us, Ts, ipopt_options=_ipopt_opts(case),
                       merge_rows=merge, guess_handover=handover)
    peer.ocp._transcribed
    if handover == "opti":
        peer._set_point(guess)
    opti = peer.ocp._method.opti
    vals = opti.initial()
    x0 = np.array(opti.debug.value(opti.x, vals)).ravel()
    g = np.array(opti.debug.value(opti.g, vals)).ravel()
    lbg = np.array(opti.debug.value(opti.lbg, vals)).ravel()
    ubg = np.array(opti.debug.value(opti.ubg, vals)).ravel()
    f = float(opti.debug.value(opti.f, vals))
    key = np.lexsort((np.round(g, 12), np.round(ubg, 12), np.round(lbg, 12)))  # rows up to their order
    out[f"{merge}-{handover}"] = {"x0": x0.tolist(), "f": f, "g": g[key].tolist(), "lbg": lbg[key].tolist(),
                                  "ubg": ubg[key].tolist(), "n_subject_to": int(opti.ng)}
print("RESULT" + json.dumps(out))
"""


def test_rockit_peer_variants_are_one_nlp_from_one_start() -> None:
    """The expert peer (rows merged into one ``subject_to`` per grid, the guess set on rockit's
    transcribed variables) and the previous peer (at most four ``subject_to`` per bound set, the guess
    through ``stage.set_initial``) hand IPOPT the same start, the same objective and the same rows
    (up to their order) on the two-phase double integrator: the build-time lever changes no number."""
    import rockit  # noqa: F401

    proc = subprocess.run([sys.executable, "-c", _VARIANTS_SCRIPT], cwd=REPO, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.loads(proc.stdout.split("RESULT", 1)[1])
    a, b = res["True-opti"], res["False-public"]
    x0a, x0b = np.array(a["x0"]), np.array(b["x0"])
    assert x0a.shape == x0b.shape and np.abs(x0a).max() > 0.1  # a real guess, not rockit's zeros
    assert np.allclose(x0a, x0b, rtol=0, atol=1e-12), np.abs(x0a - x0b).max()
    assert abs(a["f"] - b["f"]) <= 1e-12 * max(1.0, abs(a["f"]))
    for k in ("lbg", "ubg", "g"):
        va, vb = np.array(a[k]), np.array(b[k])
        assert va.shape == vb.shape, (k, va.shape, vb.shape)
        fin = np.isfinite(va)
        assert np.array_equal(fin, np.isfinite(vb)) and np.allclose(va[fin], vb[fin], rtol=0, atol=1e-10), k
