"""Generic terms: identified wrenches that no physical term of the library names.

When identification finds a residual that none of its library effects explains, the discovery
(:mod:`tjff_ocp.ident.discovery`) names it as a sum of simple terms, and the vehicle file carries
them (``effects.generic_terms``). Each term k is

    tau_k = c_k (phi_k(x, u) - a_k) d_k(x)        [N, N m], body frame FRD, about the body origin

with a **feature** phi_k (a scalar of the state and input, :data:`FEATURES`), its **anchor** a_k
(same unit as the feature; 0 unless given) and a **target** d_k (a unit wrench direction,
:data:`TARGETS`):

- a body degree of freedom ``surge``, ``sway``, ``heave`` (force along x_b, y_b, z_b [N]) or
  ``roll``, ``pitch``, ``yaw`` (moment about them [N m]): d = e_i;
- an earth axis ``x_n``, ``y_n``, ``z_n``: a force along that NED axis applied at the body origin,
  d = [R_nb^T e_a; 0] [N] (a tether, a spring to the bottom, a constant push);
- ``yaw_n``: a moment about the NED vertical, d = [0; R_nb^T e_z] [N m] (a twisting cable: with ``psi``
  a yaw spring about the vertical, which a tilted body feels partly in roll and pitch);
- ``rotor_j``: along rotor j's thrust line, d = [d_j; r_j x d_j] per newton (paper eqs. 23-29): with
  the feature ``thrust_j`` the coefficient is the fractional change of that rotor's thrust
  (c = -0.25: a damaged propeller giving 75 %);
- ``rotor_torque_j``: along rotor j's reaction torque, d = [0; s_j d_j] per N m (with ``torque_j``:
  the fractional change of its torque);
- ``rotor_unit_j``: rotor j's whole wrench, thrust and reaction torque together,
  d = T_j [d_j; r_j x d_j] + Q_j [0; s_j d_j] (with the feature ``1`` the coefficient is the
  fractional change of both: c = -0.25 is a damaged propeller giving 75 % of its thrust and torque);
- ``rotor_tilt_j``: the change of rotor j's thrust wrench per radian of tilt, d = [d'_j; r_j x d'_j]
  with d'_j = d d_j / d beta_j (with ``thrust_j``: a tilt offset of c radians).

The coefficient's unit is the target's over the feature's (``N/m`` for a force per metre of
position, ``N m s/rad`` for a moment per rad/s, ``1`` for a rotor's fractional thrust change) and
is checked when the vehicle file is loaded (:func:`coefficient_unit`).

The sum of the terms, :func:`tau_generic`, is added to the generalized force of the equation of
motion in :mod:`tjff_ocp.model.vehicle`, so that simulation, optimal control and linearization all
use it; with no terms it is exactly zero and the model is the nominal one. The coefficients and
anchors are entries ``gen_k`` and ``gen_k_x0`` of the parameter vector ``p`` (refittable by the
identification's output-error fit).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from tjff_ocp.model.propulsion import rotor_positions, thrust_directions

__all__ = ["GenericTerm", "GenericContext", "TARGETS", "FEATURES", "coefficient_unit", "target_unit",
           "feature_unit", "feature_expr", "direction_expr", "tau_generic", "term_words", "NEAR_SURFACE_REACH"]

#: Reach [m] of the ``near_surface`` feature exp(-depth / reach) (about a propeller radius, R = 0.12 m,
#: the scale of ventilation and free-surface effects).
NEAR_SURFACE_REACH = 0.15

_DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")
_ROT = tuple(range(1, 5))

#: Targets: name -> (unit of the wrench per unit of (feature x coefficient), description).
TARGETS: dict[str, tuple[str, str]] = {
    **{d: ("N" if i < 3 else "N m", f"{'force along' if i < 3 else 'moment about'} the body {'xyz'[i % 3]} axis ({d})")
       for i, d in enumerate(_DOFS)},
    **{a: ("N", f"force along the NED axis {a}, applied at the body origin") for a in ("x_n", "y_n", "z_n")},
    "yaw_n": ("N m", "moment about the NED vertical z_n"),
    **{f"rotor_{j}": ("N", f"along rotor {j}'s thrust line") for j in _ROT},
    **{f"rotor_torque_{j}": ("N m", f"along rotor {j}'s reaction torque") for j in _ROT},
    **{f"rotor_tilt_{j}": ("N rad", f"change of rotor {j}'s thrust wrench per radian of tilt") for j in _ROT},
    **{f"rotor_unit_{j}": ("1", f"rotor {j}'s whole wrench (thrust and reaction torque), as a fraction")
       for j in _ROT},
}

_VEL = {"u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s"}
_SQ = {"m/s": "m^2/s^2", "rad/s": "rad^2/s^2"}


def _prod_unit(a: str, b: str) -> str:
    if a == b:
        return _SQ[a]
    return "m rad/s^2"


#: Features: name -> (unit, description). Products ``a*b`` of two body velocities/rates, ``a|a|``.
FEATURES: dict[str, tuple[str, str]] = {
    "1": ("1", "constant (bias)"),
    "x_n": ("m", "north position"), "y_n": ("m", "east position"), "z_n": ("m", "depth coordinate (NED down)"),
    "psi": ("rad", "heading (yaw angle, continuous)"),
    "xdot_n": ("m/s", "north velocity"), "ydot_n": ("m/s", "east velocity"), "zdot_n": ("m/s", "down velocity"),
    "g_x": ("1", "x_b component of the unit down vector (-sin theta)"),
    "g_y": ("1", "y_b component of the unit down vector (cos theta sin phi)"),
    "g_z": ("1", "z_b component of the unit down vector (cos theta cos phi)"),
    **{n: (u, f"body {'velocity' if u == 'm/s' else 'rate'} {n}") for n, u in _VEL.items()},
    **{f"{n}|{n}|": (_SQ[u], f"{n} |{n}| (quadratic drag)") for n, u in _VEL.items()},
    **{f"{a}*{b}": (_prod_unit(_VEL[a], _VEL[b]), f"product {a} {b} (cross-coupled drag or Coriolis-like)")
       for i, a in enumerate(_VEL) for b in list(_VEL)[i + 1:]},
    "near_surface": ("1", f"exp(-depth / {NEAR_SURFACE_REACH} m): closeness of the hull to the surface"),
    **{f"omega_{j}": ("rad/s", f"rotor {j} speed") for j in _ROT},
    **{f"omega_{j}|omega_{j}|": ("rad^2/s^2", f"rotor {j} speed squared (signed)") for j in _ROT},
    **{f"beta_{j}": ("rad", f"rotor {j} tilt angle") for j in _ROT},
    **{f"thrust_{j}": ("N", f"rotor {j} thrust (the model's)") for j in _ROT},
    **{f"torque_{j}": ("N m", f"rotor {j} reaction torque (the model's)") for j in _ROT},
}


def target_unit(target: str) -> str:
    """Unit of the wrench a target gives per unit of (coefficient x feature)."""
    return TARGETS[target][0]


def feature_unit(feature: str) -> str:
    """Unit of a feature (and of its anchor)."""
    return FEATURES[feature][0]


def coefficient_unit(target: str, feature: str) -> str:
    """Unit of the coefficient of a (target, feature) term: the target's unit over the feature's.

    ``N`` over ``m`` is ``N/m``; a compound feature unit is bracketed (``N/(m/s)``); a feature in the
    target's own unit gives ``1``, and ``N rad`` over ``N`` gives ``rad``.
    """
    tu, fu = target_unit(target), feature_unit(feature)
    if fu == "1":
        return tu
    if fu == tu:
        return "1"
    if tu.startswith(fu + " "):
        return tu[len(fu) + 1:]
    return f"{tu}/{fu}" if " " not in fu and "/" not in fu and "^" not in fu else f"{tu}/({fu})"


@dataclass(frozen=True)
class GenericTerm:
    """One generic term c (phi(x, u) - anchor) d (see the module docstring).

    Attributes
    ----------
    target : one of :data:`TARGETS`
    feature : one of :data:`FEATURES`
    coefficient : c, in :func:`coefficient_unit` ``(target, feature)``
    anchor : a, in the feature's unit (0 for no anchor; must be 0 for the constant feature)
    description : words for people (what it looks like physically)
    """

    target: str
    feature: str
    coefficient: float
    anchor: float = 0.0
    description: str = ""

    @property
    def unit(self) -> str:
        """Unit of the coefficient."""
        return coefficient_unit(self.target, self.feature)


@dataclass(frozen=True)
class GenericContext:
    """The model quantities the features and targets are made of (CasADi SX or numbers).

    eta, nu : (6,) pose (NED position, zyx Euler angles) and body velocity (FRD)
    R_nb : (3, 3) body-to-NED rotation
    omega, beta : (4,) rotor speeds [rad/s] and tilts [rad] as the model uses them
    thrust, torque : (4,) each rotor's thrust [N] and reaction torque [N m] (the model's, with its media)
    depth : hull depth below the surface [m]
    arm_length : [m]; spin : (4,) +-1
    """

    eta: ca.SX
    nu: ca.SX
    R_nb: ca.SX
    omega: ca.SX
    beta: ca.SX
    thrust: ca.SX
    torque: ca.SX
    depth: ca.SX
    arm_length: float
    spin: Sequence[float]


def feature_expr(name: str, c: GenericContext) -> ca.SX:
    """The feature ``name`` (see :data:`FEATURES`) as an expression of the context."""
    vel = dict(zip(("u", "v", "w", "p", "q", "r"), [c.nu[i] for i in range(6)]))
    if name == "1":
        return ca.SX(1.0)
    if name in ("x_n", "y_n", "z_n"):
        return c.eta["xyz".index(name[0])]
    if name == "psi":
        return c.eta[5]
    if name in ("xdot_n", "ydot_n", "zdot_n"):
        return (c.R_nb @ c.nu[0:3])["xyz".index(name[0])]
    if name in ("g_x", "g_y", "g_z"):
        return c.R_nb[2, "xyz".index(name[2])]
    if name in vel:
        return vel[name]
    if name.endswith("|") and name[:-1].split("|")[0] in vel:
        a = vel[name.split("|")[0]]
        return a * ca.fabs(a)
    if "*" in name:
        a, b = name.split("*")
        return vel[a] * vel[b]
    if name == "near_surface":
        return ca.exp(-ca.fmax(c.depth, 0) / NEAR_SURFACE_REACH)
    for kind in ("omega", "beta", "thrust", "torque"):
        if name.startswith(kind + "_"):
            rest = name[len(kind) + 1:]
            j = int(rest[0]) - 1
            src = {"omega": c.omega, "beta": c.beta, "thrust": c.thrust, "torque": c.torque}[kind]
            if rest[1:] == "":
                return src[j]
            if kind == "omega" and rest[1:] == f"|omega_{j + 1}|":
                return src[j] * ca.fabs(src[j])
    raise KeyError(f"unknown feature '{name}'; known: {', '.join(FEATURES)}")


def direction_expr(target: str, c: GenericContext) -> ca.SX:
    """The unit wrench (6,) of ``target`` (see :data:`TARGETS`), body frame, about the body origin."""
    if target in _DOFS:
        e = np.zeros(6)
        e[_DOFS.index(target)] = 1.0
        return ca.SX(ca.DM(e))
    if target in ("x_n", "y_n", "z_n"):
        return ca.vertcat(c.R_nb["xyz".index(target[0]), :].T, ca.SX.zeros(3))
    if target == "yaw_n":
        return ca.vertcat(ca.SX.zeros(3), c.R_nb[2, :].T)
    kind, j = target.rsplit("_", 1)
    j = int(j) - 1
    r = rotor_positions(c.arm_length)[j]
    if kind == "rotor":
        d = thrust_directions(c.beta)[j]
        return ca.vertcat(d, ca.cross(r, d))
    if kind == "rotor_torque":
        d = thrust_directions(c.beta)[j]
        return ca.vertcat(ca.SX.zeros(3), float(c.spin[j]) * d)
    if kind == "rotor_unit":
        d = thrust_directions(c.beta)[j]
        return c.thrust[j] * ca.vertcat(d, ca.cross(r, d)) + c.torque[j] * ca.vertcat(ca.SX.zeros(3), float(c.spin[j]) * d)
    if kind == "rotor_unit":
        d = thrust_directions(c.beta)[j]
        return c.thrust[j] * ca.vertcat(d, ca.cross(r, d)) + c.torque[j] * ca.vertcat(ca.SX.zeros(3), float(c.spin[j]) * d)
    if kind == "rotor_tilt":
        b = ca.SX.sym("b")
        beta = [c.beta[i] for i in range(4)]
        d = thrust_directions([b if i == j else beta[i] for i in range(4)])[j]
        dd = ca.substitute(ca.jacobian(d, b), b, c.beta[j])
        return ca.vertcat(dd, ca.cross(r, dd))
    raise KeyError(f"unknown target '{target}'; known: {', '.join(TARGETS)}")


def tau_generic(terms: Sequence[GenericTerm], coefficients: Sequence, anchors: Sequence,
                c: GenericContext) -> ca.SX:
    """Sum of the generic terms, sum_k c_k (phi_k - a_k) d_k [N, N m] (6,), body frame FRD.

    Parameters
    ----------
    terms : the terms (their targets and features; their own coefficient and anchor are the nominal
        values of ``coefficients`` and ``anchors``)
    coefficients, anchors : c_k and a_k (numbers or the symbols of the parameter vector)
    c : model quantities (see :class:`GenericContext`)

    Returns
    -------
    ca.SX
        (6,) zero for no terms.
    """
    tau = ca.SX.zeros(6)
    for t, ck, ak in zip(terms, coefficients, anchors):
        tau = tau + ck * (feature_expr(t.feature, c) - ak) * direction_expr(t.target, c)
    return tau


_DIR_WORDS = {"surge": "force along x_b", "sway": "force along y_b", "heave": "force along z_b",
              "roll": "moment about x_b", "pitch": "moment about y_b", "yaw": "moment about z_b",
              "x_n": "force along x_n", "y_n": "force along y_n", "z_n": "force along z_n",
              "yaw_n": "moment about z_n (the vertical)"}


def term_words(t: GenericTerm, interval: tuple[float, float] | None = None) -> str:
    """A term in physical words and units, e.g. ``force along x_n proportional to x_n: -1.1 N/m, like a
    spring or tether pulling toward x_n = 1.0 m``."""
    ci = f" [{interval[0]:.4g}, {interval[1]:.4g}]" if interval is not None else ""
    kind, _, j = t.target.rpartition("_")
    if kind == "rotor_unit" and t.feature == "1":
        return (f"rotor {j} thrust and torque {1 + t.coefficient:.3g} x nominal (coefficient {t.coefficient:+.3g}{ci}): "
                + ("a damaged or fouled propeller" if t.coefficient < 0 else "a larger or mis-geared propeller"))
    if t.target.startswith("rotor") and t.feature in (f"thrust_{j}", f"torque_{j}"):
        what = "thrust" if t.feature.startswith("thrust") else "reaction torque"
        if kind == "rotor_tilt":
            return (f"rotor {j} tilt offset {np.rad2deg(t.coefficient):.3g} deg ({t.coefficient:.3g} rad{ci}): a "
                    "mis-mounted or mis-calibrated tilt unit")
        return (f"rotor {j} {what} {1 + t.coefficient:.3g} x nominal (coefficient {t.coefficient:+.3g}{ci}): "
                + ("a damaged or fouled propeller" if t.coefficient < 0 else "a larger or mis-geared propeller"))
    where = _DIR_WORDS.get(t.target, TARGETS[t.target][1])
    fu = feature_unit(t.feature)
    if t.feature == "1":
        s = f"constant {where}: {t.coefficient:.3g}{ci} {t.unit}"
        return s + (", like a buoyancy or weight error" if t.target in ("z_n", "heave") else ", like a bias or steady push")
    off = (f" - {t.anchor:.3g} {fu}" if t.anchor > 0 else f" + {-t.anchor:.3g} {fu}") if t.anchor else ""
    s = f"{where} proportional to {t.feature}{off}" + \
        f": {t.coefficient:.3g}{ci} {t.unit}"
    pos = {"x_n": "x_n", "y_n": "y_n", "z_n": "z_n"}
    if t.feature in pos and t.target == t.feature:
        if t.coefficient < 0:
            return s + f", like a spring or tether pulling toward {t.feature} = {t.anchor:.3g} m"
        return s + f", pushing away from {t.feature} = {t.anchor:.3g} m (unstable, unusual)"
    if t.feature == "psi" and t.target in ("yaw", "yaw_n"):
        if t.coefficient < 0:
            return s + f", like a twisting cable or a yaw spring turning back toward psi = {t.anchor:.3g} rad"
        return s + f", turning away from psi = {t.anchor:.3g} rad (unstable, unusual)"
    if t.feature in ("xdot_n", "ydot_n", "zdot_n") and t.target == t.feature[0] + "_n":
        return s + (", like a damper (tether drag)" if t.coefficient < 0 else ", injecting energy (unusual)")
    if t.feature in _VEL or t.feature.endswith("|"):
        return s + ", like a damping term"
    if t.feature == "near_surface":
        return s + ", a surface effect"
    if t.feature.startswith("g_"):
        return s + ", like a restoring (weight/buoyancy lever) error"
    return s
