"""Pre-solve checks of a maneuver: bound sets the spec contradicts on its own, caught before any NLP.

A phase's start and end values must lie inside the same phase's bounds along the phase (depth or
altitude range, the water phase's hull-submerged minimum, roll/pitch limits, tilt range), and a
phase's end must be compatible with the next phase's bounds and start values (the states are
continuous across the boundary). Rotor-speed and tilt bounds must be non-empty once the gear's
and the vehicle's defaults are filled in; a hover cannot have a non-zero vertical speed. A hover
in the air or under water must be a force balance the rotors can produce within the phase's
rotor-speed and tilt bounds (weight minus buoyancy; exact necessary conditions, see
:func:`_check_hover`), so a rotor limit below hover thrust or a tilt range that cannot point the
thrust where a level hover needs it is refused before solving.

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
        for wh in ("start", "end"):
            _check_hover(spec, params, k, wh, fail, lines)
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


# ------------------------------------------------------------------------------------------------
# hover force balance: rigorous necessary conditions from the vehicle's numbers
# ------------------------------------------------------------------------------------------------
def _curve_range(K, lo: float, hi: float) -> tuple[float, float]:
    """Range of ``K[0] w|w| + K[1] w + K[2]`` over ``w`` in [lo, hi] (ends and stationary points)."""
    def f(w: float) -> float:
        return K[0] * w * abs(w) + K[1] * w + K[2]

    pts = [lo, hi]
    if K[0] != 0:
        w_pos, w_neg = -K[1] / (2 * K[0]), K[1] / (2 * K[0])  # stationary points of the w >= 0 and w < 0 branches
        pts += [w for w in (w_pos,) if w >= 0 and lo < w < hi] + [w for w in (w_neg,) if w < 0 and lo < w < hi]
    vals = [f(w) for w in pts]
    return min(vals), max(vals)


def _cos_range(a: float, b: float) -> tuple[float, float]:
    """Range of cos over [a, b] [rad]."""
    hi = 1.0 if math.floor(b / (2 * math.pi)) >= math.ceil(a / (2 * math.pi)) else max(math.cos(a), math.cos(b))
    lo = -1.0 if math.floor((b - math.pi) / (2 * math.pi)) >= math.ceil((a - math.pi) / (2 * math.pi)) \
        else min(math.cos(a), math.cos(b))
    return lo, hi


def _smoothstep5(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _buoyancy(params, depth: float) -> float:
    """B [N] with the hull's origin at ``depth`` below the surface (the model's surface mixing)."""
    if depth == math.inf:
        return params.buoyancy_full
    if depth == -math.inf:
        return params.rho_air * params.g * params.volume
    sigma = _smoothstep5(depth / params.hull_height + 0.5)
    k = sigma + (1 - sigma) * params.rho_air / params.rho_water
    return params.rho_water * params.g * params.volume * k


def _hover_checkable(params, medium: str) -> bool:
    """Whether the hover balance below is exact for this vehicle: at rest every force but thrust,
    weight and buoyancy vanishes (no current, no generic terms, no lags), and in the phase's medium
    each rotor's thrust is exactly that medium's curve (water: no near-surface loss)."""
    if medium not in ("air", "water"):
        return False
    if params.rotor_lag is not None or params.servo_lag is not None or params.generic_terms:
        return False
    if any(abs(float(c)) > 0 for c in params.current_n):
        return False
    if medium == "water" and (params.surface_thrust_loss != 0 or any(float(v) != 0 for v in params.surface_loss_table)):
        return False
    return True


def _check_hover(spec: ManeuverSpec, params, k: int, wh: str, fail, lines: KeyLines) -> None:
    """A hover (zero velocity and acceleration) must be a force balance the rotors can produce.

    At rest the equations of motion reduce to ``tau_p = g(eta)``: the thrust vectors sum to the
    weight minus the buoyancy, rotated into the body. Hence (i) ``|W - B| <= sum_i max |T_i|``
    whatever the attitude and tilts, and (ii) at a level hover (roll and pitch fixed to 0)
    ``sum_i T_i cos(beta_i) = W - B`` exactly, with ``T_i`` in the thrust range of the rotor-speed
    bounds and ``beta_i`` in the tilt bounds. B is bracketed over the depths the point allows.
    """
    ps = spec.phases[k]
    pt: PointSpec = getattr(ps, wh)
    if not pt.hover or not _hover_checkable(params, ps.medium):
        return
    pk = ("phases", k)
    gear = params.thruster_air if ps.medium == "air" else params.thruster_water
    w_lo = gear.omega_min if ps.omega_min is None else ps.omega_min
    w_hi = gear.omega_max if ps.omega_max is None else ps.omega_max
    d_lo, d_hi = ps.depth_range()
    if ps.medium == "water":
        d_lo = max(d_lo, 0.5 * params.hull_height)
    dp = pt.depth_pair()
    if dp is not None:
        d_lo, d_hi = max(d_lo, dp[0]), min(d_hi, dp[1])
    if d_lo > d_hi:
        return  # reported by the bound checks
    W = params.weight
    need_lo, need_hi = W - _buoyancy(params, d_hi), W - _buoyancy(params, d_lo)  # W - B over the depths
    eta = [float(e) for e in params.rotor_efficiency]
    off = [float(o) for o in params.rotor_command_offset]
    where = f"the hover at the {wh} of phase {ps.name!r}"
    need_txt = (f"{need_lo:.3g} N" if abs(need_hi - need_lo) < 5e-4 else f"{need_lo:.3g} to {need_hi:.3g} N")

    def t_range(j: int, lo: float, hi: float) -> tuple[float, float]:
        a, b = _curve_range(gear.K_t, lo + off[j], hi + off[j])
        return min(eta[j] * a, eta[j] * b), max(eta[j] * a, eta[j] * b)

    def t_abs_max(hi: float) -> float:
        return sum(max(abs(x) for x in t_range(j, w_lo, hi)) for j in range(4))

    # (i) the thrust magnitude
    need_abs = 0.0 if need_lo <= 0.0 <= need_hi else min(abs(need_lo), abs(need_hi))
    have = t_abs_max(w_hi)
    if need_abs > have * (1 + 1e-9) + 1e-9:
        a, b = w_hi, max(10 * w_hi, 1.0)
        while t_abs_max(b) < need_abs and b < 1e7:
            b *= 2
        for _ in range(60):
            m = 0.5 * (a + b)
            a, b = (m, b) if t_abs_max(m) < need_abs else (a, m)
        key = pk + (("omega_max",) if ps.omega_max is not None else (wh, "hover"))
        fail(key, f"{where} needs {need_abs:.3g} N of thrust (weight minus buoyancy), but 4 rotors at "
                  f"omega <= {w_hi:g} rad/s in the {ps.medium} give at most {have:.3g} N: omega_max of phase "
                  f"{ps.name!r} must be at least {b:.4g} rad/s")
    # (ii) the vertical balance of a level hover
    roll, pitch = _pair(pt.roll_deg), _pair(pt.pitch_deg)
    if roll != (0.0, 0.0) or pitch != (0.0, 0.0):
        return
    t_lo = params.tilt_min if ps.tilt_min_deg is None else ps.tilt_min_deg * _DEG
    t_hi = params.tilt_max if ps.tilt_max_deg is None else ps.tilt_max_deg * _DEG
    s_lo = s_hi = 0.0
    for j in range(4):
        b_lo, b_hi = t_lo, t_hi
        if pt.beta_deg is not None and pt.beta_deg[j] is not None:
            pb = pt.beta_deg[j].pair()
            b_lo, b_hi = max(b_lo, pb[0] * _DEG), min(b_hi, pb[1] * _DEG)
        if b_lo > b_hi:
            return  # reported by the bound checks
        c_lo, c_hi = _cos_range(b_lo, b_hi)
        T_lo, T_hi = t_range(j, w_lo, w_hi)
        prods = [T_lo * c_lo, T_lo * c_hi, T_hi * c_lo, T_hi * c_hi]
        s_lo, s_hi = s_lo + min(prods), s_hi + max(prods)
    tol = 1e-9 * max(1.0, abs(W))
    if s_hi < need_lo - tol or s_lo > need_hi + tol:
        if ps.tilt_min_deg is not None or ps.tilt_max_deg is not None:
            key = pk + (("tilt_max_deg",) if ps.tilt_max_deg is not None else ("tilt_min_deg",))
        elif ps.omega_min is not None or ps.omega_max is not None:
            key = pk + (("omega_min",) if ps.omega_min is not None else ("omega_max",))
        else:
            key = pk + (wh, "hover")
        fail(key, f"{where} (level: roll and pitch 0) needs sum_i T_i cos(beta_i) = {need_txt} (weight minus "
                  f"buoyancy), but with tilt in [{t_lo / _DEG:g}, {t_hi / _DEG:g}] deg and omega in "
                  f"[{w_lo:g}, {w_hi:g}] rad/s it lies in [{s_lo:.3g}, {s_hi:.3g}] N")


def load_lines(path: str | Path) -> KeyLines:
    """The key path -> line map of a maneuver file (for :func:`check_maneuver`)."""
    from tjff_ocp.yamlio import load_yaml

    _, lines = load_yaml(path, SpecError)
    return lines

