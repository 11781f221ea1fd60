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
