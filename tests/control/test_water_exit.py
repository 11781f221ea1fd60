"""TVLQR tracking of the planned water exit (problems/water_exit.yaml, solved by tjff_ocp.ocp) under
model mismatch, against open-loop replay of the planned controls.

The plan is made with a 15 % rotor-speed margin below each gear's maximum (a minimum-time plan rides
its limits, and no tracking controller can push a saturated rotor harder); the tracking controller
then saturates at the full gear range. That is how a plan meant for tracking is made in practice.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.control.lqr import weights
from tjff_ocp.control.tvlqr import reference_from_solution, tracking_law, tvlqr
from tjff_ocp.model import build_model
from tjff_ocp.ocp import solve
from tjff_ocp.ocp.maneuver import build_problem
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.params import load_vehicle
from tjff_ocp.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]

#: TVLQR must keep the worst position error this many times below open-loop replay.
FACTOR = 10.0


@pytest.fixture(scope="module")
def water_exit():
    params = load_vehicle(ROOT / "problems" / "vehicles" / "tjff.yaml")
    margin = 0.85
    w_max, a_max = params.thruster_water.omega_max * margin, params.thruster_air.omega_max * margin
    spec, vehicle = load_maneuver(ROOT / "problems" / "water_exit.yaml",
                                  overrides=[f"phases.submerged.omega_max={w_max}", f"phases.breach.omega_max={w_max}",
                                             f"phases.airborne.omega_max={a_max}"])
    params = load_vehicle(vehicle)
    model = build_model(params)
    built = build_problem(spec, model, params)
    sol = solve(built.problem, built.method, verbose=False)
    assert sol.success, sol.message
    return params, model, sol


# one sign in the default suite (each took ~100 s of a 54 min suite on the loaded machine), both with -m slow
@pytest.mark.parametrize("sign", [+1, pytest.param(-1, marks=pytest.mark.slow)], ids=["plus20", "minus20"])
def test_tvlqr_tracks_the_water_exit_under_mismatch(water_exit, sign):
    params, model, sol = water_exit
    ref = reference_from_solution(sol, params)
    assert ref.x[2, 0] > 0.3 and ref.x[2, -1] < -0.3          # starts under water, ends in air
    Q, R = weights(model, omega_range=(params.thruster_air.omega_min, params.thruster_air.omega_max))
    gains = tvlqr(model, ref, Q, R)
    k = 1 + 0.2 * sign
    true = build_model(params.replace(damping_linear=params.damping_linear * k,
                                      damping_quadratic=params.damping_quadratic * k,
                                      added_mass=params.added_mass * k, volume=params.volume * (1 + 0.01 * sign)))
    replay = simulate(true, ref.x[:, 0], np.clip(ref.u, ref.u_lb, ref.u_ub), ref.t, interp="zoh", rtol=1e-7, atol=1e-9)
    closed = simulate(true, ref.x[:, 0], tracking_law(ref, gains), ref.t, rtol=1e-7, atol=1e-9)
    assert closed.success
    e_cl = np.max(np.linalg.norm(closed.x[0:3] - ref.x[0:3], axis=0))
    e_ol = np.max(np.linalg.norm(replay.x[0:3] - ref.x[0:3], axis=0)) if replay.success else np.inf
    print(f"water exit, mismatch {sign:+d}: open loop {e_ol:.3f} m, TVLQR {e_cl:.3f} m")
    assert e_cl < 0.03
    assert e_ol / e_cl > FACTOR
