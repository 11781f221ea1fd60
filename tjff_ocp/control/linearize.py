"""Exact linearization at a trim, controllability (PBH) and the physical meaning of the modes.

A = df/dx and B = df/du are CasADi's exact Jacobians of the model's SX expression, evaluated at
the trim; the result is a python-control ``StateSpace`` with the model's state and input names
(outputs = all states). Each distinct open-loop eigenvalue lambda is checked with the
Popov-Belevitch-Hautus test: the left null space of [lambda I - A, B] holds the uncontrollable
directions at lambda; a mode is stabilizable if it is controllable or Re(lambda) < 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import control as ct
import numpy as np

from tjff_ocp.control.trim import Trim
from tjff_ocp.model.vehicle import VehicleModel

__all__ = ["jacobian_functions", "linearize", "Mode", "modal_analysis", "format_modes", "is_stabilizable", "DOF_OF_STATE"]

#: The degree of freedom (or actuator) a state belongs to, for naming modes.
DOF_OF_STATE = {
    "x_n": "north position", "y_n": "east position", "z_n": "depth", "phi": "roll", "theta": "pitch",
    "psi": "yaw", "u": "surge", "v": "sway", "w": "heave", "p": "roll", "q": "pitch", "r": "yaw",
    "beta_1": "tilt 1", "beta_2": "tilt 2", "beta_3": "tilt 3", "beta_4": "tilt 4",
    "omega_1": "rotor 1", "omega_2": "rotor 2", "omega_3": "rotor 3", "omega_4": "rotor 4",
    "beta_cmd_1": "servo 1", "beta_cmd_2": "servo 2", "beta_cmd_3": "servo 3", "beta_cmd_4": "servo 4",
}

#: |lambda| below this is an integrator (eigenvalue zero) [1/s].
ZERO_EIG_TOL = 1e-7


def jacobian_functions(model: VehicleModel) -> ca.Function:
    """``ca.Function('AB', [x, u], [A, B])`` with the exact Jacobians of ``model.f`` (built once)."""
    xdot = model.f(model.x_sym, model.u_sym)
    return ca.Function("AB", [model.x_sym, model.u_sym],
                       [ca.jacobian(xdot, model.x_sym), ca.jacobian(xdot, model.u_sym)], ["x", "u"], ["A", "B"])


def linearize(model: VehicleModel, x: np.ndarray | Trim, u: np.ndarray | None = None,
              jac: ca.Function | None = None) -> ct.StateSpace:
    """Linearize ``model`` at a trim (or any point): d(dx)/dt = A dx + B du.

    Parameters
    ----------
    model : the vehicle model
    x : a :class:`Trim`, or the state (nx,) with ``u`` the input (nu,)
    u : the input when ``x`` is a state vector
    jac : a prebuilt :func:`jacobian_functions` (reused along trajectories)

    Returns
    -------
    control.StateSpace
        continuous-time, with named states, inputs and outputs (C = I, D = 0).
    """
    if isinstance(x, Trim):
        x, u = x.x, x.u
    if u is None:
        raise ValueError("linearize needs the input u when x is a state vector")
    jac = jac or jacobian_functions(model)
    A, B = (np.array(M) for M in jac(np.asarray(x, float), np.asarray(u, float)))
    return ct.ss(A, B, np.eye(model.nx), np.zeros((model.nx, model.nu)), states=list(model.state_names),
                 inputs=list(model.input_names), outputs=list(model.state_names), name="tjff_linear")


@dataclass(frozen=True)
class Mode:
    """One open-loop eigenvalue and what it means.

    Attributes
    ----------
    eigenvalue : lambda [1/s]
    kind : 'integrator', 'oscillation', 'real' (first-order decay or growth)
    dofs : the degrees of freedom that dominate its eigenvector, strongest first
    controllable : PBH test passed at this eigenvalue for this mode
    stabilizable : controllable or strictly stable
    frequency : natural frequency |lambda| [rad/s] (oscillations)
    damping_ratio : -Re(lambda) / |lambda| (oscillations)
    time_constant : 1 / |Re(lambda)| [s] (inf for integrators)
    meaning : readable description
    """

    eigenvalue: complex
    kind: str
    dofs: tuple[str, ...]
    controllable: bool
    stabilizable: bool
    frequency: float
    damping_ratio: float
    time_constant: float
    meaning: str


#: States that only integrate (position and heading): used to name modes by their velocity-level
#: content when lambda != 0 (there the position component is merely velocity / lambda).
_POSITION_STATES = ("x_n", "y_n", "z_n", "psi")


def _dominant(vec: np.ndarray, names: tuple[str, ...], share: float = 0.25,
              skip: tuple[str, ...] = ()) -> tuple[str, ...]:
    """Degrees of freedom holding at least ``share`` of the largest energy in an eigenvector."""
    energy: dict[str, float] = {}
    for n, c in zip(names, np.abs(vec) ** 2):
        if n in skip:
            continue
        d = DOF_OF_STATE.get(n, n)
        energy[d] = energy.get(d, 0.0) + float(c)
    top = max(energy.values()) if energy else 0.0
    if top <= 0.0:
        return _dominant(vec, names, share) if skip else ()
    return tuple(d for d, e in sorted(energy.items(), key=lambda kv: -kv[1]) if e >= share * top)


def _uncontrollable_space(A: np.ndarray, B: np.ndarray, lam: complex, tol: float) -> np.ndarray:
    """Orthonormal basis (columns) of the left null space of [lam I - A, B]: the uncontrollable
    left eigen-directions at lam (PBH); empty if lam is controllable."""
    n = A.shape[0]
    M = np.hstack([lam * np.eye(n) - A, B])
    U, s, _ = np.linalg.svd(M)
    scale = max(np.linalg.norm(A, 2), np.linalg.norm(B, 2), 1.0)
    rank = int(np.sum(s > tol * scale))
    return U[:, rank:]


def _zero_modes(A: np.ndarray, B: np.ndarray, names: tuple[str, ...], count: int, tol: float) -> list[Mode]:
    """Name the eigenvalues at zero: position/heading integrators (their column of A is zero),
    actuator integrators (their row of A is zero: beta_i = integral of beta_dot_i) and the rest
    (e.g. roll and pitch double integrators in air), with PBH controllability of each."""
    N = _uncontrollable_space(A, B, 0.0, tol)
    n = A.shape[0]
    scale = max(np.abs(A).max(), 1.0)
    labelled: list[tuple[str, np.ndarray]] = []
    for i, name in enumerate(names):
        if len(labelled) == count:
            break
        if np.all(np.abs(A[i, :]) <= 1e-12 * scale):
            labelled.append((f"{DOF_OF_STATE.get(name, name)} integrator ({name} integrates its rate input)",
                             np.eye(n)[i]))
        elif np.all(np.abs(A[:, i]) <= 1e-12 * scale):
            labelled.append((f"{DOF_OF_STATE.get(name, name)} integrator ({name}: no restoring force or moment)",
                             np.eye(n)[i]))
    rest = count - len(labelled)
    if rest > 0:
        # remaining zeros: the null space of A^n beyond the labelled directions (generalized eigenvectors)
        E = np.array([v for _, v in labelled]).T if labelled else np.zeros((n, 0))
        _, s, Vt = np.linalg.svd(np.linalg.matrix_power(A, min(n, 4)))
        null = Vt[np.sum(s > 1e-9 * max(s[0], 1.0)):].T
        if E.shape[1]:
            null = null - E @ (E.T @ null)
        Q, r, _ = np.linalg.svd(null, full_matrices=False) if null.size else (np.zeros((n, 0)), np.zeros(0), None)
        Q = Q[:, r > 1e-6] if null.size else Q
        for k in range(rest):
            v = Q[:, k] if k < Q.shape[1] else np.ones(n) / np.sqrt(n)
            dofs = _dominant(v, names)
            labelled.append((f"{' / '.join(dofs)} double integrator (no restoring, no damping at first order)", v))
    modes = []
    for text, v in labelled:
        # a right eigen-direction pairs with an uncontrollable left direction (biorthogonality)
        proj = float(np.linalg.norm(N.conj().T @ v)) if N.size else 0.0
        controllable = proj < 1e-6
        meaning = text + ("" if controllable else " [uncontrollable, not stabilizable]")
        modes.append(Mode(eigenvalue=0j, kind="integrator", dofs=_dominant(v, names), controllable=controllable,
                          stabilizable=controllable, frequency=0.0, damping_ratio=float("nan"),
                          time_constant=float("inf"), meaning=meaning))
    return modes


def modal_analysis(sys: ct.StateSpace, tol: float = 1e-9) -> list[Mode]:
    """Open-loop modes of a linearization with PBH controllability and their physical meaning.

    Parameters
    ----------
    sys : a StateSpace from :func:`linearize` (named states)
    tol : relative singular-value threshold of the PBH rank test

    Returns
    -------
    list of Mode, one per eigenvalue (complex pairs listed once, with Im > 0), sorted by real part.
    """
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    names = tuple(sys.state_labels)
    lam, V = np.linalg.eig(A)
    # eigenvalues at zero are defective (Jordan chains of the tilt integrators): count them by the
    # algebraic multiplicity and name them structurally
    zero = np.abs(lam) < max(ZERO_EIG_TOL, 1e-6 * np.sqrt(np.abs(A).max()))
    modes = _zero_modes(A, B, names, int(zero.sum()), tol)
    for i in np.flatnonzero(~zero):
        li = complex(lam[i])
        if li.imag < -1e-12:
            continue
        N = _uncontrollable_space(A, B, li, tol)
        controllable = N.shape[1] == 0
        dofs = _dominant(V[:, i], names, skip=_POSITION_STATES)
        stable = li.real < 0
        wn = abs(li)
        label = " / ".join(dofs)
        if abs(li.imag) > 1e-9:
            kind, zeta = "oscillation", -li.real / wn
            tc = 1.0 / abs(li.real) if li.real else float("inf")
            what = ("restoring (CG below CB) oscillation" if dofs[0] in ("roll", "pitch") and stable
                    else "restoring oscillation" if stable else "unstable oscillation")
            meaning = (f"{label} {what}: omega_n = {wn:.3f} rad/s, zeta = {zeta:.3f}, "
                       f"{'decay' if stable else 'growth'} time constant {tc:.3g} s")
        else:
            kind, zeta, tc = "real", float("nan"), 1.0 / abs(li.real)
            meaning = f"{label} {'damping' if stable else 'divergence'}: time constant {tc:.3g} s"
        if not controllable:
            meaning += " [uncontrollable" + ("" if stable else ", not stabilizable") + "]"
        modes.append(Mode(eigenvalue=li, kind=kind, dofs=dofs, controllable=controllable,
                          stabilizable=controllable or stable, frequency=wn, damping_ratio=zeta,
                          time_constant=tc, meaning=meaning))
    modes.sort(key=lambda m: (m.eigenvalue.real, m.eigenvalue.imag))
    return modes


def is_stabilizable(modes: list[Mode]) -> bool:
    """True if every mode is controllable or strictly stable."""
    return all(m.stabilizable for m in modes)


def format_modes(modes: list[Mode]) -> str:
    """A readable table of modes (one line each)."""
    lines = []
    for m in modes:
        lam = m.eigenvalue
        s = f"{lam.real:+9.4f}" + (f" +- {abs(lam.imag):.4f}j" if lam.imag else " " * 12)
        lines.append(f"  {s}  {m.meaning}")
    return "\n".join(lines)
