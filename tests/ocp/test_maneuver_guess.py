"""The water-exit guess breaks the mirror symmetry of the problem; other water phases keep the trim
(plus the file's ``solver.guess_tilt_offset_deg``).

The mirror y_b -> -y_b maps rotor 1 to 3 and 2 to 4, reverses the spins and the tilt signs, so a
tilt pattern (b1, b2, b3, b4) is mirror-symmetric iff b1 = -b3 and b2 = -b4. Started on that
manifold, IPOPT stays on it and, for the water exit, converges to a saddle point of the NLP
(BENCHMARKS.md); the pre-tilted guess starts off it.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.model import build_model
from tjff_ocp.ocp.maneuver import EXIT_PRETILT, build_problem, hover_tilt_water
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.params import load_vehicle

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"


@pytest.fixture(scope="module")
def vehicle():
    params = load_vehicle()
    return params, build_model(params)


def _tilt_guess(ph) -> np.ndarray:
    return np.array([ph.x_guess[f"beta_{i}"] for i in range(1, 5)])  # (4, 2): start, end


def test_water_exit_guess_is_pre_tilted_off_the_mirror(vehicle):
    params, model = vehicle
    spec, _ = load_maneuver(PROBLEMS / "water_exit.yaml")
    built = build_problem(spec, model, params)
    sub = built.problem.phases[0]
    b = hover_tilt_water(params, params.thruster_water.omega_min)
    beta = _tilt_guess(sub)
    assert 0.1 < EXIT_PRETILT < math.pi / 2
    np.testing.assert_allclose(beta[:, 0], [b + EXIT_PRETILT, b + EXIT_PRETILT, -(b - EXIT_PRETILT),
                                            -(b - EXIT_PRETILT)], atol=1e-12)
    # off the mirror manifold by 2 e, and the vertical force of the guess is the trim's times cos e
    assert beta[0, 0] + beta[2, 0] == pytest.approx(2 * EXIT_PRETILT)
    assert np.cos(beta[:, 0]).sum() == pytest.approx(4 * math.cos(b) * math.cos(EXIT_PRETILT), rel=1e-12)
    assert any("pre-tilted" in n for n in built.notes)


@pytest.mark.parametrize("name, offset_deg", [("dive", 0.0), ("underwater_transit", 0.0)])
def test_other_water_phases_keep_the_trim_plus_the_files_offset(vehicle, name, offset_deg):
    """The water phases keep the hover trim, shifted in all four tilts by the file's
    ``solver.guess_tilt_offset_deg`` (the common mode, off the mirror by 2 x the offset)."""
    params, model = vehicle
    spec, _ = load_maneuver(PROBLEMS / f"{name}.yaml")
    assert spec.solver.guess_tilt_offset_deg == offset_deg
    e = math.radians(offset_deg)
    built = build_problem(spec, model, params)
    for ph, ps in zip(built.problem.phases, spec.phases):
        if ps.medium != "water" or ps.guess.beta_deg is not None:
            continue
        beta = _tilt_guess(ph)[:, 0]
        assert beta[0] + beta[2] == pytest.approx(2 * e) and beta[1] + beta[3] == pytest.approx(2 * e)
        assert beta[0] - e == pytest.approx(hover_tilt_water(params, ph.u_guess["omega_1"][0]))


def test_tilt_offset_shifts_every_phase_within_the_tilt_bounds(vehicle):
    """``solver.guess_tilt_offset_deg`` adds to the tilt guesses of every phase (air, surface hints,
    water trim alike), clipped to the phase's tilt bounds."""
    params, model = vehicle
    spec0, _ = load_maneuver(PROBLEMS / "dive.yaml", ["solver.guess_tilt_offset_deg=0"])
    spec, _ = load_maneuver(PROBLEMS / "dive.yaml", ["solver.guess_tilt_offset_deg=10",
                                                     "phases.entry.tilt_max_deg=95"])
    base = [_tilt_guess(ph) for ph in build_problem(spec0, model, params).problem.phases]
    moved = [_tilt_guess(ph) for ph in build_problem(spec, model, params).problem.phases]
    e = math.radians(10)
    np.testing.assert_allclose(moved[0], base[0] + e, atol=1e-12)       # airborne: 0 -> 10 deg
    np.testing.assert_allclose(moved[2], base[2] + e, atol=1e-12)       # submerged: the trim + 10 deg
    # entry: the file's hint (90, 90, -90, -90) deg + 10, the first two clipped at the new 95 deg bound
    np.testing.assert_allclose(np.degrees(moved[1][:, 0]), [95, 95, -80, -80], atol=1e-9)
