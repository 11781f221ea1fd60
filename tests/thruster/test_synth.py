"""The synthetic bench generator: rates, timing offset, hysteresis, vibration."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from tjff_ocp.thruster.synth import preset, staircase, synth_bench


def test_rates_timing_and_staircase() -> None:
    spec = preset("air", seed=0)
    d = synth_bench(spec)
    assert d.fs == pytest.approx(1000.0) and d.fs_omega == pytest.approx(50.0)
    assert d.t_omega[0] == pytest.approx(spec.omega_phase)  # speed samples fall between force samples
    assert np.min(np.abs(d.t_omega[:, None] - d.t[None, :2000]).min(axis=1)[:10]) > 2e-4
    levels, dirs = staircase(spec)
    assert levels.size == 2 * spec.n_levels + 1 and levels[0] == levels[-1] == 0.0
    assert np.all(np.diff(levels[1:spec.n_levels + 1]) > 0) and np.all(np.diff(levels[spec.n_levels:-1]) < 0)
    assert d.duration == pytest.approx(2 * spec.rest + (levels.size - 2) * spec.hold, abs=2e-3)


def test_hysteresis_between_up_and_down() -> None:
    spec = preset("water", seed=0, noise_thrust=0.0, vibration=0.0, vibration_floor=0.0, segment_scatter=0.0)
    d = synth_bench(spec)
    levels, dirs = staircase(spec)
    edges = np.concatenate(([0.0], np.cumsum([spec.rest] + [spec.hold] * (levels.size - 2) + [spec.rest])))
    omega = np.interp(d.t, d.t_omega, d.omega)
    for k in (3, levels.size - 4):  # one level on the way up, one on the way down
        sel = (d.t > edges[k + 1] - 0.5) & (d.t < edges[k + 1] - 0.1)
        ratio = np.mean(d.thrust[sel]) / spec.thrust(np.mean(omega[sel]))
        assert ratio == pytest.approx(1 + dirs[k] * spec.hysteresis_thrust, abs=3e-3)


def test_vibration_lies_in_its_band() -> None:
    spec = preset("water", seed=0, noise_thrust=0.0)
    d = synth_bench(spec)
    f, p = signal.welch(d.thrust - signal.medfilt(d.thrust, 51), fs=d.fs, nperseg=4096)
    band = (f >= 55) & (f <= 125)
    assert np.sum(p[band]) / np.sum(p[f > 5]) > 0.95
