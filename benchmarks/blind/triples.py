"""Three-effect cases for the blind evaluation (``python3 -m benchmarks.blind.run --triples N``).

Kept apart from :data:`benchmarks.blind.run.DRAWS` and :data:`~benchmarks.blind.run.COMBOS` so that the cases
drawn for a seed there stay what they were. Each case combines three effects of the truth's own forms
(:mod:`benchmarks.blind.truth`), magnitudes drawn by the same functions as the single effects; ids ``3000 + i``.
"""
from __future__ import annotations

import numpy as np

from .run import DRAWS, EXCITATIONS, SENSORS

__all__ = ["TRIPLES", "draw_triples"]

#: The combinations, in turn: an actuator lag, a static fault and a current (or a second actuator).
TRIPLES = (("rotor_lag", "cg_shift", "current"), ("servo_lag", "payload", "current"),
           ("rotor_lag", "servo_lag", "cg_shift"), ("rotor_lag", "cg_shift", "buoyancy"))


def draw_triples(n: int, seed: int) -> list[dict]:
    """``n`` three-effect cases (:data:`TRIPLES` in turn, full state and IMU + depth in turn per combination,
    random excitation family and magnitudes from ``seed``)."""
    rng = np.random.default_rng([seed, 3571])
    cases = []
    for i in range(n):
        kinds = TRIPLES[i % len(TRIPLES)]
        cases.append({"id": 3000 + i, "effects": tuple(DRAWS[k](rng) for k in kinds),
                      "excitation": EXCITATIONS[int(rng.integers(3))],
                      "excitation_unseen": EXCITATIONS[int(rng.integers(3))],
                      "sensors": SENSORS[(i // len(TRIPLES)) % 2], "amplitude": float(rng.uniform(0.7, 1.2)),
                      "depth": float(rng.uniform(0.8, 1.6)), "seed": int(rng.integers(1 << 30))})
    return cases
