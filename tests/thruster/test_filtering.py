"""The zero-phase 10/40 Hz low-pass filter (paper section 5.1, errata 9)."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.thruster.filtering import design_lowpass, zero_phase_filter

FS = 1000.0


def _amplitude_phase(t: np.ndarray, x: np.ndarray, f: float) -> tuple[float, float]:
    """Least-squares amplitude and phase of the component at frequency f."""
    A = np.column_stack((np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)))
    (a, b), *_ = np.linalg.lstsq(A, x, rcond=None)
    return float(np.hypot(a, b)), float(np.arctan2(b, a))


def test_design_meets_the_paper_specification() -> None:
    d = design_lowpass(FS)
    assert d.order == 3  # lowest Butterworth order that meets the spec at 1000 Hz
    f_pass = np.linspace(0.1, 10.0, 50)
    f_stop = np.linspace(40.0, FS / 2 - 1, 200)
    assert d.response_db(f_pass).min() >= -1.0 - 1e-9   # zero phase: <= 1 dB loss in the pass band
    assert d.response_db(f_stop).max() <= -40.0          # >= 40 dB from the stop band edge up
    assert d.response_db([60.0])[0] <= -70.0             # the structural vibration band starts at 60 Hz


def test_filter_removes_vibration_band_and_keeps_slow_signal() -> None:
    """Measured on a signal: 2 and 8 Hz pass (>= -1 dB, no phase lag), 60-120 Hz lose >= 70 dB."""
    t = np.arange(0.0, 20.0, 1 / FS)
    slow = {2.0: 1.0, 8.0: 0.5}
    vib = {60.0: 1.0, 80.0: 1.0, 100.0: 1.0, 120.0: 1.0}
    x = sum(a * np.sin(2 * np.pi * f * t) for f, a in {**slow, **vib}.items())
    y = zero_phase_filter(design_lowpass(FS), x)
    mid = slice(2000, -2000)  # away from the ends
    for f, a in slow.items():
        amp, ph = _amplitude_phase(t[mid], y[mid], f)
        assert 20 * np.log10(amp / a) >= -1.0
        assert abs(ph) < 1e-3  # zero phase: no lag between filtered force and rotor speed
    for f, a in vib.items():
        amp, _ = _amplitude_phase(t[mid], y[mid], f)
        assert 20 * np.log10(amp / a) <= -70.0


def test_filter_rows_independently() -> None:
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2, 3000))
    d = design_lowpass(FS)
    y = zero_phase_filter(d, x)
    assert y.shape == (2, 3000)
    np.testing.assert_allclose(y[1], zero_phase_filter(d, x[1]), rtol=0, atol=1e-12)
    # white noise keeps about the fraction of its variance inside the ~14 Hz band
    assert 0.01 < np.var(y[0]) / np.var(x[0]) < 0.05


def test_band_edges_must_be_ordered_and_below_nyquist() -> None:
    with pytest.raises(ValueError, match="f_stop"):
        design_lowpass(50.0)  # a 50 Hz stream cannot carry a 40 Hz stop band
    with pytest.raises(ValueError):
        design_lowpass(FS, f_pass=40.0, f_stop=10.0)
