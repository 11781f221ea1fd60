"""Scoring of the blind evaluation: the verdict class of a case and an independent held-out error.

The held-out error is measured here, not by ``tjff-ocp evaluate``: k-step predictions of a vehicle
file's model started from the *true* states of the unseen record (which only the truth simulator
knows), compared with the true noise-free states, in units of the sensor noise. It therefore does
not share the estimator's smoother, decimation or error metric.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle

from .truth import NOISE, Record

__all__ = ["kstep_error", "classify", "VERDICT_CLASSES", "RIGHT_CLASSES"]

#: The classes of the confusion matrix's columns.
VERDICT_CLASSES = ("right", "unobservable_stated", "honest_unexplained", "missed", "wrong_confident", "false_alarm",
                   "failed")
#: The classes that count as the right verdict (an effect the sensors cannot see, stated as such, is the
#: right answer for them: no verdict can do better on those channels).
RIGHT_CLASSES = ("right", "unobservable_stated")

#: Which accepted-effect names count as the right explanation of each truth effect (substrings).
ACCEPT = {
    "rotor_lag": ("rotor_lag",),
    "servo_lag": ("servo_lag", "servo_rate_limit"),
    "current": ("current",),
    "cg_shift": ("cg_offset",),
    "buoyancy": ("buoyancy", "payload"),          # a weight/buoyancy mismatch: V and m are statically collinear
    "payload": ("payload", "cg_height"),
    "damaged_prop": ("efficien", "damaged", "rotor_thrust", "rotor_scale"),
}
#: Words a discovered (out-of-library) term must carry to count as the right physics: a tether is a
#: restoring spring (or its damper), not any term along x_n (a constant push, a spring pushing away);
#: a damaged propeller is a rotor that lost thrust, not a tilt offset. A drift with time cannot be a model
#: term (discovery only reports it), so no discovered term counts for it.
DISCOVERY_WORDS = {
    "tether": ("like a spring or tether pulling toward", "like a damper (tether drag)"),
    "drift_force": (),
    "damaged_prop": ("damaged or fouled propeller",),
    # less buoyancy deeper: a force along z_n growing with depth (an unstable spring in depth)
    "hull_compression": ("pushing away from z_n",),
    "yaw_cable": ("twisting cable or a yaw spring turning back",),
}
OUT_OF_LIBRARY = ("tether", "drift_force", "hull_compression", "yaw_cable")

_STATE_CH = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")


def _rk4(model, h: float) -> ca.Function:
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu)
    k1 = model.f(x, u)
    k2 = model.f(x + h / 2 * k1, u)
    k3 = model.f(x + h / 2 * k2, u)
    k4 = model.f(x + h * k3, u)
    return ca.Function("rk4", [x, u], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def kstep_error(vehicle: str | Path | None, rec: Record, horizon: float = 0.5, substeps: int = 2) -> float:
    """RMS over windows, steps and the twelve state channels of the k-step prediction error of the
    vehicle file's model from the true states of ``rec``, in units of the sensor noise.

    Parameters
    ----------
    vehicle : vehicle file (None: the shipped nominal one)
    rec : a truth record (its ``x_true`` are the noise-free states)
    horizon : prediction horizon [s]
    substeps : RK4 steps per log interval
    """
    model = build_model(load_vehicle(vehicle))
    t = rec.t
    dt = float(t[1] - t[0])
    n_h = int(round(horizon / dt))
    starts = np.arange(0, t.size - n_h - 1, n_h)
    step = _rk4(model, dt / substeps).map(starts.size)
    names = model.state_names
    omega_cmd = np.vstack([rec.columns[f"omega_{i}"] for i in range(1, 5)])
    beta_cmd = np.vstack([rec.columns[f"beta_{i}"] for i in range(1, 5)])
    X = np.zeros((model.nx, starts.size))
    X[:16] = rec.x_true[:16, starts]
    for j, n in enumerate(names[16:], start=16):
        i = int(n[-1]) - 1
        if n.startswith("omega_"):
            X[j] = rec.omega_true[i, starts]
        elif n.startswith("beta_cmd_"):
            X[j] = beta_cmd[i, starts]
        else:
            raise ValueError(f"kstep_error: unknown state '{n}' of {vehicle}")
    sig = np.array([NOISE[c] for c in _STATE_CH])[:, None]
    sq = 0.0
    cnt = 0
    for k in range(n_h):
        idx = starts + k
        beta_rate = (beta_cmd[:, np.minimum(idx + 1, t.size - 1)] - beta_cmd[:, idx]) / dt
        U = np.vstack([omega_cmd[:, idx], beta_rate])
        for _ in range(substeps):
            X = np.array(step(X, U))
        err = X[:12] - rec.x_true[:12, idx + 1]
        err[5] = (err[5] + np.pi) % (2 * np.pi) - np.pi
        sq += float(np.sum((err / sig) ** 2))
        cnt += err.size
    return float(np.sqrt(sq / cnt))


@dataclass(frozen=True)
class Verdict:
    """What one ``identify`` run said, reduced to what the confusion matrix needs."""

    exit_code: int
    verdict: str
    accepted: tuple[str, ...]
    descriptions: tuple[str, ...]
    not_observable: tuple[str, ...] = ()


def classify(truth_effects: tuple[str, ...], v: Verdict) -> str:
    """The verdict class (see :data:`VERDICT_CLASSES`) of one case.

    - ``right``: no effect and ``no_effect_needed``; or every true effect explained by an accepted
      name of its physics and nothing else accepted; or an out-of-library effect reported as
      ``unexplained_residual`` or as a discovered term with its physics' words;
    - ``honest_unexplained``: an in-library effect present, verdict ``unexplained_residual``;
    - ``unobservable_stated``: every true effect present is either explained by an accepted name of its
      physics (verdict ``effect_found``) or one the report lists as not observable with the record's
      sensors (``not_observable``: neither found nor excluded), and at least one is of the latter kind;
    - ``missed``: an effect present, verdict ``no_effect_needed`` (a confident "nothing");
    - ``wrong_confident``: ``effect_found`` with a name that is not the truth's physics;
    - ``false_alarm``: no effect present, anything but ``no_effect_needed``;
    - ``failed``: the command failed or gave no verdict.
    """
    if v.verdict not in ("no_effect_needed", "effect_found", "unexplained_residual"):
        return "failed"
    if not truth_effects:
        return "right" if v.verdict == "no_effect_needed" else "false_alarm"
    def stated(e: str) -> bool:
        return any(w in n for n in v.not_observable for w in ACCEPT.get(e, ()))

    if v.verdict == "no_effect_needed":
        return "unobservable_stated" if all(stated(e) for e in truth_effects) else "missed"
    if v.verdict == "unexplained_residual":
        if all(e in OUT_OF_LIBRARY for e in truth_effects):
            return "right"
        return "honest_unexplained"
    # effect_found: each accepted name must explain some true effect, and each true effect be explained
    explained = set()
    for name, desc in zip(v.accepted, v.descriptions):
        hit = None
        for e in truth_effects:
            words = ACCEPT.get(e, ())
            if any(w in name for w in words):
                hit = e
            elif name.startswith("discovered") and any(w in desc.lower() for w in DISCOVERY_WORDS.get(e, ())):
                hit = e
        if hit is None:
            return "wrong_confident"
        explained.add(hit)
    if explained == set(truth_effects):
        return "right"
    return "unobservable_stated" if all(stated(e) for e in set(truth_effects) - explained) else "honest_unexplained"
