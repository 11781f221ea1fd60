"""The augmented vehicle file carries the identified inflow terms, and the model built from it uses them."""
import numpy as np
import pytest

from tjff_ocp.ident.report import augmented_vehicle_dict, write_vehicle
from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle


def test_inflow_terms_round_trip_through_the_augmented_vehicle_file(tmp_path):
    params = load_vehicle()
    fitted = {"c_inflow": (0.0517, 0.0506, 0.0529), "c_inflow2": (0.890, 0.860, 0.920)}
    path = write_vehicle(tmp_path / "v.yaml", augmented_vehicle_dict(None, params, fitted, "run.csv"))
    text = path.read_text()
    assert "thrust_inflow_quadratic" in text and "N s^2/m^2" in text and "0.86, 0.92" in text
    v = load_vehicle(path)
    assert v.thrust_inflow_loss == pytest.approx(0.0517) and v.thrust_inflow_quadratic == pytest.approx(0.890)
    m, m0 = build_model(v), build_model(params)
    assert m.p_nominal[m.param_names.index("c_inflow2")] == pytest.approx(0.890)
    # the quadratic term is a thrust loss: moving along the thrust axes against the flow changes the
    # accelerations only through it (and the linear term); with both at zero the models agree
    x = np.array(m0.state_vector(z_n=1.0), float).ravel()
    x[6:9] = (0.3, -0.2, -0.4)
    u = np.zeros(m0.nu)
    u[:4] = 600.0
    f, f0 = np.array(m.f_p(x, u, m.p_nominal)).ravel(), np.array(m0.f_p(x, u, m0.p_nominal)).ravel()
    assert np.max(np.abs(f[6:12] - f0[6:12])) > 1e-3
    p = m.p_nominal.copy()
    p[m.param_names.index("c_inflow")] = p[m.param_names.index("c_inflow2")] = 0.0
    np.testing.assert_allclose(np.array(m.f_p(x, u, p)).ravel(), f0, rtol=0, atol=1e-12)


def test_surface_loss_and_its_reach_round_trip_through_the_augmented_vehicle_file(tmp_path):
    params = load_vehicle()
    fitted = {"c_surface": (0.1938, 0.1937, 0.1939), "L_surface": (0.2842, 0.2841, 0.2843)}
    path = write_vehicle(tmp_path / "v.yaml", augmented_vehicle_dict(None, params, fitted, "run.csv"))
    text = path.read_text()
    assert "surface_loss_reach" in text and "L_surface 95% CI [0.2841, 0.2843]" in text
    v = load_vehicle(path)
    assert v.surface_thrust_loss == pytest.approx(0.1938) and v.surface_loss_reach == pytest.approx(0.2842)
    m = build_model(v)
    assert m.p_nominal[m.param_names.index("L_surface")] == pytest.approx(0.2842)
    # an estimate just outside the estimator's bounds (round-off) is written at the bound, so the
    # file stays valid: the loss is non-negative, the reach positive
    d = augmented_vehicle_dict(None, params, {"c_surface": (-1e-9, -1e-3, 1e-3)}, "run.csv")
    assert d["effects"]["surface_thrust_loss"]["value"] == 0.0


def test_tabulated_surface_loss_round_trips_through_the_augmented_vehicle_file(tmp_path):
    params = load_vehicle()
    nodes = (0.1972, 0.1005, 0.0364, 0.0, -1e-12)      # the last one a round-off below its bound 0
    fitted = {f"cs_{k}": (v, v - 1e-4, v + 1e-4) for k, v in enumerate(nodes)}
    path = write_vehicle(tmp_path / "v.yaml", augmented_vehicle_dict(None, params, fitted, "run.csv"))
    v = load_vehicle(path)
    np.testing.assert_allclose(v.surface_loss_table, [0.1972, 0.1005, 0.0364, 0.0, 0.0])
    m = build_model(v)
    assert m.p_nominal[m.param_names.index("cs_1")] == pytest.approx(0.1005)


def _tables(n: int = 450):
    from types import SimpleNamespace

    import numpy as np

    rng = np.random.default_rng(0)
    ch = ("z", "phi", "theta", "psi", "p", "q", "r")
    t = np.arange(n) * 0.04
    return [SimpleNamespace(channels=ch, t=t, y=rng.standard_normal((len(ch), n)),
                            y_free=rng.standard_normal((len(ch), n)), noise=np.full(len(ch), 0.1)) for _ in range(2)]


def test_plot_worker_draws_the_report_plots_in_a_forked_process(tmp_path):
    """``write_report``'s plots come from a forked process (``_PlotWorker``): both PNG files, complete."""
    from types import SimpleNamespace

    from tjff_ocp.ident.report import _PlotWorker

    before, after = _tables()
    ranking = [[{"name": f"c{i}", "heldout_gain": 0.01 * i, "physical_sign": i % 2 == 0, "p_value": 1e-3}
                for i in range(5)]]
    res = SimpleNamespace(before=before, after=after, verdict="effect_found", ranking=ranking)
    w = _PlotWorker(tmp_path, res, "rec.csv")
    assert w.pid is not None          # forked (Linux)
    w.wait()
    for name, (wpx, hpx) in (("compare_heldout.png", (1320, int(1.7 * 7 * 110))), ("ranking.png", (770, 385))):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert (int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")) == (wpx, hpx)


def test_plot_worker_that_fails_draws_here_and_raises(tmp_path):
    """A plot that fails in the forked process is drawn again in this one, so its error surfaces (no silent
    missing file)."""
    from types import SimpleNamespace

    import pytest

    from tjff_ocp.ident.report import _PlotWorker

    before, after = _tables()
    after.y_free = after.y_free[:, :10]           # a table of the wrong length: matplotlib refuses it
    w = _PlotWorker(tmp_path, SimpleNamespace(before=before, after=after, verdict="x", ranking=[]), "rec.csv")
    with pytest.raises(ValueError):
        w.wait()
    assert not (tmp_path / "compare_heldout.png").exists()
