"""Result files: the vehicle-file fragment (merged into a real vehicle file), fit.json, steady points."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from tjff_ocp.params import DEFAULT_VEHICLE, load_vehicle
from tjff_ocp.results import read_csv
from tjff_ocp.thruster.pipeline import IdentifyOptions, identify
from tjff_ocp.thruster.report import fragment, summary, write_fragment, write_steady_points, write_summary
from tjff_ocp.thruster.synth import preset, synth_bench


@pytest.fixture(scope="module")
def ident():  # type: ignore[no-untyped-def]
    return identify(synth_bench(preset("water", seed=1)), "water")


def test_fragment_merges_into_the_vehicle_file(ident, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    frag_path = tmp_path / "thruster_water.yaml"
    write_fragment(ident, frag_path)
    frag = yaml.safe_load(frag_path.read_text())
    assert list(frag) == ["thrusters"] and list(frag["thrusters"]) == ["water"]
    body = frag["thrusters"]["water"]
    assert set(body) == {"K_t", "K_q", "omega_min", "omega_max"}
    assert body["K_t"]["unit"] == "N s^2, N s, N" and body["K_q"]["unit"] == "N m s^2, N m s, N m"
    assert all(body[k]["source"].startswith("bench") for k in body)
    vehicle = yaml.safe_load(Path(DEFAULT_VEHICLE).read_text())
    vehicle["thrusters"]["water"] = body
    merged = tmp_path / "merged.yaml"
    merged.write_text(yaml.safe_dump(vehicle, sort_keys=False))
    params = load_vehicle(merged)
    np.testing.assert_allclose(params.thruster_water.K_t, ident.fit.thrust.coef, rtol=1e-5)
    np.testing.assert_allclose(params.thruster_water.K_q, ident.fit.torque.coef, rtol=1e-5)
    assert params.thruster_water.omega_min == pytest.approx(ident.fit.omega_min, rel=1e-5)
    assert params.thruster_water.omega_max == pytest.approx(ident.fit.omega_max, rel=1e-5)


def test_summary_and_steady_points(ident, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    write_summary(ident, IdentifyOptions(), tmp_path / "fit.json")
    s = json.loads((tmp_path / "fit.json").read_text())
    assert s["status"] == "ok" and s["problems"] == []
    assert s["segments"]["used_in_fit"] == 15 and s["segments"]["up"] == 8 and s["segments"]["down"] == 7
    k1 = s["thrust"]["coefficients"]["K_t1"]
    assert k1["value"] == pytest.approx(ident.fit.thrust.coef[0]) and k1["unit"] == "N s^2"
    assert k1["ci95"][0] < k1["value"] < k1["ci95"][1]
    assert s["mape_percent"]["thrust"]["up"] == pytest.approx(ident.fit.mape["thrust"]["up"])
    assert set(s["mape_percent"]["torque"]) == {"up", "down", "all"}
    assert s["filter"]["thrust"]["order"] == 3 and s["filter"]["thrust"]["f_pass_Hz"] == 10.0
    assert s["filter"]["torque"]["filtered"] and s["input"]["torque_identified"]
    assert list(s["branches"]) == ["forward"] and s["branches"]["forward"]["n_speed_levels"] >= 8
    write_steady_points(ident, tmp_path / "steady_points.csv")
    with open(tmp_path / "steady_points.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert "omega [rad/s]" in rows[0] and "thrust [N]" in rows[0] and "torque [N m]" in rows[0]
    assert len(rows) == len(ident.segments)
    used = [r for r in rows if r["used_in_fit"] == "1"]
    w = np.array([float(r["omega [rad/s]"]) for r in used])
    np.testing.assert_allclose([float(r["thrust_model [N]"]) for r in used], ident.fit.thrust(w), rtol=1e-12)
    cols, units = read_csv(tmp_path / "steady_points.csv")  # reloadable with the project's reader
    assert units["omega"] == "rad/s" and units["torque"] == "N m"
    np.testing.assert_allclose(cols["thrust"], [s.thrust for s in ident.segments], rtol=1e-12)


def test_refused_fit_has_no_fragment() -> None:
    r = identify(synth_bench(preset("air", seed=4, offset_thrust=0.8)), "air")
    assert not r.fit.ok
    s = summary(r, IdentifyOptions())
    assert s["status"] == "refused" and "zero rotor speed" in s["problems"][0]
    r2 = identify(synth_bench(preset("air", seed=4, offset_thrust=0.8)), "air", IdentifyOptions(offset_tol=0.5))
    assert fragment(r2)["thrusters"]["air"]["K_t"]["value"][2] == pytest.approx(r2.fit.thrust.coef[2], rel=1e-5)
