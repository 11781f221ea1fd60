"""Transcription strategies (rockit-style ``method`` objects): Hermite-Simpson and LGR collocation.

A method knows the collocation mathematics of one mesh interval and nothing about the problem:

* where the state and control nodes sit inside an interval (normalized time ``tau`` in [0, 1]),
* how interval blocks overlap in the phase-wide node arrays,
* the symbolic defect equations of one interval (built once as an SX ``ca.Function`` and mapped over
  all intervals by :mod:`tjff_ocp.ocp.transcription`),
* the interpolating polynomials that turn node values back into continuous functions of time
  (plain numpy, so a saved solution can be interpolated without rebuilding anything).

Node layout of a phase with ``N`` intervals:

==========================  =====================  ======================
method                      state nodes            control nodes
==========================  =====================  ======================
``HermiteSimpson``          2N+1 (mesh + middle)   2N+1 (mesh + middle)
``HermiteSimpson(compressed)``  N+1 (mesh)         2N+1 (mesh + middle)
``Radau(degree=d)``         N d + 1 (start + LGR)  N d (LGR points)
==========================  =====================  ======================

References: Betts, *Practical Methods for Optimal Control*, 2nd ed., sec. 4.6 (Hermite-Simpson,
separated and compressed); Garg et al., Automatica 46 (2010) (Legendre-Gauss-Radau collocation);
Hairer & Wanner, *Solving ODEs II*, sec. IV.5 (Radau IIA order 2d-1).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["Method", "HermiteSimpson", "Radau", "method_from_dict", "lagrange_basis"]


def lagrange_basis(nodes: np.ndarray) -> np.ndarray:
    """Coefficients (highest power first) of the Lagrange basis polynomials on ``nodes``.

    Returns an array ``(n, n)`` whose row ``j`` is the polynomial that is 1 at ``nodes[j]`` and 0
    at the other nodes (``np.polyval`` order).
    """
    nodes = np.asarray(nodes, dtype=float)
    n = nodes.size
    coeffs = np.zeros((n, n))
    for j in range(n):
        p = np.array([1.0])
        for m in range(n):
            if m != j:
                p = np.polymul(p, np.array([1.0, -nodes[m]]) / (nodes[j] - nodes[m]))
        coeffs[j] = p
    return coeffs


def _polyval_rows(coeffs: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Evaluate each row polynomial of ``coeffs`` at ``tau``: returns ``(n_poly, len(tau))``.

    Horner's scheme on all rows at once: the same operations as ``np.polyval`` row by row (so the
    same numbers to the bit), without a Python loop over the rows."""
    coeffs = np.asarray(coeffs, dtype=float)
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    y = np.zeros((coeffs.shape[0], tau.size))
    for k in range(coeffs.shape[1]):
        y = y * tau[None, :] + coeffs[:, k:k + 1]
    return y


@dataclass(frozen=True)
class IntervalFunctions:
    """Symbolic building blocks of one interval, returned by :meth:`Method.interval_functions`.

    Attributes
    ----------
    defect
        ``ca.Function`` of one interval producing the defect matrix (nx, n_defects), already
        divided by the state scale. Inputs depend on the method (see its docstring).
    n_defects
        Number of defect columns per interval.
    defect_labels
        A label per defect column (``"collocation[1]"``, ``"simpson"``, ...).
    """

    defect: ca.Function
    n_defects: int
    defect_labels: tuple[str, ...]


class Method(ABC):
    """A transcription strategy. Subclasses: :class:`HermiteSimpson`, :class:`Radau`.

    Parameters
    ----------
    N
        Default number of mesh intervals per phase (a phase may override it).
    """

    kind: str = ""
    #: local-error order used by h-refinement to choose how many pieces to split an interval into
    order: int = 1

    def __init__(self, N: int = 20):
        if int(N) < 1:
            raise ValueError("N (intervals per phase) must be >= 1")
        self.N = int(N)

    # -- description ------------------------------------------------------------------------
    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """A JSON-serializable descriptor; :func:`method_from_dict` inverts it."""

    def signature(self) -> str:
        """A string identifying the discretization (without N), used in cache keys."""
        d = self.to_dict()
        d.pop("N", None)
        return repr(sorted(d.items()))

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.to_dict().items() if k != "kind")
        return f"{type(self).__name__}({args})"

    # -- node layout --------------------------------------------------------------------------
    #: local tau of the state nodes of one interval (including both ends when shared)
    tau_x: np.ndarray
    #: local tau of the control nodes of one interval
    tau_u: np.ndarray
    #: stride of interval blocks in the phase-wide state / control arrays
    stride_x: int
    stride_u: int

    def n_x_nodes(self, N: int) -> int:
        """Number of state nodes of a phase with ``N`` intervals."""
        return N * self.stride_x + (len(self.tau_x) - self.stride_x)

    def n_u_nodes(self, N: int) -> int:
        """Number of control nodes of a phase with ``N`` intervals."""
        return N * self.stride_u + (len(self.tau_u) - self.stride_u)

    def node_tau(self, fractions: np.ndarray, which: str = "x") -> np.ndarray:
        """Phase-normalized times (in [0, 1]) of all state (``"x"``) or control (``"u"``) nodes."""
        tau_loc = self.tau_x if which == "x" else self.tau_u
        stride = self.stride_x if which == "x" else self.stride_u
        edges = np.concatenate([[0.0], np.cumsum(fractions)])
        edges[-1] = 1.0
        out = []
        for i, s in enumerate(fractions):
            loc = tau_loc[:stride]
            out.append(edges[i] + s * loc)
        tail = tau_loc[stride:]
        out.append(edges[-2] + fractions[-1] * tail)
        return np.concatenate(out)

    def x_block(self, i: int) -> slice:
        """Columns of the phase state array that belong to interval ``i``."""
        return slice(i * self.stride_x, i * self.stride_x + len(self.tau_x))

    def u_block(self, i: int) -> slice:
        """Columns of the phase control array that belong to interval ``i``."""
        return slice(i * self.stride_u, i * self.stride_u + len(self.tau_u))

    def block_columns(self, N: int, which: str = "x") -> np.ndarray:
        """Column indices of all interval blocks side by side (for calling a mapped Function)."""
        n = len(self.tau_x) if which == "x" else len(self.tau_u)
        stride = self.stride_x if which == "x" else self.stride_u
        return (np.arange(N)[:, None] * stride + np.arange(n)[None, :]).ravel()

    # -- symbolic -----------------------------------------------------------------------------
    @abstractmethod
    def interval_functions(self, f: ca.Function, x_scale: np.ndarray) -> IntervalFunctions:
        """The symbolic defect Function of one interval (see subclass docstrings)."""

    @abstractmethod
    def quadrature_weights(self) -> tuple[np.ndarray, str]:
        """Weights ``w`` with ``integral over interval ~ h * sum_k w_k L_k`` and the node set
        (``"x"`` state-node block or ``"u"`` control-node block) where ``L_k`` is evaluated."""

    @abstractmethod
    def start_control_weights(self) -> np.ndarray:
        """Weights on the first interval's control block that give u at the phase start."""

    # -- numeric interpolation ----------------------------------------------------------------
    @abstractmethod
    def interpolate_x(self, X: np.ndarray, Xdot: np.ndarray, h: float, tau: np.ndarray) -> np.ndarray:
        """State polynomial of one interval at local ``tau``; X, Xdot are the interval's state-node
        block (nx, len(tau_x)) and its time derivatives; ``h`` is the interval length [s]."""

    @abstractmethod
    def interpolate_u(self, U: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Control polynomial of one interval at local ``tau`` from its control block."""


class HermiteSimpson(Method):
    """Hermite-Simpson collocation (Betts sec. 4.6), separated (default) or compressed.

    The state is a cubic Hermite polynomial on each interval, the control is quadratic (through
    the mesh points and the midpoint). Separated form keeps the midpoint state as a variable with
    the interpolation constraint; compressed form substitutes it (fewer variables, denser rows).
    Expected convergence: state error O(h^4) on smooth problems; objective likewise.

    Parameters
    ----------
    N
        Intervals per phase.
    compressed
        Eliminate the midpoint state (``True``) or keep it as a variable (``False``).
    """

    kind = "hermite_simpson"
    order = 4

    def __init__(self, N: int = 20, compressed: bool = False):
        super().__init__(N)
        self.compressed = bool(compressed)
        self.tau_x = np.array([0.0, 1.0]) if self.compressed else np.array([0.0, 0.5, 1.0])
        self.stride_x = 1 if self.compressed else 2
        self.tau_u = np.array([0.0, 0.5, 1.0])
        self.stride_u = 2

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "N": self.N, "compressed": self.compressed}

    def interval_functions(self, f: ca.Function, x_scale: np.ndarray) -> IntervalFunctions:
        """Inputs: ``X`` (nx, 3 or 2) state block, ``F`` (nx, 3 or 2) f at those nodes,
        ``U`` (nu, 3) control block, ``h``. Output ``defects`` (nx, 2) = [midpoint, simpson]
        scaled (separated), or (nx, 1) = [simpson] (compressed; it also returns ``x_mid``)."""
        nx, nu = f.size1_in(0), f.size1_in(1)
        inv_s = ca.DM(1.0 / np.asarray(x_scale, dtype=float))
        h = ca.SX.sym("h")
        U = ca.SX.sym("U", nu, 3)
        if self.compressed:
            X = ca.SX.sym("X", nx, 2)
            F = ca.SX.sym("F", nx, 2)
            x0, x1, f0, f1 = X[:, 0], X[:, 1], F[:, 0], F[:, 1]
            xm = 0.5 * (x0 + x1) + h / 8 * (f0 - f1)
            fm = f(xm, U[:, 1])
            simpson = x1 - x0 - h / 6 * (f0 + 4 * fm + f1)
            fun = ca.Function("hs_compressed", [X, F, U, h], [simpson * inv_s, xm],
                              ["X", "F", "U", "h"], ["defects", "x_mid"])
            return IntervalFunctions(fun, 1, ("simpson",))
        X = ca.SX.sym("X", nx, 3)
        F = ca.SX.sym("F", nx, 3)
        x0, xm, x1 = X[:, 0], X[:, 1], X[:, 2]
        f0, fm, f1 = F[:, 0], F[:, 1], F[:, 2]
        mid = xm - 0.5 * (x0 + x1) - h / 8 * (f0 - f1)
        simpson = x1 - x0 - h / 6 * (f0 + 4 * fm + f1)
        fun = ca.Function("hs_separated", [X, F, U, h], [ca.horzcat(mid * inv_s, simpson * inv_s)],
                          ["X", "F", "U", "h"], ["defects"])
        return IntervalFunctions(fun, 2, ("hermite_midpoint", "simpson"))

    def quadrature_weights(self) -> tuple[np.ndarray, str]:
        return np.array([1.0, 4.0, 1.0]) / 6.0, "u"

    def start_control_weights(self) -> np.ndarray:
        return np.array([1.0, 0.0, 0.0])

    def interpolate_x(self, X: np.ndarray, Xdot: np.ndarray, h: float, tau: np.ndarray) -> np.ndarray:
        x0, x1 = X[:, 0:1], X[:, -1:]
        d0, d1 = h * Xdot[:, 0:1], h * Xdot[:, -1:]
        t = np.asarray(tau, dtype=float)[None, :]
        h00 = 2 * t**3 - 3 * t**2 + 1
        h10 = t**3 - 2 * t**2 + t
        h01 = -2 * t**3 + 3 * t**2
        h11 = t**3 - t**2
        return h00 * x0 + h10 * d0 + h01 * x1 + h11 * d1

    def interpolate_u(self, U: np.ndarray, tau: np.ndarray) -> np.ndarray:
        basis = _polyval_rows(lagrange_basis(self.tau_u), np.asarray(tau, dtype=float))
        return U @ basis


class Radau(Method):
    """Legendre-Gauss-Radau orthogonal collocation of configurable degree (Radau IIA).

    On each interval the state is the degree-``d`` Lagrange polynomial through the interval start
    and the ``d`` LGR points (the last one is the interval end), and the dynamics are collocated at
    the LGR points; the control is the degree ``d-1`` polynomial through its values at the LGR
    points. Expected convergence at the mesh points: O(h^(2d-1)) on smooth problems.

    Parameters
    ----------
    N
        Intervals per phase.
    degree
        Collocation degree ``d`` (number of LGR points per interval), 1..9.
    """

    kind = "radau"

    def __init__(self, N: int = 20, degree: int = 3):
        super().__init__(N)
        if not 1 <= int(degree) <= 9:
            raise ValueError("Radau degree must be in 1..9")
        self.degree = d = int(degree)
        self.order = 2 * d - 1
        tau_c = np.array(ca.collocation_points(d, "radau"), dtype=float)
        self.tau_c = tau_c
        self.tau_x = np.concatenate([[0.0], tau_c])
        self.stride_x = d
        self.tau_u = tau_c
        self.stride_u = d
        basis_x = lagrange_basis(self.tau_x)
        # C[j, k] = l_j'(tau_k): derivative of state basis j at collocation point k
        self.C = np.array([[np.polyval(np.polyder(basis_x[j]), tk) for tk in tau_c] for j in range(d + 1)])
        basis_u = lagrange_basis(tau_c)
        # Radau IIA weights b_k = integral over [0, 1] of the degree d-1 basis on the LGR points
        self.B = np.array([np.polyval(np.polyint(basis_u[k]), 1.0) for k in range(d)])
        self._basis_x = basis_x
        self._basis_u = basis_u

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "N": self.N, "degree": self.degree}

    def interval_functions(self, f: ca.Function, x_scale: np.ndarray) -> IntervalFunctions:
        """Inputs: ``X`` (nx, d+1) state block, ``U`` (nu, d) control block, ``h``.
        Output ``defects`` (nx, d): ``sum_j C[j,k] X_j - h f(X_k, U_k)``, scaled."""
        nx, nu = f.size1_in(0), f.size1_in(1)
        d = self.degree
        inv_s = ca.DM(1.0 / np.asarray(x_scale, dtype=float))
        X = ca.SX.sym("X", nx, d + 1)
        U = ca.SX.sym("U", nu, d)
        h = ca.SX.sym("h")
        C = ca.DM(self.C)
        lhs = ca.mtimes(X, C)  # (nx, d): polynomial slope at each collocation point
        cols = []
        for k in range(d):
            cols.append((lhs[:, k] - h * f(X[:, k + 1], U[:, k])) * inv_s)
        fun = ca.Function("radau", [X, U, h], [ca.horzcat(*cols)], ["X", "U", "h"], ["defects"])
        return IntervalFunctions(fun, d, tuple(f"collocation[{k + 1}]" for k in range(d)))

    def quadrature_weights(self) -> tuple[np.ndarray, str]:
        return self.B.copy(), "u"

    def start_control_weights(self) -> np.ndarray:
        return _polyval_rows(self._basis_u, np.array([0.0]))[:, 0]

    def interpolate_x(self, X: np.ndarray, Xdot: np.ndarray, h: float, tau: np.ndarray) -> np.ndarray:
        return X @ _polyval_rows(self._basis_x, np.asarray(tau, dtype=float))

    def interpolate_u(self, U: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return U @ _polyval_rows(self._basis_u, np.asarray(tau, dtype=float))


def method_from_dict(d: dict[str, Any]) -> Method:
    """Rebuild a method from :meth:`Method.to_dict`."""
    kind = d.get("kind")
    if kind == HermiteSimpson.kind:
        return HermiteSimpson(N=d.get("N", 20), compressed=d.get("compressed", False))
    if kind == Radau.kind:
        return Radau(N=d.get("N", 20), degree=d.get("degree", 3))
    raise ValueError(f"unknown transcription method {kind!r}; expected 'hermite_simpson' or 'radau'")
