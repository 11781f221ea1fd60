"""identify / evaluate / synth through argparse: files written, vehicle file reloadable, errors non-zero."""
import argparse
import json

import pytest

from tjff_ocp.errors import DataError
from tjff_ocp.ident.cli import register
from tjff_ocp.params import load_vehicle


def _parser():
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers())
    return ap


def _run(argv):
    a = _parser().parse_args(argv)
    return a.func(a)


def test_synth_identify_evaluate(tmp_path):
    data = tmp_path / "run.csv"
    assert _run(["synth", "--effect", "buoyancy", "--duration", "14", "--rate", "25", "--seed", "2",
                 "--out", str(data)]) == 0
    truth = json.loads((tmp_path / "run.csv.truth.json").read_text())
    out = tmp_path / "out"
    assert _run(["identify", str(data), "--out", str(out), "--max-effects", "1"]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"] == "effect_found"
    assert rep["accepted_effects"][0]["name"] == "buoyancy"
    assert {"error_before", "error_after", "ranked_candidates"} <= set(rep)
    for f in ("report.md", "compare_heldout.png", "errors_before.csv", "errors_after.csv"):
        assert (out / f).is_file()
    veh = load_vehicle(out / "vehicle_augmented.yaml")
    v_true = truth["equivalent_values"]["buoyancy"]["V"]
    assert abs(veh.volume - v_true) < 0.02 * (v_true - 1.67e-3) + 2e-6
    ev = tmp_path / "eval"
    assert _run(["evaluate", str(data), "--vehicle", str(out / "vehicle_augmented.yaml"), "--out", str(ev)]) == 0
    e = json.loads((ev / "errors.json").read_text())
    assert len(e["errors"]["channels"]) == 12
    # refuses to overwrite
    with pytest.raises(DataError, match="refusing"):
        _run(["identify", str(data), "--out", str(out)])


def test_unknown_effect_and_parameter(tmp_path):
    with pytest.raises(DataError, match="unknown effect"):
        _run(["synth", "--effect", "gremlins", "--out", str(tmp_path / "x.csv")])


def test_notebook_executes():
    from pathlib import Path

    import nbformat
    from nbclient import NotebookClient

    path = Path(__file__).resolve().parents[2] / "notebooks" / "04_closing_the_loop.ipynb"
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3").execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "verdict: effect_found" in text and "current:" in text
