"""Maneuver files: schema validation with one-line errors naming file, line and key path."""
from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pytest
import yaml

from tjff_ocp.errors import SpecError
from tjff_ocp.ocp import cli
from tjff_ocp.ocp.spec import apply_overrides, json_schema, load_maneuver

ROOT = Path(__file__).resolve().parents[2]
PROBLEMS = ROOT / "problems"
SHIPPED = ["water_exit", "dive", "surface_dive", "underwater_transit"]


def _write(tmp_path: Path, text: str, name: str = "m.yaml") -> Path:
    (tmp_path / "vehicles").mkdir(exist_ok=True)
    (tmp_path / "vehicles" / "tjff.yaml").write_text((PROBLEMS / "vehicles" / "tjff.yaml").read_text())
    p = tmp_path / name
    p.write_text(text)
    return p


def _edit(src: str, old: str, new: str) -> str:
    assert old in src, old
    return src.replace(old, new, 1)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_files_validate(name):
    spec, vehicle = load_maneuver(PROBLEMS / f"{name}.yaml")
    assert spec.name == name and vehicle.is_file()
    assert all(p.duration.fixed is not None or p.duration.min > 0 for p in spec.phases)


WATER_EXIT = (PROBLEMS / "water_exit.yaml").read_text()

BAD = [
    # (old, new, key path, message fragment)
    ("duration: {min: 0.5, max: 6.0, guess: 2.0}", "duration: {min: abc, max: 6.0}",
     "phases[0].duration.min", "valid number"),
    ("    roll_max_deg: 30\n    pitch_max_deg: 30\n    start:", "    roll_max_deg: 30\n    pitch_max_deg: 30\n    depht: {min: 0}\n    start:",
     "phases[0].depht", "unknown key"),
    ("      roll_deg: {min: -10, max: 10}", "      roll_deg: {min: 10, max: -10}",
     "phases[0].end.roll_deg", "above upper bound"),
    ("      depth: 0.05\n", "      depth: -0.5\n", "phases[0]", "water phase cannot have its end in the air"),
    ("duration: {min: 0.15, max: 1.5, guess: 0.3}", "duration: {min: 0, max: 1.5}",
     "phases[1].duration", "strictly positive lower bound"),
    ("duration: {min: 0.15, max: 1.5, guess: 0.3}", "duration: {max: 1.5}",
     "phases[1].duration", "strictly positive lower bound"),
    ("    medium: surface\n", "    medium: air\n", "phases", "needs a surface phase"),
    ("    medium: surface\n", "    medium: lava\n", "phases[1].medium", "'water', 'air' or 'surface'"),
    ("      pitch_deg: 0\n      yaw_deg: 0", "      pitch_deg: 95\n      yaw_deg: 0", "phases[0].start", "(-90, 90)"),
    ("  intervals: 30", "  intervals: many", "transcription.intervals", "valid integer"),
]


@pytest.mark.parametrize("old, new, key, fragment", BAD)
def test_malformed_files_give_one_line_errors(tmp_path, old, new, key, fragment):
    path = _write(tmp_path, _edit(WATER_EXIT, old, new))
    with pytest.raises(SpecError) as exc:
        load_maneuver(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert re.match(rf"^{re.escape(str(path))}:\d+: ", msg), msg
    assert f" {key}" in msg or f": {key}:" in msg, msg
    assert fragment in msg, msg
    # the line number points at the offending key (or its parent mapping)
    line = int(msg.split(":")[1])
    text_line = path.read_text().splitlines()[line - 1]
    last = [k for k in re.split(r"[.\[\]]", key) if k and not k.isdigit()][-1]
    assert last in text_line or "name:" in text_line or "- " in text_line, (line, text_line)


def test_cli_reports_bad_file_with_exit_2(tmp_path, capsys):
    path = _write(tmp_path, _edit(WATER_EXIT, "duration: {min: 0.15, max: 1.5, guess: 0.3}",
                                  "duration: {min: 0, max: 1.5}"))
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["solve", str(path), "--out", str(tmp_path / "out")])
    assert args.func(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "strictly positive lower bound" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "out").exists()


def test_vehicle_file_missing(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(WATER_EXIT)
    with pytest.raises(SpecError, match="vehicle file not found"):
        load_maneuver(path)


def test_overrides_by_index_and_name():
    data = yaml.safe_load(WATER_EXIT)
    out = apply_overrides(data, ["phases.breach.duration.min=0.2", "phases[0].roll_max_deg=25",
                                 "transcription.method=hermite_simpson"], "x.yaml")
    assert out["phases"][1]["duration"]["min"] == 0.2 and out["phases"][0]["roll_max_deg"] == 25
    assert out["transcription"]["method"] == "hermite_simpson"
    assert data["phases"][1]["duration"]["min"] == 0.15  # the original is untouched
    with pytest.raises(SpecError, match="no list item named"):
        apply_overrides(data, ["phases.nope.duration.min=1"], "x.yaml")
    spec, _ = load_maneuver(PROBLEMS / "water_exit.yaml", ["phases.breach.duration.min=0.2"])
    assert spec.phases[1].duration.min == 0.2
    with pytest.raises(SpecError, match="strictly positive"):
        load_maneuver(PROBLEMS / "water_exit.yaml", ["phases.breach.duration.min=0"])


def test_json_schema_export(capsys):
    schema = json_schema()
    assert schema["title"] == "tjff-ocp maneuver file"
    assert {"phases", "objective", "transcription", "vehicle"} <= set(schema["properties"])
    assert "PhaseSpec" in schema["$defs"] and "medium" in schema["$defs"]["PhaseSpec"]["properties"]
    parser = argparse.ArgumentParser()
    cli.register(parser.add_subparsers())
    args = parser.parse_args(["solve", "--schema"])
    assert args.func(args) == 0
    assert json.loads(capsys.readouterr().out)["title"] == "tjff-ocp maneuver file"
