"""Study files: validation with one-line errors naming file:line: key and the nearest valid path;
grid, random and Latin-hypercube cases (reproducible from the seed, with the right distributions)."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.errors import SpecError
from tjff_ocp.study.sampling import case_id, make_cases
from tjff_ocp.study.spec import load_study

SOLVE_HEAD = """
name: s
base:
  kind: solve
  spec: @STUDIES@/small_transit.yaml
"""


def _err(write_study, text: str) -> str:
    with pytest.raises(SpecError) as ei:
        load_study(write_study(text))
    msg = str(ei.value)
    assert "\n" not in msg
    return msg


def test_grid_cases_and_nominals(write_study, lqr_study):
    st = load_study(write_study(lqr_study))
    cases = make_cases(st)
    assert len(cases) == 8
    assert [c.values["depth"] for c in cases[:2]] == [0.5, 0.5]          # last parameter varies fastest
    assert len({c.case_id for c in cases}) == 8
    assert cases[3].case_id == case_id({"depth": 1.0, "z_dev": 0.2})   # id = hash of the values only
    assert st.nominal == {"depth": 1.0, "z_dev": 0.1}
    assert st.units == {"depth": "m", "z_dev": ""}
    a, b = st.case_inputs(cases[3].values)
    assert a["trim"]["depth"] == 1.0 and a["lqr"]["max_deviation"]["z_n"] == 0.2 and a["closed_loop"] is None


def test_lhs_and_distributions(write_study):
    text = SOLVE_HEAD + """
vary:
  method: lhs
  samples: 40
  seed: 7
  parameters:
    - {key: vehicle.rigid_body.volume, name: volume, distribution: {kind: relative, percent: 1}}
    - {key: vehicle.damping.scale, name: damping, distribution: {kind: relative, percent: 20}}
    - {key: "vehicle.effects.current_n[0]", name: current, distribution: {kind: truncnormal, mean: 0, std: 0.1, min: -0.1, max: 0.1}}
    - {key: spec.phases.move.end.x, name: x, distribution: {kind: uniform, min: 0.2, max: 0.6}}
"""
    st = load_study(write_study(text))
    cases = make_cases(st)
    again = make_cases(load_study(write_study(text, "again.yaml")))
    assert [c.case_id for c in cases] == [c.case_id for c in again]      # same seed, same cases
    v = np.array([[c.values[k] for k in ("volume", "damping", "current", "x")] for c in cases])
    assert st.nominal["volume"] == pytest.approx(1.67e-3) and st.nominal["damping"] == 1.0
    assert np.all(np.abs(v[:, 0] / 1.67e-3 - 1) <= 0.01) and np.all(np.abs(v[:, 1] - 1) <= 0.2)
    assert np.all(np.abs(v[:, 2]) <= 0.1) and np.all((v[:, 3] >= 0.2) & (v[:, 3] <= 0.6))
    # Latin hypercube: each of the 40 equal strata of the uniform parameter holds exactly one sample
    strata = np.floor((v[:, 3] - 0.2) / 0.4 * 40).astype(int)
    assert sorted(strata) == list(range(40))
    # the current effect (absent from the vehicle file) is created, the damping factor applied
    from tjff_ocp.study.cases import vehicle_from_data
    from tjff_ocp.params import load_vehicle

    _, veh = st.case_inputs(cases[0].values)
    p, p0 = vehicle_from_data(veh), load_vehicle()
    assert p.current_n[0] == pytest.approx(cases[0].values["current"])
    np.testing.assert_allclose(p.damping_linear, p0.damping_linear * cases[0].values["damping"])
    assert p.volume == pytest.approx(cases[0].values["volume"])
    # random draws: reproducible and different from the LHS ones
    rnd = make_cases(load_study(write_study(text.replace("method: lhs", "method: random"), "rnd.yaml")))
    assert len(rnd) == 40 and rnd[0].case_id != cases[0].case_id


def test_bad_spec_key_names_nearest(write_study):
    msg = _err(write_study, SOLVE_HEAD + """
vary:
  parameters:
    - key: spec.phases.move.tilt_rate_max_deg
      values: [60, 120]
""")
    assert "study.yaml:9: vary.parameters[0].key:" in msg
    assert "nearest: spec.phases.move.tilt_rate_max_deg_s" in msg


def test_bad_vehicle_key_names_nearest(write_study):
    msg = _err(write_study, SOLVE_HEAD + """
vary:
  parameters:
    - {key: vehicle.rigid_body.volum, values: [1.6e-3]}
""")
    assert "vary.parameters[0].key" in msg and "nearest: vehicle.rigid_body.volume" in msg


def test_bad_value_unknown_key_and_kinds(write_study):
    msg = _err(write_study, SOLVE_HEAD + "vary:\n  parameters:\n    - {key: spec.phases.move.start.depth, values: [-1.0]}\n")
    assert "spec.phases.move.start.depth = -1.0" in msg and "water phase" in msg
    msg = _err(write_study, SOLVE_HEAD + "vary:\n  parameters:\n    - {key: spec.objective.min_time, values: [1]}\nsamples: 3\n")
    assert "study.yaml:9: samples: unknown key" in msg
    msg = _err(write_study, SOLVE_HEAD + "vary:\n  parameters:\n    - {key: spec.objective.min_time, "
                                         "distribution: {kind: uniform, min: 0, max: 1}}\n")
    assert "method grid takes values or range" in msg
    msg = _err(write_study, SOLVE_HEAD + "vary:\n  method: lhs\n  samples: 4\n  parameters:\n"
                                         "    - {key: spec.phases.move.omega_max, distribution: {kind: relative, percent: 5}}\n")
    assert "relative distribution needs a nonzero nominal value" in msg
    msg = _err(write_study, SOLVE_HEAD + "vary:\n  parameters:\n    - {key: spec.objective.min_time, values: [1]}\n"
                                         "outputs: [final_tme]\n")
    assert "unknown output 'final_tme'" in msg and "nearest: final_time" in msg
    msg = _err(write_study, SOLVE_HEAD + "vary:\n  parameters:\n    - {key: spec.objective.min_time, values: [1]}\n"
                                         "outputs: [summary.phase_duration_s.move]\n")
    assert "nearest: summary.phase_durations_s" in msg
    msg = _err(write_study, SOLVE_HEAD + "vary:\n  parameters:\n    - {key: objective.min_time, values: [1]}\n")
    assert "must start with 'spec.'" in msg


def test_cli_bad_study_is_one_line_exit_2(write_study, tmp_path, capsys):
    from tjff_ocp.cli import main

    path = write_study(SOLVE_HEAD + "vary:\n  parameters:\n    - {key: spec.phases.mve.end.x, values: [0.3]}\n")
    assert main(["study", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith("tjff-ocp study: error: ") and "nearest: spec.phases.move.end.x" in err
    assert not (tmp_path / "o").exists()                               # nothing written for bad input


def test_shipped_studies_load():
    from pathlib import Path

    studies = Path(__file__).resolve().parents[2] / "problems" / "studies"
    design = load_study(studies / "water_exit_design.yaml")
    cases = make_cases(design)
    assert len(cases) == 20 and design.units == {"tilt_rate_max": "rad/s", "start_depth": "m"}
    assert design.nominal == {"tilt_rate_max": 3.0, "start_depth": 1.0}
    mc = load_study(studies / "water_exit_tracking_mc.yaml")
    v = np.array([[c.values[k] for k in ("damping_scale", "volume", "current_north")] for c in make_cases(mc)])
    assert v.shape == (64, 3) and np.all(np.abs(v[:, 0] - 1) <= 0.2) and np.all(np.abs(v[:, 2]) <= 0.1)
    assert np.all(np.abs(v[:, 1] / mc.nominal["volume"] - 1) <= 0.01)


def test_plot_columns_are_checked(write_study):
    msg = _err(write_study, SOLVE_HEAD + "vary:\n  parameters:\n    - {key: spec.objective.min_time, name: w, values: [1]}\n"
                                         "outputs: [final_time]\nplots:\n  - {kind: response, x: w, z: final_tim}\n")
    assert "plots[0].z: 'final_tim' is not a column" in msg and "nearest: final_time" in msg
