"""The identification chain of section 5.1: align, filter, find steady segments, fit.

:func:`identify` runs the steps on a :class:`~tjff_ocp.thruster.bench.BenchData` and returns
everything a report or plot needs in one :class:`Identification`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from tjff_ocp.errors import DataError
from tjff_ocp.thruster import MEDIA
from tjff_ocp.thruster.bench import BenchData, align_to_force_time
from tjff_ocp.thruster.filtering import LowPassDesign, design_lowpass, zero_phase_filter
from tjff_ocp.thruster.fit import ThrusterFit, fit_thruster
from tjff_ocp.thruster.segments import Segment, SegmentOptions, find_steady_segments

__all__ = ["IdentifyOptions", "Identification", "identify", "MEDIA"]


@dataclass(frozen=True)
class IdentifyOptions:
    """Options of :func:`identify`.

    Attributes
    ----------
    f_pass, f_stop
        Low-pass band edges [Hz] (paper: 10 and 40).
    segments
        Steady-state detector parameters.
    constant
        Fit the constant terms ``K_t3``, ``K_q3``.
    offset_tol
        Largest tolerated significant constant term, relative to the largest fitted value.
    tare
        Subtract the mean force and torque of the rest segments (rotor stopped) before fitting.
    thrust_sign, torque_sign
        +1 or -1: multiply the measured channel (sensor axes pointing the other way).
    """

    f_pass: float = 10.0
    f_stop: float = 40.0
    segments: SegmentOptions = field(default_factory=SegmentOptions)
    constant: bool = True
    offset_tol: float = 0.05
    tare: bool = False
    thrust_sign: float = 1.0
    torque_sign: float = 1.0


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    bench
        The input recording.
    medium
        ``"water"`` or ``"air"``.
    t
        Uniform force time base [s], shape (n,).
    raw
        Thrust [N] and torque [N m] on ``t`` after sign and tare, shape (2, n).
    filtered
        The same, low-pass filtered, shape (2, n).
    omega
        Rotor speed resampled onto ``t`` [rad/s], shape (n,).
    throttle
        Throttle on ``t`` or ``None``.
    design
        The filter.
    segments
        All steady segments, including ``rest`` ones.
    fit
        The fit over the non-rest segments.
    tare
        ``(thrust, torque)`` offsets subtracted, or ``(0, 0)``.
    """

    bench: BenchData
    medium: str
    t: np.ndarray
    raw: np.ndarray
    filtered: np.ndarray
    omega: np.ndarray
    throttle: np.ndarray | None
    design: LowPassDesign
    segments: list[Segment]
    fit: ThrusterFit
    tare: tuple[float, float]

    @property
    def fit_segments(self) -> list[Segment]:
        """The segments used in the fit (not ``rest``)."""
        return [s for s in self.segments if s.direction != "rest"]


def _uniform(bench: BenchData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Force data on a uniform time base (interpolated if the sample times jitter > 5%)."""
    dt = np.diff(bench.t)
    med = float(np.median(dt))
    if float(np.max(np.abs(dt - med))) <= 0.05 * med:
        return bench.t, bench.thrust, bench.torque
    t = bench.t[0] + med * np.arange(int(np.floor((bench.t[-1] - bench.t[0]) / med)) + 1)
    return t, np.interp(t, bench.t, bench.thrust), np.interp(t, bench.t, bench.torque)


def identify(bench: BenchData, medium: str, options: IdentifyOptions = IdentifyOptions(),
             progress: Callable[[str], None] | None = None) -> Identification:
    """Identify the thrust and torque curves of one propulsion unit in one medium.

    Steps: put the force stream on a uniform time base; low-pass filter thrust and torque
    (zero phase, :mod:`~tjff_ocp.thruster.filtering`); resample the rotor speed onto the force
    time base (:func:`~tjff_ocp.thruster.bench.align_to_force_time`); find the steady segments
    (:mod:`~tjff_ocp.thruster.segments`); optionally tare with the rest segments; fit eqs.
    30-31 to the segment means and evaluate eq. 34 per throttle direction
    (:mod:`~tjff_ocp.thruster.fit`).

    Parameters
    ----------
    bench
        The recording.
    medium
        ``"water"`` or ``"air"``.
    options
        See :class:`IdentifyOptions`.
    progress
        Called with a short message after each step (e.g. ``print`` to stderr).

    Returns
    -------
    Identification
        Check ``result.fit.problems``: a fit that violates the physical checks is returned,
        not raised, so that it can still be reported and plotted.

    Raises
    ------
    DataError
        If the force sample rate cannot carry the filter's stop band, no steady segments are
        found, or too few to fit.
    """
    say = progress or (lambda msg: None)
    if medium not in MEDIA:
        raise ValueError(f"medium must be one of {MEDIA} (got {medium!r})")
    t, thrust, torque = _uniform(bench)
    fs = float(1.0 / np.median(np.diff(t)))
    if not options.f_stop < fs / 2:
        raise DataError(bench.path, f"force sample rate {fs:.4g} Hz is too low for a {options.f_stop:g} Hz "
                        f"stop band (needs > {2 * options.f_stop:g} Hz)", key="t")
    raw = np.vstack((options.thrust_sign * thrust, options.torque_sign * torque))
    say(f"read {bench.path}: {t.size} force samples at {fs:.0f} Hz, {bench.omega.size} speed samples "
        f"at {bench.fs_omega:.0f} Hz, {bench.duration:.1f} s")
    design = design_lowpass(fs, options.f_pass, options.f_stop)
    filtered = zero_phase_filter(design, raw)
    say(f"filtered thrust and torque: Butterworth order {design.order}, zero phase "
        f"(-{2 * design.gpass_db:g} dB at {design.f_pass:g} Hz, -{2 * design.gstop_db:g} dB at {design.f_stop:g} Hz)")
    aligned = BenchData(path=bench.path, t=t, thrust=thrust, torque=torque, t_omega=bench.t_omega,
                        omega=bench.omega, t_throttle=bench.t_throttle, throttle=bench.throttle)
    omega, throttle = align_to_force_time(aligned)
    segments = find_steady_segments(t, omega, filtered[0], filtered[1], throttle, options.segments)
    so = options.segments
    if not segments:
        raise DataError(bench.path, f"no steady-state segments found (each throttle level must hold rotor speed "
                        f"and thrust within {100 * so.rel_tol:g}% for at least {so.min_duration + so.window + 2 * so.trim:g} s); "
                        "is this a step recording?")
    tare = (0.0, 0.0)
    if options.tare:
        rest = [s for s in segments if s.direction == "rest"]
        if not rest:
            raise DataError(bench.path, "--tare needs a rest segment (rotor stopped for a while) but none was found")
        n = np.array([s.stop - s.start for s in rest], dtype=float)
        tare = (float(np.average([s.thrust for s in rest], weights=n)),
                float(np.average([s.torque for s in rest], weights=n)))
        raw = raw - np.array(tare)[:, None]
        filtered = filtered - np.array(tare)[:, None]
        segments = find_steady_segments(t, omega, filtered[0], filtered[1], throttle, options.segments)
    used = [s for s in segments if s.direction != "rest"]
    n_min = 3 + int(options.constant)
    say(f"found {len(segments)} steady segments ({len(used)} used: "
        f"{sum(s.direction == 'up' for s in used)} up, {sum(s.direction == 'down' for s in used)} down)")
    if len(used) < n_min:
        raise DataError(bench.path, f"only {len(used)} steady segments above rest; need at least {n_min} "
                        "throttle levels for a quadratic fit with confidence intervals")
    fit = fit_thruster(np.array([s.omega for s in used]), np.array([s.thrust for s in used]),
                       np.array([s.torque for s in used]), np.array([s.direction for s in used]),
                       constant=options.constant, offset_tol=options.offset_tol)
    say("fitted thrust and torque" + ("" if fit.ok else " (refused: " + "; ".join(fit.problems) + ")"))
    return Identification(bench=bench, medium=medium, t=t, raw=raw, filtered=filtered, omega=omega,
                          throttle=throttle, design=design, segments=segments, fit=fit, tare=tare)
