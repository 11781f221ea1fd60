"""Pre-solve checks of a maneuver: bound sets the spec contradicts on its own, caught before any NLP.

A phase's start and end values must lie inside the same phase's bounds along the phase (depth or
altitude range, the water phase's hull-submerged minimum, roll/pitch limits, tilt range), and a
phase's end must be compatible with the next phase's bounds and start values (the states are
continuous across the boundary). Rotor-speed and tilt bounds must be non-empty once the gear's
and the vehicle's defaults are filled in; a hover cannot have a non-zero vertical speed.

Each contradiction raises :class:`~tjff_ocp.errors.SpecError` as one line
``file:line: phases[k].end.altitude: ...`` naming both keys, the CLI exits 2.
"""
from __future__ import annotations

import math
from pathlib import Path

from tjff_ocp.errors import SpecError
from tjff_ocp.ocp.spec import ManeuverSpec, PhaseSpec, PointSpec
from tjff_ocp.yamlio import KeyLines, dotted

__all__ = ["check_maneuver", "load_lines"]

_DEG = math.pi / 180.0
_EPS = 1e-9


def _line(lines: KeyLines, path: tuple) -> int | None:
    for n in range(len(path), -1, -1):
        if path[:n] in lines:
            return lines[path[:n]]
    return None


def _fmt(lo: float, hi: float, unit: str) -> str:
    if lo == hi:
        return f"{lo:g} {unit}"
    a = "-inf" if not math.isfinite(lo) else f"{lo:g}"
    b = "inf" if not math.isfinite(hi) else f"{hi:g}"
    return f"[{a}, {b}] {unit}"


def _pair(v) -> tuple[float, float] | None:
    return None if v is None else v.pair()


def _phase_limits(ps: PhaseSpec, params) -> dict[str, tuple[tuple[float, float], str, tuple, str]]:
    """Per quantity (in the point's units): (bounds, unit, key path of the bound, what it is)."""
    out: dict[str, tuple[tuple[float, float], str, tuple, str]] = {}
    d_lo, d_hi = ps.depth_range()
    key = ("depth",) if ps.depth is not None else ("altitude",) if ps.altitude is not None else ("medium",)
    what = "depth bounds" if ps.depth is not None else "altitude bounds" if ps.altitude is not None else ""
    if ps.medium == "water" and 0.5 * params.hull_height > d_lo:
        d_lo = 0.5 * params.hull_height
        if ps.depth is None and ps.altitude is None:
            key, what = ("medium",), "water medium (hull submerged)"
    out["depth"] = ((d_lo, d_hi), "m", key, what or "depth bounds")
    out["roll_deg"] = ((-ps.roll_max_deg, ps.roll_max_deg), "deg", ("roll_max_deg",), "roll limit")
    out["pitch_deg"] = ((-ps.pitch_max_deg, ps.pitch_max_deg), "deg", ("pitch_max_deg",), "pitch limit")
    t_lo = params.tilt_min / _DEG if ps.tilt_min_deg is None else ps.tilt_min_deg
    t_hi = params.tilt_max / _DEG if ps.tilt_max_deg is None else ps.tilt_max_deg
    out["beta_deg"] = ((t_lo, t_hi), "deg", ("tilt_max_deg",) if ps.tilt_max_deg is not None else
                       ("tilt_min_deg",), "tilt range")
    return out


def _point_values(pt: PointSpec) -> dict[str, tuple[tuple[float, float], tuple]]:
    """Quantities a point fixes or bounds, in the units of :func:`_phase_limits`, with their key."""
    out: dict[str, tuple[tuple[float, float], tuple]] = {}
    dp = pt.depth_pair()
    if dp is not None:
        out["depth"] = (dp, ("depth",) if pt.depth is not None else ("altitude",))
    for n in ("x", "y", "roll_deg", "pitch_deg", "yaw_deg", "u", "v", "w", "p_deg_s", "q_deg_s", "r_deg_s"):
        pr = _pair(getattr(pt, n))
        if pr is not None:
            out[n] = (pr, (n,))
    if pt.at_rest or pt.hover:
        for n in ("u", "v", "w", "p_deg_s", "q_deg_s", "r_deg_s"):
            key = ("hover",) if pt.hover else ("at_rest",)
            if n in out:
                lo, hi = out[n][0]
                if lo > _EPS or hi < -_EPS:
                    out[n] = ((max(lo, 0.0), min(hi, 0.0)), (n,))  # flagged by the caller as contradiction
                    continue
            out[n] = ((0.0, 0.0), key)
    if pt.beta_deg is not None:
        for i, b in enumerate(pt.beta_deg):
            pr = _pair(b)
            if pr is not None:
                out[f"beta_{i + 1}"] = (pr, ("beta_deg", i))
    return out


def _show(what: str, pr: tuple[float, float], unit: str, altitude: bool = False) -> str:
    if what == "depth" and altitude:  # in the user's own words
        return f"altitude {_fmt(-pr[1], -pr[0], unit)}"
    return f"{what} {_fmt(pr[0], pr[1], unit)}"


def check_maneuver(spec: ManeuverSpec, params, path: str | Path, lines: KeyLines | None = None) -> None:
    """Raise :class:`SpecError` (one line, file:line: key.path) if the spec contradicts itself.

    Parameters
    ----------
    spec
        The validated maneuver.
    params
        The vehicle parameters (gear ranges, tilt limits, hull height).
    path
        The maneuver file (for the message).
    lines
        Key path -> line map from :func:`tjff_ocp.yamlio.load_yaml`.
    """
    lines = lines or {}
    where = str(path)

    def fail(key: tuple, msg: str) -> None:
        raise SpecError(where, msg, key=dotted(key), line=_line(lines, key))

    for k, ps in enumerate(spec.phases):
        pk = ("phases", k)
        gear = params.thruster_air if ps.medium == "air" else params.thruster_water
        w_lo = gear.omega_min if ps.omega_min is None else ps.omega_min
        w_hi = gear.omega_max if ps.omega_max is None else ps.omega_max
        if w_lo > w_hi:
            key = pk + (("omega_max",) if ps.omega_max is not None else ("omega_min",))
            fail(key, f"rotor-speed range [{w_lo:g}, {w_hi:g}] rad/s of phase {ps.name!r} is empty "
                      f"(the {ps.medium if ps.medium == 'air' else 'water'} gear's default fills the other end)")
        lim = _phase_limits(ps, params)
        t_lo, t_hi = lim["beta_deg"][0]
        if t_lo > t_hi:
            fail(pk + ("tilt_min_deg",), f"tilt range [{t_lo:g}, {t_hi:g}] deg of phase {ps.name!r} is empty "
                                          "(the vehicle's default fills the other end)")
        d_lo, d_hi = lim["depth"][0]
        if d_lo > d_hi:
            fail(pk + lim["depth"][2], f"depth range of phase {ps.name!r} is empty for a {ps.medium} phase: "
                                       f"the hull needs depth >= {d_lo:g} m, the bounds allow at most {d_hi:g} m")
        if ps.tilt_target_deg is not None:
            for i, b in enumerate(ps.tilt_target_deg):
                if b < t_lo - _EPS or b > t_hi + _EPS:
                    fail(pk + ("tilt_target_deg", i), f"tilt target {b:g} deg is outside the phase's tilt range "
                                                      f"[{t_lo:g}, {t_hi:g}] deg")
        for wh in ("start", "end"):
            pt: PointSpec = getattr(ps, wh)
            vals = _point_values(pt)
            for n, ((lo, hi), key) in vals.items():
                if lo > hi + _EPS:
                    fail(pk + (wh,) + key, f"{wh} of phase {ps.name!r}: {n} must be 0 at a "
                                           f"{'hover' if pt.hover else 'rest'}, but the file asks for "
                                           f"{_fmt(lo, hi, '')}".rstrip())
            if pt.hover and pt.vertical_speed is not None:
                lo, hi = pt.vertical_speed.pair()
                if lo > _EPS or hi < -_EPS:
                    fail(pk + (wh, "vertical_speed"), f"a hover has zero vertical speed, but the {wh} of phase "
                                                      f"{ps.name!r} asks for {_fmt(lo, hi, 'm/s')}")
            for n, ((lo, hi), key) in vals.items():
                lname = "beta_deg" if n.startswith("beta_") else n
                if lname not in lim:
                    continue
                (b_lo, b_hi), unit, bkey, what = lim[lname]
                if hi < b_lo - _EPS or lo > b_hi + _EPS:
                    bline = _line(lines, pk + bkey)
                    fail(pk + (wh,) + key,
                         f"{wh} {_show(n, (lo, hi), unit, key[0] == 'altitude')} is outside the "
                         f"{what} of phase {ps.name!r}: {_show(n, (b_lo, b_hi), unit, bkey[0] == 'altitude')}"
                         + (f" ({dotted(pk + bkey)}, line {bline})" if bline and bkey != ("medium",) else ""))
        # continuity into the next phase: this phase's end against the next phase's bounds and start
        if k + 1 < len(spec.phases):
            nx = spec.phases[k + 1]
            nlim = _phase_limits(nx, params)
            end_vals = _point_values(ps.end)
            start_vals = _point_values(nx.start)
            for n, ((lo, hi), key) in end_vals.items():
                lname = "beta_deg" if n.startswith("beta_") else n
                if lname in nlim:
                    (b_lo, b_hi), unit, bkey, what = nlim[lname]
                    if hi < b_lo - _EPS or lo > b_hi + _EPS:
                        fail(pk + ("end",) + key,
                             f"end {_show(n, (lo, hi), unit, key[0] == 'altitude')} of phase {ps.name!r} is outside "
                             f"the {what} of the next phase {nx.name!r}: "
                             f"{_show(n, (b_lo, b_hi), unit, bkey[0] == 'altitude')} (the states are continuous)")
                if n in start_vals:
                    (s_lo, s_hi), skey = start_vals[n]
                    if hi < s_lo - _EPS or lo > s_hi + _EPS:
                        fail(pk + ("end",) + key,
                             f"end {n} {_fmt(lo, hi, '')} of phase {ps.name!r} contradicts the start "
                             f"{n} {_fmt(s_lo, s_hi, '')} of phase {nx.name!r} "
                             f"({dotted(('phases', k + 1, 'start') + skey)}; the states are continuous)")


def load_lines(path: str | Path) -> KeyLines:
    """The key path -> line map of a maneuver file (for :func:`check_maneuver`)."""
    from tjff_ocp.yamlio import load_yaml

    _, lines = load_yaml(path, SpecError)
    return lines

