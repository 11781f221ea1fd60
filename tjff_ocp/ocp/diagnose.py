"""Why is a maneuver impossible? An elastic (slack-penalized) re-solve over the user's own limits.

When a solve fails (IPOPT finds the problem locally infeasible, or stalls far from feasibility),
every limit the user wrote is made *elastic*: a bound ``v <= ub`` becomes ``v <= ub + s`` with a
slack ``s >= 0`` that is constant over the phase, and the objective becomes the weighted sum of
the slacks (an exact L1 penalty; a small multiple of the original objective keeps it regular).
The physics stays hard: the dynamics, the medium rules (rotors in the water / in the air), the
hover and rest conditions, the continuity between phases and the start state. The relaxed
problem is always feasible, and is solved on a coarse mesh. A slack that ends up positive names a
limit that must move, and by how much: the relaxed bound ``ub + s`` is the least value with
which the maneuver becomes possible (on that mesh, and for the combination the penalty chose).

Limits made elastic (per phase): input bounds (rotor speeds, tilt rates), state bounds (tilt
range, roll/pitch limits, depth/altitude limits), the duration bounds (through a phase clock
state) and the fixed end-state targets of positions and angles. Slacks are states with zero
dynamics (so the NLP machinery of :mod:`tjff_ocp.ocp.transcription` serves unchanged).

:func:`elastic_diagnosis` works on any :class:`~tjff_ocp.ocp.problem.OcpProblem` and names limits
generically (``phase 'move': duration.max``); a ``namer`` turns them into the keys of a file
(:func:`maneuver_namer` for maneuver files: ``tilt_rate_max_deg_s``, ``duration.max``, ...).
"""
from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass
from typing import Any, Callable

import casadi as ca
import numpy as np

from tjff_ocp.ocp.methods import Method, Radau
from tjff_ocp.ocp.problem import Duration, OcpProblem, Phase

__all__ = ["Limit", "elastic_diagnosis", "maneuver_namer", "maneuver_diagnosis_options"]

#: end-state targets that may be relaxed (velocities of a hover/rest stay hard)
_TARGET_STATES = ("x_n", "y_n", "z_n", "phi", "theta", "psi", "beta_1", "beta_2", "beta_3", "beta_4")


@dataclass
class Limit:
    """One elastic limit: a group of bounds of one phase sharing one slack.

    ``kind``: ``"input"``, ``"state"`` (along the phase), ``"final"`` (end-state target) or
    ``"duration"``; ``names`` the signals; ``side`` ``"lower"`` or ``"upper"``; ``bounds`` the
    current SI values per signal; ``ref`` the nominal magnitude that normalizes the slack.
    """

    phase: int
    kind: str
    group: str
    names: tuple[str, ...]
    side: str
    bounds: np.ndarray
    ref: float
    slack: float = 0.0


def _group(name: str) -> str:
    """``omega_3`` -> ``omega``; ``beta_dot_1`` -> ``beta_dot``; ``z_n`` -> ``z_n``."""
    m = re.fullmatch(r"(.+)_([0-9]+)", name)
    return m.group(1) if m else name


def _limits(ph: Phase, k: int, refs: dict[str, float] | None = None,
            kinds: tuple[str, ...] = ("input", "state", "final", "duration")) -> list[Limit]:
    return [lim for lim in _all_limits(ph, k, refs) if lim.kind in kinds]


def _all_limits(ph: Phase, k: int, refs: dict[str, float] | None = None) -> list[Limit]:
    out: list[Limit] = []
    refs = refs or {}
    xs, us = ph.x_scale(), ph.u_scale()
    for kind, names, lb, ub, sc in (("input", ph.input_names, ph.u_lb, ph.u_ub, us),
                                    ("state", ph.state_names, ph.x_lb, ph.x_ub, xs)):
        groups: dict[tuple[str, str], list[int]] = {}
        for i, n in enumerate(names):
            for side, arr in (("lower", lb), ("upper", ub)):
                if np.isfinite(arr[i]):
                    groups.setdefault((_group(n), side), []).append(i)
        for (g, side), idx in groups.items():
            arr = lb if side == "lower" else ub
            out.append(Limit(k, kind, g, tuple(names[i] for i in idx), side, arr[idx].astype(float),
                             float(max(np.max(sc[idx]), refs.get(g, 0.0), 1e-6))))
    for i, n in enumerate(ph.state_names):
        if n not in _TARGET_STATES:
            continue
        for side, arr in (("lower", ph.xf_lb), ("upper", ph.xf_ub)):
            if np.isfinite(arr[i]):
                out.append(Limit(k, "final", n, (n,), side, np.array([arr[i]], float), float(xs[i])))
    lo, hi = ph.duration.bounds
    for side, v in (("lower", lo), ("upper", hi)):
        out.append(Limit(k, "duration", "duration", ("T",), side, np.array([v]),
                         float(max(hi, refs.get("duration", 0.0), 1e-3))))
    return out


def _elastic_problem(problem: OcpProblem, objective_weight: float, refs: dict[str, float] | None = None,
                     kinds: tuple[str, ...] = ("input", "state", "final", "duration"), target_weight: float = 10.0
                     ) -> tuple[OcpProblem, list[Limit]]:
    """The relaxed copy of ``problem`` and its limits (slack j of phase k is state ``slack_k_j``)."""
    ocp = OcpProblem()
    limits: list[Limit] = []
    for k, ph in enumerate(problem.phases):
        lims = _limits(ph, k, refs, kinds)
        limits += lims
        nx, nu, ns = ph.nx, ph.nu, len(lims)
        xa = ca.SX.sym("xa", nx + 1 + ns)
        u = ca.SX.sym("u", nu)
        x = xa[:nx]
        f = ca.Function(f"f_elastic_{k}", [xa, u], [ca.vertcat(ph.f(x, u), 1.0, ca.SX.zeros(ns))])
        names = list(ph.state_names) + [f"clock_{k}"] + [f"slack_{k}_{j}" for j in range(ns)]
        lo, hi = ph.duration.bounds
        d_ref = max(hi, (refs or {}).get("duration", 0.0))
        dur = Duration(min=max(lo / 4.0, 1e-3), max=max(hi * 3.0, hi + 3.0 * d_ref), guess=ph.duration.initial_guess) \
            if "duration" in kinds else ph.duration
        link = "all" if k == 0 else [n for n in ph.state_names if n in problem.phases[k - 1].state_names]
        q = ocp.add_phase(ph.name, f, names, ph.input_names, dur, link=None if k == 0 else link,
                          state_units=list(ph.state_units) + ["s"] + [""] * ns, input_units=ph.input_units, N=None)
        # hard parts, copied: start values, bounds not made elastic, path and boundary constraints
        q.x_lb[:nx], q.x_ub[:nx] = ph.x_lb, ph.x_ub
        q.u_lb[:], q.u_ub[:] = ph.u_lb, ph.u_ub
        q.x0_lb[:nx], q.x0_ub[:nx] = ph.x0_lb, ph.x0_ub
        q.x0_lb[nx], q.x0_ub[nx] = 0.0, 0.0
        q.xf_lb[:nx], q.xf_ub[:nx] = ph.xf_lb, ph.xf_ub
        q.x_lb[nx + 1:] = 0.0
        for n, sc in ph.x_scale_user.items():
            q.x_scale_user[n] = sc
        for n, sc in ph.u_scale_user.items():
            q.u_scale_user[n] = sc
        q.x_scale_user[f"clock_{k}"] = max(hi, 1e-3)
        for j, lim in enumerate(lims):
            q.x_scale_user[f"slack_{k}_{j}"] = lim.ref
            if lim.kind == "duration" and lim.side == "lower":
                q.x_ub[nx + 1 + j] = max(lo - dur.min, 0.0)  # a duration stays positive
            elif lim.kind == "duration":
                q.x_ub[nx + 1 + j] = dur.max - hi
            elif lim.kind == "final":
                q.x_ub[nx + 1 + j] = 3.0 * lim.ref  # bounded slacks: no unbounded Newton directions
        q.x_guess.update(ph.x_guess)
        q.u_guess.update(ph.u_guess)
        q.x_guess[f"clock_{k}"] = (0.0, ph.duration.initial_guess)

        def wrap(fun: ca.Function) -> ca.Function:
            return ca.Function(fun.name() + "_e", [xa, u], [fun(x, u)])

        for c in ph.path:
            q.add_path_constraint(c.name, wrap(c.fun), c.lb, c.ub, c.scale, c.labels)
        for c in ph.boundary:
            q.add_boundary_constraint(c.name, c.where, wrap(c.fun), c.lb, c.ub, c.scale, c.labels)
        penalty = 0
        for j, lim in enumerate(lims):
            s = xa[nx + 1 + j]
            sign = 1.0 if lim.side == "lower" else -1.0
            if lim.kind in ("input", "state"):
                arr_names = ph.input_names if lim.kind == "input" else ph.state_names
                idx = [arr_names.index(n) for n in lim.names]
                sig = u if lim.kind == "input" else x
                lb_h, ub_h = (q.u_lb, q.u_ub) if lim.kind == "input" else (q.x_lb, q.x_ub)
                orig_lo = (ph.u_lb if lim.kind == "input" else ph.x_lb)[idx]
                orig_hi = (ph.u_ub if lim.kind == "input" else ph.x_ub)[idx]
                span = np.where(np.isfinite(orig_hi - orig_lo), orig_hi - orig_lo, 0.0)
                wide = 1.0 * np.maximum(np.maximum(np.abs(lim.bounds), span), lim.ref)
                if lim.side == "lower":
                    soft = lim.bounds - wide
                    soft = np.where(lim.bounds >= 0, np.maximum(soft, 0.0), soft)  # keep the sign (rotor speeds)
                    lb_h[idx] = np.minimum(orig_lo, soft)  # softened, far bound kept finite
                    q.x_ub[nx + 1 + j] = float(np.max(lim.bounds - soft))
                else:
                    soft = lim.bounds + wide
                    soft = np.where(lim.bounds <= 0, np.minimum(soft, 0.0), soft)
                    ub_h[idx] = np.maximum(orig_hi, soft)
                    q.x_ub[nx + 1 + j] = float(np.max(soft - lim.bounds))
                expr = ca.vertcat(*[sign * sig[i] + s for i in idx])
                q.add_path_constraint(f"elastic_{lim.kind}_{lim.group}_{lim.side}",
                                      ca.Function(f"el_{k}_{j}", [xa, u], [expr]),
                                      lb=sign * lim.bounds, scale=lim.ref, labels=list(lim.names))
            elif lim.kind == "final":
                i = ph.state_names.index(lim.names[0])
                (q.xf_lb if lim.side == "lower" else q.xf_ub)[i] = -np.inf if lim.side == "lower" else np.inf
                q.add_boundary_constraint(f"elastic_final_{lim.group}_{lim.side}", "end",
                                          ca.Function(f"el_{k}_{j}", [xa, u], [sign * x[i] + s]),
                                          lb=sign * lim.bounds, scale=lim.ref, labels=[lim.names[0]])
            else:  # duration via the phase clock
                q.add_boundary_constraint(f"elastic_duration_{lim.side}", "end",
                                          ca.Function(f"el_{k}_{j}", [xa, u], [sign * xa[nx] + s]),
                                          lb=sign * lim.bounds, scale=lim.ref, labels=["T"])
            penalty = penalty + (target_weight if lim.kind == "final" else 1.0) * s / lim.ref
        for t in ph.lagrange:
            q.add_lagrange(t.name, wrap(t.fun), objective_weight * t.weight)
        for w, idx in ph.smoothness:
            q.add_control_smoothness(objective_weight * w, [ph.input_names[i] for i in idx])
        if ns:
            ocp.add_mayer(f"slacks_{k}", ca.Function(f"pen_{k}", [xa, u], [penalty]), [(k, "end")], weight=1.0)
    for m in problem.mayer:
        if m.fun is None:
            ocp.minimize_time(objective_weight * m.weight, phases=[m.refs[0][0]])
    return ocp, limits


def _elastic_guess(tr, problem: OcpProblem, limits: list[Limit], guess) -> np.ndarray:
    """Initial point of the relaxed NLP: the original trajectory (``guess``, a Solution, else the
    interpolated guess), each phase clock running from 0, and every slack just large enough that
    the starting point satisfies its elastic row."""
    from tjff_ocp.ocp.guess import interpolated_guess, simulated_guess, solution_guess

    view = _OrigView(tr, problem)
    base = interpolated_guess(tr)
    if isinstance(guess, str) and guess == "simulate":
        orig = simulated_guess(view)
    elif guess is not None:
        orig = solution_guess(view, guess)
    else:  # the original problem's own guess (its end targets shape it; the relaxed copy has none)
        orig = interpolated_guess(view)
    out = []
    slot: dict[int, int] = {}
    by_phase: dict[int, list[Limit]] = {}
    for lim in limits:
        by_phase.setdefault(lim.phase, []).append(lim)
    for k, ((T, X, U), ph, lay) in enumerate(zip(base, problem.phases, tr.layouts)):
        nx = ph.nx
        T, X[:nx], U = orig[k][0], orig[k][1], orig[k][2]
        tau_x = tr.method.node_tau(lay.fractions, "x")
        X[nx] = tau_x * T
        for j, lim in enumerate(by_phase.get(k, [])):
            if lim.kind in ("input", "state"):
                names = ph.input_names if lim.kind == "input" else ph.state_names
                arr = U if lim.kind == "input" else X
                v = np.vstack([arr[names.index(n)] for n in lim.names])
                viol = (lim.bounds[:, None] - v) if lim.side == "lower" else (v - lim.bounds[:, None])
            elif lim.kind == "final":
                v = X[ph.state_names.index(lim.names[0]), -1]
                viol = np.array([lim.bounds[0] - v if lim.side == "lower" else v - lim.bounds[0]])
            else:
                viol = np.array([lim.bounds[0] - T if lim.side == "lower" else T - lim.bounds[0]])
            X[nx + 1 + j] = max(float(np.max(viol)), 0.0) * 1.01
        slot[k] = len(by_phase.get(k, []))
        out.append((T, X, U))
    return tr.pack(out)


class _OrigView:
    """Just enough of a transcription (problem, method, layouts) for
    :func:`~tjff_ocp.ocp.guess.solution_guess` to interpolate onto the relaxed NLP's nodes in the
    original problem's variables."""

    def __init__(self, tr, problem: OcpProblem):
        self.problem, self.method, self.layouts = problem, tr.method, tr.layouts


def elastic_diagnosis(problem: OcpProblem, method: Method | None = None, *, intervals: int = 5,
                      guess: Any = None, refs: dict[str, float] | None = None,
                      kinds: tuple[str, ...] = ("input", "state", "final", "duration"), target_weight: float = 10.0,
                      namer: Callable[[Limit, np.ndarray, OcpProblem], dict[str, Any]] | None = None, max_iter: int = 500,
                      objective_weight: float = 1e-3, threshold: float = 1e-4,
                      ipopt_options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Solve the elastic version of ``problem`` and say which limits must move, and by how much.

    Parameters
    ----------
    problem
        The (infeasible) problem.
    method
        Collocation method of the relaxed solve; default ``Radau(intervals, degree=3)``.
    intervals
        Intervals per phase of the relaxed solve (a coarse mesh: a verdict, not a trajectory).
    guess
        A :class:`~tjff_ocp.ocp.solution.Solution` of ``problem`` to start from (e.g. the failed
        solve's least-infeasible iterate), ``"simulate"`` (forward simulation of the control guess:
        a dynamically consistent start, every violated limit covered by its slack) or ``None``
        (the interpolated guess).
    kinds
        Which limits are elastic (``"input"``, ``"state"``, ``"final"``, ``"duration"``).
    target_weight
        Penalty factor of the end-state targets against the limits: the mission (where to go) is
        moved only if no limit explains the infeasibility more cheaply.
    refs
        Nominal magnitudes per signal group (``{"beta_dot": 3.0}``) that normalize the slacks of
        bounds whose own value is no good yardstick (a tilt-rate limit of 1 deg/s); the larger of
        this and the variable's scale is used; ``"duration"`` sets the yardstick of the durations.
    namer
        ``namer(limit, required_si) -> {"key", "text", ...}``: the limit in the words of the
        input file; default generic names.
    max_iter
        IPOPT iteration cap of the relaxed solve.
    objective_weight
        Weight of the original objective terms (keeps the relaxed problem regular).
    threshold
        A slack counts when above ``threshold`` times the limit's nominal magnitude.

    Returns
    -------
    dict
        ``status`` (``"diagnosed"``: limits found; ``"no_limit"``: the relaxed problem needs no
        slack, so the failure is numerical or in a hard rule; ``"failed"``: the relaxed solve
        itself did not converge), ``limits`` (the ones that must move: ``key``, ``text``,
        ``current``, ``required``, ``phase``), ``time_s``, ``iterations``.
    """
    from tjff_ocp.ocp.solve import CONVERGED, _phase_solutions
    from tjff_ocp.ocp.transcription import transcribe

    t0 = time.perf_counter()
    ocp, limits = _elastic_problem(problem, objective_weight, refs, kinds, target_weight)
    method = method or Radau(N=intervals, degree=3)
    meshes = [np.full(intervals, 1.0 / intervals) for _ in ocp.phases]
    tr = transcribe(ocp, method, meshes, cache=True)
    opts = {"print_level": 0, "max_iter": max_iter}
    opts.update(ipopt_options or {})
    nlp = tr.solver(opts)
    lbx, ubx, lbg, ubg = tr.bounds()
    w0 = np.clip(_elastic_guess(tr, problem, limits, guess), lbx, ubx)
    res = nlp(x0=w0, p=tr.parameters(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    stats = nlp.stats()
    status_ipopt = str(stats.get("return_status", "unknown"))
    w = np.array(res["x"]).ravel()
    phases = _phase_solutions(tr, w)
    out_limits = []
    nx_of = [ph.nx for ph in problem.phases]
    slot = {}
    for lim in limits:
        j = slot.get(lim.phase, 0)
        slot[lim.phase] = j + 1
        ps = phases[lim.phase]
        lim.slack = float(np.max(ps.x[nx_of[lim.phase] + 1 + j]))
        if lim.slack <= threshold * lim.ref:
            continue
        req = lim.bounds - lim.slack if lim.side == "lower" else lim.bounds + lim.slack
        info = (namer or _generic_name)(lim, req, problem)
        info.update({"phase": problem.phases[lim.phase].name, "kind": lim.kind, "side": lim.side,
                     "slack_si": lim.slack})
        out_limits.append(info)
    out_limits = _merge(out_limits)
    converged = status_ipopt in CONVERGED
    status = "diagnosed" if out_limits and converged else "failed" if not converged else "no_limit"
    return {"status": status, "ipopt_status": status_ipopt, "solution": _original_solution(problem, phases), "iterations": int(stats.get("iter_count", 0)),
            "time_s": time.perf_counter() - t0, "intervals_per_phase": intervals, "limits": out_limits,
            "text": _text(status, out_limits)}


def _text(status: str, limits: list[dict[str, Any]]) -> str:
    if status == "diagnosed":
        return "infeasible as written; to make it feasible: " + "; ".join(d["text"] for d in limits)
    if status == "no_limit":
        return ("the elastic re-solve needs no change of any limit: the failure is numerical or comes from a "
                "hard rule (dynamics, media, hover, continuity)")
    return "the elastic re-solve did not converge either: no verdict on which limit to move"


def _merge(items: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per key (e.g. tilt_rate_max_deg_s from its lower and upper side): the larger need."""
    by: dict[tuple, dict[str, Any]] = {}
    for d in items:
        key = (d["phase"], d["key"])
        if key not in by or d.get("severity", 0.0) > by[key].get("severity", 0.0):
            by[key] = d
    return sorted(by.values(), key=lambda d: -d.get("severity", 0.0))


def _generic_name(lim: Limit, req: np.ndarray, problem: OcpProblem) -> dict[str, Any]:
    ph = problem.phases[lim.phase]
    if lim.kind == "duration":
        key = "duration.min" if lim.side == "lower" else "duration.max"
    elif lim.kind == "final":
        key = f"final.{lim.group}.{'min' if lim.side == 'lower' else 'max'}"
    else:
        key = f"{lim.kind}.{lim.group}.{'min' if lim.side == 'lower' else 'max'}"
    r = float(np.min(req) if lim.side == "lower" else np.max(req))
    word = "at most" if lim.side == "lower" else "at least"
    cur = float(np.min(lim.bounds) if lim.side == "lower" else np.max(lim.bounds))
    return {"key": key, "current": cur, "required": r, "unit": "SI", "severity": lim.slack / lim.ref,
            "text": f"{key} of phase {ph.name} must be {word} {r:.4g} (now {cur:.4g})"}


def maneuver_namer(spec, z_surface: float = 0.0) -> Callable[[Limit, np.ndarray, OcpProblem], dict[str, Any]]:
    """Names in the words of a maneuver file (:mod:`tjff_ocp.ocp.spec`): YAML keys, degrees, depth
    or altitude as the file wrote them (``z_surface``: the vehicle's surface level in NED z)."""
    deg = 180.0 / math.pi

    def name(lim: Limit, req: np.ndarray, problem: OcpProblem) -> dict[str, Any]:
        ps = spec.phases[lim.phase]
        lo_side = lim.side == "lower"
        r_si = float(np.min(req) if lo_side else np.max(req))
        cur_si = float(np.min(lim.bounds) if lo_side else np.max(lim.bounds))
        sev = lim.slack / lim.ref
        word = "at most" if lo_side else "at least"
        g = lim.group
        conv, unit = 1.0, ""
        if lim.kind == "input" and g == "beta_dot":
            key, conv, unit, word = "tilt_rate_max_deg_s", deg, "deg/s", "at least"
            r_si, cur_si = abs(r_si), abs(cur_si)
        elif lim.kind == "input" and g == "omega":
            key, unit = ("omega_min" if lo_side else "omega_max"), "rad/s"
        elif lim.kind == "state" and g == "beta":
            key, conv, unit = ("tilt_min_deg" if lo_side else "tilt_max_deg"), deg, "deg"
        elif lim.kind == "state" and g in ("phi", "theta"):
            key = "roll_max_deg" if g == "phi" else "pitch_max_deg"
            conv, unit, word = deg, "deg", "at least"
            r_si, cur_si = abs(r_si), abs(cur_si)
        elif lim.kind in ("state", "final") and g == "z_n":
            zs = z_surface
            where = "" if lim.kind == "state" else "end."
            pt = ps.end if lim.kind == "final" else ps
            if (pt.altitude if lim.kind == "final" else ps.altitude) is not None:
                key = f"{where}altitude" + ((".max" if lo_side else ".min") if lim.kind == "state" else "")
                r_si, cur_si = -(r_si - zs), -(cur_si - zs)
                word = "at least" if lo_side else "at most"
            else:
                key = f"{where}depth" + ((".min" if lo_side else ".max") if lim.kind == "state" else "")
                r_si, cur_si = r_si - zs, cur_si - zs
            unit = "m"
        elif lim.kind == "final":
            names = {"x_n": ("x", 1.0, "m"), "y_n": ("y", 1.0, "m"), "phi": ("roll_deg", deg, "deg"),
                     "theta": ("pitch_deg", deg, "deg"), "psi": ("yaw_deg", deg, "deg")}
            if g in names:
                k, conv, unit = names[g]
                key = f"end.{k}"
            else:
                key, conv, unit = f"end.beta_deg[{int(g[-1]) - 1}]", deg, "deg"
        elif lim.kind == "duration":
            if ps.duration.fixed is not None:
                key = "duration"
            else:
                key = "duration.min" if lo_side else "duration.max"
            unit = "s"
        else:
            key, unit = f"{lim.kind}.{g}", ""
        r, cur = r_si * conv, cur_si * conv
        return {"key": f"phases.{ps.name}.{key}", "yaml_key": key, "current": cur, "required": r, "unit": unit,
                "severity": sev,
                "text": f"{key} of phase {ps.name} must be {word} {r:.3g} {unit} (now {cur:.3g} {unit})".replace(" )", ")")}

    return name


def _original_solution(problem: OcpProblem, phases) -> Any:
    """The relaxed trajectory in the original problem's variables (clock and slacks dropped), as a
    :class:`~tjff_ocp.ocp.solution.Solution` usable as an initial guess."""
    from dataclasses import replace

    from tjff_ocp.ocp.solution import Solution

    out = []
    for ps, ph in zip(phases, problem.phases):
        n = ph.nx
        out.append(replace(ps, x=ps.x[:n], xdot=ps.xdot[:n], state_names=ph.state_names,
                           state_units=ph.state_units, x_scale=ps.x_scale[:n]))
    return Solution(phases=out, status="elastic", ipopt_status="", objective=float("nan"), iterations=0,
                    build_time=0.0, solve_time=0.0, resim_error=float("nan"), resim_tol=float("nan"),
                    max_violation=float("nan"))


def maneuver_diagnosis_options(spec, params) -> dict[str, Any]:
    """Keyword arguments of :func:`elastic_diagnosis` for a maneuver file: its key names, and
    yardsticks from the vehicle (the servo's tilt-rate limit, 1 s for durations) so that a tiny
    limit the user wrote is not itself the measure of how far it must move."""
    return {"namer": maneuver_namer(spec, params.z_surface),
            "refs": {"beta_dot": float(params.tilt_rate_max), "duration": 1.0}}
