"""The fit-thruster subcommand, through register() and as python -m."""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tjff_ocp.errors import SolveError, TjffError
from tjff_ocp.thruster import cli
from tjff_ocp.thruster.bench import write_bench_csv
from tjff_ocp.thruster.synth import preset, synth_bench

ROOT = Path(__file__).resolve().parents[2]


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="tjff-ocp")
    sub = parser.add_subparsers(dest="command", required=True)
    cli.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def test_fit_thruster_writes_all_results(bench_files: dict[str, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "res"
    assert _run(["fit-thruster", str(bench_files["air"]), "--medium", "air", "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["thruster_air.yaml", "fit.json", "steady_points.csv", "signals.png",
                            "fit_thrust.png", "fit_torque.png"])
    s = json.loads((out / "fit.json").read_text())
    assert s["status"] == "ok" and s["medium"] == "air"
    assert s["thrust"]["coefficients"]["K_t1"]["value"] == pytest.approx(1.11e-5, rel=0.10)
    captured = capsys.readouterr()
    assert "MAPE (eq. 34)" in captured.out and "K_t1 = " in captured.out
    assert "found 17 steady segments (15 used: 8 up, 7 down)" in captured.err  # progress on stderr
    # a second run must not overwrite the results
    before = (out / "fit.json").read_bytes()
    with pytest.raises(TjffError, match=r"thruster_air.yaml: exists; pass --force"):
        _run(["fit-thruster", str(bench_files["air"]), "--medium", "air", "--out", str(out)])
    assert (out / "fit.json").read_bytes() == before
    assert _run(["fit-thruster", str(bench_files["air"]), "--medium", "air", "--out", str(out),
                 "--force", "--no-constant", "--quiet", "--no-plots"]) == 0
    s2 = json.loads((out / "fit.json").read_text())
    assert s2["thrust"]["coefficients"]["K_t3"] == {"value": 0.0, "unit": "N", "fitted": False,
                                                   "stderr": 0.0, "ci95": [0.0, 0.0]}


def test_refused_fit_is_saved_and_raises(tmp_path: Path) -> None:
    bench = tmp_path / "offset.csv"
    write_bench_csv(bench, synth_bench(preset("air", seed=4, offset_thrust=0.8, n_levels=6, hold=2.0)))
    out = tmp_path / "res"
    with pytest.raises(SolveError) as err:
        _run(["fit-thruster", str(bench), "--medium", "air", "--out", str(out), "--no-plots", "--quiet"])
    msg = str(err.value)
    assert "\n" not in msg and "offset.csv: thruster fit refused" in msg and "zero rotor speed" in msg
    assert json.loads((out / "fit.json").read_text())["status"] == "refused"
    assert not (out / "thruster_air.yaml").exists()
    assert _run(["fit-thruster", str(bench), "--medium", "air", "--out", str(out), "--no-plots",
                 "--quiet", "--force", "--tare"]) == 0
    assert (out / "thruster_air.yaml").exists()


def test_out_must_be_a_directory(bench_files: dict[str, Path], tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("mine")
    with pytest.raises(TjffError, match="must be a directory"):
        _run(["fit-thruster", str(bench_files["water"]), "--medium", "water", "--out", str(f)])
    assert f.read_text() == "mine"


def test_module_entry_point(bench_files: dict[str, Path], tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t [s],thrust [N],torque [N m]\n0,1,2\n")
    p = subprocess.run([sys.executable, "-m", "tjff_ocp.thruster.cli", "fit-thruster", str(bad),
                        "--medium", "water", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert lines[-1].startswith("tjff-ocp fit-thruster: error: ") and "bad.csv:1: omega: missing column 'omega [rad/s]'" in lines[-1]
    assert "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-m", "tjff_ocp.thruster.cli", "fit-thruster", str(bench_files["water"]),
                        "--medium", "water", "--out", str(tmp_path / "o"), "--no-plots", "--quiet"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "o" / "thruster_water.yaml").exists()


def test_registered_in_the_project_command_line() -> None:
    from tjff_ocp.cli import build_parser

    args = build_parser().parse_args(["fit-thruster", "b.csv", "--medium", "air", "--out", "o", "--tare"])
    assert args.func is cli.run and args.tare and args.medium == "air"
