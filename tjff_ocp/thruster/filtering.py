"""Zero-phase low-pass filter for the bench force and torque signals (paper section 5.1).

The paper filters thrust and reaction torque with "pass band 10 Hz, stop band 40 Hz"; errata 9
reads this as a low-pass filter (it is called band-pass in the text). Here it is a Butterworth
design from :func:`scipy.signal.buttord` (lowest order that meets the specification), applied
forward and backward with :func:`scipy.signal.sosfiltfilt` so that it adds no phase lag: the
steady-state segments in the filtered force stay aligned in time with the rotor speed.

Running the filter twice squares its magnitude response, so the single-pass design uses half
the decibels of the zero-phase target: the defaults ``gpass_db = 0.5``, ``gstop_db = 20`` give a
zero-phase response with at most 1 dB loss below 10 Hz and at least 40 dB attenuation from 40 Hz
up (at 1000 Hz sampling this is a 3rd-order filter, second-order sections).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

__all__ = ["LowPassDesign", "design_lowpass", "zero_phase_filter"]


@dataclass(frozen=True)
class LowPassDesign:
    """A Butterworth low-pass designed for zero-phase (forward-backward) use.

    Attributes
    ----------
    fs
        Sample rate [Hz].
    f_pass, f_stop
        Pass-band and stop-band edges [Hz].
    gpass_db, gstop_db
        Single-pass design specification [dB]: maximum loss in the pass band, minimum
        attenuation in the stop band. The zero-phase response has twice these values.
    order
        Filter order chosen by :func:`scipy.signal.buttord`.
    f_cutoff
        The -3 dB frequency of the single-pass filter [Hz].
    sos
        Second-order sections, shape (n_sections, 6).
    """

    fs: float
    f_pass: float
    f_stop: float
    gpass_db: float
    gstop_db: float
    order: int
    f_cutoff: float
    sos: np.ndarray

    def response_db(self, f: np.ndarray) -> np.ndarray:
        """Zero-phase magnitude response [dB] at frequencies ``f`` [Hz] (2x the single pass)."""
        _, h = signal.sosfreqz(self.sos, worN=np.atleast_1d(np.asarray(f, dtype=float)), fs=self.fs)
        return 2.0 * 20.0 * np.log10(np.maximum(np.abs(h), 1e-300))

    def describe(self) -> dict:
        """A JSON-ready summary of the design."""
        return {"type": "Butterworth low-pass, zero-phase (scipy.signal.sosfiltfilt)",
                "design": "scipy.signal.buttord / butter (sos)",
                "fs_Hz": self.fs, "f_pass_Hz": self.f_pass, "f_stop_Hz": self.f_stop,
                "single_pass_gpass_dB": self.gpass_db, "single_pass_gstop_dB": self.gstop_db,
                "zero_phase_max_passband_loss_dB": 2 * self.gpass_db,
                "zero_phase_min_stopband_attenuation_dB": 2 * self.gstop_db,
                "order": self.order, "f_cutoff_Hz": self.f_cutoff}


def design_lowpass(fs: float, f_pass: float = 10.0, f_stop: float = 40.0,
                   gpass_db: float = 0.5, gstop_db: float = 20.0) -> LowPassDesign:
    """Design the paper's low-pass filter (pass band ``f_pass``, stop band ``f_stop``).

    Parameters
    ----------
    fs
        Sample rate of the signals to filter [Hz].
    f_pass, f_stop
        Pass-band and stop-band edge frequencies [Hz], ``0 < f_pass < f_stop < fs / 2``.
    gpass_db, gstop_db
        Single-pass specification [dB]; zero-phase filtering doubles both.

    Returns
    -------
    LowPassDesign

    Raises
    ------
    ValueError
        If the band edges are not ordered or the stop band is not below the Nyquist frequency.
    """
    if not (0.0 < f_pass < f_stop < fs / 2.0):
        raise ValueError(f"need 0 < f_pass ({f_pass} Hz) < f_stop ({f_stop} Hz) < fs/2 ({fs / 2:.4g} Hz)")
    order, wn = signal.buttord(f_pass, f_stop, gpass_db, gstop_db, fs=fs)
    sos = signal.butter(order, wn, btype="low", output="sos", fs=fs)
    return LowPassDesign(fs=float(fs), f_pass=float(f_pass), f_stop=float(f_stop), gpass_db=float(gpass_db),
                         gstop_db=float(gstop_db), order=int(order), f_cutoff=float(wn), sos=sos)


def zero_phase_filter(design: LowPassDesign, x: np.ndarray) -> np.ndarray:
    """Filter signals forward and backward (no phase lag).

    Parameters
    ----------
    design
        From :func:`design_lowpass`, for the sample rate of ``x``.
    x
        Uniformly sampled signals, shape (n_points,) or (n_signals, n_points).

    Returns
    -------
    ndarray
        The filtered signals, same shape as ``x``.
    """
    return signal.sosfiltfilt(design.sos, np.asarray(x, dtype=float), axis=-1)
