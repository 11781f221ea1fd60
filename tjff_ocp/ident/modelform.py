"""A test for model-form error that every cross-validation fold shares: the estimate split by frequency.

The folds of :mod:`tjff_ocp.ident.crossval` cut the record in time. A model form that is wrong the same way
over the whole record (a servo knee of another shape, a rotor lag with a second pole the model lacks) biases
every fold alike, and no interval built from the fit or its folds sees it. Such an error shows in
*frequency* instead: a first-order lag fitted to a two-pole truth, or a smooth knee fitted to a hard clip, is
the best compromise of a form that fits the slow and the fast part of the response differently, so the
estimate that the low-frequency half of the record's information gives differs from the high-frequency
half's. A right form gives the same value from both, within their (independent) errors.

**The test** (:func:`band_split`). At the converged output-error fit, the whitened output sensitivities
``J`` (to the free parameters and the segments' initial states, as for the covariance) and the whitened
residual ``r`` are Fourier transformed over time. Per frequency bin ``f`` they give an information matrix
``H_f = Re(J_f^H J_f)`` and a score ``g_f = Re(J_f^H r_f)``, whose sums over all bins are ``J^T J`` and
``J^T r = 0`` (Parseval). Split the bins at a frequency ``f_s`` into a low and a high band ``b``; one
Gauss-Newton step from the estimate on each band alone, ``delta_b = -H_b^+ g_b``, is that band's estimate
(to first order), with variance ``s_b^2 H_b^+`` (``s_b^2`` the band's own residual power per degree of
freedom, so a coloured residual does not raise false alarms by itself). The two bands' data are
independent, so under the model ``d = delta_lo - delta_hi`` has variance ``V_lo + V_hi`` and
``z_j = d_j / sqrt((V_lo + V_hi)_jj)`` is standard normal. Per parameter the split ``f_s`` is where both
bands determine it equally well (``(V_lo)_jj`` closest to ``(V_hi)_jj``), on a log grid of :data:`N_SPLITS`
frequencies. No refit, no new simulation: one sensitivity run at the estimate and a few FFTs.

**Flag and widening** (:func:`widen_for_model_form`). A parameter is flagged when ``|z_j|`` exceeds the
two-sided :data:`ALPHA` quantile with a Bonferroni correction over the free parameters (``|z| > 3.2`` for 9
parameters at 1 %). Its estimate then depends on which part of the spectrum it comes from by more than the
noise explains: it is an *effective* value of the model's form, not the physical value of a truth of another
form. Its interval is widened to ``h + max(|delta_lo_j|, |delta_hi_j|)`` (``h`` the calibrated half-width):
it covers both bands' estimates with their statistical error, and the report labels it ``model_form``: it
covers the candidate form's effective value over the record's spectrum, not necessarily the physical
parameter of a truth whose form differs.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from tjff_ocp.ident.data import Dataset
from tjff_ocp.ident.fit import FitResult, _affects_outputs, discrete_model
from tjff_ocp.model import VehicleModel

__all__ = ["band_split", "knee_shift", "flag_threshold", "widen_for_model_form", "ALPHA", "N_SPLITS", "KNEE_ALTERNATIVES"]

#: Family-wise level of the model-form flag over a fit's free parameters (Bonferroni).
ALPHA = 0.01
#: Candidate split frequencies (log grid from :data:`F_LOW` to 0.8 x Nyquist).
N_SPLITS = 24
#: Lowest split frequency [Hz].
F_LOW = 0.05
#: The servo knee's alternative powers (:func:`knee_shift`): a softer knee and a hard clip.
KNEE_ALTERNATIVES = (16, float("inf"))
#: A parameter whose interval the knee's sensitivity widens by more than this fraction is labelled ``model_form``.
KNEE_LABEL_FRACTION = 0.1


def _band_sums(J: np.ndarray, R: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                                   np.ndarray]:
    """Per-bin information, score and residual power of one segment (Parseval-scaled: their sums over the bins
    are ``J^T J``, ``J^T r`` and ``r^T r``), the bins' frequencies [Hz] and their real degrees of freedom."""
    ny, N, k = J.shape
    Jf = np.fft.rfft(J, axis=1)
    Rf = np.fft.rfft(R, axis=1)
    w = np.full(Jf.shape[1], 2.0)
    w[0] = 1.0
    if N % 2 == 0:
        w[-1] = 1.0
    H = np.real(np.einsum("ifk,ifl->fkl", np.conj(Jf), Jf)) * (w / N)[:, None, None]
    g = np.real(np.einsum("ifk,if->fk", np.conj(Jf), Rf)) * (w / N)[:, None]
    P = np.sum(np.abs(Rf) ** 2, axis=0) * (w / N)
    return H, g, P, np.fft.rfftfreq(N, dt), w * ny


def _whitened_jacobians(model: VehicleModel, data: Dataset, fit: FitResult) -> list[np.ndarray] | None:
    """Per training segment the whitened output sensitivities (ny, N, k0 + n_free) to the initial states that
    affect the outputs and to the free parameters, at the estimate (as for the covariance); None if not finite."""
    dm = discrete_model(model, data.dt, data.output_names, fit.free, fit.p, data.input_substeps)
    U, Uh = dm.model_inputs(data), dm.output_inputs(data)
    sig = np.asarray(fit.sigma, float)
    free_x0 = ~dm.fixed_mask(data) & _affects_outputs(dm, data)
    th = np.asarray(fit.estimate, float)
    out = []
    for (i0, i1), X, R in zip(fit.segments, fit.X, fit.residual):
        with np.errstate(all="ignore"):
            Sx, Sp, _ = dm.sensitivities(X, U[:, i0:i1], th, Uh=Uh[:, i0:i1])
        if data.mask is not None:
            Sx, Sp = Sx * data.mask[:, i0:i1, None], Sp * data.mask[:, i0:i1, None]
        J = np.concatenate([Sx[:, :, free_x0], Sp], axis=2) / sig[:, None, None]
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(R))):
            return None
        out.append(J)
    return out


def knee_shift(model: VehicleModel, data: Dataset, fit: FitResult, powers: Sequence[float] = KNEE_ALTERNATIVES) -> dict:
    """The estimate's sensitivity to the servo rate limit's knee, a shape the model fixes (module text).

    For a model with a rate-limited servo whose ``k_servo`` is free: per alternative knee power (a softer knee,
    16, and a hard clip) the first-order shift of the estimate if the model had that knee,
    ``-(J^T J)^+ J^T (y_alt - y)`` (whitened, the initial states refitted too; ``y_alt`` the alternative model's
    free run from the fitted initial states with the fitted parameters). Returns ``{"shift", "shifts", "ok"}``:
    per parameter the largest absolute shift over the alternatives, and each alternative's; zeros (``ok``
    False) when the model has no free rate limit."""
    from tjff_ocp.ident.fit import simulate_outputs, wrap_output_error
    from tjff_ocp.model import build_model
    from tjff_ocp.model import vehicle

    nf = len(fit.free)
    none = {"shift": np.zeros(nf), "shifts": {}, "ok": False}
    if "k_servo" not in fit.free or model.params.servo_rate_limit is None or not fit.X:
        return none
    Js = _whitened_jacobians(model, data, fit)
    if Js is None:
        return none
    sig = np.asarray(fit.sigma, float)
    nt = sum(J.shape[2] - nf for J in Js) + nf
    H = np.zeros((nt, nt))
    off = 0
    cols_of = []
    for J in Js:
        k0 = J.shape[2] - nf
        cols = np.r_[off:off + k0, nt - nf:nt]
        Jm = J.reshape(-1, J.shape[2])
        H[np.ix_(cols, cols)] += Jm.T @ Jm
        cols_of.append(cols)
        off += k0
    dg = np.diag(H)
    D = np.where(dg > 0, 1.0 / np.sqrt(np.where(dg > 0, dg, 1.0)), 0.0)
    Hp = D[:, None] * np.linalg.pinv(D[:, None] * H * D[None, :], rcond=1e-10) * D[None, :]
    shifts = {}
    for pw in powers:
        saved = vehicle.SERVO_KNEE_POWER
        vehicle.SERVO_KNEE_POWER = pw
        try:
            alt = build_model(model.params)
        finally:
            vehicle.SERVO_KNEE_POWER = saved
        g = np.zeros(nt)
        for (i0, i1), X, J, cols in zip(fit.segments, fit.X, Js, cols_of):
            with np.errstate(all="ignore"):
                _, Y0 = simulate_outputs(model, data, fit.p, X[:, 0], (i0, i1))
                _, Y1 = simulate_outputs(alt, data, fit.p, X[:, 0], (i0, i1))
            dY = wrap_output_error(Y1 - Y0, data.output_names) / sig[:, None]
            if data.mask is not None:
                dY = np.where(data.mask[:, i0:i1], dY, 0.0)
            if not np.all(np.isfinite(dY)):
                return none
            g[cols] += np.einsum("ink,in->k", J, dY)
        shifts[str(pw)] = -(Hp @ g)[-nf:]
    return {"shift": np.max(np.abs(np.array(list(shifts.values()))), axis=0), "shifts": shifts, "ok": True}


def band_split(model: VehicleModel, data: Dataset, fit: FitResult, n_splits: int = N_SPLITS) -> dict:
    """The frequency-split test of ``fit`` (module text).

    Returns ``{"z", "delta_low", "delta_high", "se_diff", "split_hz", "ok"}``: arrays over ``fit.free``
    (``z`` the standardized difference of the low- and high-band estimates, ``delta_*`` each band's estimate
    minus the fit's [parameter units], ``split_hz`` the split used), ``ok`` False (and NaN arrays) when the
    sensitivities are not finite or no split determines a parameter in both bands."""
    nf = len(fit.free)
    nan = np.full(nf, np.nan)
    bad = {"z": nan, "delta_low": nan, "delta_high": nan, "se_diff": nan, "split_hz": nan, "ok": False}
    if not nf or not fit.X:
        return bad
    Js = _whitened_jacobians(model, data, fit)
    if Js is None:
        return bad
    parts = [_band_sums(J, np.asarray(R, float), data.dt) for J, R in zip(Js, fit.residual)]
    k0 = [p[0].shape[1] - nf for p in parts]
    nt = sum(k0) + nf
    f_nyq = 0.5 / data.dt
    splits = np.geomspace(F_LOW, 0.8 * f_nyq, n_splits)
    # Jacobi scaling by the whole record's information (the parameters' units differ by orders of magnitude)
    Htot = np.zeros((nt, nt))
    off = 0
    for (H, *_), k in zip(parts, k0):
        cols = np.r_[off:off + k, nt - nf:nt]
        Htot[np.ix_(cols, cols)] += H.sum(0)
        off += k
    dg = np.diag(Htot)
    D = np.where(dg > 0, 1.0 / np.sqrt(np.where(dg > 0, dg, 1.0)), 0.0)

    def band(lo: float, hi: float):
        Hb, gb, Pb, db = np.zeros((nt, nt)), np.zeros(nt), 0.0, 0.0
        off = 0
        for (H, g, P, f, dof), k in zip(parts, k0):
            sel = (f >= lo) & (f < hi)
            cols = np.r_[off:off + k, nt - nf:nt]
            Hb[np.ix_(cols, cols)] += H[sel].sum(0)
            gb[cols] += g[sel].sum(0)
            Pb += float(P[sel].sum())
            db += float(dof[sel].sum())
            off += k
        Hp = D[:, None] * np.linalg.pinv(D[:, None] * Hb * D[None, :], rcond=1e-10) * D[None, :]
        s2 = Pb / max(db - 0.5 * nt, 1.0)
        return -(Hp @ gb)[-nf:], s2 * np.diag(Hp)[-nf:]

    bands = [(band(0.0, fs), band(fs, np.inf)) for fs in splits]
    out = {k: nan.copy() for k in ("z", "delta_low", "delta_high", "se_diff", "split_hz")}
    for j in range(nf):
        best, score = None, np.inf
        for i, ((dl, vl), (dh, vh)) in enumerate(bands):
            if vl[j] > 0 and vh[j] > 0 and np.isfinite(vl[j]) and np.isfinite(vh[j]):
                s = abs(np.log(vl[j] / vh[j]))
                if s < score:
                    best, score = i, s
        if best is None:
            continue
        (dl, vl), (dh, vh) = bands[best]
        se = float(np.sqrt(vl[j] + vh[j]))
        out["delta_low"][j], out["delta_high"][j], out["se_diff"][j] = dl[j], dh[j], se
        out["z"][j] = (dl[j] - dh[j]) / se
        out["split_hz"][j] = splits[best]
    return {**out, "ok": bool(np.any(np.isfinite(out["z"])))}


def flag_threshold(n: int, alpha: float = ALPHA) -> float:
    """The ``|z|`` above which a parameter is flagged: two-sided, Bonferroni over ``n`` parameters."""
    from scipy import special
    return float(special.ndtri(1.0 - alpha / (2.0 * max(n, 1))))


def widen_for_model_form(half_width: np.ndarray, test: dict, alpha: float = ALPHA,
                         names: Sequence[str] = ()) -> dict:
    """The half-widths widened where the frequency-split test flags a model-form error, plus the servo knee's
    sensitivity ``test["knee_shift"]`` if given (module text).

    Returns ``{"half_width", "flagged", "factor", "threshold", "flagged_band", "flagged_knee"}``: per parameter the
    new half-width, whether it was flagged (by the frequency split, by the knee's sensitivity), and the widening
    factor (1 where not flagged)."""
    h = np.asarray(half_width, float)
    z = np.asarray(test.get("z", np.full(h.size, np.nan)), float)
    thr = flag_threshold(h.size, alpha)
    band = np.isfinite(z) & (np.abs(z) > thr)
    shift = np.fmax(np.abs(np.nan_to_num(test.get("delta_low", 0.0))), np.abs(np.nan_to_num(test.get("delta_high", 0.0))))
    new = np.where(band, h + shift, h)
    # the knee's sensitivity (knee_shift): always added, labelled where it is not negligible
    knee = np.abs(np.nan_to_num(np.asarray(test.get("knee_shift", np.zeros(h.size)), float)))
    knee_flag = knee > KNEE_LABEL_FRACTION * h
    flagged = band | knee_flag
    new = new + knee
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(h > 0, new / h, 1.0)
    return {"half_width": new, "flagged": flagged, "factor": factor, "threshold": thr, "flagged_band": band,
            "flagged_knee": knee_flag}
