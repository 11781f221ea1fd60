"""The vehicle file: loading, provenance, and one-line errors for bad files."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.errors import ParameterFileError
from tjff_ocp.params import DEFAULT_VEHICLE, dump_vehicle_file, load_vehicle, load_vehicle_file

TEXT = DEFAULT_VEHICLE.read_text()


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "vehicle.yaml"
    p.write_text(text)
    return p


def line_of(text: str, needle: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), 1) if needle in ln)


def test_shipped_vehicle_loads_with_si_values(params):
    assert params.mass == 1.63
    assert params.arm_length == 0.19
    assert params.buoyancy_full / params.weight == pytest.approx(1.0225, rel=1e-3)
    np.testing.assert_allclose(params.added_mass, params.added_mass.T)
    assert params.added_mass[1, 3] == -0.042
    assert params.tilt_max == pytest.approx(np.pi)


def test_every_quantity_has_unit_and_source():
    vf = load_vehicle_file(DEFAULT_VEHICLE)
    n = 0
    for section in ("environment", "rigid_body", "hull", "thrusters", "actuators"):
        for _, q in getattr(vf, section):
            if hasattr(q, "source"):
                assert q.unit and re.match(r"(paper|published|assumed)", q.source)
                n += 1
    assert n >= 15


@pytest.mark.parametrize("old,new,key,expect,line_needle", [
    ("mass: {value: 1.63,", "mass: {value: -1.63,", "rigid_body.mass", "must be > 0", "  mass:"),
    ("mass: {value: 1.63, unit: kg,", "mass: {value: 1630, unit: g,", "rigid_body.mass", "unit must be 'kg'", "  mass:"),
    ("volume: {value: 1.67e-3,", "volume: {value: abc,", "rigid_body.volume", "must be a number", "  volume:"),
    ("      - [0.0,  -0.042,  0.0,   0.008,  0.0,   0.0]", "      - [0.0,   0.042,  0.0,   0.008,  0.0,   0.0]",
     "added_mass.matrix", "symmetric", "  matrix:"),
    ("      - [0.0,   0.0,    0.0,   0.0,    0.0,   0.010]", "      - [0.0,   0.0,    0.0,   0.0,    0.0,   -0.010]",
     "added_mass.matrix", "positive definite", "  matrix:"),
    ("hull:\n  height:", "hull:\n  heigth:", "hull.heigth", "unknown key", "heigth"),
    ("  arm_length: {value: 0.19, unit: m, source: \"published: 380 mm wheelbase, L = 0.19 m\"}\n", "",
     "thrusters.arm_length", "required key is missing", "thrusters:"),
    ("omega_min: {value: 150.0,", "omega_min: {value: 1500.0,", "thrusters.air", "must be below omega_max", "  air:"),
])
def test_bad_vehicle_file_gives_one_line_error(tmp_path, old, new, key, expect, line_needle):
    assert old in TEXT
    text = TEXT.replace(old, new, 1)
    path = write(tmp_path, text)
    with pytest.raises(ParameterFileError) as info:
        load_vehicle(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path) + ":")
    assert key in msg and expect in msg
    # the line number points into the offending block
    line = int(msg.split(":")[1])
    assert line == line_of(text, line_needle)


def test_duplicate_key_and_bad_yaml(tmp_path):
    p = write(tmp_path, TEXT.replace("name: TJ-FlyingFish\n", "name: TJ-FlyingFish\nname: again\n"))
    with pytest.raises(ParameterFileError, match=r"vehicle.yaml:\d+: name: duplicate key"):
        load_vehicle(p)
    p = write(tmp_path, "name: [unclosed\n")
    with pytest.raises(ParameterFileError, match="not valid YAML"):
        load_vehicle(p)
    with pytest.raises(ParameterFileError, match="cannot read file"):
        load_vehicle(tmp_path / "missing.yaml")


def test_dump_round_trip_and_no_overwrite(tmp_path):
    vf = load_vehicle_file(DEFAULT_VEHICLE)
    out = tmp_path / "copy.yaml"
    dump_vehicle_file(vf, out, header="copied")
    assert load_vehicle(out).mass == 1.63
    with pytest.raises(ParameterFileError, match="refusing to overwrite"):
        dump_vehicle_file(vf, out)
