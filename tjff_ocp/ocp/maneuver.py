"""Build the declarative :class:`~tjff_ocp.ocp.problem.OcpProblem` of a maneuver file for the vehicle.

The vehicle model supplies the dynamics and the model outputs used by constraints and objectives
(``depth_rotors``, ``power``); this module turns the human-unit maneuver spec into SI bounds.

Media (documented in ``docs/maneuver_files.md``):

* ``water``: the hull is fully submerged (depth >= hull_height/2) and every rotor is in the water
  (rotor depth >= medium_band/2) at every node; rotor speeds in the water gear
  (``params.thruster_water``).
* ``air``: every rotor is out of the water (rotor depth <= -medium_band/2) at every node, so the
  fast gear never meets water; rotor speeds in the air gear (``params.thruster_air``).
* ``surface``: the crossing. No medium constraint; rotor speeds in the **water gear** (the slow
  gear is the only one a wet rotor can turn, and in air it gives almost no thrust, so the vehicle
  crosses on momentum, buoyancy and water-gear thrust). Its minimum duration is the dwell for the
  gear and tilt change, which happens at the boundary between the surface and the air phase,
  where every rotor is out of the water.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from tjff_ocp.ocp.methods import HermiteSimpson, Method, Radau
from tjff_ocp.ocp.problem import Duration, OcpProblem, Phase
from tjff_ocp.ocp.spec import ManeuverSpec, PhaseSpec, PointSpec

__all__ = ["build_problem", "make_method", "hover_tilt_water", "Built", "EXIT_PRETILT"]

_DEG = math.pi / 180.0

#: Pre-tilt [rad] of the tilt guess of a water exit (a water phase that starts at a hover and ends
#: rising): the diagonal pair 3, 4 tilted by this much towards thrust-up, the pair 1, 2 by as much
#: further down, off the mirror-symmetric trim (see ``_guess``).
EXIT_PRETILT = 0.3


@dataclass
class Built:
    """The problem built from a maneuver, and what was chosen by default (for the summary)."""

    problem: OcpProblem
    method: Method
    notes: list[str]


def make_method(spec: ManeuverSpec) -> Method:
    """The transcription method of the spec."""
    t = spec.transcription
    if t.method == "radau":
        return Radau(N=t.intervals, degree=t.degree)
    return HermiteSimpson(N=t.intervals, compressed=t.compressed)


def hover_tilt_water(params, omega: float) -> float:
    """Tilt b [rad] of the pattern (b, b, -b, -b) that holds a fully submerged vehicle at rest with
    all rotors at ``omega`` in the water gear: 4 T(omega) cos(b) = -(B - W) (thrust up is beta = 0).

    The pattern cancels the horizontal forces and the tilt moments pairwise. Returns pi (all thrust
    down) if even that cannot hold the net buoyancy, 0 if the vehicle is heavy.
    """
    k = params.thruster_water.K_t
    thrust = k[0] * omega**2 + k[1] * omega + k[2]
    c = -(params.buoyancy_full - params.weight) / (4 * thrust)
    return float(math.acos(min(1.0, max(-1.0, c))))


def _functions(model) -> dict[str, ca.Function]:
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    xdot = model.f(x, u)
    iw = model.state_names.index("u")
    out = {
        "vertical_speed": ca.Function("vertical_speed", [x, u], [xdot[model.state_names.index("z_n")]]),
        "nu_dot": ca.Function("nu_dot", [x, u], [xdot[iw:iw + 6]]),
        "tilt_rate": ca.Function("tilt_rate", [x, u], [u[4:8]]),
        "depth_rotors": model.output("depth_rotors"),
        "power": model.output("power"),
    }
    return out


def _gear(params, medium: str):
    return params.thruster_air if medium == "air" else params.thruster_water


def build_problem(spec: ManeuverSpec, model, params) -> Built:
    """The optimal-control problem of a maneuver spec for a vehicle model.

    Parameters
    ----------
    spec
        The validated maneuver file.
    model
        ``tjff_ocp.model.build_model(params)``.
    params
        The vehicle parameters.
    """
    fns = _functions(model)
    ocp = OcpProblem()
    notes: list[str] = []
    zs = params.z_surface
    h_half = 0.5 * params.hull_height
    band_half = 0.5 * params.medium_band
    for k, ps in enumerate(spec.phases):
        d = ps.duration
        dur = Duration(fixed=d.fixed) if d.fixed is not None else Duration(min=d.min, max=d.max, guess=d.guess)
        ph = ocp.add_phase(ps.name, model.f, model.state_names, model.input_names, duration=dur,
                           state_units=model.state_units, input_units=model.input_units, N=ps.intervals)
        ph.medium = ps.medium  # type: ignore[attr-defined]
        gear = _gear(params, ps.medium)
        w_lo = gear.omega_min if ps.omega_min is None else ps.omega_min
        w_hi = gear.omega_max if ps.omega_max is None else ps.omega_max
        if w_lo > w_hi:
            raise ValueError(f"phase {ps.name!r}: omega_min {w_lo} is above omega_max {w_hi}")
        tilt_lo = params.tilt_min if ps.tilt_min_deg is None else ps.tilt_min_deg * _DEG
        tilt_hi = params.tilt_max if ps.tilt_max_deg is None else ps.tilt_max_deg * _DEG
        rate = params.tilt_rate_max if ps.tilt_rate_max_deg_s is None else ps.tilt_rate_max_deg_s * _DEG
        for i in range(1, 5):
            ph.bound_input(f"omega_{i}", w_lo, w_hi)
            ph.bound_input(f"beta_dot_{i}", -rate, rate)
            ph.bound_state(f"beta_{i}", tilt_lo, tilt_hi)
        ph.bound_state("phi", -ps.roll_max_deg * _DEG, ps.roll_max_deg * _DEG)
        ph.bound_state("theta", -ps.pitch_max_deg * _DEG, ps.pitch_max_deg * _DEG)
        d_lo, d_hi = ps.depth_range()
        if ps.medium == "water":
            d_lo = max(d_lo, h_half)
            ph.add_path_constraint("rotors_in_water", fns["depth_rotors"], lb=band_half,
                                   labels=[f"rotor_{i}" for i in range(1, 5)])
        elif ps.medium == "air":
            ph.add_path_constraint("rotors_in_air", fns["depth_rotors"], ub=-band_half,
                                   labels=[f"rotor_{i}" for i in range(1, 5)])
        if d_lo > d_hi:
            raise ValueError(f"phase {ps.name!r}: depth bounds [{d_lo}, {d_hi}] m are empty for a {ps.medium} phase")
        ph.bound_state("z_n", zs + d_lo, zs + d_hi)
        _point(ph, ps.start, "start", fns, zs)
        _point(ph, ps.end, "end", fns, zs)
        if ps.tilt_target_deg is not None:
            ph.final(**{f"beta_{i + 1}": v * _DEG for i, v in enumerate(ps.tilt_target_deg)})
        # nominal magnitudes (scaling)
        ph.scale(x_n=1.0, y_n=1.0, z_n=1.0, phi=1.0, theta=1.0, psi=1.0, u=1.0, v=1.0, w=1.0,
                 p=1.0, q=1.0, r=1.0, **{f"beta_{i}": math.pi / 2 for i in range(1, 5)},
                 **{f"omega_{i}": w_hi for i in range(1, 5)}, **{f"beta_dot_{i}": rate for i in range(1, 5)})
        _guess(ph, ps, params, w_lo, w_hi, tilt_lo, tilt_hi, notes, spec.solver.guess_tilt_offset_deg * _DEG)
        # objective terms along the phase
        obj = spec.objective
        if obj.min_energy > 0:
            ph.add_lagrange("energy", fns["power"], obj.min_energy)
        if obj.control_effort > 0:
            x = ca.SX.sym("x", model.nx)
            u = ca.SX.sym("u", model.nu)
            e = ca.sumsqr(u[0:4] / w_hi) + ca.sumsqr(u[4:8] / rate)
            ph.add_lagrange("control_effort", ca.Function("effort", [x, u], [e]), obj.control_effort)
        if obj.control_rate > 0:
            ph.add_control_smoothness(obj.control_rate)
    if spec.objective.min_time > 0:
        ocp.minimize_time(spec.objective.min_time)
    return Built(ocp, make_method(spec), notes)


def _point(ph: Phase, pt: PointSpec, where: str, fns: dict[str, ca.Function], zs: float) -> None:
    """Boundary conditions of a phase start or end."""
    vals: dict[str, tuple[float, float]] = {}

    def put(name: str, pair: tuple[float, float] | None, scale: float = 1.0, offset: float = 0.0) -> None:
        if pair is not None:
            vals[name] = (pair[0] * scale + offset, pair[1] * scale + offset)

    def rng(v) -> tuple[float, float] | None:
        return None if v is None else v.pair()

    put("x_n", rng(pt.x))
    put("y_n", rng(pt.y))
    put("z_n", pt.depth_pair(), 1.0, zs)
    put("phi", rng(pt.roll_deg), _DEG)
    put("theta", rng(pt.pitch_deg), _DEG)
    put("psi", rng(pt.yaw_deg), _DEG)
    put("u", rng(pt.u))
    put("v", rng(pt.v))
    put("w", rng(pt.w))
    put("p", rng(pt.p_deg_s), _DEG)
    put("q", rng(pt.q_deg_s), _DEG)
    put("r", rng(pt.r_deg_s), _DEG)
    if pt.beta_deg is not None:
        for i, b in enumerate(pt.beta_deg):
            put(f"beta_{i + 1}", rng(b), _DEG)
    if pt.at_rest or pt.hover:
        for n in ("u", "v", "w", "p", "q", "r"):
            vals[n] = (0.0, 0.0)
    (ph.initial if where == "start" else ph.final)(**vals)
    if pt.vertical_speed is not None:
        lo, hi = pt.vertical_speed.pair()
        ph.add_boundary_constraint("vertical_speed", where, fns["vertical_speed"], lo, hi, labels=["dz_n/dt"])
    if pt.rotor_depth is not None:
        lo, hi = pt.rotor_depth.pair()
        ph.add_boundary_constraint("rotor_depth", where, fns["depth_rotors"], lo, hi,
                                   labels=[f"rotor_{i}" for i in range(1, 5)])
    if pt.hover:
        ph.add_boundary_constraint("hover_acceleration", where, fns["nu_dot"], 0.0, 0.0,
                                   labels=["u_dot", "v_dot", "w_dot", "p_dot", "q_dot", "r_dot"])
        ph.add_boundary_constraint("hover_tilt_rate", where, fns["tilt_rate"], 0.0, 0.0,
                                   labels=[f"beta_dot_{i}" for i in range(1, 5)])


def _exits_from_hover(ps: PhaseSpec) -> bool:
    """A water phase that starts at a hover and ends rising (``vertical_speed`` max < 0): a water exit."""
    vs = ps.end.vertical_speed
    return ps.medium == "water" and bool(ps.start.hover) and vs is not None and vs.pair()[1] < 0


def _guess(ph: Phase, ps: PhaseSpec, params, w_lo: float, w_hi: float, tilt_lo: float, tilt_hi: float,
           notes: list[str], tilt_offset: float = 0.0) -> None:
    """Control and tilt guesses: the phase's hints, else a medium-specific trim.

    Water: the symmetric hover trim (b, b, -b, -b) of :func:`hover_tilt_water`, except for a water
    exit (:func:`_exits_from_hover`), whose guess is pre-tilted: (b + e, b + e, -(b - e), -(b - e))
    with e = :data:`EXIT_PRETILT`, the diagonal pair 3, 4 closer to the thrust-up it needs to climb,
    the pair 1, 2 further down (the vertical force changes by the factor cos e). The symmetric
    trim lies on the mirror symmetry of the problem (y_b -> -y_b swaps rotors 1 <-> 3, 2 <-> 4,
    reverses the spins and the tilt signs); a Newton-type solver started on it stays on it and
    converges to the best mirror-symmetric trajectory, which for the water exit is a saddle point
    of the NLP, not a minimum (BENCHMARKS.md, "Water exit: the old optimum was a saddle"). The
    pre-tilted start reaches a local minimum at the shipped N = 30. With the path constraints at each
    phase's first node (issue 14) 0.5 and 0.4 fall back to the saddle (J = 2.0707) at N = 30, 0.3
    reaches J = 1.9997 (0.7: 2.0071); which of the many nearby minima is reached depends on the
    path, so the value is a tested choice, not a derived one.

    ``tilt_offset`` [rad] (the file's ``solver.guess_tilt_offset_deg``) is added to all four tilts
    of every phase: the same common mode (e, e, e, e) off the mirror symmetry, for the maneuvers whose
    pre-solve otherwise creeps along the symmetric trajectories to a saddle (surface dive 124 -> 75
    pre-solve iterations, underwater transit 54 -> 35 with 0.3 rad, the same optima; BENCHMARKS.md,
    planner speed, s14-cold4).
    """
    if ps.guess.omega is not None:
        w_g = ps.guess.omega
    elif ps.medium == "air":
        w_g = math.sqrt(params.weight / (4 * params.thruster_air.K_t[0]))  # hover in air
    else:
        w_g = w_lo
    w_g = float(np.clip(w_g, w_lo, w_hi))
    ph.guess(**{f"omega_{i}": w_g for i in range(1, 5)}, **{f"beta_dot_{i}": 0.0 for i in range(1, 5)})
    if ps.guess.beta_deg is not None:
        betas = [b * _DEG for b in ps.guess.beta_deg]
    elif ps.medium == "water":
        b = hover_tilt_water(params, w_g)
        e = EXIT_PRETILT if _exits_from_hover(ps) else 0.0
        betas = [b + e, b + e, -(b - e), -(b - e)]
        if e:
            notes.append(f"phase {ps.name!r}: water-exit tilt guess pre-tilted by {e:g} rad off the "
                         "mirror-symmetric hover trim")
    else:
        betas = [0.0] * 4
    ph.guess(**{f"beta_{i + 1}": float(np.clip(b + tilt_offset, tilt_lo, tilt_hi)) for i, b in enumerate(betas)})
    if ps.guess.depth is not None:
        ph.guess(z_n=(params.z_surface + ps.guess.depth[0], params.z_surface + ps.guess.depth[1]))
