"""A current that changes during the record, told apart from a force that changes during the record.

The library's ``current`` is constant. A real current varies slowly (tide, a passing vessel's wake); the
blind truth's varies by +-20 % over 45 s. A constant current then explains the record to the noise floor but
leaves a slow residual, and the verdict's whiteness test fails. Relaxing that test, or adding a time-varying
current as a model term, would also let a slowly varying horizontal *force* through (a paying-out cable: the
blind benchmark's out-of-library drift force): both act on the vehicle through the surge and sway forces.

They differ in how they act. A current is a velocity of the water: it enters through the relative velocity
nu_r = nu - [R_nb^T v_c; 0], in the damping D(nu_r) nu_r (anisotropic: surge, sway and heave differ, and
quadratic in nu_r), in the added-mass Coriolis and Munk moment C_A(nu_r) nu_r (a yaw moment proportional to
(X_udot - Y_vdot) u_r v_r) and in the rotors' inflow. So its effect on the outputs depends on the vehicle's
velocity and heading. A force along a NED axis at the body origin is the same push whatever the vehicle does.

:func:`slow_current_test` asks which of the two, *equally flexible in time*, explains the slow part of the
k-step (prediction-error) residual of the final model:

* the k-step prediction residual over the whole record, as in the verdict (smoothed states at every sample,
  predicted ``horizon`` ahead, whitened by the noise floor);
* its sensitivities to a change of the current (vc_n, vc_e) and to a horizontal NED force (F_n, F_e), each held
  over the prediction window (finite differences of the same k-step prediction);
* the change as a slow function of time, a piecewise-linear (hat) basis with knots every ``knot_s``: the
  *current* model r + S_c(t) dvc(t), the *force* model r + S_F(t) dF(t), the same number of parameters;
* cross-validated over ``folds`` interleaved folds of ``block_s`` blocks (the slow function is interpolated
  between blocks, never extrapolated): the cost of each model on each fold's blocks, fitted on the others.

The current is *varying* (and may be named ``current``, its estimate the record's mean) only if on **every**
fold the current model lowers the cost and the force model explains less than :data:`FORCE_SHARE_MAX` of what
the current model explains; the verdict then judges whiteness on the held-out residual with the fitted slow
current removed. Otherwise nothing changes: a residual a force explains as well is not given the name
``current``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from tjff_ocp.ident.data import Dataset
from tjff_ocp.ident.fit import _mapped, discrete_model, np_call, smooth_states, wrap_output_error
from tjff_ocp.model import VehicleModel, build_model
from tjff_ocp.model.generic import GenericTerm

__all__ = ["SlowCurrentTest", "slow_current_test", "FORCE_SHARE_MAX", "KNOT_S", "BLOCK_S", "FOLDS"]

#: The force model may explain at most this share of what the current model explains (cross-validated cost
#: reduction, on every fold) for the slow residual to be called a varying current.
FORCE_SHARE_MAX = 0.5
#: Knot spacing [s] of the slow time basis (piecewise linear): a current that changes over tens of seconds.
KNOT_S = 10.0
#: Cross-validation blocks [s], dealt to the folds in turn.
BLOCK_S = 1.0
#: Number of interleaved folds.
FOLDS = 5
#: Finite-difference steps: current [m/s], force [N].
EPS_CURRENT = 0.01
EPS_FORCE = 0.05


@dataclass
class SlowCurrentTest:
    """Result of :func:`slow_current_test`.

    Attributes
    ----------
    varying : the slow residual is a varying current (the current model wins decisively on every fold)
    cost_none, cost_current, cost_force : (folds,) cross-validated whitened cost per fold
    gain_current, gain_force : (folds,) 1 - cost / cost_none per fold
    amplitude : largest |dvc(t)| of the current model fitted on the whole record [m/s]
    knots : the basis' knot times [s]; dvc : (2, knots) the fitted change of (vc_n, vc_e) at them [m/s]
    r_k_corrected : per held-out segment, the whitened k-step residual with the fitted slow current removed
    reason : one line for the report
    """

    varying: bool
    cost_none: np.ndarray
    cost_current: np.ndarray
    cost_force: np.ndarray
    gain_current: np.ndarray
    gain_force: np.ndarray
    amplitude: float
    knots: np.ndarray
    dvc: np.ndarray
    r_k_corrected: list = field(default_factory=list)
    reason: str = ""

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {"varying_current": bool(self.varying), "reason": self.reason,
                "cv_cost_none": self.cost_none.tolist(), "cv_cost_current": self.cost_current.tolist(),
                "cv_cost_force": self.cost_force.tolist(), "cv_gain_current": self.gain_current.tolist(),
                "cv_gain_force": self.gain_force.tolist(), "amplitude_m_s": float(self.amplitude),
                "knots_s": self.knots.tolist(), "dvc_n_m_s": self.dvc[0].tolist(), "dvc_e_m_s": self.dvc[1].tolist(),
                "folds": int(self.cost_none.size), "knot_s": KNOT_S, "block_s": BLOCK_S,
                "force_share_max": FORCE_SHARE_MAX}


def _force_model(model: VehicleModel) -> tuple[VehicleModel, list[str]]:
    """The model with two constant NED forces along x_n and y_n (generic terms, coefficient 0) and their names."""
    from tjff_ocp.ident.discovery import augment_with_terms
    prm = augment_with_terms(model.params, [GenericTerm("x_n", "1", 0.0), GenericTerm("y_n", "1", 0.0)])
    m2 = build_model(prm)
    new = [n for n in m2.param_names if n not in model.param_names and not n.endswith("_x0")]
    return m2, new[-2:]


def _step_start(dm):
    """Start compiling ``dm.F`` (the discrete step with the directions' parameters symbolic) as C
    (:func:`tjff_ocp.ident.ccode.compile_start`: the compiler runs as its own process while the smoother runs);
    ``None`` when it is compiled already or compiling is off."""
    from tjff_ocp.ident import ccode
    if getattr(dm, "_varying_F", None) is not None or not ccode.enabled():
        return None
    return ccode.compile_start({"varying_F": dm.F})


def _step_function(dm, pending=None):
    """``dm.F`` as compiled C (the same SX operations in the same order, so the same numbers to the bit, about
    5x faster than the virtual machine for about 1 s of compiler CPU), kept on ``dm``; ``dm.F`` itself when
    compiling is off or fails. ``pending``: the compile :func:`_step_start` started."""
    F = getattr(dm, "_varying_F", None)
    if F is None:
        pending = pending if pending is not None else _step_start(dm)
        cc = pending.result() if pending is not None else None
        F = cc["varying_F"] if cc is not None else dm.F
        dm._varying_F = F
    return F


def _kstep(dm, X0: np.ndarray, U: np.ndarray, Uh: np.ndarray, K: int, ths: Sequence[np.ndarray],
           F=None) -> list[np.ndarray]:
    """Outputs predicted ``K`` steps ahead from every state of ``X0``, with ``dm``'s symbolic parameters at each
    vector of ``ths``: one list entry per vector. All vectors are stepped in one mapped call per step (on
    :data:`tjff_ocp.ident.fit.MAP_THREADS` threads; each column is evaluated on its own, so the numbers are
    those of one call per vector). ``F``: the step function to map (default ``dm.F``, compiled)."""
    n = X0.shape[1]
    m, D = n - K, len(ths)
    Xk = np.tile(X0[:, :m], (1, D))
    TH = np.repeat(np.stack([np.asarray(th, float) for th in ths], axis=1), m, axis=1)
    Fm = _mapped(F if F is not None else _step_function(dm), m * D)
    for j in range(K):
        Xk = np_call(Fm, Xk, np.tile(U[:, j:m + j], (1, D)), TH)[0]
    Y = np_call(_mapped(dm.h, m * D), Xk, np.tile(Uh[:, K:], (1, D)), TH)[0]
    return [Y[:, d * m:(d + 1) * m] for d in range(D)]


def slow_current_test(model: VehicleModel, data: Dataset, p: np.ndarray, segments: Sequence[tuple[int, int]],
                      heldout: Sequence[tuple[int, int]], sigma: np.ndarray, horizon: float = 0.5,
                      free: Sequence[str] = (), folds: int = FOLDS, knot_s: float = KNOT_S,
                      block_s: float = BLOCK_S) -> SlowCurrentTest:
    """Does a slowly varying current, rather than an equally flexible slowly varying NED force, explain the
    slow part of the final model's k-step residual? (module text).

    Parameters
    ----------
    model, p : the final model (with ``current``'s parameters vc_n, vc_e) and its fitted parameter vector
    data, sigma : the record (as fitted) and the noise floor per channel
    segments : the segments whose k-step residuals are regressed (training and held-out: the whole record)
    heldout : the held-out segments (each must lie inside one of ``segments``) for the corrected residual
    horizon : k-step prediction horizon [s]
    free : the final fit's other free parameters (base parameters, other effects'): nuisance directions that
        both models may adjust as well (a linearized joint refit), so that a base parameter that absorbed part
        of the variation (yaw damping x1.5 on a varying current) does not leave its own colour
    """
    p = np.asarray(p, float)
    K = max(1, int(round(horizon / data.dt)))
    mF, fnames = _force_model(model)
    pF = np.array([p[model.param_names.index(n)] if n in model.param_names else v
                   for n, v in zip(mF.param_names, mF.p_nominal)])
    for n in fnames:
        pF[mF.param_names.index(n)] = 0.0
    nuis = [n for n in free if n in mF.param_names and n not in ("vc_n", "vc_e")]
    steps = [(n, 1e-3 * max(abs(pF[mF.param_names.index(n)]), 1e-3)) for n in nuis]
    dirs = [("vc_n", EPS_CURRENT), ("vc_e", EPS_CURRENT), (fnames[0], EPS_FORCE), (fnames[1], EPS_FORCE)] + steps
    # one discrete model with the directions' parameters symbolic, shared by every direction and segment
    dm = discrete_model(mF, data.dt, data.output_names, [n for n, _ in dirs], pF, data.input_substeps)
    th0 = pF[dm.idx]
    pending = _step_start(dm)           # the compiler runs beside the smoother
    U_all, Uh_all = dm.model_inputs(data), dm.output_inputs(data)
    R, S, T, where = [], [], [], []
    for i0, i1 in segments:
        n = i1 - i0
        if n <= K + 2:
            continue
        Xs = smooth_states(model, data, p, (i0, i1), sigma)
        U, Uh = U_all[:, i0:i1], Uh_all[:, i0:i1]
        Ym = data.outputs[:, i0:i1][:, K:]
        ths = [th0]
        for j, (_, e) in enumerate(dirs):
            th = th0.copy()
            th[j] += e
            ths.append(th)
        Y0, *Yd = _kstep(dm, Xs, U, Uh, K, ths, _step_function(dm, pending))
        r = wrap_output_error(Y0 - Ym, data.output_names) / sigma[:, None]
        Sj = [wrap_output_error(Yj - Y0, data.output_names) / (e * sigma[:, None]) for Yj, (_, e) in zip(Yd, dirs)]
        R.append(r)
        S.append(np.stack(Sj, axis=2))                        # (ny, n - K, 4)
        T.append(data.t[i0:i1][K // 2:n - K + K // 2])        # the middle of each prediction window
        where.append((i0, i1))
    r = np.hstack(R)
    Sall = np.concatenate(S, axis=1)
    t = np.concatenate(T)
    ny, N = r.shape
    t0, t1 = float(t.min()), float(t.max())
    nk = max(3, int(round((t1 - t0) / knot_s)) + 1)
    knots = np.linspace(t0, t1, nk)
    B = np.array([np.interp(t, knots, np.eye(nk)[k]) for k in range(nk)])      # (nk, N)

    nn = len(nuis)

    def design(cols: Sequence[int]) -> np.ndarray:
        slow = [(Sall[:, :, c] * B[k][None, :]).T.ravel() for k in range(nk) for c in cols]
        return np.stack(slow + [Sall[:, :, 4 + j].T.ravel() for j in range(nn)], axis=1)

    y = -r.T.ravel()                                          # r + A c ~ 0
    ok = np.isfinite(y)
    A_c, A_f = design([0, 1]), design([2, 3])
    ok &= np.all(np.isfinite(A_c), axis=1) & np.all(np.isfinite(A_f), axis=1)
    blk = np.repeat(np.floor((t - t0) / block_s).astype(int) % folds, ny)
    c0, cc, cf = np.zeros(folds), np.zeros(folds), np.zeros(folds)
    for f in range(folds):
        tr, te = ok & (blk != f), ok & (blk == f)
        if nn:      # the null model: the other free parameters re-adjusted, no slow term
            A0 = A_c[:, 2 * nk:]
            coef = np.linalg.lstsq(A0[tr], y[tr], rcond=None)[0]
            c0[f] = float(np.sum((y[te] - A0[te] @ coef) ** 2))
        else:
            c0[f] = float(np.sum(y[te] ** 2))
        for A, out in ((A_c, cc), (A_f, cf)):
            coef = np.linalg.lstsq(A[tr], y[tr], rcond=None)[0]
            out[f] = float(np.sum((y[te] - A[te] @ coef) ** 2))
    gc, gf = 1.0 - cc / c0, 1.0 - cf / c0
    varying = bool(np.all(gc > 0) and np.all(gf < FORCE_SHARE_MAX * gc))
    coef = np.linalg.lstsq(A_c[ok], y[ok], rcond=None)[0]
    dvc = coef[:2 * nk].reshape(nk, 2).T
    amp = float(np.max(np.hypot(*(dvc @ B))))
    # the held-out residual with the fitted slow current removed (for the verdict's whiteness test)
    corr = (A_c @ coef).reshape(N, ny).T
    corrected, off = [], 0
    for (i0, i1), rr in zip(where, R):
        m = rr.shape[1]
        for h0, h1 in heldout:
            if i0 <= h0 and h1 <= i1 and h1 - h0 > K:
                a = h0 - i0
                corrected.append(rr[:, a:a + (h1 - h0 - K)] + corr[:, off + a:off + a + (h1 - h0 - K)])
        off += m
    reason = (f"slow residual: a varying current (cross-validated gain {', '.join(f'{g:.3f}' for g in gc)} on "
              f"{folds} folds) against a varying NED force ({', '.join(f'{g:.3f}' for g in gf)}): "
              + ("the current's, decisively" if varying else "not decisively a current"))
    return SlowCurrentTest(varying, c0, cc, cf, gc, gf, amp, knots, dvc, corrected, reason)
