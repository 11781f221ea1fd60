"""Three effects at once, named by the triple screening (tjff_ocp/ident/triple.py); slow (one 60 s record, about
170 s of CPU).

The record is blind seed 21 case 3000 of ``benchmarks/blind/triples.py`` (``--triples 8 --seed 21``): a rotor lag of
0.0843 s, a CG shift of (-2.05, +2.61) mm and a current of 0.182 m/s (+-20 % over 45 s), full state, random steps.
Before the triple screening it ended ``unexplained_residual``: no single refit passed every fold, and no pair left
the base parameters physical; the closest, ``current + cg_offset``, converged with the heave damping x3.58 and the
yaw damping x0.27 (the rotor lag missing). This case was looked at while writing the triple screening (tuned on).
"""
from __future__ import annotations

import numpy as np
import pytest

from blind_records import identify_truth
from tjff_blind.triples import draw_triples
from tjff_blind.truth import TruthConfig, simulate_record

pytestmark = pytest.mark.slow


def test_rotor_lag_cg_shift_and_current_are_named_together():
    case = next(c for c in draw_triples(8, 21) if c["id"] == 3000)
    rec = simulate_record(TruthConfig(effects=case["effects"], duration=60.0, rate=100.0, sensors=case["sensors"],
                                      amplitude=case["amplitude"], depth=case["depth"], excitation=case["excitation"],
                                      seed=case["seed"]))
    res = identify_truth(rec)
    assert res.verdict == "effect_found", (res.verdict, res.reason)
    assert sorted(a["name"] for a in res.accepted) == ["cg_offset", "current", "rotor_lag"]
    # found together, by the triple screening, in round 1
    assert all(a["round"] == 1 and len(a.get("fitted_jointly_with", [])) == 2 for a in res.accepted)
    est = {p["name"]: (p["estimate"], tuple(p["ci95"])) for a in res.accepted for p in a["parameters"]}
    truth = {e.name: e.values for e in case["effects"]}
    V, chi = truth["current"]["V"], truth["current"]["chi"]
    for name, value, tol in (("tau_rotor", truth["rotor_lag"]["tau"], 0.1),
                             ("x_G", truth["cg_shift"]["dx"], 0.15), ("y_G", truth["cg_shift"]["dy"], 0.15),
                             ("vc_n", V * np.cos(chi), 0.1), ("vc_e", V * np.sin(chi), 0.1)):
        v, (lo, hi) = est[name]
        # within its 95 % interval and within tol of the truth (the current's over the record's +-20 % change: of V)
        ref = V if name.startswith("vc_") else abs(value)
        assert lo <= value <= hi and abs(v - value) <= tol * ref, (name, v, lo, hi, value)
