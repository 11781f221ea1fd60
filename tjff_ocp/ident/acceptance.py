"""What an identified model must satisfy before the loop calls it an explanation.

One place for the rules of verdict discipline (``docs/identification.md``, "When an effect is accepted
(verdict discipline)"):

* :data:`PLAUSIBLE_FACTOR`: how far (a factor either way) each base parameter may move from its
  nominal value in an accepted model. A refit that needs more is compensating for something the
  model lacks, whatever it lowers the error by. The estimator itself is bounded by
  :data:`ESTIMATOR_FACTOR` times that (so that a fit cannot run off to a degenerate vehicle, thrust
  near zero or damping x200, while the drift it wants stays visible).
* :func:`passivity_violation`: the symmetric part of the low-rate damping matrix must be positive
  semi-definite (damping removes energy).
* :func:`degenerate`: thrust and torque coefficients near zero are not a vehicle.
* :func:`whiteness`: the held-out residual must be white by an autocorrelation test.
* :func:`non_finite`: any non-finite error, estimate or interval makes a verdict a failure.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["PLAUSIBLE_FACTOR", "ESTIMATOR_FACTOR", "plausible_factor", "estimator_bounds", "implausible",
           "passivity_violation", "degenerate", "whiteness", "non_finite", "WHITE_MAX_LAG_S", "WHITE_LEVEL",
           "WHITE_MIN_BAND", "DEGENERATE_FRACTION", "efficiency_violation", "slow_share", "undetermined"]

#: Plausible range of a base parameter in an accepted model: ``nominal / f <= estimate <= nominal * f``
#: (by name prefix; the first match counts). Damping from CFD tables is uncertain to a factor of
#: about 3 (the paper's Tables 3-4 give one hull; real hulls with cables and sensors differ); thruster
#: coefficients are bench-measured (a fouled or damaged propeller loses thrust, it does not lose
#: two thirds of it on all four); mass and inertia are weighed or computed from CAD.
PLAUSIBLE_FACTOR: dict[str, float] = {
    "dL_": 3.0,       # linear damping
    "dQ_": 3.0,       # quadratic damping
    "Kt_": 1.5,       # thrust coefficient (omega|omega|)
    "Kq_": 2.0,       # reaction-torque coefficient
    "I_": 2.0,        # inertia about the CG
    "MA_": 3.0,       # added mass
    "m": 1.3,         # mass (exact name)
    "V": 1.3,         # displaced volume (exact name)
}
#: The estimator's bounds of a base parameter: this many times wider than its plausible range.
ESTIMATOR_FACTOR = 10.0
#: A thrust or torque coefficient below this fraction of nominal makes the model degenerate.
DEGENERATE_FRACTION = 0.2


def plausible_factor(name: str) -> float | None:
    """The plausible factor of a base parameter (None: no range, e.g. an effect's own parameter)."""
    if name in ("m", "V"):
        return PLAUSIBLE_FACTOR[name]
    for k, f in PLAUSIBLE_FACTOR.items():
        if k.endswith("_") and name.startswith(k):
            return f
    return None


def estimator_bounds(name: str, nominal: float) -> tuple[float, float] | None:
    """Bounds of the estimator for a base parameter with a positive nominal value (None if none apply)."""
    f = plausible_factor(name)
    if f is None or not np.isfinite(nominal) or nominal <= 0:
        return None
    F = f * ESTIMATOR_FACTOR
    return nominal / F, nominal * F


def implausible(names: Sequence[str], values: np.ndarray, nominal: dict[str, float]) -> dict[str, float]:
    """Base parameters outside their plausible range: {name: estimate / nominal}."""
    out = {}
    for n, v in zip(names, np.asarray(values, float)):
        f = plausible_factor(n)
        v0 = nominal.get(n, 0.0)
        if f is None or v0 <= 0:
            continue
        r = float(v) / v0
        if not (np.isfinite(r) and 1.0 / f <= r <= f):
            out[n] = r
    return out


def undetermined(name: str, ratio: float, ci_high: float, nominal: float) -> bool:
    """A base parameter below its plausible range that the record does not determine: its 95 % interval
    (upper end ``ci_high``) reaches into the plausible range, or, for an estimate at the estimator's lower
    bound (where the interval is only a curvature), up to the nominal value itself (a damping of a DOF the
    record hardly excites: heave with the depth held by the autopilot, 0.031 +- 0.105 or 0.013 +- 0.39 at the
    bound, nominal 0.39). Such a parameter is not evidence of a missing effect: a runaway that compensates for
    one is determined. A value *above* the range is never excused (a compensating damping grows, with a tight
    interval)."""
    f = plausible_factor(name)
    if f is None or not (nominal > 0 and np.isfinite(ratio) and np.isfinite(ci_high)):
        return False
    at_bound = ratio <= 1.05 / (f * ESTIMATOR_FACTOR)
    return ratio < 1.0 / f and ci_high >= (nominal if at_bound else nominal / f)


def passivity_violation(values: dict[str, float]) -> float:
    """Smallest eigenvalue of the symmetric part of the damping matrix at low rates, if negative (else 0).

    D(0) = diag(dL_surge .. dL_yaw) with the linear couplings D(2,4) = D(4,2) = dC_sway_roll and
    D(1,5) = D(5,1) = dC_surge_pitch (:func:`tjff_ocp.model.hydrodynamics.D`); the quadratic terms
    vanish at low rates. An indefinite D injects energy along its negative eigenvector.
    """
    dofs = ("surge", "sway", "heave", "roll", "pitch", "yaw")
    Dm = np.diag([values.get(f"dL_{d}", 0.0) for d in dofs])
    Dm[1, 3] = Dm[3, 1] = values.get("dC_sway_roll", 0.0)
    Dm[0, 4] = Dm[4, 0] = values.get("dC_surge_pitch", 0.0)
    lam = float(np.min(np.linalg.eigvalsh(0.5 * (Dm + Dm.T))))
    return lam if lam < 0 else 0.0


def degenerate(values: dict[str, float], nominal: dict[str, float]) -> dict[str, float]:
    """Thrust/torque coefficients below :data:`DEGENERATE_FRACTION` of nominal: {name: estimate / nominal}."""
    out = {}
    for n in ("Kt_water", "Kq_water", "Kt_air", "Kq_air"):
        if n in values and nominal.get(n, 0.0) > 0:
            r = values[n] / nominal[n]
            if not (np.isfinite(r) and r >= DEGENERATE_FRACTION):
                out[n] = float(r)
    return out


def efficiency_violation(values: dict[str, float]) -> list[str]:
    """Why per-rotor efficiencies ``eta_1..4`` are not a physical vehicle (empty: they are).

    While ``rotor_efficiency`` is in the model the thrust and torque coefficients are held at nominal and
    the efficiencies carry their common factor, so the plausible range of ``Kt_`` (:data:`PLAUSIBLE_FACTOR`)
    applies to their mean, and a single rotor below :data:`DEGENERATE_FRACTION` is a degenerate thruster.
    """
    etas = [values[f"eta_{i}"] for i in range(1, 5) if f"eta_{i}" in values]
    if not etas or all(e == 1.0 for e in etas):
        return []
    out = []
    f = PLAUSIBLE_FACTOR["Kt_"]
    mean = float(np.mean(etas))
    if not (np.isfinite(mean) and 1.0 / f <= mean <= f):
        out.append(f"mean rotor efficiency {mean:.3g} outside the thrust coefficient's plausible range (x{f:g})")
    low = [f"eta_{i} {e:.3g}" for i, e in enumerate(etas, start=1) if not (np.isfinite(e) and e >= DEGENERATE_FRACTION)]
    if low:
        out.append("degenerate rotor efficiency (" + ", ".join(low) + f" < {DEGENERATE_FRACTION:g})")
    return out


#: Lags [s] of the whiteness test: 1 .. this many seconds.
WHITE_MAX_LAG_S = 1.0
#: Level of the portmanteau (Box-Pierce) band of a white residual's autocorrelations.
WHITE_LEVEL = 0.99
#: The band is at least this wide: a residual at the noise floor may keep a slow part of a few
#: percent of its variance (the initial-state error of the free run, parameter error); 0.2 is the
#: RMS autocorrelation of a residual about 20 % of whose variance is slow and smooth.
WHITE_MIN_BAND = 0.2


def whiteness(R: Sequence[np.ndarray], dt: float, channels: Sequence[str], folds: int = 3) -> dict:
    """Autocorrelation test of whitened residuals (per segment (ny, n), concatenated per channel).

    Each segment is cut into ``folds`` pieces and a straight line is removed from each (the free
    run's slow drift from its initial-state error is not a model error the test should see; a
    model error at the excitation's time scales stays). A channel passes if the root mean square of
    its normalized autocorrelations rho_k over lags k = 1 .. L (L = :data:`WHITE_MAX_LAG_S` / dt) is
    within the band max(sqrt(chi2_L^-1(:data:`WHITE_LEVEL`) / (n L)), :data:`WHITE_MIN_BAND`): the
    Box-Pierce statistic n sum rho_k^2 of a white residual is chi-square with L degrees of freedom;
    the floor allows the few percent of slow variance a residual at the noise floor keeps.

    Returns ``{"white": bool, "band": float, "max_lag": int, "channels": {name: RMS autocorrelation},
    "failed": [names]}``.
    """
    Rs = []
    for r in R:
        r = np.atleast_2d(np.asarray(r, float))
        for ix in np.array_split(np.arange(r.shape[1]), max(1, folds)):
            if ix.size < 3:
                continue
            t = np.linspace(-1, 1, ix.size)
            seg = r[:, ix]
            if np.all(np.isfinite(seg)):
                coef = np.polyfit(t, seg.T, 1)
                seg = seg - (coef[0][:, None] * t[None] + coef[1][:, None])
            Rs.append(seg)
    ny = Rs[0].shape[0] if Rs else 0
    n_tot = sum(r.shape[1] for r in Rs)
    L = max(1, int(round(WHITE_MAX_LAG_S / dt)))
    from scipy import special
    # chi2.ppf(WHITE_LEVEL, L) of scipy.stats (the same function; scipy.stats costs about 1 s of CPU to import)
    band = max(float(np.sqrt(2 * special.gammaincinv(L / 2, WHITE_LEVEL) / (max(n_tot, 1) * L))), WHITE_MIN_BAND)
    out: dict[str, float] = {}
    failed = []
    for i in range(ny):
        num = np.zeros(L)
        den = 0.0
        for r in Rs:
            x = r[i] - np.mean(r[i])
            den += float(x @ x)
            for lag in range(1, min(L, x.size - 1) + 1):
                num[lag - 1] += float(x[lag:] @ x[:-lag])
        rho = float(np.sqrt(np.mean((num / den) ** 2))) if den > 0 and np.isfinite(den) else float("nan")
        out[channels[i]] = rho
        if not (np.isfinite(rho) and abs(rho) <= band):
            failed.append(channels[i])
    return {"white": not failed, "band": float(band), "max_lag": L, "channels": out, "failed": failed}


def slow_share(R: Sequence[np.ndarray], dt: float, channels: Sequence[str], folds: int = 3,
               span_s: float = WHITE_MAX_LAG_S) -> dict[str, float]:
    """Share of each channel's residual variance that is slower than ``span_s``: the variance of its
    ``span_s`` moving average over its own variance, on the pieces :func:`whiteness` tests (a line removed
    from each). About ``dt / span_s`` for a white residual (0.04 at 25 Hz over 1 s); near 1 for a residual that
    is a slow drift (a current or a force that changes during the record, which constant parameters cannot
    follow). A label for a residual that fails the whiteness test, not a test of its own."""
    w = max(1, int(round(span_s / dt)))
    num = np.zeros(len(channels))
    den = np.zeros(len(channels))
    for r in R:
        r = np.atleast_2d(np.asarray(r, float))
        for ix in np.array_split(np.arange(r.shape[1]), max(1, folds)):
            if ix.size < 2 * w or not np.all(np.isfinite(r[:, ix])):
                continue
            t = np.linspace(-1, 1, ix.size)
            seg = r[:, ix]
            coef = np.polyfit(t, seg.T, 1)
            seg = seg - (coef[0][:, None] * t[None] + coef[1][:, None])
            kern = np.ones(w) / w
            sm = np.array([np.convolve(x, kern, mode="valid") for x in seg])
            num += np.sum(sm ** 2, axis=1) * seg.shape[1] / sm.shape[1]
            den += np.sum(seg ** 2, axis=1)
    return {c: float(n / d) if d > 0 else float("nan") for c, n, d in zip(channels, num, den)}


def non_finite(items: dict[str, np.ndarray | float | Sequence[float]]) -> list[str]:
    """Names of the items holding a non-finite number."""
    bad = []
    for k, v in items.items():
        a = np.asarray(v, float)
        if a.size and not np.all(np.isfinite(a)):
            bad.append(k)
    return bad
