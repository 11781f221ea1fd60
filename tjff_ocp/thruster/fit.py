"""Quadratic thrust and torque fits in rotor speed (paper eqs. 30-31) with confidence intervals.

The model is the vehicle file's form (errata 7: an ``omega|omega|`` basis keeps the sign
and the gradient defined)::

    T(omega) = K_t1 omega|omega| + K_t2 omega + K_t3          [N]        (eq. 30)
    Q(omega) = K_q1 omega|omega| + K_q2 omega + K_q3          [N m]      (eq. 31)

fitted by ordinary least squares to the steady-state points (one point per steady segment:
its mean speed and mean force), throttle-up and throttle-down points together, as the paper
does. Coefficient standard errors come from ``s^2 (X^T X)^-1`` with ``s^2`` the residual
variance, the 95% intervals from Student's t with ``n - p`` degrees of freedom. Fit quality is
the mean absolute percentage error of eq. 34,

    MAPE = 100% / N * sum | (y_o,i - y_i) / y_i |,

with ``y_o`` the steady data and ``y`` the model, computed separately over the up and the down
points (the paper's Table 2). The polynomial is meaningful only inside the fitted speed range.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import stats

from tjff_ocp.errors import SolveError

__all__ = ["PolyFit", "ThrusterFit", "fit_quadratic", "fit_thruster", "mape", "physical_problems",
           "distinct_levels", "mirror", "BRANCHES"]

#: The two curves of a reversible propulsion unit, fitted separately.
BRANCHES = ("forward", "reverse")

_NAMES = {"thrust": ("K_t", "N", ("N s^2", "N s", "N")),
          "torque": ("K_q", "N m", ("N m s^2", "N m s", "N m"))}


def mape(observed: np.ndarray, model: np.ndarray) -> float:
    """Mean absolute percentage error of eq. 34 [%] (divides by the model value).

    Parameters
    ----------
    observed
        Steady-state data ``y_o``, shape (N,).
    model
        Model values ``y`` at the same points, shape (N,), non-zero.

    Returns
    -------
    float
        ``100 / N * sum(|(observed - model) / model|)``; ``nan`` for ``N = 0``.
    """
    yo, y = np.asarray(observed, dtype=float), np.asarray(model, dtype=float)
    if yo.size == 0:
        return float("nan")
    return float(100.0 * np.mean(np.abs((yo - y) / y)))


def _basis(omega: np.ndarray, free: tuple[bool, bool, bool]) -> np.ndarray:
    w = np.asarray(omega, dtype=float)
    cols = (w * np.abs(w), w, np.ones_like(w))
    return np.column_stack([c for c, f in zip(cols, free) if f])


@dataclass(frozen=True)
class PolyFit:
    """A fitted ``y = c1 omega|omega| + c2 omega + c3`` with its statistics.

    Attributes
    ----------
    quantity
        ``"thrust"`` or ``"torque"``.
    coef
        ``[c1, c2, c3]`` in SI (``units``); a term left out of the fit is 0.
    stderr
        Standard errors, shape (3,) (0 for terms left out).
    ci95
        95% confidence intervals, shape (3, 2) (``[0, 0]`` for terms left out).
    free
        Which terms were fitted.
    n
        Number of points; ``dof = n - sum(free)``.
    rmse
        Root-mean-square residual [N or N m].
    cov
        Coefficient covariance, shape (3, 3) (zero rows/columns for terms left out).
    t_quantile
        Student-t quantile used for the intervals (``level`` two-sided, ``dof`` degrees).
    """

    quantity: str
    coef: np.ndarray
    stderr: np.ndarray
    ci95: np.ndarray
    free: tuple[bool, bool, bool]
    n: int
    rmse: float
    cov: np.ndarray
    t_quantile: float

    @property
    def symbol(self) -> str:
        """``K_t`` or ``K_q``."""
        return _NAMES[self.quantity][0]

    @property
    def unit(self) -> str:
        """Unit of the fitted quantity."""
        return _NAMES[self.quantity][1]

    @property
    def coef_units(self) -> tuple[str, str, str]:
        """Units of the three coefficients."""
        return _NAMES[self.quantity][2]

    @property
    def dof(self) -> int:
        """Residual degrees of freedom."""
        return self.n - int(sum(self.free))

    def __call__(self, omega: np.ndarray) -> np.ndarray:
        """Evaluate the polynomial at rotor speeds ``omega`` [rad/s]."""
        w = np.asarray(omega, dtype=float)
        return self.coef[0] * w * np.abs(w) + self.coef[1] * w + self.coef[2]

    def band(self, omega: np.ndarray) -> np.ndarray:
        """Half-width of the confidence band of the fitted curve at ``omega`` (same level as ``ci95``)."""
        w = np.asarray(omega, dtype=float)
        X = np.stack((w * np.abs(w), w, np.ones_like(w)), axis=-1)
        return self.t_quantile * np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", X, self.cov, X), 0.0))

    def slope(self, omega: np.ndarray) -> np.ndarray:
        """Derivative with respect to ``omega``."""
        w = np.asarray(omega, dtype=float)
        return 2.0 * self.coef[0] * np.abs(w) + self.coef[1]

    def describe(self) -> dict:
        """A JSON-ready summary (coefficients, standard errors, 95% intervals, units)."""
        out = {}
        for i in range(3):
            name = f"{self.symbol}{i + 1}"
            out[name] = {"value": float(self.coef[i]), "unit": self.coef_units[i], "fitted": bool(self.free[i]),
                         "stderr": float(self.stderr[i]),
                         "ci95": [float(self.ci95[i, 0]), float(self.ci95[i, 1])]}
        return {"coefficients": out, "n_points": self.n, "dof": self.dof,
                "rmse": float(self.rmse), "rmse_unit": self.unit}


def fit_quadratic(omega: np.ndarray, y: np.ndarray, quantity: str = "thrust", constant: bool = True,
                  level: float = 0.95) -> PolyFit:
    """Least-squares fit of ``y = c1 omega|omega| + c2 omega (+ c3)``.

    Parameters
    ----------
    omega
        Rotor speeds [rad/s], shape (N,).
    y
        Thrust [N] or torque [N m], shape (N,).
    quantity
        ``"thrust"`` or ``"torque"`` (names and units only).
    constant
        Fit the constant term ``c3`` (the paper's full quadratic); ``False`` fixes it at 0.
    level
        Confidence level of the intervals.

    Returns
    -------
    PolyFit

    Raises
    ------
    SolveError
        With fewer points than coefficients plus one, or a rank-deficient design (all points at
        the same speed).
    """
    if quantity not in _NAMES:
        raise ValueError(f"quantity must be 'thrust' or 'torque' (got {quantity!r})")
    w = np.asarray(omega, dtype=float)
    yv = np.asarray(y, dtype=float)
    free = (True, True, bool(constant))
    p = int(sum(free))
    if w.size < p + 1:
        raise SolveError(f"{quantity} fit: {w.size} steady points cannot determine {p} coefficients with "
                         f"confidence intervals (need at least {p + 1} distinct speeds)")
    X = _basis(w, free)
    scale = np.linalg.norm(X, axis=0)
    scale[scale == 0] = 1.0
    Xs = X / scale
    if np.linalg.matrix_rank(Xs) < p:
        raise SolveError(f"{quantity} fit: the steady points do not span {p} distinct speeds")
    beta_s, *_ = np.linalg.lstsq(Xs, yv, rcond=None)
    resid = yv - Xs @ beta_s
    dof = w.size - p
    s2 = float(resid @ resid) / dof
    cov_s = s2 * np.linalg.inv(Xs.T @ Xs)
    beta = beta_s / scale
    se = np.sqrt(np.diag(cov_s)) / scale
    tq = float(stats.t.ppf(0.5 + level / 2.0, dof))
    idx = np.flatnonzero(free)
    coef = np.zeros(3)
    stderr = np.zeros(3)
    cov = np.zeros((3, 3))
    coef[idx] = beta
    stderr[idx] = se
    cov[np.ix_(idx, idx)] = cov_s / np.outer(scale, scale)
    ci = np.column_stack((coef - tq * stderr, coef + tq * stderr))
    return PolyFit(quantity=quantity, coef=coef, stderr=stderr, ci95=ci, free=free, n=int(w.size),
                   rmse=float(np.sqrt(np.mean(resid ** 2))), cov=cov, t_quantile=tq)


def physical_problems(fit: PolyFit, omega_min: float, omega_max: float, offset_tol: float = 0.05,
                      max_ci: float = 0.5) -> list[str]:
    """Reasons why a fitted curve is not a physical propeller characteristic (empty if none).

    Checks: positive curvature (``c1 > 0``); no significant value at zero speed (``c3`` is
    refused when its 95% interval excludes 0 *and* ``|c3|`` exceeds ``offset_tol`` times the
    largest fitted value in the range); positive and increasing inside ``[omega_min, omega_max]``;
    a determined curvature (the 95% interval half-width of ``c1`` at most ``max_ci`` times
    ``|c1|``: wider intervals mean the steady points do not pin the curve down).

    Parameters
    ----------
    fit
        The fitted curve.
    omega_min, omega_max
        Fitted speed range [rad/s].
    offset_tol
        Largest tolerated ``|c3|`` relative to the largest value in the range.
    max_ci
        Largest tolerated half-width of the 95% interval of ``c1``, relative to ``|c1|``.

    Returns
    -------
    list of str
        One sentence per violated condition.
    """
    s, u = fit.symbol, fit.coef_units
    out: list[str] = []
    c1, _, c3 = fit.coef
    if c1 <= 0:
        out.append(f"{fit.quantity}: negative curvature {s}1 = {c1:.4g} {u[0]} <= 0 "
                   f"(a propeller's {fit.quantity} grows with omega^2)")
    w = np.linspace(omega_min, omega_max, 201)
    y = fit(w)
    y_max = float(np.max(np.abs(y)))
    if fit.free[2]:
        lo, hi = fit.ci95[2]
        significant = lo > 0 or hi < 0
        if significant and abs(c3) > offset_tol * y_max:
            out.append(f"{fit.quantity}: {s}3 = {c3:.4g} {u[2]} (95% CI [{lo:.3g}, {hi:.3g}]) is {fit.quantity} "
                       f"at zero rotor speed, {100 * abs(c3) / y_max:.1f}% of the largest fitted value "
                       f"(limit {100 * offset_tol:.0f}%); tare the sensor (--tare uses the rest segments) "
                       f"or fit without the constant (--no-constant)")
    half = float(fit.ci95[0, 1] - fit.coef[0])
    if c1 != 0 and half > max_ci * abs(c1):
        out.append(f"{fit.quantity}: {s}1 = {c1:.4g} {u[0]} +-{100 * half / abs(c1):.0f}% (95% CI, limit "
                   f"+-{100 * max_ci:.0f}%, --max-ci): the steady points do not determine the curve (too few or too "
                   f"close speed levels, or too much scatter)")
    if np.any(y <= 0):
        w_bad = float(w[np.argmax(y <= 0)])
        out.append(f"{fit.quantity}: the fit is <= 0 at omega = {w_bad:.4g} rad/s inside the fitted range "
                   f"[{omega_min:.4g}, {omega_max:.4g}] rad/s (check the sensor sign, --thrust-sign/--torque-sign)")
    dec = fit.slope(w) < 0
    if np.any(dec) and c1 > 0:
        w_bad = float(w[np.flatnonzero(dec)[-1]])
        out.append(f"{fit.quantity}: the fit decreases with rotor speed up to omega = {w_bad:.4g} rad/s "
                   f"inside the fitted range [{omega_min:.4g}, {omega_max:.4g}] rad/s "
                   f"({s}2 = {fit.coef[1]:.4g} {u[1]})")
    return out


@dataclass(frozen=True)
class ThrusterFit:
    """Thrust and torque fits of one medium, their MAPE table and the physical checks.

    Attributes
    ----------
    thrust, torque
        Fits over all (up and down) steady points of the branch; ``torque`` is ``None`` when the
        data has no torque (not identified).
    omega_min, omega_max
        Speed range of the steady points [rad/s]: the range where the fit is valid (negative
        speeds for the reverse branch).
    mape
        ``{"thrust": {"up": %, "down": %, "all": %}, "torque": {...}}`` (eq. 34, Table 2);
        ``nan`` where a direction has no points.
    n_points
        ``{"up": n, "down": n}``.
    by_direction
        Separate fits over the up points and over the down points (where there are enough
        points): ``{"up": {"thrust": PolyFit, "torque": PolyFit}, ...}``; they show the
        hysteresis but are not written to the vehicle file.
    problems
        Reasons for refusing the fit (empty when physical).
    branch
        ``"forward"`` or ``"reverse"``.
    n_levels
        Distinct speed levels among the points (:func:`distinct_levels`).
    """

    thrust: PolyFit
    torque: PolyFit | None
    omega_min: float
    omega_max: float
    mape: dict[str, dict[str, float]]
    n_points: dict[str, int]
    by_direction: dict[str, dict[str, PolyFit]] = field(default_factory=dict)
    problems: tuple[str, ...] = ()
    branch: str = "forward"
    n_levels: int = 0

    @property
    def curves(self) -> list[PolyFit]:
        """The fitted curves: thrust, and torque when it was identified."""
        return [self.thrust] + ([self.torque] if self.torque is not None else [])

    @property
    def ok(self) -> bool:
        """True when no physical check failed."""
        return not self.problems

    def raise_if_refused(self) -> None:
        """Raise :class:`~tjff_ocp.errors.SolveError` (one line, all reasons) if refused."""
        if self.problems:
            raise SolveError("thruster fit refused: " + "; ".join(self.problems))


def distinct_levels(omega: np.ndarray, rel_tol: float = 0.02) -> list[float]:
    """The distinct speed levels among steady points.

    Speeds are sorted by magnitude; a new level starts where a speed exceeds the first speed of
    the current level by more than ``rel_tol`` times the largest magnitude (no chaining: a dense
    sweep counts as many levels, repeated visits of a few levels as few).

    Parameters
    ----------
    omega
        Speeds of the steady points [rad/s], shape (N,).
    rel_tol
        Level width relative to the largest ``|omega|``.

    Returns
    -------
    list of float
        The mean speed of each level, by increasing magnitude.
    """
    w = np.asarray(omega, dtype=float)
    if w.size == 0:
        return []
    order = np.argsort(np.abs(w))
    ws = w[order]
    tol = rel_tol * float(np.max(np.abs(w)))
    levels: list[list[float]] = [[float(ws[0])]]
    for x in ws[1:]:
        if abs(x) - abs(levels[-1][0]) > tol:
            levels.append([float(x)])
        else:
            levels[-1].append(float(x))
    return [float(np.mean(v)) for v in levels]


def mirror(fit: PolyFit) -> PolyFit:
    """The curve ``-y(-omega)``: maps a reverse-branch fit to a forward-looking one and back.

    With ``y = c1 w|w| + c2 w + c3``, ``-y(-w) = c1 w|w| + c2 w - c3``: the constant changes sign.
    """
    s = np.array([1.0, 1.0, -1.0])
    return replace(fit, coef=fit.coef * s, ci95=np.sort(fit.ci95 * s[:, None], axis=1),
                   cov=fit.cov * np.outer(s, s))


def fit_thruster(omega: np.ndarray, thrust: np.ndarray, torque: np.ndarray | None, direction: np.ndarray,
                 constant: bool = True, offset_tol: float = 0.05, level: float = 0.95,
                 branch: str = "forward", max_ci: float = 0.5) -> ThrusterFit:
    """Fit eqs. 30-31 to the steady-state points of one branch and evaluate eq. 34 per direction.

    Parameters
    ----------
    omega, thrust, torque
        Steady-state points: rotor speed [rad/s], thrust [N], torque [N m] (or ``None``:
        thrust-only data), shape (N,). Reverse-branch points have negative speed and thrust.
    direction
        ``"up"`` or ``"down"`` per point, shape (N,).
    constant
        Fit the constant terms ``K_t3``, ``K_q3`` (default, as the paper).
    offset_tol, max_ci
        See :func:`physical_problems`.
    level
        Confidence level of the coefficient intervals.
    branch
        ``"forward"`` or ``"reverse"``. The reverse branch is fitted as the mirrored curve
        ``-T(-omega)`` (so that the same physical checks apply) and reported in the vehicle's
        ``omega|omega|`` basis at negative speeds.

    Returns
    -------
    ThrusterFit
        Check :attr:`ThrusterFit.problems` (or call :meth:`ThrusterFit.raise_if_refused`).
    """
    if branch not in BRANCHES:
        raise ValueError(f"branch must be one of {BRANCHES} (got {branch!r})")
    sign = 1.0 if branch == "forward" else -1.0
    w = sign * np.asarray(omega, dtype=float)
    d = np.asarray(direction)
    ys = {"thrust": sign * np.asarray(thrust, dtype=float)}
    if torque is not None:
        ys["torque"] = sign * np.asarray(torque, dtype=float)
    fits = {q: fit_quadratic(w, y, q, constant, level) for q, y in ys.items()}
    w_lo, w_hi = float(np.min(w)), float(np.max(w))
    table: dict[str, dict[str, float]] = {}
    for q in ("thrust", "torque"):
        if q not in ys:
            table[q] = {"up": float("nan"), "down": float("nan"), "all": float("nan")}
            continue
        y = ys[q]
        table[q] = {k: mape(y[d == k], fits[q](w[d == k])) for k in ("up", "down")}
        table[q]["all"] = mape(y, fits[q](w))
    by_dir: dict[str, dict[str, PolyFit]] = {}
    for k in ("up", "down"):
        sel = d == k
        p = 2 + int(constant)
        if np.unique(w[sel]).size >= p + 1:
            by_dir[k] = {q: fit_quadratic(w[sel], y[sel], q, constant, level) for q, y in ys.items()}
    problems: list[str] = []
    for q in ys:
        problems += physical_problems(fits[q], w_lo, w_hi, offset_tol, max_ci)
    if branch == "reverse":
        problems = [f"reverse {p} (checked on the mirrored curve -T(-omega))" for p in problems]
        fits = {q: mirror(f) for q, f in fits.items()}
        by_dir = {k: {q: mirror(f) for q, f in v.items()} for k, v in by_dir.items()}
        w_lo, w_hi = -w_hi, -w_lo
    return ThrusterFit(thrust=fits["thrust"], torque=fits.get("torque"), omega_min=w_lo, omega_max=w_hi,
                       mape=table, n_points={k: int(np.sum(d == k)) for k in ("up", "down")},
                       by_direction=by_dir, problems=tuple(problems), branch=branch,
                       n_levels=len(distinct_levels(w)))
