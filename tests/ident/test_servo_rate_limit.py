"""A rate-limited tilt servo from the blind evaluation's independent truth (benchmarks/blind/truth.py: a
first-order servo clipped at 2 rad/s, its own integration, no import of tjff_ocp.ident) is named
``servo_rate_limit`` with the rate limit inside its 95 % interval (slow: a 30 s record at 100 Hz, ~6 min on a
shared 2-core machine)."""
from __future__ import annotations

import json

import pytest


#: The blind truth's servo rate limit [rad/s] (benchmarks/blind/truth.py).
TRUE_RATE_LIMIT = 2.0


@pytest.mark.slow
def test_blind_rate_limited_servo_is_named_with_its_rate_limit(tmp_path):
    """Case 5 of the blind draw (seed 7): servo lag 0.113 s on pilot-like doublets, full state. The
    first-order servo_lag alone leaves a held-out cost ~65 x the rate-limited model's; the accepted
    effect is servo_rate_limit, its rate limit's interval covers the truth, its time constant is within 0.5 %."""
    from tjff_blind.run import draw_cases, run_case

    case = next(c for c in draw_cases(12, 7) if "+".join(e.name for e in c["effects"]) == "servo_lag")
    row = run_case(case, tmp_path, 30.0, 100.0, 3000.0, [])
    rep = json.loads((tmp_path / f"case_{case['id']:03d}" / "ident" / "report.json").read_text())
    acc = {a["name"]: a for a in rep["accepted_effects"]}
    assert rep["verdict"] == "effect_found" and list(acc) == ["servo_rate_limit"], (row, rep["reason"])
    par = {p["name"]: p for p in acc["servo_rate_limit"]["parameters"]}
    lo, hi = par["k_servo"]["ci95"]
    assert 1.0 / hi <= TRUE_RATE_LIMIT <= 1.0 / lo, par["k_servo"]
    # the smooth knee biases the time constant by ~0.2 % (0.11314 [0.11295, 0.11333] for 0.11337 s at the
    # commit): within 0.5 % of the truth
    tau = case["effects"][0].values["tau"]
    assert par["tau_servo"]["estimate"] == pytest.approx(tau, rel=5e-3), (par["tau_servo"], tau)
    assert row["class"] == "right" and row["error_ratio"] >= 2.0, row
