"""The damping fit reproduces the paper's CFD tables (errata 8)."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.damping import DOF_NAMES, fit_damping, load_cfd_tables


def test_fit_reproduces_tables_within_stated_mape():
    fit = fit_damping()
    mape = dict(zip(DOF_NAMES, fit.mape_percent))
    for dof in ("surge", "sway", "heave"):
        assert mape[dof] <= 2.0
    for dof in ("roll", "pitch", "yaw"):
        assert mape[dof] <= 5.0
    assert np.all(fit.linear >= 0) and np.all(fit.quadratic >= 0)
    # the quadratic part dominates; least-squares values of errata 8
    np.testing.assert_allclose(fit.quadratic[:3], [8.46, 11.36, 25.27], atol=0.01)


def test_table4_columns_and_units():
    tables = load_cfd_tables()
    rate, torque = tables["roll"]
    assert rate[0] == pytest.approx(np.deg2rad(10))
    assert torque[-1] == pytest.approx(0.1977)  # the roll column is the paper's second
    assert tables["pitch"][1][-1] == pytest.approx(0.1579)


def test_fit_recovers_known_coefficients_exactly():
    U = np.linspace(0.1, 2, 10)
    tables = {d: (U, 0.3 * U + 5.0 * U**2) for d in DOF_NAMES}
    fit = fit_damping(tables)
    np.testing.assert_allclose(fit.linear, 0.3, rtol=1e-9)
    np.testing.assert_allclose(fit.quadratic, 5.0, rtol=1e-9)
    assert np.all(fit.mape_percent < 1e-8)


def test_stored_fit_is_scipys_nnls_to_the_bit():
    """A vehicle load takes the stored coefficients (no scipy.optimize import); they must be
    exactly what scipy's NNLS gives on the current tables (re-run ``python3 -m tjff_ocp.damping``
    after changing a table: the stored file is then ignored until it is rewritten)."""
    from tjff_ocp import damping

    assert damping._stored_fit() is not None  # the stored file belongs to the shipped tables
    stored, fitted = fit_damping(), fit_damping(use_stored=False)
    assert stored.linear.tobytes() == fitted.linear.tobytes()
    assert stored.quadratic.tobytes() == fitted.quadratic.tobytes()
    assert stored.mape_percent.tobytes() == fitted.mape_percent.tobytes()


def test_vehicle_load_imports_no_scipy():
    import subprocess
    import sys

    code = ("import sys\nfrom tjff_ocp.params import load_vehicle\nload_vehicle()\n"
            "print(sorted(m for m in ('scipy', 'scipy.optimize') if m in sys.modules))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"
