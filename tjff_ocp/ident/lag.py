"""Exact discrete first-order lag, shared by the synthetic truth and the lag candidates."""
from __future__ import annotations

import numpy as np

__all__ = ["first_order_lag"]


def first_order_lag(cmd: np.ndarray, dt: float, tau: float, y0: np.ndarray, ramp: bool = False) -> np.ndarray:
    """Response y of ``tau y' = cmd - y`` sampled every ``dt`` [s], exactly discretized.

    Parameters
    ----------
    cmd : (n_signals, n_points) command samples
    dt : sample interval [s];  tau : time constant [s]
    y0 : (n_signals,) initial output
    ramp : command linear between samples (True) or held (zero-order hold, False)
    """
    a = np.exp(-dt / tau)
    y = np.empty_like(cmd, dtype=float)
    y[:, 0] = y0
    for k in range(cmd.shape[1] - 1):
        y[:, k + 1] = a * y[:, k] + (1 - a) * cmd[:, k]
        if ramp:
            slope = (cmd[:, k + 1] - cmd[:, k]) / dt
            y[:, k + 1] += slope * (dt - tau * (1 - a))  # exact response to a ramp over one interval
    return y
