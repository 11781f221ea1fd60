"""Damping coefficients fitted to the paper's CFD tables (Tables 3 and 4).

Each degree of freedom gets ``F = d_L U + d_Q U|U|`` with ``d_L, d_Q >= 0`` (errata 8), fitted by
non-negative least squares over all tabulated points. Table 4's rates are in deg/s and are
converted to rad/s before fitting; its columns are pitch, roll, yaw.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import numpy as np
from scipy.optimize import nnls

__all__ = ["DampingFit", "load_cfd_tables", "fit_damping", "DOF_NAMES"]

DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class DampingFit:
    """Fitted linear and quadratic damping per DOF (order surge, sway, heave, roll, pitch, yaw).

    Attributes
    ----------
    linear
        d_L [N s/m] for the translational DOFs, [N m s/rad] for the rotational DOFs.
    quadratic
        d_Q [N s^2/m^2] translational, [N m s^2/rad^2] rotational.
    mape_percent
        Mean absolute percentage error of the fit against the CFD points, per DOF.
    """

    linear: np.ndarray
    quadratic: np.ndarray
    mape_percent: np.ndarray


def _read(name: str) -> np.ndarray:
    text = resources.files("tjff_ocp.data").joinpath(name).read_text()
    rows = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    return np.array([[float(v) for v in r.split(",")] for r in rows[1:]])


def load_cfd_tables() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Return ``{dof: (speed, force)}`` in SI units (m/s or rad/s; N or N m) from Tables 3-4."""
    t3 = _read("cfd_damping_translational.csv")
    t4 = _read("cfd_damping_rotational.csv")
    rate = np.deg2rad(t4[:, 0])
    return {
        "surge": (t3[:, 0], t3[:, 1]),
        "sway": (t3[:, 0], t3[:, 2]),
        "heave": (t3[:, 0], t3[:, 3]),
        "roll": (rate, t4[:, 2]),
        "pitch": (rate, t4[:, 1]),
        "yaw": (rate, t4[:, 3]),
    }


def fit_damping(tables: dict[str, tuple[np.ndarray, np.ndarray]] | None = None) -> DampingFit:
    """Fit ``F = d_L U + d_Q U|U|`` with non-negative coefficients to each DOF's table.

    Parameters
    ----------
    tables
        ``{dof: (speed, force)}``; defaults to the paper's CFD tables.

    Returns
    -------
    DampingFit
    """
    tables = load_cfd_tables() if tables is None else tables
    lin, quad, mape = [], [], []
    for dof in DOF_NAMES:
        speed, force = (np.asarray(a, float) for a in tables[dof])
        A = np.column_stack([speed, speed * np.abs(speed)])
        coef, _ = nnls(A, force)
        pred = A @ coef
        lin.append(coef[0])
        quad.append(coef[1])
        mape.append(100.0 * np.mean(np.abs((pred - force) / force)))
    return DampingFit(np.array(lin), np.array(quad), np.array(mape))
