"""Residual analysis: held-out error tables, per-DOF generalized-force residual, diagnostics.

* Error tables (MATLAB ``compare``): per channel RMSE and fit % = 100 (1 - ||y - yhat|| /
  ||y - mean(y)||) for the free-run simulation (initial state estimated on the first 2 s) and for
  k-step-ahead predictions started from smoothed states; and the factor RMSE / noise floor.
* Diagnostics (MATLAB ``resid``): residual autocorrelation and cross-correlation with the inputs
  and states up to +-25 lags, with the 99% band of a white residual, and the signature of an
  unexplained residual (which DOFs, correlated with which signals, dominant frequency).
* The per-DOF generalized-force residual M (nu_dot_meas - f_nu(x, u, p)) from Savitzky-Golay
  derivatives (equation error), for full-state data.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from tjff_ocp.ident.data import CHANNEL_DOF, CHANNEL_UNITS, INPUT_COLUMNS, Dataset
from tjff_ocp.ident.fit import (DiscreteModel, discrete_model, estimate_initial_state, smooth_states,
                                wrap_output_error)
from tjff_ocp.model import VehicleModel

__all__ = ["ErrorTable", "error_table", "fit_percent", "autocorrelation", "cross_correlation", "signature",
           "generalized_force_residual"]


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """Fit % = 100 (1 - ||y - yhat|| / ||y - mean(y)||) (MATLAB ``compare``)."""
    den = np.linalg.norm(y - np.mean(y))
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den)) if den > 0 else float("nan")


@dataclass
class ErrorTable:
    """Held-out errors per channel for free-run and k-step prediction.

    Attributes
    ----------
    channels : measured channels; rows of every array
    rmse_free, fit_free : free-run RMSE [channel unit] and fit [%]
    rmse_k, fit_k : k-step-ahead RMSE and fit
    noise : noise floor of each channel (standard deviation)
    k_steps : prediction horizon [samples]; horizon_s the same in seconds
    y, y_free : measured and free-run outputs (ny, n) on the held-out data (concatenated)
    """

    channels: tuple[str, ...]
    rmse_free: np.ndarray
    fit_free: np.ndarray
    rmse_k: np.ndarray
    fit_k: np.ndarray
    noise: np.ndarray
    k_steps: int
    horizon_s: float
    t: np.ndarray
    y: np.ndarray
    y_free: np.ndarray
    #: per held-out segment, the whitened k-step prediction residual (ny, n - k_steps) (for the whiteness test)
    r_k: list = None

    @property
    def whitened_mse_free(self) -> np.ndarray:
        """(RMSE / noise)^2 per channel, free run."""
        return (self.rmse_free / self.noise) ** 2

    def as_dict(self) -> dict:
        """JSON-ready table (per channel, with DOF and unit)."""
        return {"k_steps": self.k_steps, "horizon_s": self.horizon_s, "channels": [
            {"channel": c, "dof": CHANNEL_DOF[c], "unit": CHANNEL_UNITS[c], "rmse_free_run": float(a),
             "fit_percent_free_run": float(b), "rmse_k_step": float(d), "fit_percent_k_step": float(e),
             "noise_floor": float(n), "factor_free_run": float(a / n), "factor_k_step": float(d / n)}
            for c, a, b, d, e, n in zip(self.channels, self.rmse_free, self.fit_free, self.rmse_k, self.fit_k,
                                        self.noise)]}


def error_table(model: VehicleModel, data: Dataset, p: np.ndarray, segments: Sequence[tuple[int, int]],
                sigma: np.ndarray, horizon: float = 0.5) -> tuple[ErrorTable, list[np.ndarray], list[np.ndarray]]:
    """Held-out error table of a model with parameters ``p`` on ``segments``.

    Returns the table and, per segment, the free-run states and whitened free-run residuals.
    """
    dm = discrete_model(model, data.dt, data.output_names, (), p, data.input_substeps)
    th = np.zeros(0)
    K = max(1, int(round(horizon / data.dt)))
    ys, yf, yk_meas, yk, ts, Xs, Rs, rks = [], [], [], [], [], [], [], []
    Ms, Mk = [], []        # measured samples (all, unless the data carry a native-sample mask)
    U_all = dm.model_inputs(data)
    Uh_all = dm.output_inputs(data)
    for i0, i1 in segments:
        x0 = estimate_initial_state(model, data, p, (i0, i1), sigma)
        U, Uh = U_all[:, i0:i1], Uh_all[:, i0:i1]
        X = dm.simulate(x0, U, th)
        Y = dm.outputs(X, Uh, th)
        Ym = data.outputs[:, i0:i1]
        ys.append(Ym)
        yf.append(Y)
        ts.append(data.t[i0:i1])
        Xs.append(X)
        Rs.append(wrap_output_error(Y - Ym, data.output_names) / sigma[:, None])
        Ms.append(data.weights[:, i0:i1] > 0)
        if data.mask is not None:       # compared at each channel's measured samples only
            Rs[-1] = np.where(Ms[-1], Rs[-1], 0.0)
        # k-step: from smoothed states at every sample
        Xs_s = smooth_states(model, data, p, (i0, i1), sigma)
        n = i1 - i0
        if n > K:
            Xk = Xs_s[:, :n - K]
            Fm = dm.F.map(n - K)
            for j in range(K):
                Xk = np.array(Fm(Xk, U[:, j:n - K + j], np.zeros((0, n - K))))
            yk.append(dm.outputs(Xk, Uh[:, K:], th))
            yk_meas.append(Ym[:, K:])
            Mk.append(Ms[-1][:, K:])
            rks.append(wrap_output_error(yk[-1] - yk_meas[-1], data.output_names) / sigma[:, None])
            if data.mask is not None:
                rks[-1] = np.where(Mk[-1], rks[-1], 0.0)
    Y, YF, MM = np.hstack(ys), np.hstack(yf), np.hstack(Ms)
    EF = wrap_output_error(Y - YF, data.output_names)          # yaw compared wrapped
    rm_f = np.array([np.sqrt(np.mean(e[m] ** 2)) for e, m in zip(EF, MM)])
    fit_f = np.array([fit_percent(a[m], b[m]) for a, b, m in zip(Y, YF, MM)])
    if yk:
        YKm, YK, MK = np.hstack(yk_meas), np.hstack(yk), np.hstack(Mk)
        EK = wrap_output_error(YKm - YK, data.output_names)
        rm_k = np.array([np.sqrt(np.mean(e[m] ** 2)) for e, m in zip(EK, MK)])
        fit_k = np.array([fit_percent(a[m], b[m]) for a, b, m in zip(YKm, YK, MK)])
    else:
        rm_k = fit_k = np.full(len(data.output_names), np.nan)
    tab = ErrorTable(tuple(data.output_names), rm_f, fit_f, rm_k, fit_k, np.asarray(sigma, float), K, K * data.dt,
                     np.concatenate(ts), Y, YF, rks)
    return tab, Xs, Rs


def autocorrelation(r: np.ndarray, max_lag: int = 25) -> np.ndarray:
    """Normalized autocorrelation (ny, max_lag + 1) of each residual row."""
    r = np.atleast_2d(r) - np.mean(np.atleast_2d(r), axis=1, keepdims=True)
    n = r.shape[1]
    den = np.sum(r * r, axis=1) + 1e-300
    return np.array([[np.sum(row[l:] * row[:n - l]) / d for l in range(max_lag + 1)] for row, d in zip(r, den)])


def cross_correlation(r: np.ndarray, s: np.ndarray, max_lag: int = 25) -> np.ndarray:
    """Normalized cross-correlation (lags -max_lag..max_lag) of a residual row with a signal."""
    r = r - r.mean()
    s = s - s.mean()
    n = r.size
    den = np.sqrt(np.sum(r * r) * np.sum(s * s)) + 1e-300
    out = []
    for l in range(-max_lag, max_lag + 1):
        out.append(np.sum(r[max(l, 0):n + min(l, 0)] * s[max(-l, 0):n - max(l, 0)]) / den)
    return np.array(out)


def signature(data: Dataset, residuals: Sequence[np.ndarray], segments: Sequence[tuple[int, int]],
              X: Sequence[np.ndarray], state_names: Sequence[str], excess_threshold: float = 1.5) -> dict:
    """Signature of what the model misses: DOFs with excess residual, correlated signals, frequency."""
    R = np.hstack(residuals)
    mse = np.mean(R ** 2, axis=1)
    chans = [c for c, m in zip(data.output_names, mse) if m > excess_threshold]
    dofs = sorted({CHANNEL_DOF[c] for c in chans}, key=lambda d: ("surge", "sway", "heave", "roll", "pitch", "yaw").index(d))
    sig_signals = {}
    for i, n in enumerate(INPUT_COLUMNS):
        sig_signals[n] = np.hstack([data.inputs[i, a:b] for a, b in segments])
    for i, n in enumerate(state_names[:12]):
        sig_signals[n] = np.hstack([x[i] for x in X])
    sig_signals["t"] = np.hstack([data.t[a:b] for a, b in segments])
    corr = []
    for c in chans:
        r = R[data.output_names.index(c)]
        best = []
        for n, s in sig_signals.items():
            if np.std(s) < 1e-12:
                continue
            xc = cross_correlation(r, s, 10)
            best.append((float(np.max(np.abs(xc))), n))
        best.sort(reverse=True)
        spec = np.abs(np.fft.rfft(r - r.mean())) ** 2
        f = np.fft.rfftfreq(r.size, data.dt)
        f_peak = float(f[1 + np.argmax(spec[1:])]) if spec.size > 1 else 0.0
        corr.append({"channel": c, "whitened_mse": float(mse[data.output_names.index(c)]),
                     "correlated_with": [{"signal": n, "max_abs_xcorr": v} for v, n in best[:3]],
                     "dominant_frequency_hz": f_peak})
    return {"dofs": dofs, "channels": corr}


def generalized_force_residual(model: VehicleModel, data: Dataset, p: np.ndarray, X: np.ndarray,
                               seg: tuple[int, int]) -> np.ndarray:
    """(6, n) generalized-force residual M (nu_dot_meas - f_nu(x, u, p)) [N, N m] on a segment.

    ``nu_dot_meas`` is the Savitzky-Golay derivative of the measured body velocities and rates
    where they are measured, of the fitted states otherwise.
    """
    from scipy.signal import savgol_filter

    dm = DiscreteModel(model, data.dt, (), (), p)
    i0, i1 = seg
    n = i1 - i0
    win = min(max(2 * (int(0.15 / data.dt) // 2) + 1, 7), n - (1 - n % 2))
    Xm = X.copy()
    meas = dm.measured_state_mask(data)
    Xd = dm.data_states(data)[:, i0:i1]
    Xm[meas] = Xd[meas]
    nu_s = savgol_filter(Xm[6:12], win, 3, axis=1)
    nud = savgol_filter(Xm[6:12], win, 3, deriv=1, delta=data.dt, axis=1)
    Xm[6:12] = nu_s
    U = dm.output_inputs(data)[:, i0:i1]
    f = np.array(model.f_p.map(n)(Xm, U, np.tile(np.asarray(p)[:, None], (1, n))))[6:12]
    Mm = np.array(model.terms["M"](Xm[:, 0]))
    return Mm @ (nud - f)
