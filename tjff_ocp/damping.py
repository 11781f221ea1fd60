"""Damping coefficients fitted to the paper's CFD tables (Tables 3 and 4).

Each degree of freedom gets ``F = d_L U + d_Q U|U|`` with ``d_L, d_Q >= 0`` (errata 8), fitted by
non-negative least squares over all tabulated points. Table 4's rates are in deg/s and are
converted to rad/s before fitting; its columns are pitch, roll, yaw.
"""
from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import hashlib
import json

import numpy as np

__all__ = ["DampingFit", "load_cfd_tables", "fit_damping", "write_stored_fit", "DOF_NAMES"]

#: The NNLS fit of the paper's tables, stored by :func:`write_stored_fit` (scipy's ``nnls``, to the
#: bit) with the tables' SHA-256: a vehicle load then needs no ``scipy.optimize`` import (0.6-1 s at
#: every start). Used only while the tables are unchanged; ``tests/test_damping.py`` re-fits and
#: compares.
_STORED = "damping_fit.json"
_TABLES = ("cfd_damping_translational.csv", "cfd_damping_rotational.csv")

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


def _tables_digest() -> str:
    h = hashlib.sha256()
    for name in _TABLES:
        h.update(resources.files("tjff_ocp.data").joinpath(name).read_bytes())
    return h.hexdigest()


def _stored_fit() -> tuple[np.ndarray, np.ndarray] | None:
    """The stored (linear, quadratic) coefficients if they belong to the current tables."""
    try:
        data = json.loads(resources.files("tjff_ocp.data").joinpath(_STORED).read_text())
        if data["tables_sha256"] != _tables_digest():
            return None
        lin = np.array([float.fromhex(v) for v in data["linear"]])
        quad = np.array([float.fromhex(v) for v in data["quadratic"]])
    except (OSError, KeyError, ValueError, TypeError):
        return None
    return (lin, quad) if lin.shape == quad.shape == (len(DOF_NAMES),) else None


def write_stored_fit() -> str:
    """Fit the paper's tables with scipy's NNLS and store the result next to them (run
    ``python3 -m tjff_ocp.damping`` after changing a table); returns the file's path."""
    fit = fit_damping(use_stored=False)
    path = resources.files("tjff_ocp.data").joinpath(_STORED)
    text = json.dumps({"tables": list(_TABLES), "tables_sha256": _tables_digest(), "method": "scipy.optimize.nnls",
                       "dofs": list(DOF_NAMES), "linear": [float(v).hex() for v in fit.linear],
                       "quadratic": [float(v).hex() for v in fit.quadratic]}, indent=1)
    with open(str(path), "w", encoding="utf-8") as fh:
        fh.write(text + "\n")
    return str(path)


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


def fit_damping(tables: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                use_stored: bool = True) -> DampingFit:
    """Fit ``F = d_L U + d_Q U|U|`` with non-negative coefficients to each DOF's table.

    Parameters
    ----------
    tables
        ``{dof: (speed, force)}``; defaults to the paper's CFD tables.
    use_stored
        For the paper's tables, take the coefficients stored by :func:`write_stored_fit` (the same
        NNLS result to the bit, without importing ``scipy.optimize``) if the tables are unchanged.

    Returns
    -------
    DampingFit
    """
    stored = _stored_fit() if tables is None and use_stored else None
    tables = load_cfd_tables() if tables is None else tables
    if stored is None:
        from scipy.optimize import nnls
    lin, quad, mape = [], [], []
    for k, dof in enumerate(DOF_NAMES):
        speed, force = (np.asarray(a, float) for a in tables[dof])
        A = np.column_stack([speed, speed * np.abs(speed)])
        coef = np.array([stored[0][k], stored[1][k]]) if stored is not None else nnls(A, force)[0]
        pred = A @ coef
        lin.append(coef[0])
        quad.append(coef[1])
        mape.append(100.0 * np.mean(np.abs((pred - force) / force)))
    return DampingFit(np.array(lin), np.array(quad), np.array(mape))


if __name__ == "__main__":
    print(f"wrote {write_stored_fit()}")
