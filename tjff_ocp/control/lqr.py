"""LQR around a trim: Bryson's-rule weights and python-control's ``lqr``.

Bryson's rule (Bryson and Ho, 1975; Franklin, Powell and Emami-Naeini sec. 7.6): with the largest
acceptable deviation dx_i of each state and du_j of each input from the trim,
Q = diag(1 / dx_i^2), R = diag(1 / du_j^2). The gain K minimises
integral(dx' Q dx + du' R du) dt for the linearization and du = -K dx.
"""
from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from tjff_ocp.control.linearize import Mode, is_stabilizable, modal_analysis
from tjff_ocp.errors import SolveError
from tjff_ocp.model.vehicle import VehicleModel

__all__ = ["default_max_deviation", "default_max_input", "bryson", "weights", "LqrDesign", "design_lqr"]


def default_max_deviation(model: VehicleModel) -> dict[str, float]:
    """Default largest acceptable state deviations (SI, radians) for Bryson's rule.

    Position 0.2 m, roll and pitch 10 deg, heading 15 deg, velocities 0.3 m/s, body rates 45 deg/s,
    tilts 30 deg; actuator-lag states: the input defaults.
    """
    d = {"x_n": 0.2, "y_n": 0.2, "z_n": 0.2, "phi": np.deg2rad(10), "theta": np.deg2rad(10),
         "psi": np.deg2rad(15), "u": 0.3, "v": 0.3, "w": 0.3, "p": np.deg2rad(45), "q": np.deg2rad(45),
         "r": np.deg2rad(45)}
    span_w = model.params.thruster_water.omega_max - model.params.thruster_water.omega_min
    for i in range(1, 5):
        d[f"beta_{i}"] = np.deg2rad(30)
        d[f"omega_{i}"] = span_w / 2
        d[f"beta_cmd_{i}"] = np.deg2rad(30)
    return {n: float(d[n]) for n in model.state_names}


def default_max_input(model: VehicleModel, omega_range: tuple[float, float] | None = None) -> dict[str, float]:
    """Default largest acceptable input deviations: half the rotor-speed range, the tilt-rate limit."""
    lo, hi = omega_range or (model.params.thruster_water.omega_min, model.params.thruster_water.omega_max)
    span = max(hi - lo, 1e-3)
    d = {f"omega_{i}": span / 2 for i in range(1, 5)}
    d.update({f"beta_dot_{i}": model.params.tilt_rate_max for i in range(1, 5)})
    return {n: float(d[n]) for n in model.input_names}


def bryson(names: tuple[str, ...], max_values: dict[str, float]) -> np.ndarray:
    """Diagonal Bryson weight diag(1 / max_i^2) in the order of ``names``."""
    return np.diag([1.0 / max_values[n] ** 2 for n in names])


def weights(model: VehicleModel, max_deviation: dict[str, float] | None = None,
            max_input: dict[str, float] | None = None, Q_diag: dict[str, float] | None = None,
            R_diag: dict[str, float] | None = None, Q_matrix: np.ndarray | None = None,
            R_matrix: np.ndarray | None = None,
            omega_range: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Q and R: Bryson's rule from (default-filled) maximum deviations, then per-signal overrides.

    Parameters
    ----------
    model : names the states and inputs
    max_deviation, max_input : SI maxima per signal name (missing ones take the defaults)
    Q_diag, R_diag : diagonal weights per signal name replacing Bryson's
    Q_matrix, R_matrix : full matrices replacing everything else
    omega_range : rotor-speed range of the trim (for the default input maxima)

    Returns
    -------
    (Q, R) : (nx, nx), (nu, nu)
    """
    dev = {**default_max_deviation(model), **(max_deviation or {})}
    inp = {**default_max_input(model, omega_range), **(max_input or {})}
    Q, R = bryson(model.state_names, dev), bryson(model.input_names, inp)
    for n, w in (Q_diag or {}).items():
        i = model.state_names.index(n)
        Q[i, i] = w
    for n, w in (R_diag or {}).items():
        j = model.input_names.index(n)
        R[j, j] = w
    if Q_matrix is not None:
        Q = np.asarray(Q_matrix, float)
    if R_matrix is not None:
        R = np.asarray(R_matrix, float)
    return Q, R


@dataclass(frozen=True)
class LqrDesign:
    """An LQR gain and what it does to the linearization.

    Attributes
    ----------
    K : (nu, nx) gain, du = -K dx
    S : (nx, nx) Riccati solution
    Q, R : the weights used
    open_loop_eigenvalues, closed_loop_eigenvalues : (nx,) complex [1/s]
    modes : open-loop modal analysis (PBH, meaning)
    """

    K: np.ndarray
    S: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    open_loop_eigenvalues: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    modes: list[Mode]

    @property
    def stability_margin(self) -> float:
        """-max Re(closed-loop eigenvalue) [1/s]: > 0 means asymptotically stable."""
        return float(-np.max(self.closed_loop_eigenvalues.real))


def design_lqr(sys: ct.StateSpace, Q: np.ndarray, R: np.ndarray) -> LqrDesign:
    """LQR gain for a linearization (python-control ``lqr``) with a stabilizability check first.

    Parameters
    ----------
    sys : StateSpace from :func:`tjff_ocp.control.linearize.linearize`
    Q : (nx, nx) positive semi-definite state weight
    R : (nu, nu) positive definite input weight

    Raises
    ------
    SolveError
        if (A, B) is not stabilizable (naming the modes) or the Riccati equation has no solution.
    ValueError
        if Q is not PSD or R is not PD (specs validate this earlier with file and line).
    """
    Q, R = np.asarray(Q, float), np.asarray(R, float)
    if np.linalg.eigvalsh((Q + Q.T) / 2).min() < -1e-12 * max(1.0, np.abs(Q).max()):
        raise ValueError("Q is not positive semi-definite")
    if np.linalg.eigvalsh((R + R.T) / 2).min() <= 0:
        raise ValueError("R is not positive definite")
    modes = modal_analysis(sys)
    if not is_stabilizable(modes):
        bad = "; ".join(m.meaning for m in modes if not m.stabilizable)
        raise SolveError(f"LQR impossible: the linearization is not stabilizable ({bad})")
    try:
        K, S, E = ct.lqr(sys, Q, R)
    except Exception as exc:  # python-control raises ControlArgument / ValueError / slycot errors
        raise SolveError(f"LQR Riccati solve failed: {str(exc).splitlines()[0]}") from None
    A = np.asarray(sys.A)
    return LqrDesign(K=np.asarray(K), S=np.asarray(S), Q=Q, R=R, open_loop_eigenvalues=np.linalg.eigvals(A),
                     closed_loop_eigenvalues=np.asarray(E), modes=modes)
