"""Bad measured data gives one-line DataErrors naming the row and column."""
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.errors import DataError
from tjff_ocp.ident.data import read_data_csv, write_data_csv, noise_floor
from tjff_ocp.ident.synth import SynthConfig, synthesize


@pytest.fixture(scope="module")
def csv_text(tmp_path_factory) -> str:
    r = synthesize(SynthConfig(duration=4, rate=25, seed=3))
    p = tmp_path_factory.mktemp("d") / "ok.csv"
    write_data_csv(p, r.data)
    return p.read_text()


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


def _edit(text: str, row: int, col: str, value: str) -> str:
    lines = text.splitlines()
    names = [h.split(" [")[0] for h in lines[0].split(",")]
    cells = lines[row].split(",")
    cells[names.index(col)] = value
    lines[row] = ",".join(cells)
    return "\n".join(lines) + "\n"


def test_roundtrip(tmp_path, csv_text):
    ds = read_data_csv(_write(tmp_path, csv_text))
    assert ds.sensor_set == "full_state" and ds.n == 101
    assert abs(ds.dt - 0.04) < 1e-9


@pytest.mark.parametrize("col,value,where", [("p", "nan", "p"), ("omega_2", "inf", "omega_2")])
def test_nonfinite(tmp_path, csv_text, col, value, where):
    with pytest.raises(DataError) as e:
        read_data_csv(_write(tmp_path, _edit(csv_text, 7, col, value)))
    assert e.value.line == 8 and e.value.key == where and "\n" not in str(e.value)


def test_time_not_increasing(tmp_path, csv_text):
    lines = csv_text.splitlines()
    t5 = lines[5].split(",")[0]
    with pytest.raises(DataError, match="strictly increasing") as e:
        read_data_csv(_write(tmp_path, _edit(csv_text, 6, "t", t5)))
    assert e.value.line == 7 and e.value.key == "t"


def test_missing_column(tmp_path, csv_text):
    lines = csv_text.splitlines()
    keep = [i for i, h in enumerate(lines[0].split(",")) if not h.startswith("beta_3")]
    text = "\n".join(",".join(ln.split(",")[i] for i in keep) for ln in lines) + "\n"
    with pytest.raises(DataError, match="missing required column") as e:
        read_data_csv(_write(tmp_path, text))
    assert e.value.key == "beta_3"


def test_degrees_instead_of_radians(tmp_path, csv_text):
    with pytest.raises(DataError, match="degrees") as e:
        read_data_csv(_write(tmp_path, _edit(csv_text, 10, "phi", "12.5")))
    assert e.value.line == 11 and e.value.key == "phi"


def test_wrong_unit_in_header(tmp_path, csv_text):
    text = csv_text.replace("phi [rad]", "phi [deg]", 1)
    with pytest.raises(DataError, match="expected 'rad'"):
        read_data_csv(_write(tmp_path, text))


def test_no_excitation(tmp_path, csv_text):
    lines = csv_text.splitlines()
    names = [h.split(" [")[0] for h in lines[0].split(",")]
    first = lines[1].split(",")
    out = [lines[0]]
    for ln in lines[1:]:
        cells = ln.split(",")
        for c in ("omega_1", "omega_2", "omega_3", "omega_4", "beta_1", "beta_2", "beta_3", "beta_4"):
            cells[names.index(c)] = first[names.index(c)]
        out.append(",".join(cells))
    with pytest.raises(DataError, match="too little excitation"):
        read_data_csv(_write(tmp_path, "\n".join(out) + "\n"))


def test_extra_column_ignored_with_notice(tmp_path, csv_text):
    lines = csv_text.splitlines()
    lines = [lines[0] + ",battery [V]"] + [ln + ",15.1" for ln in lines[1:]]
    ds = read_data_csv(_write(tmp_path, "\n".join(lines) + "\n"), verbose=False)
    assert any("battery" in n for n in ds.notices)


def test_noise_floor_estimator():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 10, 2000)
    y = np.sin(t)[None] + 0.01 * rng.standard_normal((1, t.size))
    assert abs(noise_floor(y)[0] - 0.01) < 0.0015
