"""Controller YAML specs (one-line errors naming file:line: key) and the ``linearize`` CLI."""
from __future__ import annotations

import argparse
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.control import cli as control_cli
from tjff_ocp.control.spec import load_controller_spec
from tjff_ocp.errors import SpecError, TrimError

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = ROOT / "problems" / "vehicles" / "tjff.yaml"


def _write(tmp_path: Path, body: str, name: str = "spec.yaml") -> Path:
    p = tmp_path / name
    p.write_text(f"vehicle: {VEHICLE}\n" + textwrap.dedent(body))
    return p


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    control_cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_shipped_specs_load(model):
    for name in ("hover_underwater.yaml", "hover_air.yaml"):
        spec, m = load_controller_spec(ROOT / "problems" / name)
        assert m.state_names == model.state_names
        assert spec.closed_loop is not None and spec.closed_loop.search is not None
    spec, _ = load_controller_spec(ROOT / "problems" / "hover_underwater.yaml")
    # degrees at the edge, radians inside; groups expand
    assert spec.lqr.max_deviation["phi"] == pytest.approx(np.deg2rad(10))
    assert spec.lqr.max_deviation["beta_3"] == pytest.approx(np.deg2rad(30))
    assert spec.lqr.max_input["beta_dot_2"] == pytest.approx(np.deg2rad(170))
    assert spec.trim.condition().z_n == 1.0


@pytest.mark.parametrize("body,line,key,words", [
    ("trim: {mode: hover_water, depth: 1.0}\nlqr:\n  Q: {phi: -1.0}\n", 4, "lqr.Q",
     "Q is not positive semi-definite: weight of phi is -1.0"),
    ("trim: {mode: hover_water, depth: 1.0}\nlqr:\n  R: {omega: 0.0}\n", 4, "lqr.R",
     "R is not positive definite: weight of omega_1 is 0.0"),
    ("trim: {mode: hover_water, depth: 1.0}\nlqr:\n  max_deviation: {roll_deg: 5}\n", 4, "lqr.max_deviation",
     "unknown state 'roll_deg'; expected one of: x_n, y_n, z_n, phi"),
    ("trim: {mode: hover_water, depth: 1.0}\nclosed_loop:\n  perturbation: {zz: 0.1}\n", 4,
     "closed_loop.perturbation", "unknown state 'zz'"),
    ("trim: {mode: hover_water, depth: 1.0}\nlqr:\n  max_input: {beta_dot_deg: 5}\n", 4, "lqr.max_input",
     "beta_dot_1 is in rad/s, so it takes no '_deg' suffix"),
    ("trim: {mode: hover_water, depth: 1.0}\nlqr:\n  Q_matrix: [[1, 0], [0, 1]]\n", 4, "lqr.Q_matrix",
     "Q_matrix must be 16 x 16"),
    ("trim: {mode: hover_water, depth: 1.0}\nlqr:\n  R_matrix: " + str((-np.eye(8)).tolist()) + "\n", 4,
     "lqr.R_matrix", "R_matrix is not positive definite (smallest eigenvalue -1)"),
    ("trim: {mode: hover_water}\n", 2, "trim", "mode hover_water needs 'depth'"),
    ("trim: {mode: hover_air, altitude: 2, depth: 1}\n", 2, "trim", "'depth' belongs to mode hover_water"),
    ("trim: {mode: hover_water, depth: 1.0, tilts_deg: [1, 2]}\n", 2, "trim.tilts_deg", "at least 4 items"),
    ("trim: {mode: hover_water, depth: 1.0}\nlqr:\n  weights: {}\n", 4, "lqr.weights",
     "unknown key; expected one of: Q, Q_matrix, R, R_matrix, max_deviation, max_input"),
])
def test_bad_specs_give_one_line_errors(tmp_path, body, line, key, words):
    path = _write(tmp_path, body)
    with pytest.raises(SpecError) as exc:
        load_controller_spec(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}:{line}: {key}: "), msg
    assert words in msg
    assert "\n" not in msg


def test_non_psd_full_q_matrix(tmp_path):
    Q = np.eye(16)
    Q[0, 1] = Q[1, 0] = 2.0     # eigenvalues 3 and -1
    path = _write(tmp_path, f"trim: {{mode: hover_water, depth: 1.0}}\nlqr:\n  Q_matrix: {Q.tolist()}\n")
    with pytest.raises(SpecError, match=r"lqr\.Q_matrix: Q_matrix is not positive semi-definite \(smallest eigenvalue -1\)"):
        load_controller_spec(path)


def test_missing_vehicle_file(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("vehicle: nowhere.yaml\ntrim: {mode: float}\n")
    with pytest.raises(SpecError, match=r"s\.yaml:1: vehicle: vehicle file not found"):
        load_controller_spec(p)


def test_cli_writes_lqr_json(tmp_path, model, water_trim, water_design, capsys):
    path = _write(tmp_path, """\
        trim: {mode: hover_water, depth: 1.0}
        closed_loop:
          duration: 10.0
          perturbation: {phi_deg: 10, z_n: 0.2}
        """)
    out = tmp_path / "out"
    assert _run(["linearize", str(path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "roll restoring (CG below CB) oscillation" in printed and "converged" in printed
    data = json.loads((out / "lqr.json").read_text())
    assert data["state_names"] == list(model.state_names) and data["input_names"] == list(model.input_names)
    np.testing.assert_allclose(data["trim"]["x"], water_trim.x, atol=1e-9)
    np.testing.assert_allclose(data["trim"]["u"], water_trim.u, atol=1e-9)
    _, des, _, _ = water_design
    np.testing.assert_allclose(np.array(data["A"]), water_design[0].A, atol=1e-12)
    np.testing.assert_allclose(np.array(data["B"]), water_design[0].B, atol=1e-12)
    np.testing.assert_allclose(np.array(data["K"]), des.K, rtol=1e-6, atol=1e-9)   # default Bryson = fixture
    assert len(data["open_loop_eigenvalues"]) == 16 and len(data["closed_loop_eigenvalues"]) == 16
    assert max(e["re"] for e in data["closed_loop_eigenvalues"]) < 0
    assert data["closed_loop"]["converged"] is True
    assert (out / "closed_loop.csv").read_text().splitlines()[0].startswith("t [s],x_n [m]")


def test_cli_trim_that_does_not_exist(tmp_path):
    path = _write(tmp_path, "trim: {mode: hover_water, depth: 1.0, tilts_deg: [0, 0, 0, 0]}\n")
    with pytest.raises(TrimError, match="no hover_water trim: the heave acceleration"):
        _run(["linearize", str(path), "--out", str(tmp_path / "o")])
    assert not (tmp_path / "o" / "lqr.json").exists()


def test_main_cli_exits_nonzero_with_one_line(tmp_path, capsys):
    from tjff_ocp.cli import main
    path = _write(tmp_path, "trim: {mode: hover_air, altitude: 2.0, omega_range: [150, 400]}\n")
    assert main(["linearize", str(path), "--out", str(tmp_path / "o")]) != 0
    err = capsys.readouterr().err.strip()
    assert "no hover_air trim" in err and len(err.splitlines()) == 1


def test_cli_float_is_not_stabilizable(tmp_path):
    from tjff_ocp.errors import SolveError
    path = _write(tmp_path, "trim: {mode: float}\n")
    with pytest.raises(SolveError, match="not stabilizable"):
        _run(["linearize", str(path), "--out", str(tmp_path / "o")])
