"""`tjff-ocp simulate`: outputs, and one-line errors with a non-zero exit code."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.cli import main
from tjff_ocp.results import read_csv

ROOT = Path(__file__).resolve().parents[2]


def test_simulate_float_writes_csv_json_and_plots(tmp_path):
    out = tmp_path / "sim"
    assert main(["simulate", str(ROOT / "problems" / "simulate_float.yaml"), "--out", str(out)]) == 0
    cols, units = read_csv(out / "simulation.csv")
    assert units["t"] == "s" and units["z_n"] == "m" and units["phi"] == "rad" and units["omega_1"] == "rad/s"
    # released at 1 m it rises to the surface and rights itself
    assert cols["z_n"][0] == 1.0 and cols["z_n"][-1] < 0.1
    assert abs(cols["phi"][-1]) < np.deg2rad(2)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "success"
    for name in ("states", "tilt_angles", "rotor_speeds", "depth", "side_view"):
        assert (out / f"{name}.png").stat().st_size > 10_000


def test_bad_spec_gives_one_line_error_and_exit_code(tmp_path, capsys):
    spec = tmp_path / "bad.yaml"
    shutil.copytree(ROOT / "problems" / "vehicles", tmp_path / "vehicles")
    spec.write_text("vehicle: vehicles/tjff.yaml\nduration: 1.0\nsample_time: 0.1\ncontrols:\n"
                    "  - {t: 0.0, omega: [1, 2, 3]}\n")
    assert main(["simulate", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "bad.yaml:5: controls[0].omega" in err
    spec.write_text("vehicle: vehicles/tjff.yaml\nduration: 1.0\nsample_time: 0.1\nspeed: 3\n"
                    "controls:\n  - {t: 0.0, omega: [1, 2, 3, 4]}\n")
    assert main(["simulate", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml:4: speed: unknown key" in err
