"""Running studies: the local pool and a Dask LocalCluster give the same rows; a killed study
resumes without losing or repeating a case; a failing case is a row with its reason while the rest
finish; continuation warm-starts from solved neighbours; the CLI's exit codes."""
from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from tjff_ocp.cli import main
from tjff_ocp.errors import SpecError
from tjff_ocp.study import load_study, read_results, run_study
from tjff_ocp.study.results import read_units
from tjff_ocp.study.sampling import make_cases

from pathlib import Path

STUDIES = Path(__file__).resolve().parents[2] / "problems" / "studies"


def _by_id(table):
    return {cid: i for i, cid in enumerate(table["case_id"])}


def _same_rows(out_a, out_b, value: str) -> None:
    a, b = read_results(out_a), read_results(out_b)
    ia, ib = _by_id(a), _by_id(b)
    assert set(ia) == set(ib)
    order_a = [ia[k] for k in sorted(ia)]
    order_b = [ib[k] for k in sorted(ib)]
    assert list(a["status"][order_a]) == list(b["status"][order_b])
    np.testing.assert_allclose(a[value][order_a], b[value][order_b], rtol=1e-7)
    np.testing.assert_allclose(a["iterations"][order_a], b["iterations"][order_b])


def test_pool_and_dask_give_the_same_rows(write_study, lqr_study, tmp_path):
    """8 LQR designs on a local pool of 2 spawned processes and on a Dask LocalCluster of 2 worker
    processes started here: the same rows either way."""
    distributed = pytest.importorskip("distributed")
    study = load_study(write_study(lqr_study))
    rep = run_study(study, tmp_path / "pool", workers=2, stream=None, plots=False)
    assert rep.backend == "local pool" and rep.workers == 2 and len(rep.ran) == 8
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        rep_d = run_study(study, tmp_path / "dask", cluster=cluster.scheduler_address.replace("tcp://", "dask://"),
                          stream=None, plots=False)
    assert rep_d.backend.startswith("dask tcp://127.0.0.1") and rep_d.workers == 2 and len(rep_d.ran) == 8
    _same_rows(tmp_path / "pool", tmp_path / "dask", "trim_power")
    t = read_results(tmp_path / "dask")
    assert len(set(t["worker"])) == 2 and set(t["status"]) == {"stable"}


@pytest.fixture(scope="module")
def pool_run(tmp_path_factory):
    """The shipped 6-case sweep (tiny mesh) on a local pool of 2 spawned processes."""
    out = tmp_path_factory.mktemp("pool")
    study = load_study(STUDIES / "small_sweep.yaml")
    rep = run_study(study, out, workers=2, stream=None, plots=False)
    return study, out, rep


@pytest.mark.slow
def test_pool_runs_every_case_with_physical_trends(pool_run):
    study, out, rep = pool_run
    t = read_results(out)
    assert rep.backend == "local pool" and rep.workers == 2
    assert sorted(t["case_id"]) == sorted(c.case_id for c in make_cases(study))
    assert set(t["status"]) == {"solved"} and t["success"].all()
    assert len(set(t["worker"])) == 2                                 # both processes did work
    # a longer move takes longer; a faster tilt servo never makes it slower
    for rate in (60.0, 120.0):
        m = t["tilt_rate_max"] == rate
        ft = t["final_time"][m][np.argsort(t["distance"][m])]
        assert np.all(np.diff(ft) > 0.02)
    for d in (0.3, 0.5, 0.7):
        slow = t["final_time"][(t["distance"] == d) & (t["tilt_rate_max"] == 60)][0]
        fast = t["final_time"][(t["distance"] == d) & (t["tilt_rate_max"] == 120)][0]
        assert fast <= slow + 1e-3
    np.testing.assert_allclose(t["summary.phase_durations_s.move"], t["final_time"], rtol=1e-12)
    assert read_units(out)["final_time"] == "s" and read_units(out)["distance"] == "m"
    header = (out / "results.csv").read_text().splitlines()[0]
    assert "final_time [s]" in header and "tilt_rate_max [deg/s]" in header and header.startswith("case_id,")


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_solves(pool_run, tmp_path):
    """The 6-case solve sweep on a Dask LocalCluster: the same statuses, objectives and iterations."""
    distributed = pytest.importorskip("distributed")
    study, out_pool, _ = pool_run
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        rep = run_study(study, tmp_path, cluster=cluster.scheduler_address, stream=None, plots=False)
    assert len(rep.ran) == 6
    _same_rows(out_pool, tmp_path, "objective")


def test_resume_after_a_kill_loses_and_repeats_nothing(write_study, lqr_study, tmp_path):
    study = load_study(write_study(lqr_study))
    out = tmp_path / "out"
    first = run_study(study, out, workers=1, stream=None, plots=False)
    assert len(first.ran) == 8 and first.summary["succeeded"] == 8
    full = read_results(out)
    # trim power of a deep hover does not depend on the depth (no surface effect below 0.16 m)
    assert np.ptp(full["trim_power"]) < 1e-6 * full["trim_power"].max()
    assert np.all(full["stability_margin"] > 0)
    # "kill" the study after 3 rows: the table holds only what finished
    table = pq.read_table(out / "results.parquet")
    pq.write_table(table.slice(0, 3), out / "results.parquet")
    kept = set(table.column("case_id").to_pylist()[:3])
    with pytest.raises(SpecError, match="pass --resume"):
        run_study(study, out, workers=1, stream=None, plots=False)
    again = run_study(study, out, workers=1, resume=True, stream=None, plots=False)
    all_ids = {c.case_id for c in make_cases(study)}
    assert set(again.skipped) == kept
    assert sorted(again.ran) == sorted(all_ids - kept) and len(again.ran) == 5
    t = read_results(out)
    assert sorted(t["case_id"]) == sorted(all_ids)                     # nothing lost, nothing twice
    i_full, i_t = _by_id(full), _by_id(t)
    for cid in all_ids:
        assert t["trim_power"][i_t[cid]] == pytest.approx(full["trim_power"][i_full[cid]], rel=1e-9)
    assert len((out / "results.csv").read_text().splitlines()) == 1 + 8
    # a resumed study with nothing left to do runs nothing
    assert run_study(study, out, workers=1, resume=True, stream=None, plots=False).ran == []


def test_a_failing_case_is_a_row_and_the_rest_finish(write_study, lqr_study, tmp_path):
    text = lqr_study.replace("""    - key: spec.lqr.max_deviation.z_n
      name: z_dev
      values: [0.1, 0.2]""", """    - key: vehicle.thrusters.water.omega_max
      name: omega_max
      values: [50.0, 5.0]""")
    out = tmp_path / "out"
    code = main(["study", str(write_study(text)), "--out", str(out), "--workers", "1"])
    assert code == 1                                                   # not every case succeeded
    t = read_results(out)
    bad = t["omega_max"] == 5.0
    assert bad.sum() == 4 and set(t["status"][bad]) == {"invalid"}
    assert all("omega_min (10.0) must be below omega_max (5.0)" in r for r in t["reason"][bad])
    assert set(t["status"][~bad]) == {"stable"} and t["success"][~bad].all()
    assert np.isnan(t["trim_power"][bad]).all() and np.isfinite(t["trim_power"][~bad]).all()
    import json

    s = json.loads((out / "summary.json").read_text())
    assert s["cases"] == 8 and s["succeeded"] == 4 and s["by_status"] == {"stable": 4, "invalid": 4}
    assert len(s["failures"]) == 4 and s["outputs"]["trim_power"]["n"] == 4
    assert (out / "success_depth_omega_max.png").is_file()


def test_continuation_warm_starts_from_the_nearest_solved_case(write_study, tmp_path):
    text = (STUDIES / "small_sweep.yaml").read_text().replace("spec: small_transit.yaml",
                                                               f"spec: {STUDIES}/small_transit.yaml")
    text = text.replace("values: [60, 120]", "values: [120]").replace("continuation: {enabled: false}",
                                                                       "continuation: {enabled: true}")
    study = load_study(write_study(text))
    rep = run_study(study, tmp_path, workers=1, stream=None, plots=False)
    t = read_results(tmp_path)
    order = [_by_id(t)[c] for c in rep.ran]
    assert t["warm_start_from"][order[0]] == ""                        # the first case starts cold
    for k in order[1:]:                                                # the others from a solved neighbour
        src = t["warm_start_from"][k]
        assert src in set(t["case_id"]) and t["success"][_by_id(t)[src]]
        assert abs(t["distance"][_by_id(t)[src]] - t["distance"][k]) == pytest.approx(0.2)
    assert t["success"].all()
    ft = t["final_time"][np.argsort(t["distance"])]
    assert np.all(np.diff(ft) > 0.02)                                  # a longer move takes longer
    assert rep.summary["continuation"]["warm_started"] == 2 and rep.summary["continuation"]["enabled"]


@pytest.mark.slow
def test_track_monte_carlo_flies_one_nominal_plan_on_each_vehicle(write_study, tmp_path):
    """TVLQR tracking of one nominal plan (small transit, 8 intervals) on 2 perturbed vehicles:
    closed loop beats open-loop replay of the planned controls on each."""
    text = f"""
name: track_mc
base:
  kind: track
  spec: {STUDIES}/small_transit.yaml
  set: {{transcription.intervals: 8}}
tracking: {{max_position_error: 0.05}}
vary:
  method: lhs
  samples: 2
  seed: 1
  parameters:
    - {{key: vehicle.damping.scale, name: damping_scale, distribution: {{kind: relative, percent: 20}}}}
    - {{key: "vehicle.effects.current_n[0]", name: current_north, distribution: {{kind: uniform, min: -0.1, max: 0.1}}}}
outputs: [tracking_error, open_loop_error, plan_final_time, summary.max_error_per_axis_m.x_n]
"""
    rep = run_study(load_study(write_study(text)), tmp_path, workers=1, stream=None, plots=True)
    t = read_results(tmp_path)
    assert set(t["status"]) == {"tracked"} and len(t["status"]) == 2
    assert np.all(t["tracking_error"] < 0.05) and np.all(t["open_loop_error"] > 2 * t["tracking_error"])
    assert np.ptp(t["plan_final_time"]) == 0.0                         # one plan for every case
    assert np.all(t["summary.max_error_per_axis_m.x_n"] <= t["tracking_error"] + 1e-12)
    assert rep.summary["plan"]["status"] == "solved" and rep.summary["success_rate"] == 1.0
    assert (tmp_path / "hist_tracking_error.png").is_file()
