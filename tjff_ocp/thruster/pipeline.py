"""The identification chain of section 5.1: filter, find steady segments, split the branches, fit.

:func:`identify` runs the steps on a :class:`~tjff_ocp.thruster.bench.BenchData` time series or
a :class:`~tjff_ocp.thruster.bench.SteadyTable` and returns everything a report or plot needs
in one :class:`Identification`.

Each channel keeps its own sample times. A force channel is low-pass filtered (zero phase) only
when its own sample rate carries the filter's stop band (``f_stop < fs / 2``); a slower channel
(a 5-10 Hz load cell) is not filtered, and its steady value is the plain mean of its native
samples inside the segment (averaging is then the low-pass; the segment's standard error says
how well it is known). The steady segments are found on a uniform grid at the rate of the
faster of the rotor-speed and thrust streams, with a test window of at least six samples of
the slower one; the segment means are then taken from each channel's own samples (the speed's
as the median, which ignores the drop-outs of optical and electrical speed probes).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from tjff_ocp.errors import DataError
from tjff_ocp.thruster import MEDIA
from tjff_ocp.thruster.bench import BenchData, SteadyTable
from tjff_ocp.thruster.filtering import LowPassDesign, design_lowpass, zero_phase_filter
from tjff_ocp.thruster.fit import BRANCHES, ThrusterFit, distinct_levels, fit_thruster
from tjff_ocp.thruster.segments import Segment, SegmentOptions, find_steady_segments

__all__ = ["IdentifyOptions", "Identification", "Channel", "identify", "MEDIA", "MIN_SAMPLES_PER_SEGMENT"]

#: Fewest native samples of a force channel for a segment mean (fewer: the segment is dropped).
MIN_SAMPLES_PER_SEGMENT = 3
#: Test window of the steady detector, in samples of the slowest stream (at least).
MIN_WINDOW_SAMPLES = 6


@dataclass(frozen=True)
class IdentifyOptions:
    """Options of :func:`identify`.

    Attributes
    ----------
    f_pass, f_stop
        Low-pass band edges [Hz] (paper: 10 and 40); a channel sampled at or below ``2 f_stop``
        is not filtered (its samples are averaged over each steady segment).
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
    max_ci
        Largest tolerated 95% half-width of ``K_t1`` / ``K_q1`` relative to the value.
    level_tol
        Two steady points are at the same speed level when their speeds differ by less than this
        fraction of the largest speed (:func:`~tjff_ocp.thruster.fit.distinct_levels`).
    branches
        ``"both"``, ``"forward"`` or ``"reverse"``: which curves to fit.
    """

    f_pass: float = 10.0
    f_stop: float = 40.0
    segments: SegmentOptions = field(default_factory=SegmentOptions)
    constant: bool = True
    offset_tol: float = 0.05
    tare: bool = False
    thrust_sign: float = 1.0
    torque_sign: float = 1.0
    max_ci: float = 0.5
    level_tol: float = 0.02
    branches: str = "both"


@dataclass(frozen=True)
class Channel:
    """One force channel as measured and as used.

    Attributes
    ----------
    name
        ``"thrust"`` or ``"torque"``.
    t_raw, raw
        Native sample times [s] and values (after sign and tare) [N or N m].
    t, values
        The samples the segment means are taken from: the filtered signal on a uniform time
        base, or the native samples when the channel is not filtered.
    design
        The filter, or ``None`` when the rate is too low for it.
    fs
        Native sample rate [Hz].
    """

    name: str
    t_raw: np.ndarray
    raw: np.ndarray
    t: np.ndarray
    values: np.ndarray
    design: LowPassDesign | None
    fs: float

    def describe(self, options: IdentifyOptions) -> dict:
        """A JSON-ready summary of how the channel was treated."""
        if self.design is not None:
            return {"filtered": True, "fs_Hz": self.fs, **self.design.describe()}
        return {"filtered": False, "fs_Hz": self.fs,
                "reason": f"sample rate {self.fs:.4g} Hz <= 2 x stop band {options.f_stop:g} Hz: not filtered, "
                          "the native samples are averaged over each steady segment"}


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify`.

    Attributes
    ----------
    bench
        The input (time series or steady-point table).
    medium
        ``"water"`` or ``"air"``.
    channels
        ``{"thrust": Channel, "torque": Channel}`` (no torque entry for thrust-only data; empty
        for a table).
    t
        Uniform grid the steady segments were detected on [s] (empty for a table).
    omega
        Rotor speed on ``t`` [rad/s].
    throttle
        Command on ``t`` or ``None``.
    segments
        All steady segments (or table rows), including ``rest`` ones.
    fits
        ``{"forward": ThrusterFit, "reverse": ThrusterFit}``, the branches that have points.
    tare
        ``(thrust, torque)`` offsets subtracted, or ``(0, 0)``.
    notes
        Assumptions made while reading and fitting.
    """

    bench: BenchData | SteadyTable
    medium: str
    channels: dict[str, Channel]
    t: np.ndarray
    omega: np.ndarray
    throttle: np.ndarray | None
    segments: list[Segment]
    fits: dict[str, ThrusterFit]
    tare: tuple[float, float]
    notes: tuple[str, ...] = ()

    @property
    def fit(self) -> ThrusterFit:
        """The forward fit (the reverse one if there is no forward branch)."""
        return self.fits.get("forward") or self.fits["reverse"]

    @property
    def ok(self) -> bool:
        """True when every fitted branch passed the checks."""
        return all(f.ok for f in self.fits.values())

    @property
    def problems(self) -> list[str]:
        """The reasons for refusing, over all branches."""
        return [p for f in self.fits.values() for p in f.problems]

    @property
    def has_torque(self) -> bool:
        """True when torque was identified."""
        return self.bench.torque is not None

    @property
    def is_table(self) -> bool:
        """True for a steady-point table input."""
        return isinstance(self.bench, SteadyTable)

    @property
    def fit_segments(self) -> list[Segment]:
        """The segments used in the fits (not ``rest``)."""
        return [s for s in self.segments if s.direction != "rest" and s.branch in self.fits]

    @property
    def design(self) -> LowPassDesign | None:
        """The thrust channel's filter (``None`` if unfiltered)."""
        ch = self.channels.get("thrust")
        return ch.design if ch is not None else None


def _uniform(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A channel on a uniform time base (interpolated if the sample times jitter > 5%)."""
    dt = np.diff(t)
    med = float(np.median(dt))
    if float(np.max(np.abs(dt - med))) <= 0.05 * med:
        return t, x
    tu = t[0] + med * np.arange(int(np.floor((t[-1] - t[0]) / med)) + 1)
    return tu, np.interp(tu, t, x)


def _channel(name: str, t: np.ndarray, x: np.ndarray, options: IdentifyOptions) -> Channel:
    fs = float(1.0 / np.median(np.diff(t)))
    if options.f_stop < fs / 2.0:
        tu, xu = _uniform(t, x)
        fsu = float(1.0 / np.median(np.diff(tu)))
        design = design_lowpass(fsu, options.f_pass, options.f_stop)
        return Channel(name, t, x, tu, zero_phase_filter(design, xu), design, fs)
    return Channel(name, t, x, t, x, None, fs)


def _mean_in(t: np.ndarray, x: np.ndarray, a: float, b: float, robust: bool = False) -> tuple[float, float, int]:
    """Mean (or median), standard deviation and count of the samples with ``a <= t <= b``."""
    k0, k1 = np.searchsorted(t, a, side="left"), np.searchsorted(t, b, side="right")
    v = x[k0:k1]
    if v.size == 0:
        return float("nan"), float("nan"), 0
    return float(np.median(v) if robust else np.mean(v)), float(np.std(v)), int(v.size)


def _segments(bench: BenchData, channels: dict[str, Channel], options: IdentifyOptions
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, list[Segment], float]:
    """Steady segments on a uniform grid, with means from each channel's own samples."""
    th = channels["thrust"]
    fs_w = bench.fs_omega
    if th.design is not None and 1.0 / np.median(np.diff(th.t)) >= fs_w:
        grid = th.t
    else:
        fs_g = max(fs_w, th.fs)
        a, b = max(th.t[0], bench.t_omega[0]), min(th.t[-1], bench.t_omega[-1])
        grid = a + np.arange(int(np.floor((b - a) * fs_g)) + 1) / fs_g
    omega_g = np.interp(grid, bench.t_omega, bench.omega)
    thrust_g = np.interp(grid, th.t, th.values)
    throttle_g = None
    if bench.throttle is not None and bench.t_throttle is not None:
        j = np.clip(np.searchsorted(bench.t_throttle, grid, side="right") - 1, 0, bench.throttle.size - 1)
        throttle_g = bench.throttle[j]
    window = max(options.segments.window, MIN_WINDOW_SAMPLES / min(fs_w, th.fs))
    so = replace(options.segments, window=window)
    raw = find_steady_segments(grid, omega_g, thrust_g, None, throttle_g, so)
    out: list[Segment] = []
    tq = channels.get("torque")
    for s in raw:
        w, w_sd, n_w = _mean_in(bench.t_omega, bench.omega, s.t_start, s.t_stop, robust=True)
        T, T_sd, n_T = _mean_in(th.t, th.values, s.t_start, s.t_stop)
        Q, Q_sd, n_Q = (_mean_in(tq.t, tq.values, s.t_start, s.t_stop) if tq is not None
                        else (float("nan"), float("nan"), 0))
        if n_w == 0:
            w, w_sd = s.omega, s.omega_std
        if n_T < MIN_SAMPLES_PER_SEGMENT or (tq is not None and n_Q < MIN_SAMPLES_PER_SEGMENT):
            continue
        out.append(replace(s, omega=w, omega_std=w_sd, thrust=T, thrust_std=T_sd, torque=Q, torque_std=Q_sd,
                           n_thrust=n_T, n_torque=n_Q))
    return grid, omega_g, throttle_g, out, window


def _table_segments(table: SteadyTable, options: IdentifyOptions, sign: tuple[float, float]) -> list[Segment]:
    """One segment per table row (labelled up/down by the command, else the speed, and rest)."""
    w = table.omega
    lev = table.throttle if table.throttle is not None else w
    w_top = float(np.max(np.abs(w)))
    tol = options.segments.range_tol * float(np.ptp(lev)) + 1e-12
    out: list[Segment] = []
    prev, prev_dir = None, "up"
    for i in range(w.size):
        if prev is None:
            d = "up" if w.size < 2 or lev[1] >= lev[0] else "down"
        elif lev[i] > prev + tol:
            d = "up"
        elif lev[i] < prev - tol:
            d = "down"
        else:
            d = prev_dir
        prev, prev_dir = float(lev[i]), d
        Q = float(sign[1] * table.torque[i]) if table.torque is not None else float("nan")
        out.append(Segment(start=i, stop=i + 1, t_start=float("nan"), t_stop=float("nan"), omega=float(w[i]),
                           thrust=float(sign[0] * table.thrust[i]), torque=Q, omega_std=float("nan"),
                           thrust_std=float("nan"), torque_std=float("nan"),
                           throttle=float(table.throttle[i]) if table.throttle is not None else float("nan"),
                           direction="rest" if abs(w[i]) <= options.segments.rest_frac * w_top else d,
                           n_thrust=1, n_torque=int(table.torque is not None), line=int(table.lines[i])))
    return out


def _assign_branches(segments: list[Segment], notes: list[str], options: IdentifyOptions) -> list[Segment]:
    """Forward (speed > 0) and reverse (speed < 0); an unsigned speed takes the thrust's sign."""
    moving = [s for s in segments if s.direction != "rest"]
    if not moving:
        return segments
    T_top = max(abs(s.thrust) for s in moving)
    unsigned = all(s.omega >= 0 for s in moving)
    reverse_seen = unsigned and any(s.thrust < -options.segments.rest_frac * T_top for s in moving)
    flip = [s for s in moving if s.thrust < 0] if reverse_seen else []
    if flip:
        notes.append(f"the speed column has no sign; {len(flip)} steady points with negative thrust are taken "
                     "as reverse rotation (negative speed)")
        if len(flip) == len(moving):
            notes.append("every steady point has negative thrust: if the propeller turns one way only, the load "
                         "cell's axis points against the thrust (use --thrust-sign -1)")
    out = []
    for s in segments:
        if s in flip:
            s = replace(s, omega=-s.omega)
        out.append(replace(s, branch="reverse" if s.omega < 0 else "forward"))
    return out


def _fit_branches(path: str, segments: list[Segment], options: IdentifyOptions, has_torque: bool,
                  say: Callable[[str], None]) -> dict[str, ThrusterFit]:
    used = [s for s in segments if s.direction != "rest"]
    wanted = BRANCHES if options.branches == "both" else (options.branches,)
    n_min = 3 + int(options.constant)
    fits: dict[str, ThrusterFit] = {}
    for br in wanted:
        pts = [s for s in used if s.branch == br]
        if not pts:
            continue
        w = np.array([s.omega for s in pts])
        levels = distinct_levels(w, options.level_tol)
        need = max(3, n_min)
        if len(levels) < need:
            shown = ", ".join(f"{x:.4g}" for x in levels)
            raise DataError(path, f"{br}: the {len(pts)} steady points span only {len(levels)} distinct speed "
                            f"level{'s' if len(levels) != 1 else ''} ({shown} rad/s; levels closer than "
                            f"{100 * options.level_tol:g}% of the top speed count as one); a quadratic needs at "
                            f"least {need}{' (3 with --no-constant)' if options.constant else ''}")
        fits[br] = fit_thruster(w, np.array([s.thrust for s in pts]),
                                np.array([s.torque for s in pts]) if has_torque else None,
                                np.array([s.direction for s in pts]), constant=options.constant,
                                offset_tol=options.offset_tol, branch=br, max_ci=options.max_ci)
        f = fits[br]
        say(f"fitted {br} {'thrust and torque' if has_torque else 'thrust (no torque)'} on {len(pts)} points, "
            f"{len(levels)} speed levels" + ("" if f.ok else " (refused: " + "; ".join(f.problems) + ")"))
    if not fits:
        which = "" if options.branches == "both" else f" on the {options.branches} branch"
        raise DataError(path, f"no steady points above rest{which} to fit")
    return fits


def identify(bench: BenchData | SteadyTable, medium: str, options: IdentifyOptions = IdentifyOptions(),
             progress: Callable[[str], None] | None = None) -> Identification:
    """Identify the thrust (and torque) curves of one propulsion unit in one medium.

    Steps for a time series: filter each force channel whose rate allows it (zero phase,
    :mod:`~tjff_ocp.thruster.filtering`), find the steady segments on the rotor speed and thrust
    (:mod:`~tjff_ocp.thruster.segments`) and average each channel's own samples over them;
    optionally tare with the rest segments. A table's rows are the steady points. The points are
    split into the forward (positive speed) and reverse (negative speed) branch; each branch
    needs enough distinct speed levels and is fitted separately with eqs. 30-31 and evaluated
    with eq. 34 per throttle direction (:mod:`~tjff_ocp.thruster.fit`).

    Parameters
    ----------
    bench
        The recording or table.
    medium
        ``"water"`` or ``"air"``.
    options
        See :class:`IdentifyOptions`.
    progress
        Called with a short message after each step (e.g. ``print`` to stderr).

    Returns
    -------
    Identification
        Check ``result.ok`` / ``result.problems``: a fit that violates the physical checks is
        returned, not raised, so that it can be reported and plotted.

    Raises
    ------
    DataError
        No steady segments, too few speed levels on a branch, or ``--tare`` without a rest segment.
    """
    say = progress or (lambda msg: None)
    if medium not in MEDIA:
        raise ValueError(f"medium must be one of {MEDIA} (got {medium!r})")
    notes = list(bench.notes)
    sign = (options.thrust_sign, options.torque_sign)
    if isinstance(bench, SteadyTable):
        say(f"read {bench.path}: steady-point table, {bench.omega.size} rows"
            f"{'' if bench.has_torque else ', no torque'}")
        segments = _table_segments(bench, options, sign)
        tare = (0.0, 0.0)
        if options.tare:
            rest = [s for s in segments if s.direction == "rest"]
            if not rest:
                raise DataError(bench.path, "--tare needs rest rows (rotor stopped) but the table has none")
            tare = (float(np.mean([s.thrust for s in rest])),
                    float(np.mean([s.torque for s in rest])) if bench.has_torque else 0.0)
            segments = [replace(s, thrust=s.thrust - tare[0], torque=s.torque - tare[1]) for s in segments]
        segments = _assign_branches(segments, notes, options)
        fits = _fit_branches(bench.path, segments, options, bench.has_torque, say)
        return Identification(bench=bench, medium=medium, channels={}, t=np.zeros(0), omega=np.zeros(0),
                              throttle=None, segments=segments, fits=fits, tare=tare, notes=tuple(notes))

    def channels(tare: tuple[float, float]) -> dict[str, Channel]:
        ch = {"thrust": _channel("thrust", bench.t, sign[0] * bench.thrust - tare[0], options)}
        if bench.torque is not None and bench.torque_times is not None:
            ch["torque"] = _channel("torque", bench.torque_times, sign[1] * bench.torque - tare[1], options)
        return ch

    chans = channels((0.0, 0.0))
    say(f"read {bench.path} ({bench.fmt}): {bench.t.size} thrust samples at {bench.fs:.3g} Hz, "
        + (f"{bench.torque.size} torque samples at {bench.fs_torque:.3g} Hz, " if bench.torque is not None
           else "no torque, ")
        + f"{bench.omega.size} speed samples at {bench.fs_omega:.3g} Hz, {bench.duration:.1f} s")
    for c in chans.values():
        if c.design is not None:
            say(f"filtered {c.name}: Butterworth order {c.design.order}, zero phase "
                f"(-{2 * c.design.gpass_db:g} dB at {c.design.f_pass:g} Hz, -{2 * c.design.gstop_db:g} dB at "
                f"{c.design.f_stop:g} Hz)")
        else:
            msg = (f"{c.name} at {c.fs:.3g} Hz is not filtered (a {options.f_stop:g} Hz stop band needs > "
                   f"{2 * options.f_stop:g} Hz): its samples are averaged over each steady segment")
            say(msg)
            notes.append(msg)
    t, omega, throttle, segments, window = _segments(bench, chans, options)
    if window > options.segments.window:
        notes.append(f"steady-test window widened from {options.segments.window:g} s to {window:.3g} s "
                     f"({MIN_WINDOW_SAMPLES} samples of the slowest stream)")
    so = options.segments
    if not segments:
        raise DataError(bench.path, f"no steady-state segments found (each throttle level must hold rotor speed "
                        f"and thrust within {100 * so.rel_tol:g}% for at least {so.min_duration + window + 2 * so.trim:.3g} s); "
                        "is this a step recording? (shorter holds: lower --min-duration, --window, --trim; noisier "
                        "data: raise --rel-tol, --range-tol)")
    tare = (0.0, 0.0)
    if options.tare:
        rest = [s for s in segments if s.direction == "rest"]
        if not rest:
            raise DataError(bench.path, "--tare needs a rest segment (rotor stopped for a while) but none was found")
        n = np.array([s.stop - s.start for s in rest], dtype=float)
        tare = (float(np.average([s.thrust for s in rest], weights=n)),
                float(np.average([s.torque for s in rest], weights=n)) if "torque" in chans else 0.0)
        chans = channels(tare)
        t, omega, throttle, segments, _ = _segments(bench, chans, options)
    segments = _assign_branches(segments, notes, options)
    used = [s for s in segments if s.direction != "rest"]
    say(f"found {len(segments)} steady segments ({len(used)} used: "
        f"{sum(s.direction == 'up' for s in used)} up, {sum(s.direction == 'down' for s in used)} down)")
    fits = _fit_branches(bench.path, segments, options, bench.torque is not None, say)
    return Identification(bench=bench, medium=medium, channels=chans, t=t, omega=omega, throttle=throttle,
                          segments=segments, fits=fits, tare=tare, notes=tuple(notes))
