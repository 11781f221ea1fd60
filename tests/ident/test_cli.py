"""identify / evaluate / synth: through the ``tjff-ocp`` console script end to end, files written,
vehicle file reloadable, errors one line and non-zero.

The notebook 04_closing_the_loop (which asserts its verdict) is executed by tests/test_notebooks.py."""
import argparse
import json
import shutil
import subprocess
import sys

import pytest

from tjff_ocp.errors import DataError
from tjff_ocp.ident.cli import register
from tjff_ocp.params import load_vehicle


def _cli():
    exe = shutil.which("tjff-ocp")
    return [exe] if exe else [sys.executable, "-m", "tjff_ocp.cli"]


def _sh(args, cwd):
    return subprocess.run(_cli() + args, cwd=cwd, capture_output=True, text=True, timeout=600)


def _parser():
    ap = argparse.ArgumentParser()
    register(ap.add_subparsers())
    return ap


def _run(argv):
    a = _parser().parse_args(argv)
    return a.func(a)


def test_console_script_synth_identify_evaluate(tmp_path):
    p = _sh(["synth", "--effect", "current=0.12,-0.08,0", "--duration", "12", "--rate", "40", "--seed", "1",
             "--out", "data.csv"], tmp_path)
    assert p.returncode == 0, p.stderr
    truth = json.loads((tmp_path / "data.csv.truth.json").read_text())
    p = _sh(["identify", "data.csv", "--out", "out", "--max-effects", "1", "--fit-rate", "20"], tmp_path)
    assert p.returncode == 0, p.stderr
    assert "fit[base]" in p.stderr and "trace:" in p.stderr        # progress is shown
    out = tmp_path / "out"
    rep = json.loads((out / "report.json").read_text())
    assert rep["verdict"] == "effect_found"
    acc = rep["accepted_effects"][0]
    assert acc["name"] == "current" and acc["attribution"] == "unique"
    eq = truth["equivalent_values"]["current"]
    for prm in acc["parameters"]:
        lo, hi = prm["ci95"]
        assert lo - 0.05 * abs(eq[prm["name"]]) - 2e-3 <= eq[prm["name"]] <= hi + 0.05 * abs(eq[prm["name"]]) + 2e-3
    assert {"error_before", "error_after", "ranked_candidates", "collinear_pairs", "refused_candidates"} <= set(rep)
    # cross-validated on 3 folds, each refitted without and with the current on its own training part
    cv = acc["cross_validation"]
    assert cv["k"] == 3 and [f["is_loop_split"] for f in cv["folds"]] == [False, False, True]
    assert all(f["cost"] < f["cost_before"] and f["gain"] > 0 for f in cv["folds"]), cv["folds"]
    assert cv["gain_spread"]["min"] > 0 and set(cv["estimate_spread"]) >= {"vc_n", "vc_e"}
    # the reported intervals are the calibrated ones, the same in every place they are reported
    iv = rep["intervals"]
    assert iv["calibrated"] and iv["dof"] == 2 and "95 %" in iv["method"]
    # the model-form test (ident/modelform.py) ran and, on the project's own right-form record, flags nothing
    assert iv["model_form"]["ok"] and iv["model_form"]["flagged"] == [] and iv["covers_model_form"]
    assert "MODEL-FORM" not in iv["method"] and set(iv["model_form"]["parameters"]) == set(iv["parameters"])
    for prm in acc["parameters"]:
        q = iv["parameters"][prm["name"]]
        assert prm["ci95"] == q["ci95"] and prm["interval_source"] == q["source"] in ("model", "inflated", "folds")
        half = (q["ci95"][1] - q["ci95"][0]) / 2
        # the model-based error times the fit's one inflation factor and the pooled t, or the parameter's own folds
        expect = (iv["t_quantile"] * q["se_fold"] if q["source"] == "folds"
                  else iv["t_pooled"] * iv["inflation"] * q["se_model"])
        assert half >= 1.959 * q["se_model"] * (1 - 1e-9) and half == pytest.approx(expect, rel=1e-9)
        assert len(q["fold_estimates"]) == 3
    md = (out / "report.md").read_text()
    assert "## 95 % intervals" in md and "### Cross-validation of current" in md
    before = {c["channel"]: c["factor_free_run"] for c in rep["error_before"]["channels"]}
    after = {c["channel"]: c["factor_free_run"] for c in rep["error_after"]["channels"]}
    after_k = {c["channel"]: c["factor_k_step"] for c in rep["error_after"]["channels"]}
    # k-step error near the noise floor; the free run (which integrates the truth's slowly varying
    # current over the held-out 3.6 s) at least 3x closer to it than before
    assert max(after_k.values()) < 2.5 and max(after.values()) < max(before.values()) / 3
    for f in ("report.md", "compare_heldout.png", "errors_before.csv", "errors_after.csv", "vehicle_augmented.yaml"):
        assert (out / f).is_file()
    veh = load_vehicle(out / "vehicle_augmented.yaml")
    est = {prm["name"]: prm["estimate"] for prm in acc["parameters"]}
    assert abs(veh.current_n[0] - est["vc_n"]) < 1e-6 and abs(veh.current_n[1] - est["vc_e"]) < 1e-6
    p = _sh(["evaluate", "data.csv", "--vehicle", "out/vehicle_augmented.yaml", "--out", "eval", "--fit-rate", "20"],
            tmp_path)
    assert p.returncode == 0, p.stderr
    e = json.loads((tmp_path / "eval" / "errors.json").read_text())
    assert len(e["errors"]["channels"]) == 12
    # stdout shows what errors.json holds, free run and k-step (the help says both): one row per channel
    assert "free run" in p.stdout and "k-step" in p.stdout
    rows = {ln.split()[0]: [float(v) for v in ln.split()[1:]] for ln in p.stdout.splitlines()[1:]}
    for c in e["errors"]["channels"]:
        rmse_f, fit_f, rmse_k, fit_k, noise = rows[c["channel"]]
        assert abs(rmse_f - c["rmse_free_run"]) <= 1e-3 * c["rmse_free_run"]
        assert abs(rmse_k - c["rmse_k_step"]) <= 1e-3 * c["rmse_k_step"] and rmse_k != rmse_f
        assert abs(fit_f - c["fit_percent_free_run"]) <= 0.051 and abs(fit_k - c["fit_percent_k_step"]) <= 0.051
        assert abs(noise - c["noise_floor"]) <= 1e-2 * c["noise_floor"]
    # refuses to overwrite: one line, non-zero
    p = _sh(["identify", "data.csv", "--out", "out"], tmp_path)
    assert p.returncode != 0 and "refusing" in p.stderr and "Traceback" not in p.stderr


def test_unknown_effect_and_parameter(tmp_path):
    with pytest.raises(DataError, match="unknown effect"):
        _run(["synth", "--effect", "gremlins", "--out", str(tmp_path / "x.csv")])
    with pytest.raises(DataError, match="takes 3 value"):
        _run(["synth", "--effect", "current=0.1", "--out", str(tmp_path / "x.csv")])
