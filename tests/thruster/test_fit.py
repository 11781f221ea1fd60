"""Quadratic fits (eqs. 30-31), confidence intervals, MAPE (eq. 34) and the physical checks."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.errors import SolveError
from tjff_ocp.thruster.fit import fit_quadratic, fit_thruster, mape

W = np.linspace(10.0, 50.0, 12)


def test_noiseless_points_are_recovered_exactly() -> None:
    k = np.array([9e-3, 0.02, 0.1])
    y = k[0] * W * np.abs(W) + k[1] * W + k[2]
    f = fit_quadratic(W, y + 1e-12 * np.sin(W), "thrust")
    np.testing.assert_allclose(f.coef, k, rtol=1e-7)
    assert np.all(f.ci95[:, 1] - f.ci95[:, 0] < 1e-9)
    np.testing.assert_allclose(f(W), y, rtol=1e-9)
    np.testing.assert_allclose(f.slope(W), 2 * k[0] * W + k[1], rtol=1e-9)
    g = fit_quadratic(W, 9e-3 * W ** 2, "thrust", constant=False)
    assert g.coef[2] == 0.0 and g.free == (True, True, False) and g.dof == W.size - 2
    assert g.coef[0] == pytest.approx(9e-3, rel=1e-10)


def test_confidence_intervals_have_their_nominal_coverage() -> None:
    """Gaussian noise, 400 replications: the 95% interval of each coefficient covers the truth 93-97%."""
    rng = np.random.default_rng(7)
    k = np.array([9e-3, 0.0, 0.0])
    truth = k[0] * W ** 2
    hits = np.zeros(3)
    band_hits = 0
    n_rep = 400
    for _ in range(n_rep):
        f = fit_quadratic(W, truth + 0.2 * rng.standard_normal(W.size), "thrust")
        hits += (f.ci95[:, 0] <= k) & (k <= f.ci95[:, 1])
        band_hits += abs(f(30.0) - 9e-3 * 900) <= f.band(30.0)
    assert np.all((hits / n_rep > 0.92) & (hits / n_rep < 0.98)), hits / n_rep
    assert 0.92 < band_hits / n_rep < 0.98


def test_mape_is_eq_34() -> None:
    assert mape(np.array([110.0, 90.0]), np.array([100.0, 100.0])) == pytest.approx(10.0)
    assert mape(np.array([2.0]), np.array([1.0])) == pytest.approx(100.0)  # divides by the model value
    assert np.isnan(mape(np.array([]), np.array([])))


def test_mape_is_computed_per_throttle_direction() -> None:
    rng = np.random.default_rng(1)
    truth = 9e-3 * W ** 2
    d = np.array(["up", "down"] * (W.size // 2))
    y = truth * np.where(d == "up", 1 + 0.08 * rng.choice([-1, 1], W.size), 1 + 0.005 * rng.standard_normal(W.size))
    f = fit_thruster(W, y, 0.015 * y, d)
    assert f.n_points == {"up": 6, "down": 6}
    for q in ("thrust", "torque"):
        assert 5.0 < f.mape[q]["up"] < 11.0          # the noisy branch
        assert f.mape[q]["down"] < 2.0               # the clean branch
        assert min(f.mape[q]["up"], f.mape[q]["down"]) < f.mape[q]["all"] < max(f.mape[q]["up"], f.mape[q]["down"])
    assert f.ok and f.problems == ()
    assert set(f.by_direction) == {"up", "down"}


@pytest.mark.parametrize("y, constant, needle", [
    (-1e-3 * W ** 2 + 0.5 * W, True, "thrust: negative curvature K_t1"),
    (9e-3 * W ** 2 + 2.0, True, "is thrust at zero rotor speed, 8.1% of the largest"),
    (9e-3 * W ** 2 - 0.5 * W + 8.0, True, "thrust: the fit decreases with rotor speed"),
    (9e-3 * W ** 2 - 0.3 * W, False, "thrust: the fit is <= 0 at omega = 10 rad/s"),
])
def test_meaningless_fits_are_refused(y: np.ndarray, constant: bool, needle: str) -> None:
    rng = np.random.default_rng(0)
    yy = y + 0.01 * rng.standard_normal(W.size)
    q = 1.4e-4 * W ** 2
    f = fit_thruster(W, yy, q, np.array(["up"] * W.size), constant=constant)
    assert not f.ok
    assert any(needle in p for p in f.problems), f.problems
    with pytest.raises(SolveError) as err:
        f.raise_if_refused()
    assert "\n" not in str(err.value) and needle in str(err.value)


def test_small_constant_within_tolerance_is_accepted() -> None:
    rng = np.random.default_rng(0)
    y = 9e-3 * W ** 2 + 0.3 + 0.01 * rng.standard_normal(W.size)  # 1.3% of 22.5 N: below the 5% limit
    f = fit_thruster(W, y, 1.4e-4 * W ** 2, np.array(["down"] * W.size))
    assert f.ok
    assert f.thrust.ci95[2, 0] > 0  # significant, but small
    assert not fit_thruster(W, y, 1.4e-4 * W ** 2, np.array(["down"] * W.size), offset_tol=0.01).ok


def test_too_few_points_is_a_solve_error() -> None:
    with pytest.raises(SolveError, match="3 steady points cannot determine 3 coefficients"):
        fit_quadratic(W[:3], W[:3] ** 2, "thrust")
    with pytest.raises(SolveError, match="distinct speeds"):
        fit_quadratic(np.full(6, 20.0), np.full(6, 3.6), "torque")
