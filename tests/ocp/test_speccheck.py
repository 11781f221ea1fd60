"""Pre-solve contradiction checks: one line ``file:line: key.path: ...``, exit 2, no solve (issue 14)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _solve(tmp_path: Path, spec: str, *sets: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "tjff_ocp.cli", "solve", str(ROOT / "problems" / spec), "--quiet",
           "--out", str(tmp_path / "out")]
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.parametrize("spec, sets, key, words", [
    ("underwater_transit.yaml", ["phases.transit.end.depth=2.5"], "phases[0].end.depth",
     ["end depth 2.5 m", "depth [0.3, 2] m"]),
    ("water_exit.yaml", ["phases.airborne.end.altitude=5", "phases.airborne.altitude.max=2"],
     "phases[2].end.altitude", ["end altitude 5 m", "altitude [-inf, 2] m"]),
    ("dive.yaml", ["phases.airborne.omega_max=100"], "phases[0].omega_max", ["[150, 100] rad/s"]),
    ("dive.yaml", ["phases.submerged.end.vertical_speed=1"], "phases[2].end.vertical_speed", ["hover"]),
    ("dive.yaml", ["phases.airborne.end.roll_deg=40"], "phases[0].end.roll_deg", ["roll limit"]),
    ("water_exit.yaml", ["phases.submerged.end.pitch_deg=25"], "phases[0].end.pitch_deg",
     ["next phase 'breach'", "pitch limit"]),
    # hover force balance (issue 14): rotor limit below hover thrust in the air, a tilt range that
    # cannot point the thrust down at a level underwater hover of the buoyant vehicle
    ("water_exit.yaml", ["phases.airborne.omega_max=400"], "phases[2].omega_max",
     ["hover at the end of phase 'airborne'", "at most 7.1 N", "must be at least 599.7 rad/s"]),
    ("dive.yaml", ["phases.airborne.omega_max=500"], "phases[0].omega_max",
     ["hover at the start of phase 'airborne'", "must be at least 599.7 rad/s"]),
    ("water_exit.yaml", ["phases.submerged.tilt_max_deg=60", "phases.submerged.tilt_min_deg=-60"],
     "phases[0].tilt_max_deg", ["level: roll and pitch 0", "tilt in [-60, 60] deg", "[1.8, 90] N"]),
    ("underwater_transit.yaml", ["phases.transit.depth.max=0.8"], "phases[0].start.depth",
     ["start depth 1 m", "depth [0.3, 0.8] m"]),
])
def test_contradiction_is_one_line_naming_the_key(spec, sets, key, words):
    from tjff_ocp.errors import SpecError
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines
    from tjff_ocp.params import load_vehicle

    path = ROOT / "problems" / spec
    m, vehicle = load_maneuver(path, sets)
    with pytest.raises(SpecError) as exc:
        check_maneuver(m, load_vehicle(vehicle), path, load_lines(path))
    text = str(exc.value)
    assert "\n" not in text
    assert text.startswith(f"{path}:") and text[len(f"{path}:"):].split(":")[0].isdigit(), text
    assert f": {key}: " in text
    for w in words:
        assert w in text, text


def test_shipped_maneuvers_pass_the_checks():
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines
    from tjff_ocp.params import load_vehicle

    for name in ("water_exit", "dive", "surface_dive", "underwater_transit"):
        path = ROOT / "problems" / f"{name}.yaml"
        m, vehicle = load_maneuver(path)
        check_maneuver(m, load_vehicle(vehicle), path, load_lines(path))  # no error


def test_cli_exits_2_with_one_line_before_solving(tmp_path):
    spec = "underwater_transit.yaml"
    r = _solve(tmp_path, spec, "phases.transit.end.depth=2.5")
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr  # no banner, no IPOPT log, no traceback
    assert lines[0].startswith(f"tjff-ocp solve: error: {ROOT / 'problems' / spec}:")
    assert ": phases[0].end.depth: end depth 2.5 m is outside the depth bounds" in lines[0]
    assert not (tmp_path / "out").exists()  # nothing solved, nothing written


def test_line_number_points_at_the_key():
    from tjff_ocp.errors import SpecError
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines
    from tjff_ocp.params import load_vehicle

    path = ROOT / "problems" / "underwater_transit.yaml"
    m, vehicle = load_maneuver(path, ["phases.transit.end.depth=2.5"])
    with pytest.raises(SpecError) as exc:
        check_maneuver(m, load_vehicle(vehicle), path, load_lines(path))
    line_no = exc.value.line
    text = (ROOT / "problems" / "underwater_transit.yaml").read_text().splitlines()
    assert text[line_no - 1].strip().startswith("depth:")  # the end.depth line of the file
    assert "end:" in "\n".join(text[max(0, line_no - 8):line_no - 1])


@pytest.mark.parametrize("spec, sets", [
    ("water_exit.yaml", ["phases.airborne.omega_max=600"]),  # just above sqrt(W / (4 K_t)) = 599.7 rad/s
    ("water_exit.yaml", ["phases.submerged.tilt_max_deg=95", "phases.submerged.tilt_min_deg=-95"]),
    ("underwater_transit.yaml", ["phases.transit.omega_max=12"]),
])
def test_hover_checks_pass_feasible_limits(spec, sets):
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.speccheck import check_maneuver, load_lines
    from tjff_ocp.params import load_vehicle

    path = ROOT / "problems" / spec
    m, vehicle = load_maneuver(path, sets)
    check_maneuver(m, load_vehicle(vehicle), path, load_lines(path))  # no error: the check only refuses the impossible


def test_hover_balance_matches_the_model():
    """The balance the check uses (sum T_i cos(beta_i) = W - B at a level hover) is the model's: at the
    trim (b, b, -b, -b) it implies, the model's accelerations vanish; 1 % more thrust does not hold."""
    import numpy as np

    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import hover_tilt_water
    from tjff_ocp.ocp.speccheck import _buoyancy
    from tjff_ocp.params import load_vehicle

    params = load_vehicle(ROOT / "problems" / "vehicles" / "tjff.yaml")
    model = build_model(params)
    zs = params.z_surface
    b = hover_tilt_water(params, 20.0)
    x = np.zeros(model.nx)
    x[model.state_names.index("z_n")] = zs + 1.0
    x[12:16] = [b, b, -b, -b]
    nu_dot = np.array(model.f(x, np.r_[[20.0] * 4, [0.0] * 4])).ravel()[6:12]
    assert np.max(np.abs(nu_dot)) < 1e-9
    assert params.weight - _buoyancy(params, 1.0) == pytest.approx(params.weight - params.buoyancy_full, abs=1e-12)
    nu_dot2 = np.array(model.f(x, np.r_[[20.0 * 1.005] * 4, [0.0] * 4])).ravel()[6:12]
    assert abs(nu_dot2[2]) > 1e-3
