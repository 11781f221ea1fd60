"""Automatic detection of the steady-state segments of a throttle-step bench recording.

A sample is *steady* when, in a centred window of ``window`` seconds, neither the rotor speed
nor the (filtered) thrust changes: the means of the window's two halves may differ by at most
``max(rel_tol * |level|, range_tol * full_range)``, where ``level`` is the signal's value and
``full_range`` its range over the whole recording (the absolute floor keeps slow levels, where
a relative band would be narrower than the sensor noise, from being rejected). Comparing
half-window means rather than the raw spread makes the test insensitive to the noise left
after filtering while still catching steps and drifts. Runs of steady
samples are trimmed by ``trim`` seconds at both ends and kept if at least ``min_duration`` long.

Each segment is labelled by the throttle direction that led into it: ``up`` if its level (the
throttle if the file has one, otherwise the rotor speed) is above the previous segment's,
``down`` if below; a segment at the same level as its predecessor keeps the predecessor's
label. Segments whose speed is below ``rest_frac`` of the largest segment speed are ``rest``
(rotor stopped or idling); they are not fitted (eq. 34 divides by the model value, which is
near zero there) but can serve as the sensor's zero (tare).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SegmentOptions", "Segment", "find_steady_segments", "DIRECTIONS"]

DIRECTIONS = ("up", "down")


@dataclass(frozen=True)
class SegmentOptions:
    """Parameters of the steady-state detector.

    Attributes
    ----------
    window
        Centred window for the spread test [s].
    min_duration
        Shortest segment kept, after trimming [s].
    trim
        Removed at each end of a steady run [s].
    rel_tol
        Allowed spread relative to the signal level [-].
    range_tol
        Allowed spread relative to the signal's full range over the recording [-].
    rest_frac
        Segments below this fraction of the largest segment speed are ``rest`` [-].
    """

    window: float = 0.5
    min_duration: float = 1.0
    trim: float = 0.2
    rel_tol: float = 0.02
    range_tol: float = 0.01
    rest_frac: float = 0.05

    def describe(self) -> dict:
        """A JSON-ready summary."""
        return {"window_s": self.window, "min_duration_s": self.min_duration, "trim_s": self.trim,
                "rel_tol": self.rel_tol, "range_tol": self.range_tol, "rest_frac": self.rest_frac}


@dataclass(frozen=True)
class Segment:
    """One steady-state segment; the means are the steady-state point used in the fit.

    Attributes
    ----------
    start, stop
        Sample indices into the force time base, ``stop`` exclusive.
    t_start, t_stop
        Times [s].
    omega, thrust, torque
        Segment means: rotor speed [rad/s], thrust [N], reaction torque [N m] (``nan`` when the
        recording has no torque).
    omega_std, thrust_std, torque_std
        Standard deviations within the segment (same units).
    throttle
        Mean command (fraction or us), ``nan`` without a command channel.
    direction
        ``"up"``, ``"down"`` or ``"rest"``.
    branch
        ``"forward"`` (positive speed and thrust) or ``"reverse"`` (negative speed and thrust).
    n_thrust, n_torque
        Number of native thrust and torque samples averaged (1 for a table row).
    line
        File line of a steady-point table row (0 for a time-series segment).
    """

    start: int
    stop: int
    t_start: float
    t_stop: float
    omega: float
    thrust: float
    torque: float
    omega_std: float
    thrust_std: float
    torque_std: float
    throttle: float
    direction: str
    branch: str = "forward"
    n_thrust: int = 0
    n_torque: int = 0
    line: int = 0


def _half_window_change(x: np.ndarray, h: int) -> np.ndarray:
    """|mean(x[k:k+h]) - mean(x[k-h:k])| for each k (``inf`` where the window leaves the data)."""
    cs = np.concatenate(([0.0], np.cumsum(x, dtype=float)))
    out = np.full(x.size, np.inf)
    k = np.arange(h, x.size - h + 1)
    out[k] = np.abs((cs[k + h] - cs[k]) - (cs[k] - cs[k - h])) / h
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def find_steady_segments(t: np.ndarray, omega: np.ndarray, thrust: np.ndarray, torque: np.ndarray | None,
                         throttle: np.ndarray | None = None,
                         options: SegmentOptions = SegmentOptions()) -> list[Segment]:
    """Find the steady-state segments of a step recording.

    Parameters
    ----------
    t
        Uniform force time base [s], shape (n,).
    omega
        Rotor speed on ``t`` [rad/s], shape (n,).
    thrust, torque
        Filtered thrust [N] and torque [N m] on ``t``, shape (n,) (torque may be ``None``; only
        rotor speed and thrust decide what is steady).
    throttle
        Throttle on ``t`` [-], shape (n,), or ``None``.
    options
        Detector parameters.

    Returns
    -------
    list of Segment
        In time order; may be empty.
    """
    t = np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(t)))
    n_win = max(2, int(round(options.window / dt)))
    mask = np.ones(t.size, dtype=bool)
    for x in (omega, thrust):
        x = np.asarray(x, dtype=float)
        rng = float(np.ptp(x))
        band = np.maximum(options.rel_tol * np.abs(x), options.range_tol * rng)
        mask &= _half_window_change(x, n_win // 2) <= band
    n_trim = int(round(options.trim / dt))
    n_min = int(round(options.min_duration / dt))
    raw: list[tuple[int, int]] = []
    for a, b in _runs(mask):
        a, b = a + n_trim, b - n_trim
        if b - a >= max(n_min, 2):
            raw.append((int(a), int(b)))
    if not raw:
        return []
    w_means = np.array([np.mean(omega[a:b]) for a, b in raw])
    w_top = float(np.max(np.abs(w_means)))
    level_src = throttle if throttle is not None else omega
    levels = np.array([np.mean(level_src[a:b]) for a, b in raw])
    level_tol = options.range_tol * float(np.ptp(level_src)) + 1e-12
    segments: list[Segment] = []
    prev_level = float(np.mean(level_src[: max(1, n_win)]))
    prev_dir = "up"
    for k, (a, b) in enumerate(raw):
        lev = levels[k]
        if lev > prev_level + level_tol:
            direction = "up"
        elif lev < prev_level - level_tol:
            direction = "down"
        elif k + 1 < len(raw) and k == 0:
            direction = "up" if levels[k + 1] > lev else "down"
        else:
            direction = prev_dir
        prev_level, prev_dir = lev, direction
        label = "rest" if abs(w_means[k]) <= options.rest_frac * w_top else direction
        segments.append(Segment(
            start=a, stop=b, t_start=float(t[a]), t_stop=float(t[b - 1]),
            omega=float(w_means[k]), thrust=float(np.mean(thrust[a:b])),
            torque=float(np.mean(torque[a:b])) if torque is not None else float("nan"),
            omega_std=float(np.std(omega[a:b])), thrust_std=float(np.std(thrust[a:b])),
            torque_std=float(np.std(torque[a:b])) if torque is not None else float("nan"),
            throttle=float(np.mean(throttle[a:b])) if throttle is not None else float("nan"),
            direction=label))
    return segments
