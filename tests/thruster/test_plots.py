"""Plots after the paper's Figs. 7-13."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from tjff_ocp.thruster.pipeline import identify
from tjff_ocp.thruster.plots import plot_fit, plot_signals, save_plots
from tjff_ocp.thruster.synth import preset, synth_bench


def test_plots_show_the_data_and_the_fit(tmp_path: Path) -> None:
    r = identify(synth_bench(preset("air", seed=1, n_levels=6, hold=2.0)), "air")
    fig = plot_fit(r, "thrust")
    ax = fig.axes[0]
    curve = ax.lines[0]
    np.testing.assert_allclose(curve.get_ydata(), r.fit.thrust(curve.get_xdata()))
    markers = [ln for ln in ax.lines if ln.get_marker() in ("^", "v")]
    assert sum(ln.get_xdata().size for ln in markers) == len(r.fit_segments)
    sig = plot_signals(r)
    assert len(sig.axes) == 3
    filtered = sig.axes[1].lines[1]
    np.testing.assert_allclose(filtered.get_ydata(), r.channels["thrust"].values)
    files = save_plots(r, tmp_path)
    assert [f.name for f in files] == ["signals.png", "fit_thrust.png", "fit_torque.png"]
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 20_000
