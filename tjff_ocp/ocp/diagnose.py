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
An elastic input bound is relaxed through an affine map of the NLP's input (:func:`_map_inputs`),
so the control polynomial stays inside the moved bound between the nodes as the original
problem's Bernstein rows demand. The named change is then checked by solving the original problem
with the limits moved, started from the elastic trajectory, at the mesh and refinement settings
the user solves with (``verify_at``), raising the move when that does not converge, within a CPU
budget; the verdict states only what the check established (values that solve, values with which
IPOPT converges there, or lower bounds not confirmed).

Limits made elastic (per phase): input bounds (rotor speeds, tilt rates), state bounds (tilt
range, roll/pitch limits, depth/altitude limits), the duration bounds (through a phase clock
state) and the fixed end-state targets of positions and angles. Slacks are states with zero
dynamics (so the NLP machinery of :mod:`tjff_ocp.ocp.transcription` serves unchanged).

:func:`elastic_diagnosis` works on any :class:`~tjff_ocp.ocp.problem.OcpProblem` and names limits
generically (``phase 'move': duration.max``); a ``namer`` turns them into the keys of a file
(:func:`maneuver_namer` for maneuver files: ``tilt_rate_max_deg_s``, ``duration.max``, ...).
"""
from __future__ import annotations

import contextlib
import math
import re
import time
from dataclasses import dataclass
from typing import Any, Callable

import casadi as ca
import numpy as np

from tjff_ocp.ocp.methods import Method, Radau
from tjff_ocp.ocp.problem import Duration, OcpProblem, Phase

__all__ = ["CpuDeadline", "Limit", "elastic_diagnosis", "resumed_outcome", "maneuver_namer", "maneuver_diagnosis_options", "maneuver_user_limits",
           "run_wall_target", "first_solve_wall", "first_solve_wall_pending", "first_stop_record",
           "wall_stopped_text", "hedge_text"]

#: magnitude [rad] a softened bound never passes: roll and pitch stay clear of the Euler singularity
_SOFT_CAP = {"phi": 80.0 * math.pi / 180.0, "theta": 80.0 * math.pi / 180.0}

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
            kinds: tuple[str, ...] = ("input", "state", "final", "duration"),
            hard: Callable[[Limit], bool] | None = None) -> list[Limit]:
    return [lim for lim in _all_limits(ph, k, refs) if lim.kind in kinds and not (hard is not None and hard(lim))]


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
                     kinds: tuple[str, ...] = ("input", "state", "final", "duration"), target_weight: float = 10.0,
                     hard: Callable[[Limit], bool] | None = None) -> tuple[OcpProblem, list[Limit]]:
    """The relaxed copy of ``problem`` and its limits (slack j of phase k is state ``slack_k_j``)."""
    ocp = OcpProblem()
    limits: list[Limit] = []
    maps: list[list[tuple[float, float, int | None, int | None]]] = []
    for k, ph in enumerate(problem.phases):
        lims = _limits(ph, k, refs, kinds, hard)
        limits += lims
        nx, nu, ns = ph.nx, ph.nu, len(lims)
        xa = ca.SX.sym("xa", nx + 1 + ns)
        v = ca.SX.sym("u", nu)
        x = xa[:nx]
        umap = _input_map(ph, lims)
        maps.append(umap)
        u = ca.vertcat(*_map_inputs(umap, [v[i] for i in range(nu)], xa[nx + 1:]))  # the input the vehicle sees
        f = ca.Function(f"f_elastic_{k}", [xa, v], [ca.vertcat(ph.f(x, u), 1.0, ca.SX.zeros(ns))])
        names = list(ph.state_names) + [f"clock_{k}"] + [f"slack_{k}_{j}" for j in range(ns)]
        lo, hi = ph.duration.bounds
        d_ref = max(hi, (refs or {}).get("duration", 0.0))
        soft_lo = any(lim.kind == "duration" and lim.side == "lower" for lim in lims)
        soft_hi = any(lim.kind == "duration" and lim.side == "upper" for lim in lims)
        # a duration bound made elastic is widened (its elastic row holds it); a hard one stays
        dur = Duration(min=max(lo / 4.0, 1e-3) if soft_lo else lo,
                       max=max(hi * 3.0, hi + 3.0 * d_ref) if soft_hi else hi,
                       guess=ph.duration.initial_guess) if soft_lo or soft_hi else ph.duration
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
        xs_k, us_k = ph.x_scale(), ph.u_scale()
        for lim in lims:  # a signal whose bound may move is scaled by the yardstick of the move
            if lim.kind == "input":
                for n in lim.names:
                    q.u_scale_user[n] = max(float(us_k[ph.input_names.index(n)]), lim.ref)
            elif lim.kind == "state":
                for n in lim.names:
                    q.x_scale_user[n] = max(float(xs_k[ph.state_names.index(n)]), lim.ref)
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
            return ca.Function(fun.name() + "_e", [xa, v], [fun(x, u)])

        for c in ph.path:
            q.add_path_constraint(c.name, wrap(c.fun), c.lb, c.ub, c.scale, c.labels)
        for c in ph.boundary:
            q.add_boundary_constraint(c.name, c.where, wrap(c.fun), c.lb, c.ub, c.scale, c.labels)
        penalty = 0
        for j, lim in enumerate(lims):
            s = xa[nx + 1 + j]
            sign = 1.0 if lim.side == "lower" else -1.0
            if lim.kind == "input":
                # no row: the NLP's input is the mapped one (``_input_map``), whose own bounds and
                # Bernstein hull rows stay the original ones, so the vehicle's input keeps inside
                # the bound moved by the slack between the nodes too, as the original problem's does
                idx = [ph.input_names.index(n) for n in lim.names]
                orig_lo, orig_hi = ph.u_lb[idx], ph.u_ub[idx]
                span = np.where(np.isfinite(orig_hi - orig_lo), orig_hi - orig_lo, 0.0)
                wide = np.maximum(np.maximum(np.abs(lim.bounds), span), lim.ref)
                if lim.side == "lower":
                    soft = lim.bounds - wide
                    soft = np.where(lim.bounds >= 0, np.maximum(soft, 0.0), soft)  # keep the sign (rotor speeds)
                    q.x_ub[nx + 1 + j] = float(np.max(lim.bounds - soft))
                else:
                    soft = lim.bounds + wide
                    soft = np.where(lim.bounds <= 0, np.minimum(soft, 0.0), soft)
                    q.x_ub[nx + 1 + j] = float(np.max(soft - lim.bounds))
            elif lim.kind == "state":
                arr_names = ph.state_names
                idx = [arr_names.index(n) for n in lim.names]
                sig = x
                lb_h, ub_h = q.x_lb, q.x_ub
                orig_lo, orig_hi = ph.x_lb[idx], ph.x_ub[idx]
                span = np.where(np.isfinite(orig_hi - orig_lo), orig_hi - orig_lo, 0.0)
                wide = 1.0 * np.maximum(np.maximum(np.abs(lim.bounds), span), lim.ref)
                if lim.side == "lower":
                    soft = lim.bounds - wide
                    soft = np.where(lim.bounds >= 0, np.maximum(soft, 0.0), soft)  # keep the sign (rotor speeds)
                    soft = np.maximum(soft, np.minimum(-_SOFT_CAP.get(lim.group, np.inf), lim.bounds))
                    lb_h[idx] = np.minimum(orig_lo, soft)  # softened, far bound kept finite
                    q.x_ub[nx + 1 + j] = float(np.max(lim.bounds - soft))
                else:
                    soft = lim.bounds + wide
                    soft = np.where(lim.bounds <= 0, np.minimum(soft, 0.0), soft)
                    soft = np.minimum(soft, np.maximum(_SOFT_CAP.get(lim.group, np.inf), lim.bounds))
                    ub_h[idx] = np.maximum(orig_hi, soft)
                    q.x_ub[nx + 1 + j] = float(np.max(soft - lim.bounds))
                expr = ca.vertcat(*[sign * sig[i] + s for i in idx])
                q.add_path_constraint(f"elastic_{lim.kind}_{lim.group}_{lim.side}",
                                      ca.Function(f"el_{k}_{j}", [xa, v], [expr]),
                                      lb=sign * lim.bounds, scale=lim.ref, labels=list(lim.names))
            elif lim.kind == "final":
                i = ph.state_names.index(lim.names[0])
                (q.xf_lb if lim.side == "lower" else q.xf_ub)[i] = -np.inf if lim.side == "lower" else np.inf
                q.add_boundary_constraint(f"elastic_final_{lim.group}_{lim.side}", "end",
                                          ca.Function(f"el_{k}_{j}", [xa, v], [sign * x[i] + s]),
                                          lb=sign * lim.bounds, scale=lim.ref, labels=[lim.names[0]])
            else:  # duration via the phase clock
                q.add_boundary_constraint(f"elastic_duration_{lim.side}", "end",
                                          ca.Function(f"el_{k}_{j}", [xa, v], [sign * xa[nx] + s]),
                                          lb=sign * lim.bounds, scale=lim.ref, labels=["T"])
            penalty = penalty + (target_weight if lim.kind == "final" else 1.0) * s / lim.ref
        for t in ph.lagrange:
            q.add_lagrange(t.name, wrap(t.fun), objective_weight * t.weight)
        for w, idx in ph.smoothness:
            q.add_control_smoothness(objective_weight * w, [ph.input_names[i] for i in idx])
        if ns:
            ocp.add_mayer(f"slacks_{k}", ca.Function(f"pen_{k}", [xa, v], [penalty]), [(k, "end")], weight=1.0)
    for m in problem.mayer:
        if m.fun is None:
            ocp.minimize_time(objective_weight * m.weight, phases=[m.refs[0][0]])
    ocp.input_maps = maps  # type: ignore[attr-defined]
    return ocp, limits


def _input_map(ph: Phase, lims: list[Limit]) -> list[tuple[float, float, int | None, int | None]]:
    """Per input of ``ph``: ``(lb, ub, j_lo, j_hi)``, its bounds and the slots of the slacks of its
    elastic lower and upper limit (``None``: hard) for :func:`_map_inputs`."""
    out = []
    for i, n in enumerate(ph.input_names):
        j_lo = j_hi = None
        for j, lim in enumerate(lims):
            if lim.kind == "input" and n in lim.names:
                if lim.side == "lower":
                    j_lo = j
                else:
                    j_hi = j
        out.append((float(ph.u_lb[i]), float(ph.u_ub[i]), j_lo, j_hi))
    return out


def _map_inputs(umap, v, s, inverse: bool = False) -> list:
    """The input the vehicle sees from the NLP's input ``v`` (per input, symbolic or arrays) and the
    slacks ``s`` (indexable by slot); ``inverse``: ``v`` from the vehicle's input.

    An input with an elastic bound is stretched affinely, ``[lb, ub]`` onto ``[lb - s_lo, ub + s_hi]``
    (a hard side's slack is 0, so that side stays where it is); with only one finite bound it is
    shifted by the slack (``u = v + s_hi``, ``v <= ub``).
    The NLP bounds ``v`` (nodes and Bernstein coefficients) by the original ``[lb, ub]``; a map that
    is affine in ``v`` maps the coefficients of ``v``'s polynomial onto those of ``u``'s (the basis
    sums to one), so ``u`` is held inside the moved bounds between the nodes as well."""
    out = []
    for vi, (lb, ub, j_lo, j_hi) in zip(v, umap):
        s_lo = 0.0 if j_lo is None else s[j_lo]
        s_hi = 0.0 if j_hi is None else s[j_hi]
        if j_lo is None and j_hi is None:
            out.append(vi)
        elif not (math.isfinite(lb) and math.isfinite(ub) and ub - lb > 0.0):  # the other side unbounded
            out.append(vi - s_hi + s_lo if inverse else vi + s_hi - s_lo)
        elif inverse:
            out.append(lb + (vi - lb + s_lo) * (ub - lb) / (ub - lb + s_lo + s_hi))
        else:
            out.append(lb - s_lo + (vi - lb) * (ub - lb + s_lo + s_hi) / (ub - lb))
    return out


def _nodes_map(ocp: OcpProblem, problem: OcpProblem, nodes: list[tuple[float, np.ndarray, np.ndarray]],
               inverse: bool = False) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Node values of the relaxed NLP (NLP inputs ``v``) -> the vehicle's inputs ``u`` (or back with
    ``inverse``), with each node's slack values."""
    out = []
    for k, ((T, X, U), ph) in enumerate(zip(nodes, problem.phases)):
        S = X[ph.nx + 1:]
        if S.shape[1] != U.shape[1]:  # slacks are constant along the phase: any node's value
            S = np.repeat(S[:, -1:], U.shape[1], axis=1)
        U2 = np.vstack(_map_inputs(ocp.input_maps[k], list(U), S, inverse))
        out.append((T, X, U2))
    return out


def _elastic_guess(tr, problem: OcpProblem, limits: list[Limit], guess) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Initial point of the relaxed NLP (unscaled node values per phase): the original trajectory
    (``guess``, a Solution, else the interpolated guess), each phase clock running from 0, and every
    slack just large enough that the starting point satisfies its elastic row."""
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
    for k, ((T, X, U), ph, lay) in enumerate(zip(base, problem.phases, tr.layouts)):
        nx = ph.nx
        T, X[:nx], U = orig[k][0], orig[k][1], orig[k][2]
        X[nx] = tr.method.node_tau(lay.fractions, "x") * T
        out.append((T, X, U))
    return _nodes_map(tr.problem, problem, _cover_slacks(problem, limits, out), inverse=True)


def _cover_slacks(problem: OcpProblem, limits: list[Limit], nodes: list[tuple[float, np.ndarray, np.ndarray]],
                  margin: float = 1.01) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Set every slack of ``nodes`` (unscaled node values of the relaxed NLP) to the least value
    that covers its limit's violation by the trajectory (times ``margin``); the slack rows hold."""
    by_phase: dict[int, list[Limit]] = {}
    for lim in limits:
        by_phase.setdefault(lim.phase, []).append(lim)
    out = []
    for k, ((T, X, U), ph) in enumerate(zip(nodes, problem.phases)):
        X, U = X.copy(), U.copy()
        nx = ph.nx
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
                t_end = float(X[nx, -1]) if X.shape[0] > nx else T
                viol = np.array([lim.bounds[0] - t_end if lim.side == "lower" else t_end - lim.bounds[0]])
            X[nx + 1 + j] = max(float(np.max(viol)), 0.0) * margin + 1e-6 * lim.ref
        out.append((T, X, U))
    return out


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
                      ipopt_options: dict[str, Any] | None = None, soften_first: bool | str = "auto",
                      verify: bool = True, verify_margin: float = 0.02,
                      verify_margins: tuple[float, ...] | None = None, verify_at: dict[str, Any] | None = None,
                      verify_budget_s: float | None = None, verify_cpu_deadline: float | None = None,
                      verify_first_refinements: int | None = None, elastic_min_s: float = 0.0,
                      hard: Callable[[Limit], bool] | None = None, fallback: bool = True,
                      bracket: bool = True, wall_deadline: float | None = None,
                      wall_tail: dict[str, float] | None = None, resume_predicted: bool = False,
                      from_below: bool = True) -> dict[str, Any]:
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
    ipopt_options
        IPOPT options of the relaxed solves (default: print level 0 and ``max_iter``).
    soften_first
        ``"auto"``: solve the relaxed problem from the guess, and only if that does not converge,
        first with every elastic limit held at its softened value, then the relaxed problem from
        that solution; ``True``/``False``: always/never the softened stage.
    verify
        Re-solve the original problem (hard limits) on the same coarse mesh with each named limit
        moved ``1 + verify_margin`` times its slack, from the relaxed trajectory; the result is
        ``verification`` (``solves``, ``ipopt_status``, ``iterations``) and part of the text.
    verify_margin
        The relative margin of that check.
    verify_margins
        Several margins, tried in turn until one solves (a bracket upwards); the verdict then
        states the values with the margin that solved, as ``required`` (``estimate``: the elastic
        value). If none solves, the values are stated as lower bounds, not confirmed.
    verify_at
        Where the check solves: ``None``, the coarse mesh of the diagnosis (IPOPT converged counts);
        or the settings of the user's own solve, ``method``, ``meshes`` (``None``: the problem's
        mesh), ``refine``, ``max_refinements``, ``resim_tol`` (status ``solved`` counts).
    verify_budget_s
        CPU seconds of the diagnosis after which no further margin is tried (``None``: no limit).
    verify_cpu_deadline
        A deadline on the process' CPU clock (a ``time.process_time()`` value) after which no
        further margin is tried either: the failed solve before the diagnosis counts, so that a
        whole run ends within a wall-time target. The relaxed solves stop there too (see
        ``elastic_min_s``; the verdict is then ``failed`` with ``out_of_time``), and it is returned
        as ``cpu_deadline`` for the solve resumed after a ``no_limit`` verdict.
    elastic_min_s
        CPU seconds from the start of the diagnosis the relaxed solves may always take, even past
        ``verify_cpu_deadline`` (the verdict comes from them; a failed solve before the diagnosis
        that took most of the run's budget must not leave none): their deadline is the later of the
        two.
    verify_first_refinements
        ``None`` (default): a check that converges at ``verify_at`` keeps its margin and refines as
        ``verify_at`` says. An integer: every margin but the last refines at most this many times,
        and one that converges without reaching the re-simulation tolerance passes on to the next
        margin (for a value at the edge of feasibility that refines slowly).
    hard
        ``hard(limit) -> bool``: limits that stay hard in the first attempt (e.g. the vehicle's own
        limits, :func:`maneuver_user_limits`).
    fallback
        If the first attempt (with ``hard`` or without ``"final"`` in ``kinds``) fails, retry with
        every limit elastic, the end targets included.
    bracket
        When the check at ``verify_at`` solved and every named limit moves by at most
        :data:`NEAR_THRESHOLD`: solve the problem as written from the checked solution, and if that
        does not solve, bisect the move between the written and the checked value
        (:func:`_bracket`; ``bracket`` in the result, and the least value that solved is stated). A
        solve as written makes the status ``"solved_as_written"`` (``as_written``: the solution).
    wall_deadline
        A hard deadline on the wall clock (a ``time.perf_counter()`` value: for ``tjff-ocp solve``
        :data:`RUN_WALL_S` after the command's start) for every stage of the diagnosis: the relaxed
        solves (whatever ``elastic_min_s``), the checks at ``verify_at`` and on the coarse mesh, the
        bracket (whatever its :data:`BRACKET_MIN_S`; with less than :data:`BRACKET_SKIP_S` left it
        does not start, ``bracket["skipped"]``), and, through ``wall_deadline`` in the result, the
        solve :func:`~tjff_ocp.ocp.solve.solve` resumes after a ``no_limit`` verdict. No solve
        starts, or runs, past it; ``wall_cut`` in the result names the stages it cut
        (``"elastic"``, ``"check"``, ``"coarse"``, ``"bracket"``, ``"resumed"``). A cut stage ends
        with a hedged verdict: a cut relaxed solve gives no verdict (``failed``, ``out_of_time``), a
        cut check states lower bounds, not confirmed, a cut bracket or resumed solve never ends
        "infeasible as written" or solved (``None``: no wall deadline).
    wall_tail
        The run's end, kept clear of what follows the diagnosis: ``{"end", "t", "cpu", "tail_cpu_s"}``
        (a ``time.perf_counter()`` value the run should end by, the wall and CPU clocks when the run's
        solve started, the CPU seconds of the run after the diagnosis' deadline). The wall deadline
        becomes the earlier of ``wall_deadline`` and ``end`` less ``tail_cpu_s`` times the load the
        run has seen since ``t`` (wall over CPU seconds, at least 1): on a machine shared 12-17 deep
        the ~1.2 s of CPU after the deadline (the stopped iteration, re-simulation, the outputs) took
        3-4 s of wall time (``wall_reserve_s`` in the result; ``None``: ``wall_deadline`` as given).
    resume_predicted
        After a ``no_limit`` verdict with ``verify_at``: ``resume_meshes`` in the result, the meshes
        sized from the elastic trajectory's re-simulation (as after a pre-solve), on which
        :func:`~tjff_ocp.ocp.solve.solve` then resumes (``False``: it resumes on its current mesh).
        ``elastic_resim`` (that trajectory's re-simulation error per phase and the predicted
        intervals) is in the result after a ``no_limit`` verdict either way.
    from_below
        After a ``no_limit`` verdict with ``verify_at`` whose coarse trajectory is no motion of the vehicle
        (it re-simulates at :data:`NO_EVIDENCE_RESIM` or more): a continuation from a tightened start
        (:func:`_from_below`): the relaxed problem solved with the symmetric input limits (tilt rates) that
        trajectory rides held at :data:`FROM_BELOW_FRACTION` of their values, then as written from that
        solution. If that names a limit, its verdict (checked as any other) is the result, with
        ``from_below`` saying how it was found; otherwise ``from_below`` records the attempt and the
        ``no_limit`` verdict stands. Within the run's deadlines (``False``: no continuation).

    Returns
    -------
    dict
        ``status`` (``"diagnosed"``: limits found; ``"no_limit"``: the relaxed problem needs no
        slack, so the failure is numerical or in a hard rule; ``"failed"``: the relaxed solve
        itself did not converge; ``"solved_as_written"``: see ``bracket``), ``limits`` (the ones that must move: ``key``, ``text``,
        ``current``, ``required``, ``phase``), ``stages`` (each relaxed solve), ``verification``,
        ``time_s``, ``iterations``.
    """
    from tjff_ocp.ocp.solve import CONVERGED, _phase_solutions
    from tjff_ocp.ocp.transcription import transcribe

    t0, c0 = time.perf_counter(), time.process_time()
    wall_reserve = None
    if wall_tail is not None and wall_deadline is not None:  # the time after the deadline, at this load
        load = max((t0 - float(wall_tail["t"])) / max(c0 - float(wall_tail["cpu"]), 0.2), 1.0)
        wall_reserve = min(load, WALL_LOAD_CAP) * float(wall_tail["tail_cpu_s"])
        wall_deadline = min(wall_deadline, float(wall_tail["end"]) - wall_reserve)
    if fallback and (hard is not None or "final" not in kinds):
        first = elastic_diagnosis(problem, method, intervals=intervals, guess=guess, refs=refs, kinds=kinds,
                                  target_weight=target_weight, namer=namer, max_iter=max_iter,
                                  objective_weight=objective_weight, threshold=threshold,
                                  ipopt_options=ipopt_options, soften_first=soften_first, verify=verify,
                                  verify_margin=verify_margin, verify_margins=verify_margins, verify_at=verify_at,
                                  verify_budget_s=verify_budget_s, verify_cpu_deadline=verify_cpu_deadline,
                                  verify_first_refinements=verify_first_refinements, elastic_min_s=elastic_min_s,
                                  hard=hard, fallback=False, bracket=bracket, wall_deadline=wall_deadline,
                                  resume_predicted=resume_predicted, from_below=from_below)
        if wall_reserve is not None:
            first["wall_reserve_s"] = wall_reserve
        if first["status"] != "failed" or first.get("out_of_time"):
            return first  # a verdict, or no time left for a second attempt
        # the limits the user wrote cannot explain it (or the relaxed solve failed): every limit,
        # the vehicle's and the end targets too
        wide = tuple(dict.fromkeys(tuple(kinds) + ("input", "state", "final", "duration")))
        second = elastic_diagnosis(problem, method, intervals=intervals, guess=guess, refs=refs, kinds=wide,
                                   target_weight=target_weight, namer=namer, max_iter=max_iter,
                                   objective_weight=objective_weight, threshold=threshold,
                                   ipopt_options=ipopt_options, soften_first=soften_first, verify=verify,
                                   verify_margin=verify_margin, verify_margins=verify_margins, verify_at=verify_at,
                                   verify_budget_s=None if verify_budget_s is None else
                                   max(verify_budget_s - (time.process_time() - c0), 0.0),
                                   verify_cpu_deadline=verify_cpu_deadline,
                                   verify_first_refinements=verify_first_refinements,
                                   elastic_min_s=max(elastic_min_s - (time.process_time() - c0), 0.0),
                                   hard=None, fallback=False, bracket=bracket, wall_deadline=wall_deadline,
                                   resume_predicted=resume_predicted, from_below=from_below)
        second["stages"] = first["stages"] + second["stages"]
        second["iterations"] += first["iterations"]
        second["time_s"] += first["time_s"]
        second["fallback"] = "every limit (the vehicle's and the end targets too)"
        if wall_reserve is not None:
            second["wall_reserve_s"] = wall_reserve
        return second
    if wall_deadline is not None and time.perf_counter() >= wall_deadline:
        # no wall time left for the relaxed solve: no verdict (building it would cost seconds more)
        text = _text("failed", [], None, True, wall=True)
        none = {"status": "failed", "ipopt_status": "not run (time budget)", "solution": None, "iterations": 0,
                "stages": [], "intervals_per_phase": intervals, "limits": [], "out_of_time": True,
                "cpu_deadline": verify_cpu_deadline, "wall_deadline": wall_deadline, "wall_cut": ["elastic"],
                "wall_left_s": wall_deadline - time.perf_counter(), "time_s": time.perf_counter() - t0,
                "text": text, **({} if wall_reserve is None else {"wall_reserve_s": wall_reserve})}
        hedge_text(none, wall_tail)
        return none
    ocp, limits = _elastic_problem(problem, objective_weight, refs, kinds, target_weight, hard)
    method = method or Radau(N=intervals, degree=3)
    meshes = [np.full(intervals, 1.0 / intervals) for _ in ocp.phases]
    tr = transcribe(ocp, method, meshes, cache=True)
    slack_cols = _slack_columns(ocp, problem, limits)
    opts = {"print_level": 0, "max_iter": max_iter}
    opts.update(ipopt_options or {})
    stages: list[dict[str, Any]] = []
    first_nodes = _elastic_guess(tr, problem, limits, guess)
    elastic_deadline = None if verify_cpu_deadline is None else max(verify_cpu_deadline, c0 + elastic_min_s)
    wall_cut: list[str] = []
    # the relaxed solves stop at the run's CPU deadline too (but always get elastic_min_s of CPU), and
    # at its hard wall deadline whatever elastic_min_s
    with CpuDeadline(elastic_deadline, wall_deadline) as clock:
        res, st = _elastic_stages(tr, ocp, problem, limits, slack_cols, opts, first_nodes, soften_first, stages,
                                  clock)
    out_of_time = clock.hit and st["status"] not in CONVERGED
    if out_of_time and _wall_passed(wall_deadline):
        wall_cut.append("elastic")
    status_ipopt = st["status"] + (" (time budget)" if out_of_time else "")
    w = np.array(res["x"]).ravel()
    phases = _phase_solutions(tr, w)
    moved: list[Limit] = []
    for lim in limits:
        ps = phases[lim.phase]
        lim.slack = float(np.max(ps.x[slack_cols[lim.phase][_slot(limits, lim)]]))
        if lim.slack > threshold * lim.ref:
            moved.append(lim)
    out_limits = _named(problem, moved, 0.0, namer)
    converged = status_ipopt in CONVERGED
    status = "diagnosed" if out_limits and converged else "failed" if not converged else "no_limit"
    at_stop = [] if converged else out_limits
    if not converged:  # the slacks of an iterate that did not converge name no limit (``slacks_at_stop``: what they were)
        out_limits = []
    orig = _original_solution(problem, phases, ocp.input_maps)
    out: dict[str, Any] = {"status": status, "ipopt_status": status_ipopt, "solution": orig,
                           "iterations": sum(s["iterations"] for s in stages), "stages": stages,
                           "intervals_per_phase": intervals, "limits": out_limits}
    if out_of_time:
        out["out_of_time"] = True
    if at_stop:
        out["slacks_at_stop"] = [{k: d[k] for k in ("key", "current", "required", "unit") if k in d} for d in at_stop]
        out["violation_at_stop"] = float(st.get("inf", math.nan))  # the relaxed problem's own, at that iterate
    if verify_cpu_deadline is not None:
        out["cpu_deadline"] = verify_cpu_deadline
    if wall_deadline is not None:
        out["wall_deadline"] = wall_deadline  # the resumed solve after a no_limit verdict ends there too
        out["wall_cut"] = wall_cut
        if wall_reserve is not None:
            out["wall_reserve_s"] = wall_reserve
    if status == "no_limit" and verify_at is not None and not _wall_passed(wall_deadline):
        # how far the coarse feasible trajectory is from one that can be flown: its re-simulation
        # error, and the mesh it predicts for the file's tolerance (a second or less)
        try:
            out["elastic_resim"], meshes_r = _elastic_resim(problem, orig, verify_at)
            if resume_predicted:
                out["resume_meshes"] = meshes_r
        except (RuntimeError, ValueError) as exc:  # the verdict stands without it
            out["elastic_resim"] = {"error": f"not run ({type(exc).__name__})"}
    errs_r = (out.get("elastic_resim") or {}).get("resim_error_per_phase") or []
    if from_below and status == "no_limit" and verify_at is not None and errs_r and max(errs_r) >= NO_EVIDENCE_RESIM:
        # no evidence either way: the coarse mesh admits a motion the vehicle cannot fly; a continuation
        # from a tightened start may find the limit it hides (the dive near its tilt-rate threshold)
        fb = _from_below(problem, out, limits, dict(
            method=method, intervals=intervals, guess=guess, refs=refs, kinds=kinds, target_weight=target_weight,
            namer=namer, max_iter=max_iter, objective_weight=objective_weight, threshold=threshold,
            ipopt_options=ipopt_options, soften_first=soften_first, verify=verify, verify_margin=verify_margin,
            verify_margins=verify_margins, verify_at=verify_at, verify_budget_s=verify_budget_s,
            verify_cpu_deadline=verify_cpu_deadline, verify_first_refinements=verify_first_refinements,
            hard=hard, fallback=False, bracket=bracket, wall_deadline=wall_deadline,
            resume_predicted=resume_predicted, from_below=False))
        if fb is not None:
            fb["time_s"] = time.perf_counter() - t0
            hedge_text(fb, wall_tail)
            return fb
    if verify and status == "diagnosed":
        margins = tuple(verify_margins) if verify_margins else (verify_margin,)
        if verify_at is None:  # the coarse mesh of the diagnosis
            at = {"method": method, "meshes": meshes, "refine": False, "mesh": "coarse"}
        else:
            at = {"refine": True, **verify_at, "mesh": "shipped",
                  "coarse": {"method": method, "meshes": meshes, "refine": False}}
        try:
            out["verification"] = _verify(problem, moved, orig, opts, margins, at, verify_budget_s, c0,
                                          verify_cpu_deadline, verify_first_refinements,
                                          wall_deadline=wall_deadline)
        except (RuntimeError, ValueError) as exc:  # the verdict stands; say the check could not run
            out["verification"] = {"solves": False, "ipopt_status": f"not run ({type(exc).__name__}: "
                                                                    f"{str(exc).strip()[:80]})",
                                   "iterations": 0, "margin": margins[0], "mesh": at["mesh"], "tried": []}
        ver = out["verification"]
        wall_cut += ver.get("wall_cut", [])
        # the values the verdict states: the least ones the check confirmed (the elastic estimate
        # when its first margin solved, a raised value when only a larger margin did); when none
        # did, the elastic estimate, stated as a lower bound
        estimate = {(d["phase"], d["key"]): d["required"] for d in out_limits}
        if ver["solves"] or ver.get("converges"):
            out_limits = _named(problem, moved, ver["margin"] if ver["solves"] else ver["converges_margin"], namer)
        for d in out_limits:
            d["estimate"] = estimate.get((d["phase"], d["key"]), d["required"])
            d["verified"] = bool(ver["solves"])  # the maneuver solves with this value at the file's mesh
            d["feasible_at_file_mesh"] = bool(ver["solves"] or ver.get("converges"))
        out["limits"] = out_limits
        sol_ok = ver.pop("_solution", None)
        if bracket and sol_ok is not None and verify_at is not None and _moves(out_limits) <= NEAR_THRESHOLD:
            # near the threshold the positive slack is a local result: solve the file as written from
            # the confirmed neighbour, then bisect between the written value and the confirmed one
            # (from the check that solved, or that converged at the file's mesh when its refinement was
            # cut by the deadline: a point of the neighbouring problem all the same)
            br = _bracket(problem, moved, sol_ok, ver["margin"] if ver["solves"] else ver["converges_margin"], opts,
                          at, verify_cpu_deadline, wall_deadline)
            sol_w = br.pop("solution_as_written", None)
            out["bracket"] = br
            if br.get("out_of_time") and _wall_passed(wall_deadline, BRACKET_SKIP_S):
                wall_cut.append("bracket")
            if sol_w is not None:
                out["status"] = status = "solved_as_written"
                out["as_written"] = sol_w
            elif any(st["solves"] for st in br["steps"]):  # a value nearer the written one solves
                estimate = {(d["phase"], d["key"]): d.get("estimate", d["required"]) for d in out_limits}
                out_limits = _named(problem, moved, br["upper_margin"], namer)
                for d in out_limits:
                    d["estimate"] = estimate.get((d["phase"], d["key"]), d["required"])
                    d["verified"] = d["feasible_at_file_mesh"] = True
                out["limits"] = out_limits
            if sol_w is None:
                below = _named(problem, moved, br["lower_margin"], namer)
                out["bracket"]["below"] = [{"key": d["key"], "value": d["required"]} for d in below]
    out["time_s"] = time.perf_counter() - t0
    if wall_deadline is not None:
        out["wall_left_s"] = wall_deadline - time.perf_counter()
    out["text"] = _near_threshold(status, out_limits, _text(status, out_limits, out.get("verification"), out_of_time,
                                                              "elastic" in wall_cut))
    if "bracket" in out:
        out["text"] = _bracket_text(out["bracket"], out["text"], out_limits)
    hedge_text(out, wall_tail)  # what a cut stage left unchecked
    return out


#: the fraction of their values at which :func:`_from_below` holds the limits a no-evidence coarse trajectory rides
FROM_BELOW_FRACTION: float = 0.3

#: a limit counts as ridden when one of its signals is within 1e-3 of the bound on at least this fraction of
#: the phase's control nodes
FROM_BELOW_RIDDEN: float = 0.3

#: CPU seconds the continuation's relaxed solves may always take past the run's CPU deadline (its wall
#: deadline still ends them): the tightened solve of the dive at 3.47 deg/s took 196 iterations, the one
#: as written from it 33 (6.1 and 1.3 s of CPU on the shared machine, s14-diag9)
FROM_BELOW_MIN_S: float = 6.0

#: CPU seconds the check of a limit the continuation names may take past the run's CPU deadline (IPOPT
#: converged after 83 iterations at the dive's 15/15/15 intervals with the corpus' 3.85 deg/s)
FROM_BELOW_CHECK_S: float = 12.0

#: wall seconds the continuation needs left before the run's wall deadline to start
FROM_BELOW_SKIP_S: float = 4.0


def _ridden(problem: OcpProblem, sol: Any, limits: list[Limit]) -> list[Limit]:
    """The symmetric input limits (``-r <= u <= r``, the tilt rates) that ``sol`` rides: a signal within 1e-3
    of the bound on at least :data:`FROM_BELOW_RIDDEN` of the phase's control nodes (either side)."""
    out: list[Limit] = []
    by = {(lim.phase, lim.group, lim.side): lim for lim in limits if lim.kind == "input"}
    for (k, g, side), lim in by.items():
        if side != "upper" or (k, g, "lower") not in by:
            continue
        lo = by[(k, g, "lower")]
        if lo.names != lim.names or not np.allclose(-lo.bounds, lim.bounds) or np.any(lim.bounds <= 0.0):
            continue
        ph = problem.phases[k]
        u = np.asarray(sol.phases[k].u, float)
        frac = max(float(np.mean(np.abs(u[ph.input_names.index(n)]) >= (1.0 - 1e-3) * b))
                   for n, b in zip(lim.names, lim.bounds))
        if frac >= FROM_BELOW_RIDDEN:
            out += [lo, lim]
    return out


def _from_below(problem: OcpProblem, out: dict[str, Any], limits: list[Limit],
                kw: dict[str, Any]) -> dict[str, Any] | None:
    """The continuation of :func:`elastic_diagnosis` after a ``no_limit`` verdict without evidence (``out``):
    the relaxed problem solved with the ridden symmetric input limits (:func:`_ridden`) held at
    :data:`FROM_BELOW_FRACTION` of their values (they then need a slack: a start on the honest side of the
    threshold), then as written from that solution (``kw``: the diagnosis' arguments; its check, bracket and
    deadlines as usual). Returns that second diagnosis when it names a limit (``from_below`` in it: how it was
    found, ``stages`` and ``iterations`` of all three relaxed solves), else ``None`` with ``out["from_below"]``
    recording the attempt. Not started with less than :data:`FROM_BELOW_SKIP_S` of wall time left."""
    ridden = _ridden(problem, out["solution"], limits)
    rec: dict[str, Any] = {"fraction": FROM_BELOW_FRACTION,
                           "limits": sorted({f"phase {problem.phases[lim.phase].name!r}: {lim.group}" for lim in ridden})}
    out["from_below"] = rec
    if not ridden:
        rec["status"] = "not run (no ridden limit)"
        return None
    if _wall_passed(kw.get("wall_deadline"), FROM_BELOW_SKIP_S):
        rec["status"] = "not run (time budget)"
        return None
    saved = [(ph.u_lb.copy(), ph.u_ub.copy()) for ph in problem.phases]
    c_start = time.process_time()
    try:
        for lim in ridden:
            ph = problem.phases[lim.phase]
            idx = [ph.input_names.index(n) for n in lim.names]
            (ph.u_lb if lim.side == "lower" else ph.u_ub)[idx] = lim.bounds * FROM_BELOW_FRACTION
        tight = elastic_diagnosis(problem, **{**kw, "verify": False, "bracket": False, "elastic_min_s": FROM_BELOW_MIN_S})
    finally:
        for ph, (lb, ub) in zip(problem.phases, saved):
            ph.u_lb[:], ph.u_ub[:] = lb, ub
    rec["tightened"] = {"status": tight["status"], "iterations": tight["iterations"],
                        "limits": [{k: d[k] for k in ("key", "current", "required") if k in d} for d in tight["limits"]]}
    if tight["status"] != "diagnosed" or tight.get("solution") is None:
        rec["status"] = f"tightened relaxed solve {tight['status']}"
        return None
    spent = time.process_time() - c_start
    # the check of what it names gets FROM_BELOW_CHECK_S of CPU past the run's CPU deadline (the wall deadline
    # still ends it): the first relaxed solve and the continuation have used the run's CPU budget by then
    cpu_dl = kw.get("verify_cpu_deadline")
    if cpu_dl is not None:
        cpu_dl = max(float(cpu_dl), time.process_time() + FROM_BELOW_CHECK_S)
    second = elastic_diagnosis(problem, **{**kw, "guess": tight["solution"], "verify_cpu_deadline": cpu_dl,
                                           "elastic_min_s": max(FROM_BELOW_MIN_S - spent, 2.0)})
    rec["status"] = f"as written from it: {second['status']}"
    rec["as_written"] = {"status": second["status"], "iterations": second["iterations"]}
    errs = (out.get("elastic_resim") or {}).get("resim_error_per_phase") or []
    if second["status"] not in ("diagnosed", "solved_as_written"):
        errs2 = (second.get("elastic_resim") or {}).get("resim_error_per_phase") or []
        if second["status"] == "no_limit" and errs2 and errs and max(errs2) < max(errs):
            # no limit needed either, from a trajectory nearer one that can be flown: the solve resumes from it
            rec["resumes_from_it"] = True
            out["solution"] = second["solution"]  # (out["elastic_resim"] stays the first relaxed solve's)
            if "resume_meshes" in second:
                out["resume_meshes"] = second["resume_meshes"]
        rec["elastic_resim"] = errs2
        return None
    second["from_below"] = rec
    second["stages"] = (out["stages"] + [dict(st, stage="tightened " + st["stage"]) for st in tight["stages"]] +
                        second["stages"])
    second["iterations"] += out["iterations"] + tight["iterations"]
    second["first_relaxed"] = {"status": "no_limit", "iterations": out["iterations"], "elastic_resim": out.get("elastic_resim")}
    text = str(second["text"]).split(_HEDGE_SEP)[0]
    second["text"] = (text + f" (found by continuation: the relaxed solve as written needed no limit moved, but on its "
                      f"coarse mesh that trajectory re-simulates at {max(errs):.1e}, no motion of the vehicle; solved "
                      f"first with the limits it rides ({', '.join(rec['limits'])}) held at {FROM_BELOW_FRACTION:g} x, "
                      "then as written from there, it needs the change above)")
    return second


#: IPOPT iterations per mesh of one solve of :func:`_bracket` (the water exit near its submerged
#: duration threshold, as written from the neighbour confirmed at 0.738 s: 91 + 23 iterations)
BRACKET_MAX_ITER = 150

#: CPU seconds the bracket may always take (past the run's deadline): a feasible spec near its
#: threshold is solved as written from the confirmed neighbour (the water exit at 0.664 s submerged:
#: ~100-115 iterations from the neighbour confirmed at 0.738 s, 10-12 s of CPU at ~100 ms per iteration,
#: more on a loaded machine: 12 s cut it after 81-99 iterations in 3 of 4 runs at load 7-15)
BRACKET_MIN_S = 15.0

#: bisection steps of the bracket after the written value (each from the nearest value that solved)
BRACKET_STEPS = 3

#: wall seconds before the run's hard wall deadline (``wall_deadline``) below which the bracket does
#: not start (a solve as written from the neighbour needs 50-115 iterations, 4-12 s: less is no try)
BRACKET_SKIP_S = 2.0


def _elastic_resim(problem: OcpProblem, orig: Any, at: dict[str, Any]) -> tuple[dict[str, Any], list[np.ndarray]]:
    """The elastic trajectory ``orig`` re-simulated (its error per phase) and the meshes it predicts
    for the tolerance of ``at`` (``verify_at``: the file's method, meshes and tolerance), as
    :func:`~tjff_ocp.ocp.presolve.predicted_meshes` sizes a first mesh from a pre-solve."""
    from tjff_ocp.ocp.presolve import predicted_meshes
    from tjff_ocp.ocp.transcription import _default_meshes

    tol = float(at.get("resim_tol", 1e-3))
    meshes0 = _default_meshes(problem, at["method"], at.get("meshes"))
    meshes, info = predicted_meshes(problem, meshes0, orig, tol, int(at.get("max_intervals", 400)))
    return ({"resim_error_per_phase": [float(e) for e in info.get("coarse_error", [])], "resim_tol": tol,
             "file_intervals": [int(m.size) for m in meshes0], "predicted_intervals": [int(m.size) for m in meshes],
             "predicted_error_per_phase": [float(e) for e in info.get("predicted_after", [])],
             "cpu_s": float(info.get("cpu_s", 0.0))}, meshes)


def _wall_passed(wall_deadline: float | None, within: float = 0.0) -> bool:
    """Whether the hard wall deadline (a ``time.perf_counter()`` value) has passed, or is less than
    ``within`` seconds away (``False`` without one)."""
    return wall_deadline is not None and time.perf_counter() >= wall_deadline - within


def _moves(limits: list[dict[str, Any]]) -> float:
    """The largest relative move of the named limits (``inf`` if one has no values)."""
    moves = [abs(d["required"] - d["current"]) / max(abs(d["current"]), 1e-9) for d in limits
             if "required" in d and "current" in d]
    return max(moves) if moves and len(moves) == len(limits) else math.inf


def _bracket(problem: OcpProblem, moved: list[Limit], sol_ok: Any, m_ok: float, opts: dict[str, Any],
             at: dict[str, Any], cpu_deadline: float | None, wall_deadline: float | None = None) -> dict[str, Any]:
    """Near the threshold: the file as written, solved from ``sol_ok`` (the solution the check
    confirmed with the limits moved by their slacks times ``1 + m_ok``), then bisection on the move
    between the written value (margin -1: no move) and the least one that solved, each solve started
    from the nearest value that solved, at the file's mesh and refinement (``at``), within
    :data:`BRACKET_MAX_ITER` iterations per mesh and the run's CPU deadline (but always
    :data:`BRACKET_MIN_S`), and never past ``wall_deadline`` (a ``time.perf_counter()`` value: the
    hard deadline of the whole run; with less than :data:`BRACKET_SKIP_S` left no solve starts).

    Returns ``steps`` (per solve: ``margin``, ``solves``, ``ipopt_status``, ``iterations``),
    ``lower_margin`` (the largest move that did not solve, -1: as written), ``upper_margin`` (the
    least that solved), ``out_of_time``, ``skipped`` (no solve started: ``wall_left_s`` was below
    :data:`BRACKET_SKIP_S`), and ``solution_as_written`` (a solved
    :class:`~tjff_ocp.ocp.solution.Solution` of the file as written, or absent)."""
    c0 = time.process_time()
    deadline = c0 + BRACKET_MIN_S if cpu_deadline is None else max(cpu_deadline, c0 + BRACKET_MIN_S)
    ipopt = {**opts, "max_iter": min(int(opts.get("max_iter", BRACKET_MAX_ITER)), BRACKET_MAX_ITER)}
    lo, hi, best = -1.0, float(m_ok), sol_ok
    steps: list[dict[str, Any]] = []
    out: dict[str, Any] = {}
    cut = False
    if wall_deadline is not None:
        out["wall_left_s"] = wall_left = wall_deadline - time.perf_counter()
        if wall_left < BRACKET_SKIP_S:  # no time for a solve as written: the hedged verdict stands
            out.update({"steps": steps, "lower_margin": lo, "upper_margin": hi, "out_of_time": True,
                        "skipped": True, "time_s": 0.0, "iterations": 0})
            return out
    with CpuDeadline(deadline, wall_deadline) as clock:
        m = -1.0
        while True:
            # on the mesh the nearest solved value ended on (refined for it: usually no refinement round)
            where = {**at, "attempt_only": True, "meshes": [np.asarray(p.fractions, float) for p in best.phases]}
            r = _verify(problem, moved, best, ipopt, (m,), where, None, c0)
            sol = r.pop("_solution", None)
            steps.append({k: r[k] for k in ("margin", "solves", "status", "ipopt_status", "iterations",
                                            "intervals_per_phase", "resim_error", "time_s")})
            if r["solves"]:
                hi, best = m, sol
                if m == -1.0:
                    out["solution_as_written"] = sol
                    break
            else:
                lo = m
            if clock.hit or len(steps) > BRACKET_STEPS or time.process_time() >= deadline:
                break
            if wall_deadline is not None and time.perf_counter() >= wall_deadline - BRACKET_SKIP_S:
                cut = True  # too little wall time left for another step
                break
            m = 0.5 * ((1.0 + lo) + (1.0 + hi)) - 1.0  # the middle of the move
    out.update({"steps": steps, "lower_margin": lo, "upper_margin": hi, "out_of_time": bool(clock.hit) or cut,
                "time_s": time.process_time() - c0, "iterations": sum(st["iterations"] for st in steps)})
    return out


def _bracket_text(br: dict[str, Any], text: str, limits: list[dict[str, Any]]) -> str:
    """The verdict's text with what the bracket of :func:`_bracket` established."""
    first = br["steps"][0] if br["steps"] else None
    if first is None:
        if br.get("skipped"):
            return (f"{text} [bracket: the file as written was not solved from the confirmed neighbour: "
                    f"{max(br.get('wall_left_s', 0.0), 0.0):.1f} s of the run's wall-time budget left]")
        return text
    if first["solves"]:
        return ("solved as written: near the threshold the elastic re-solve (a local method) asked for "
                + "; ".join(d["text"] for d in limits) + f", but the file as written solves ({first['iterations']} "
                "iterations, started from the solution with that value)")
    stopped = "User_Requested_Stop" in first["ipopt_status"] and br.get("out_of_time") and len(br["steps"]) == 1
    how = (f"the file as written, solved from the confirmed neighbour, was stopped at the time budget after "
           f"{first['iterations']} iterations" if stopped else
           f"the file as written did not solve from the confirmed neighbour ({first['ipopt_status']}, "
           f"{first['iterations']} iterations)")
    below = "; ".join(f"{d['key']} = {d['value']:.4g}" for d in br.get("below", []))
    mids = br["steps"][1:]
    if mids:
        how += "; bisection between the written and the confirmed value: " + ", ".join(
            f"moved {100 * (1.0 + st['margin']):.0f} % of the way {'solves' if st['solves'] else 'did not solve'}"
            for st in mids)
    if br["lower_margin"] > -1.0 and below:
        how += f"; the threshold lies between {below} (did not solve) and the stated value (solves)"
    if br.get("out_of_time") and not stopped:
        how += "; the bisection stopped at the time budget"
    return f"{text} [bracket: {how}]"


#: A diagnosis whose every named limit moves by at most this fraction of its value is "near the threshold":
#: the elastic re-solve is a local method, and there its positive slack does not prove infeasibility (the
#: borderline set: a water exit with 0.664 s submerged, told "at least 0.738 s", solves as written with a
#: longer solve; BENCHMARKS.md, the corpus of impossible maneuvers)
NEAR_THRESHOLD = 0.15


def _near_threshold(status: str, limits: list[dict[str, Any]], text: str) -> str:
    """The verdict's text, hedged when every named limit moves by at most :data:`NEAR_THRESHOLD`."""
    if status != "diagnosed" or not limits:
        return text
    moves = [abs(d["required"] - d["current"]) / max(abs(d["current"]), 1e-9) for d in limits
             if "required" in d and "current" in d]
    if len(moves) != len(limits) or max(moves) > NEAR_THRESHOLD:
        return text
    return text.replace(
        "infeasible as written", f"no feasible trajectory found as written, but NOT shown infeasible: the limits "
        f"below move by at most {100 * max(moves):.2g} %, near the threshold, where the elastic re-solve (a local "
        "method) cannot prove infeasibility; a longer solve (solver.ipopt.max_iter) may solve the file as written", 1)


def _elastic_stages(tr, ocp: OcpProblem, problem: OcpProblem, limits: list[Limit], slack_cols: dict[int, np.ndarray],
                    opts: dict[str, Any], first_nodes, soften_first: bool | str, stages: list[dict[str, Any]],
                    clock: "CpuDeadline") -> tuple[dict[str, Any], dict[str, Any]]:
    """The relaxed solves of :func:`elastic_diagnosis` (appended to ``stages``): the elastic problem
    from ``first_nodes`` and, with ``soften_first`` ``"auto"`` if that does not converge (and the
    deadline of ``clock`` has not passed), the softened stage, then the elastic one from there."""
    from tjff_ocp.ocp.solve import CONVERGED

    for soften in ([False, True] if soften_first == "auto" else [bool(soften_first)]):
        if stages and clock.hit:  # the run's deadline passed: no further stage
            break
        nodes = first_nodes
        opts2 = dict(opts)
        if soften:
            # stage 1: every elastic limit held at its softened value (the slacks fixed at their upper
            # bounds): a problem as easy as the shipped maneuvers, whose solution satisfies the physics;
            # stage 2 then only has to shrink the slacks from there
            saved = [q.x_lb.copy() for q in ocp.phases]
            try:
                for k, cols in slack_cols.items():
                    ocp.phases[k].x_lb[cols] = ocp.phases[k].x_ub[cols]
                res1, st1 = _run(tr, opts, nodes)
            finally:
                for q, lb in zip(ocp.phases, saved):
                    q.x_lb[:] = lb
            stages.append({"stage": "softened", "ipopt_status": st1["status"], "iterations": st1["iter"]})
            if clock.hit:
                break
            if st1["status"] in CONVERGED or st1["inf"] < 1e-4:
                nodes = _nodes_map(ocp, problem, tr.unpack(np.array(res1["x"]).ravel()))  # vehicle inputs
                nodes = _nodes_map(ocp, problem, _cover_slacks(problem, limits, nodes), inverse=True)
                for key, v in _FROM_FEASIBLE.items():
                    opts2.setdefault(key, v)
        res, st = _run(tr, opts2, nodes)
        stages.append({"stage": "elastic", "ipopt_status": st["status"], "iterations": st["iter"]})
        if st["status"] in CONVERGED:
            break
    return res, st


class CpuDeadline:
    """Context: every IPOPT solve of a transcription stops at its next iteration once the process'
    CPU clock (``time.process_time()``) passes ``deadline`` (``None``: no deadline of its own; an
    earlier one already set stays), or the wall clock (``time.perf_counter()``) passes ``wall``
    (the same rule). ``hit`` says whether a solve inside was stopped by a deadline
    (read live inside the context, kept after it)."""

    def __init__(self, deadline: float | None, wall: float | None = None):
        self.deadline = deadline
        self.wall = wall
        self._hit: bool | None = None

    @property
    def hit(self) -> bool:
        from tjff_ocp.ocp.transcription import _IterationRecorder

        return bool(_IterationRecorder.deadline_hit) if self._hit is None else self._hit

    def __enter__(self) -> "CpuDeadline":
        from tjff_ocp.ocp.transcription import _IterationRecorder

        self.saved = (_IterationRecorder.deadline, _IterationRecorder.deadline_hit)
        self.saved_wall = _IterationRecorder.wall_deadline
        if self.deadline is not None:
            old = _IterationRecorder.deadline
            _IterationRecorder.deadline = self.deadline if old is None else min(old, self.deadline)
        if self.wall is not None:
            old = _IterationRecorder.wall_deadline
            _IterationRecorder.wall_deadline = self.wall if old is None else min(old, self.wall)
        _IterationRecorder.deadline_hit = False
        self._hit = None
        return self

    def __exit__(self, *exc: Any) -> None:
        from tjff_ocp.ocp.transcription import _IterationRecorder

        self._hit = bool(_IterationRecorder.deadline_hit)
        _IterationRecorder.deadline, hit = self.saved
        _IterationRecorder.wall_deadline = self.saved_wall
        _IterationRecorder.deadline_hit = hit or self._hit


def _named(problem: OcpProblem, moved: list[Limit], margin: float,
           namer: Callable[[Limit, np.ndarray, OcpProblem], dict[str, Any]] | None) -> list[dict[str, Any]]:
    """The moved limits in the words of the file, each moved by its slack times ``1 + margin``
    (merged: one entry per key)."""
    out = []
    for lim in moved:
        d = lim.slack * (1.0 + margin)
        req = lim.bounds - d if lim.side == "lower" else lim.bounds + d
        info = (namer or _generic_name)(lim, req, problem)
        info.update({"phase": problem.phases[lim.phase].name, "kind": lim.kind, "side": lim.side,
                     "slack_si": lim.slack})
        out.append(info)
    return _merge(out)


#: IPOPT options of the elastic stage when it starts from the softened stage's solution
_FROM_FEASIBLE: dict[str, Any] = {"mu_init": 1e-4, "bound_push": 1e-6, "bound_frac": 1e-6}


def _slot(limits: list[Limit], lim: Limit) -> int:
    """Position of ``lim`` among the limits of its phase (its slack's column)."""
    return [x for x in limits if x.phase == lim.phase].index(lim)


def _slack_columns(ocp: OcpProblem, problem: OcpProblem, limits: list[Limit]) -> dict[int, np.ndarray]:
    """Per phase, the state indices of the slacks in the relaxed problem."""
    out: dict[int, np.ndarray] = {}
    for k, ph in enumerate(problem.phases):
        n = sum(1 for lim in limits if lim.phase == k)
        out[k] = ph.nx + 1 + np.arange(n)
    return out


def _run(tr, opts: dict[str, Any], nodes) -> tuple[dict[str, Any], dict[str, Any]]:
    """One IPOPT solve of ``tr`` from unscaled node values; (result, {status, iter, inf})."""
    nlp = tr.solver(opts)
    lbx, ubx, lbg, ubg = tr.bounds()
    w0 = np.clip(tr.pack(nodes), lbx, ubx)
    res = nlp(x0=w0, p=tr.parameters(), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    stats = nlp.stats()
    g = np.array(res["g"]).ravel()
    x = np.array(res["x"]).ravel()
    inf = max(float(np.max(np.maximum(np.maximum(lbg - g, g - ubg), 0.0), initial=0.0)),
              float(np.max(np.maximum(np.maximum(lbx - x, x - ubx), 0.0), initial=0.0)))
    return res, {"status": str(stats.get("return_status", "unknown")), "iter": int(stats.get("iter_count", 0)),
                 "inf": inf}


def _verify(problem: OcpProblem, moved: list[Limit], start: Any, opts: dict[str, Any], margins: tuple[float, ...],
            at: dict[str, Any], budget_s: float | None, c0: float, cpu_deadline: float | None = None,
            first_refinements: int | None = None, wall_deadline: float | None = None) -> dict[str, Any]:
    """Re-solve the original problem (hard limits, no slacks) with every named limit moved by its
    slack times ``1 + margin``, from the elastic trajectory, for each margin of ``margins`` in turn
    until one solves (a bracket upwards: the value the verdict states is the least that solved).

    ``at``: where the check solves: ``method``, ``meshes`` (``None``: the problem's own mesh, the one
    the user will solve), ``refine`` and the refinement settings of the user's solve; ``mesh`` names
    it (``"shipped"`` or ``"coarse"``). On the shipped mesh a margin counts when the solve ends
    ``solved`` (converged, re-simulation within tolerance, after the user's refinements); on the
    coarse mesh when IPOPT converged. ``budget_s``: every IPOPT iteration stops once the diagnosis
    (started at CPU time ``c0``) has taken that much CPU time, or at ``cpu_deadline`` (a
    ``time.process_time()`` value: the failed solve before the diagnosis counts too). A margin that
    converges at the first mesh ends the bracket (its refinement is the file's) unless
    ``first_refinements`` is set: then every margin but the last refines at most that many times and
    one that converges without re-simulating within tolerance passes on to the next, larger margin.
    If the shipped mesh confirms no margin,
    the first margin is checked on the coarse mesh ``at["coarse"]`` (``coarse``: that result).
    ``wall_deadline`` (a ``time.perf_counter()`` value, the run's hard wall deadline) ends every
    solve of the check and of the coarse check, whatever their CPU budgets; no solve starts after it
    (``wall_cut``: the stages it cut, ``"check"``, ``"coarse"``).
    The problem's bounds are restored."""
    from tjff_ocp.ocp.solve import CONVERGED, solve
    from tjff_ocp.ocp.transcription import _IterationRecorder

    def attempt(m: float, where: dict[str, Any], start: Any = start) -> dict[str, Any]:
        ipopt = dict(opts)
        for key, v in _FROM_FEASIBLE.items():  # the elastic trajectory satisfies the moved limits
            ipopt.setdefault(key, v)
        t1 = time.perf_counter()
        with _moved(problem, moved, m):
            meshes, predicted = where.get("meshes"), None
            if where.get("predict") and meshes is None and where.get("refine"):
                # the first mesh sized from the elastic trajectory's re-simulation, as the solve sizes
                # it from its pre-solve (a value on the edge of feasibility may need a finer mesh)
                from tjff_ocp.ocp.presolve import predicted_meshes
                from tjff_ocp.ocp.transcription import _default_meshes

                meshes, predicted = predicted_meshes(problem, _default_meshes(problem, where["method"], None), start,
                                                     float(where.get("resim_tol", 1e-3)),
                                                     int(where.get("max_intervals", 400)))
            sol = solve(problem, where["method"], guess=start, meshes=meshes,
                        refine=bool(where.get("refine")), max_refinements=int(where.get("max_refinements", 3)),
                        resim_tol=float(where.get("resim_tol", 1e-3)), max_intervals=int(where.get("max_intervals", 400)),
                        verbose=False, ipopt_options=ipopt, cache=True)
        ok = sol.status == "solved" if where.get("mesh") == "shipped" else sol.ipopt_status in CONVERGED
        # IPOPT converged on the file's first mesh: the moved limits admit the maneuver there,
        # whether or not the re-simulation reached its tolerance (refinement) before the check ended
        conv = bool(sol.history) and sol.history[0]["ipopt_status"] in CONVERGED if where.get("mesh") == "shipped" \
            else ok
        return {"margin": m, "status": sol.status, "ipopt_status": sol.ipopt_status, "converges": bool(conv),
                "iterations": int(sol.iterations), "intervals_per_phase": [p.N for p in sol.phases],
                "resim_error": float(sol.resim_error), "solves": bool(ok), "time_s": time.perf_counter() - t1,
                "predicted_mesh": None if predicted is None else [int(np.size(fr)) for fr in meshes],
                "meshes": [{"intervals": h["intervals"], "ipopt_status": h["ipopt_status"],
                            "iterations": h["iterations"], "resim_error": h["resim_error"]} for h in sol.history],
                "_solution": sol if ok or conv else None}  # popped by the caller (a start for the bracket)

    if at.get("attempt_only"):  # one solve from ``start`` (the bracket of :func:`_bracket`)
        return attempt(margins[0], at)
    tried: list[dict[str, Any]] = []
    ok_margin: float | None = None
    out_of_time = False
    saved, saved_wall = _IterationRecorder.deadline, _IterationRecorder.wall_deadline
    if wall_deadline is not None:
        _IterationRecorder.wall_deadline = wall_deadline if saved_wall is None else min(saved_wall, wall_deadline)
    wall_cut: list[str] = []
    deadline = None if budget_s is None else c0 + budget_s
    if cpu_deadline is not None:  # the run's CPU clock (the failed solve before the diagnosis included)
        deadline = cpu_deadline if deadline is None else min(deadline, cpu_deadline)
    _IterationRecorder.deadline = deadline
    _IterationRecorder.deadline_hit = False
    n_ref = int(at.get("max_refinements", 3))
    try:
        for i, m in enumerate(margins):
            if _wall_passed(wall_deadline):
                out_of_time = True
                wall_cut.append("check")
                break
            if deadline is not None and time.process_time() >= deadline:
                out_of_time = True
                break
            # every margin but the last refines at most ``first_refinements`` times: a named value at
            # the edge of feasibility (bang-bang controls on the moved bound) may need many rounds
            # to re-simulate within tolerance, a larger move fewer; the last one refines as the file says
            last = i == len(margins) - 1
            where = at if last or first_refinements is None else \
                {**at, "max_refinements": min(n_ref, int(first_refinements))}
            tried.append(attempt(m, where))
            tried[-1]["max_refinements"] = int(where.get("max_refinements", 3))
            if _IterationRecorder.deadline_hit and not tried[-1]["solves"]:
                out_of_time = True
                tried[-1]["ipopt_status"] += " (time budget)"
                if _wall_passed(wall_deadline):
                    wall_cut.append("check")
                break
            if tried[-1]["solves"]:
                ok_margin = m
                break
            if tried[-1]["converges"] and first_refinements is None:
                break  # feasible there, and its refinement ended as the file's own solve would
    finally:
        _IterationRecorder.deadline, _IterationRecorder.wall_deadline = saved, saved_wall
        _IterationRecorder.deadline_hit = False
    last = tried[-1] if tried else {"ipopt_status": "not run (time budget)", "intervals_per_phase": None}
    conv = [t for t in tried if t["converges"]]
    out = {"solves": ok_margin is not None, "mesh": at.get("mesh", "coarse"),
           "converges": bool(conv), "converges_margin": conv[0]["margin"] if conv else None,
           "margin": ok_margin if ok_margin is not None else margins[0], "ipopt_status": last["ipopt_status"],
           "iterations": sum(t["iterations"] for t in tried), "intervals_per_phase": last["intervals_per_phase"],
           "tried": tried, "out_of_time": out_of_time, "budget_s": budget_s, "cpu_deadline": cpu_deadline}
    if ok_margin is None and not conv and at.get("coarse") is not None and _wall_passed(wall_deadline):
        # no wall time left for the coarse check: said as a check that did not finish
        out["coarse"] = {"margin": margins[0], "solves": False, "converges": False, "iterations": 0,
                         "ipopt_status": "not run (time budget)", "status": "not run", "time_s": 0.0}
        wall_cut.append("coarse")
    elif ok_margin is None and not conv and at.get("coarse") is not None:
        # the coarse check is cheap (20-90 iterations on 5 intervals per phase), but bounded too
        with CpuDeadline(None if deadline is None else max(deadline, time.process_time()) + COARSE_CHECK_S,
                         wall_deadline) as clock:
            out["coarse"] = attempt(margins[0], {**at["coarse"], "mesh": "coarse"})
        if clock.hit and not out["coarse"]["solves"]:
            out["coarse"]["ipopt_status"] += " (time budget)"
            if _wall_passed(wall_deadline):
                wall_cut.append("coarse")
    if wall_deadline is not None:
        out["wall_cut"] = list(dict.fromkeys(wall_cut))
    out["time_s"] = sum(t.get("time_s", 0.0) for t in tried) + out.get("coarse", {}).get("time_s", 0.0)
    # the bracket's start: the solution that solved, else the first that converged at the file's mesh
    out["_solution"] = next((t["_solution"] for t in tried if t["solves"]),
                            next((t["_solution"] for t in tried if t["converges"]), None))
    for t in tried + ([out["coarse"]] if "coarse" in out else []):
        t.pop("_solution", None)
    return out


class _moved:
    """Context: the problem's named limits moved by their slacks times ``1 + margin`` (restored on exit)."""

    def __init__(self, problem: OcpProblem, moved: list[Limit], margin: float):
        self.problem, self.moved, self.margin = problem, moved, margin

    def __enter__(self) -> OcpProblem:
        from dataclasses import replace

        self.saved = [(ph.u_lb.copy(), ph.u_ub.copy(), ph.x_lb.copy(), ph.x_ub.copy(), ph.xf_lb.copy(),
                       ph.xf_ub.copy(), ph.duration) for ph in self.problem.phases]
        for lim in self.moved:
            ph = self.problem.phases[lim.phase]
            d = lim.slack * (1.0 + self.margin)
            sign = -1.0 if lim.side == "lower" else 1.0
            if lim.kind in ("input", "state"):
                names = ph.input_names if lim.kind == "input" else ph.state_names
                idx = [names.index(n) for n in lim.names]
                arr = (ph.u_lb if lim.side == "lower" else ph.u_ub) if lim.kind == "input" else \
                    (ph.x_lb if lim.side == "lower" else ph.x_ub)
                arr[idx] = lim.bounds + sign * d
            elif lim.kind == "final":
                i = ph.state_names.index(lim.names[0])
                (ph.xf_lb if lim.side == "lower" else ph.xf_ub)[i] = lim.bounds[0] + sign * d
            else:
                lo, hi = ph.duration.bounds
                lo, hi = (max(lo - d, 1e-3), hi) if lim.side == "lower" else (lo, hi + d)
                ph.duration = replace(ph.duration, fixed=None, min=lo, max=max(hi, lo), guess=None)
        return self.problem

    def __exit__(self, *exc: Any) -> None:
        for ph, (ulb, uub, xlb, xub, flb, fub, dur) in zip(self.problem.phases, self.saved):
            ph.u_lb[:], ph.u_ub[:], ph.x_lb[:], ph.x_ub[:], ph.xf_lb[:], ph.xf_ub[:] = ulb, uub, xlb, xub, flb, fub
            ph.duration = dur


def _text(status: str, limits: list[dict[str, Any]], verification: dict[str, Any] | None = None,
          out_of_time: bool = False, wall: bool = False) -> str:
    if status == "diagnosed":
        if verification is None:
            return "infeasible as written; to make it feasible: " + "; ".join(d["text"] for d in limits)
        shipped = verification["mesh"] == "shipped"
        n = verification.get("intervals_per_phase")
        where = ("at the mesh of the file" + (f" (reached {'/'.join(str(i) for i in n)} intervals)" if n else "")
                 if shipped else "on the coarse mesh of the diagnosis")
        tried = verification.get("tried") or []
        failed = [t["margin"] for t in tried if not t["solves"]]
        if verification["solves"]:
            m = verification["margin"]
            how = (f"the elastic estimate moved {100 * m:g} % further" if not failed else
                   "; ".join(_attempt_text(t) for t in tried if not t["solves"]) + f": these are {100 * m:g} % further")
            return ("infeasible as written; to make it feasible: " + "; ".join(d["text"] for d in limits) +
                    f" (checked: with these values the maneuver solves {where}, started from the elastic "
                    f"trajectory; {how})")
        if shipped and verification.get("converges"):
            t = next(t for t in tried if t["converges"])
            m0 = t["meshes"][0]
            conv = [t for t in tried if t["converges"]]
            best_t, best = min(((c, m) for c in conv for m in c["meshes"]
                                if m["ipopt_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")),
                               key=lambda cm: cm[1]["resim_error"])
            last = tried[-1]
            stop = (("the run's wall-time deadline passed" if "check" in verification.get("wall_cut", []) else
                     "its CPU budget ran out") if "time budget" in last["ipopt_status"] else
                    f"the file's refinement ended ({len(last['meshes']) - 1} refinements, "
                    f"{'/'.join(str(i) for i in last['meshes'][-1]['intervals'])} intervals)")
            pcts = ", ".join(f"{100 * c['margin']:g}" for c in conv)
            moved = f"with the limits moved {pcts} % further,"
            return ("infeasible as written; to make it feasible: " + "; ".join(d["text"] for d in limits) +
                    f" (checked: with these values IPOPT converges at the mesh of the file "
                    f"({'/'.join(str(i) for i in m0['intervals'])} intervals), started from the elastic trajectory; "
                    f"{moved} the least re-simulation error was {best['resim_error']:.1e} (at "
                    f"{'/'.join(str(i) for i in best['intervals'])} intervals) when {stop}, above tolerance: "
                    "feasible there, NOT confirmed to re-simulate within tolerance; the solve may end 'inaccurate')")
        budget = verification.get("budget_s") or float("nan")
        why = ("the check was stopped at the run's wall-time deadline before it confirmed a value"
               if "check" in verification.get("wall_cut", []) else
               f"no check finished within the diagnosis' CPU budget ({budget:g} s)"
               if verification.get("out_of_time") else
               f"with the changes up to {100 * max(failed, default=verification['margin']):g} % larger it still "
               f"did not solve ({verification['ipopt_status']})")
        coarse = verification.get("coarse")
        on_coarse = ("" if not shipped else
                     f"; with them moved {100 * coarse['margin']:g} % further it solves on the coarse mesh of the "
                     "diagnosis" if coarse and coarse["solves"] else
                     "; the check on the coarse mesh of the diagnosis did not finish within its budget either"
                     if coarse and "time budget" in coarse["ipopt_status"] else
                     "; not on the coarse mesh of the diagnosis either")
        return ("infeasible as written; at least these changes are needed (lower bounds, NOT confirmed to "
                "suffice): " + "; ".join(d["text"] for d in limits) +
                f" (not confirmed {where}: {why}{on_coarse})")
    if status == "no_limit":
        return ("the elastic re-solve needs no change of any limit: the failure is numerical or comes from a "
                "hard rule (dynamics, media, hover, continuity)")
    if out_of_time:
        return ("the elastic re-solve did not finish within the diagnosis' time budget" +
                (" (stopped at the run's wall-time deadline)" if wall else "") +
                ": no verdict on which limit to move, and none that the maneuver is infeasible")
    return "the elastic re-solve did not converge either: no verdict on which limit to move"


def resumed_outcome(diagnosis: dict[str, Any], sol: Any, resumed: list[dict[str, Any]]) -> None:
    """After a ``no_limit`` diagnosis whose resumed solve did not succeed: say so in ``diagnosis``
    (``resumed``: how it ended, ``text``) in the words of what is known. ``sol`` is the solution
    the solve returns, ``resumed`` the history entries of the resumed solve and its refinements."""
    out_of_time = any(h.get("time_budget") for h in resumed)
    last = resumed[-1] if resumed else {}
    iters = sum(int(h.get("iterations", 0)) for h in resumed)
    mesh = "/".join(str(p.N) for p in sol.phases)
    n = diagnosis.get("intervals_per_phase")
    er = diagnosis.get("elastic_resim") or {}
    errs = er.get("resim_error_per_phase") or []
    tol = float(er.get("resim_tol", 0.0))
    pred = er.get("predicted_intervals") or []
    finer = pred if pred and errs and max(errs) > tol and pred != er.get("file_intervals") else []
    slack0 = f"every slack 0 at {n} intervals per phase, {diagnosis.get('iterations', 0)} iterations"
    no_evidence = bool(errs) and max(errs) >= NO_EVIDENCE_RESIM
    fb = diagnosis.get("from_below") or {}
    if no_evidence:
        # the coarse "feasible" trajectory is not a motion of the vehicle: the coarse mesh admits it
        # (the dive near its tilt-rate threshold: 8e2), so it is no evidence either way
        head = (f"no verdict: the elastic re-solve needs no limit moved on its coarse mesh ({slack0}), but that "
                f"trajectory re-simulates at {max(errs):.1e} (tolerance {tol:.1e}): the coarse mesh admits motions the "
                "vehicle cannot fly, so it shows neither that the maneuver is feasible nor which limit must move")
    elif errs and max(errs) > tol:
        head = (f"feasible per the elastic re-solve on its coarse mesh ({slack0}: no limit needs to move; that "
                f"trajectory re-simulates at {max(errs):.1e}, above the tolerance {tol:.1e})")
    elif errs:
        head = (f"feasible per the elastic re-solve ({slack0}: no limit needs to move; that trajectory re-simulates "
                f"at {max(errs):.1e}, within the tolerance {tol:.1e}: it can be flown)")
    else:
        head = f"feasible per the elastic re-solve ({slack0}: no limit needs to move)"
    if fb.get("status") and "no ridden limit" not in fb["status"]:  # the continuation (_from_below) named none either
        head += (f" (a continuation from a tightened start, the limits it rides held at {fb.get('fraction', 0):g} x: "
                 f"{fb['status']}" + (f", its trajectory re-simulates at {max(fb['elastic_resim']):.1e}: the solve "
                                      "resumes from it" if fb.get("resumes_from_it") and fb.get("elastic_resim") else "")
                 + ")")
    if sol.status == "inaccurate":
        what = (f"IPOPT converged on {mesh} intervals, but the re-simulation error {sol.resim_error:.1e} is above "
                f"the tolerance {sol.resim_tol:.1e} ({len(resumed)} meshes, {iters} iterations)")
    else:
        what = (f"IPOPT stopped ({str(last.get('ipopt_status', sol.ipopt_status)).split(' (')[0]}) after {iters} "
                f"iterations on {mesh} intervals, max constraint violation {sol.max_violation:.1e}")
    deadline = diagnosis.get("cpu_deadline")
    if out_of_time and _wall_passed(diagnosis.get("wall_deadline")):
        diagnosis.setdefault("wall_cut", []).append("resumed")
    if out_of_time:
        done = "reach the re-simulation tolerance" if sol.status == "inaccurate" else "converge"
        wall = "resumed" in diagnosis.get("wall_cut", [])
        lead = "; the solve resumed from it did not " if no_evidence else ", but the solve did not "
        text = (f"{head}{lead}{done} within the budget: {what}; the solve resumed from the "
                f"elastic trajectory was stopped at the diagnosis' {'wall-time ' if wall else ''}deadline, so a longer "
                "solve may still succeed (--time-budget and solver.ipopt.max_iter give it time" +
                (f"; a first mesh of about {'/'.join(str(i) for i in finer)} intervals, phases.<name>.intervals, is "
                 "predicted from the elastic trajectory's re-simulation" if finer else "") + ")")
    else:
        text = (f"{head}; the solve resumed from it did not succeed either: {what}" if no_evidence
                else f"{head}, but the solve resumed from the elastic trajectory did not succeed: {what}")
    diagnosis["resumed"] = {"status": sol.status, "out_of_time": out_of_time, "iterations": iters,
                            "intervals_per_phase": [p.N for p in sol.phases], "resim_error": float(sol.resim_error),
                            "meshes": [{"intervals": h.get("intervals"), "ipopt_status": h.get("ipopt_status"),
                                        "iterations": h.get("iterations"), "resim_error": h.get("resim_error")}
                                       for h in resumed],
                            "cpu_deadline": deadline}
    diagnosis["text"] = text


def _attempt_text(t: dict[str, Any]) -> str:
    """How one check of :func:`_verify` that did not solve ended, in a few words."""
    head = f"the elastic estimate moved {100 * t['margin']:g} % further"
    ok = [m for m in t.get("meshes", []) if m["ipopt_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")]
    if t.get("converges") and ok:
        best = min(ok, key=lambda m: m["resim_error"])
        return (f"{head} converged but re-simulated at {best['resim_error']:.1e} (above tolerance) after "
                f"{len(t['meshes']) - 1} refinements")
    return f"{head} did not solve ({t['ipopt_status']})"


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


def _original_solution(problem: OcpProblem, phases, maps: list | None = None) -> Any:
    """The relaxed trajectory in the original problem's variables (clock and slacks dropped, the
    vehicle's inputs from the NLP's through ``maps``), as a
    :class:`~tjff_ocp.ocp.solution.Solution` usable as an initial guess."""
    from dataclasses import replace

    from tjff_ocp.ocp.solution import Solution

    out = []
    for k, (ps, ph) in enumerate(zip(phases, problem.phases)):
        n = ph.nx
        u = ps.u
        if maps is not None:
            S = np.repeat(ps.x[n + 1:, -1:], u.shape[1], axis=1)
            u = np.vstack(_map_inputs(maps[k], list(u), S))
        out.append(replace(ps, x=ps.x[:n], xdot=ps.xdot[:n], u=u, state_names=ph.state_names,
                           state_units=ph.state_units, x_scale=ps.x_scale[:n]))
    return Solution(phases=out, status="elastic", ipopt_status="", objective=float("nan"), iterations=0,
                    build_time=0.0, solve_time=0.0, resim_error=float("nan"), resim_tol=float("nan"),
                    max_violation=float("nan"))


def maneuver_user_limits(spec, params) -> Callable[[Limit], bool]:
    """``hard(limit)`` for a maneuver file: True for a bound the file does not write (the gear's
    rotor-speed range, the vehicle's tilt range and rate, the hull-submerged depth of a water
    phase), so the first elastic re-solve moves only limits the user can edit and the durations."""
    h_half = 0.5 * params.hull_height

    def hard(lim: Limit) -> bool:
        ps = spec.phases[lim.phase]
        lo = lim.side == "lower"
        g = lim.group
        if lim.kind == "duration":
            return False
        if lim.kind == "input" and g == "omega":
            return (ps.omega_min if lo else ps.omega_max) is None
        if lim.kind == "input" and g == "beta_dot":
            return ps.tilt_rate_max_deg_s is None
        if lim.kind == "state" and g == "beta":
            return (ps.tilt_min_deg if lo else ps.tilt_max_deg) is None
        if lim.kind == "state" and g in ("phi", "theta"):
            return False
        if lim.kind == "state" and g == "z_n":
            d_lo, d_hi = ps.depth_range()
            if lo:
                return not math.isfinite(d_lo) or (ps.medium == "water" and d_lo < h_half)
            return not math.isfinite(d_hi)
        return True

    return hard


def maneuver_diagnosis_options(spec, params, started: float | None = None) -> dict[str, Any]:
    """Keyword arguments of :func:`elastic_diagnosis` for a maneuver file: its key names, and
    yardsticks from the vehicle (the servo's tilt-rate limit, 1 s for durations) so that a tiny
    limit the user wrote is not itself the measure of how far it must move; the named change is
    checked at the file's own mesh and refinement settings (:data:`VERIFY_MARGINS`,
    :data:`VERIFY_BUDGET_S`, :data:`VERIFY_RUN_BUDGET_S` from this call on). The run's deadline
    (``verify_cpu_deadline``) bounds the whole diagnosis path: the relaxed solves (but they always
    get :data:`ELASTIC_MIN_S`), the checks, and in :func:`~tjff_ocp.ocp.solve.solve` the solve
    resumed after a ``no_limit`` verdict with its refinements. Every one of these stages, and the
    near-threshold bracket, also ends at a hard wall-clock deadline (``wall_deadline``),
    :data:`RUN_WALL_S` after ``started`` (a ``time.perf_counter()`` value: the command's start,
    :func:`tjff_ocp.clock.command_start`, for ``tjff-ocp solve``; ``None``: this call), whatever
    their CPU budgets: on a loaded machine the CPU budgets alone let a run take 50-100 s of wall
    time (BENCHMARKS.md, the corpus of impossible maneuvers, s14-diag7). A check that converges
    at the file's mesh keeps its margin and refines as the file says (no larger move: on the
    corpus' dive and transit larger moves re-simulated no better, BENCHMARKS.md)."""
    from tjff_ocp.ocp.maneuver import make_method

    t = spec.transcription
    t_start = time.perf_counter() if started is None else float(started)
    target = run_wall_target()
    return {"namer": maneuver_namer(spec, params.z_surface),
            "refs": {"beta_dot": float(params.tilt_rate_max), "duration": 1.0},
            "kinds": ("input", "state", "duration"), "hard": maneuver_user_limits(spec, params),
            "verify_at": {"method": make_method(spec), "meshes": None, "refine": t.refine,
                          "max_refinements": t.max_refinements, "resim_tol": t.resim_tol},
            "verify_margins": VERIFY_MARGINS, "verify_budget_s": VERIFY_BUDGET_S, "elastic_min_s": ELASTIC_MIN_S,
            "verify_cpu_deadline": time.process_time() + VERIFY_RUN_BUDGET_S,
            "wall_deadline": None if target is None else t_start + max(target - (TARGET_WALL_S - RUN_WALL_S), 0.0),
            # the solve before the diagnosis stops at these wall points unless it has come near feasibility
            # (first_solve_wall; solve() hands the rest of this dict to elastic_diagnosis)
            "first_solve_wall": None if target is None else tuple(t_start + f * target for f in FIRST_SOLVE_WALL),
            "command_start": t_start,
            "wall_tail": None if target is None else
            {"end": t_start + target, "t": time.perf_counter(), "cpu": time.process_time(), "tail_cpu_s": TAIL_CPU_S}}


#: fractions of the run's wall-time target (:data:`TARGET_WALL_S`: 12 and 18 s of 30) after which the solve
#: before the diagnosis (the library's or the cold pre-solve, the first mesh) stops, whatever its iteration
#: count, if no iterate has come within 1e-3 of feasibility (the first), or within 1e-6 (the second): the
#: early stop's iteration rule alone let that solve take up to 62 s of wall time on a machine shared 14-19
#: deep (bl_dive_submerged_rate_0.9x: 78 pre-solve iterations in 56.6 s, BENCHMARKS.md s14-diag7), leaving
#: the diagnosis no time. A solve whose iterates are feasible to 1e-6 is never stopped by the clock (a
#: feasible maneuver that is only slow), and a stopped one is ``failed``, never ``infeasible``: the clock is
#: no evidence (:func:`wall_stopped_text`). Each solve gets 20 iterations first
#: (``_IterationRecorder.stall_wall_min_iter``: the cold dive is within 3e-5 of feasibility after 12), the
#: ones after a solve stopped so none (a pre-solve's first mesh, the cold path after the library's start), and
#: none past the third point (0.6 of the target, 18 s: on a machine loaded ~13 deep 20 pre-solve iterations took
#: until 30.8 s, BENCHMARKS.md s14-diag8)
FIRST_SOLVE_WALL: tuple[float, float, float] = (0.4, 0.6, 0.6)


@contextlib.contextmanager
def first_solve_wall(diagnose: Any):  # type: ignore[no-untyped-def]
    """Within this block the solves with an early stop (the pre-solves, the first mesh of a solve with
    ``diagnose``) also stop at the wall points ``diagnose["first_solve_wall"]`` (of
    :func:`maneuver_diagnosis_options`; :data:`FIRST_SOLVE_WALL`) when they have not come near feasibility
    (:attr:`tjff_ocp.ocp.transcription._IterationRecorder.stall_wall`). Without such points (``diagnose``
    not a dict, or the wall target ``off``) nothing changes. Nested blocks restore the outer setting."""
    from tjff_ocp.ocp.transcription import _IterationRecorder

    walls = diagnose.get("first_solve_wall") if isinstance(diagnose, dict) else None
    prev = _IterationRecorder.stall_wall, _IterationRecorder.wall_stop_seen, _IterationRecorder.stall_wall_iterations
    if walls is not None and prev[0] != tuple(float(w) for w in walls):
        _IterationRecorder.stall_wall = tuple(float(w) for w in walls)
        _IterationRecorder.wall_stop_seen = False
        _IterationRecorder.stall_wall_iterations = 0
    try:
        yield
    finally:
        (_IterationRecorder.stall_wall, _IterationRecorder.wall_stop_seen,
         _IterationRecorder.stall_wall_iterations) = prev


def first_solve_wall_pending(diagnose: Any) -> bool:
    """Whether ``diagnose`` has wall points (:func:`first_solve_wall`) not yet in force."""
    from tjff_ocp.ocp.transcription import _IterationRecorder

    walls = diagnose.get("first_solve_wall") if isinstance(diagnose, dict) else None
    return walls is not None and _IterationRecorder.stall_wall != tuple(float(w) for w in walls)


def first_stop_record(diagnose: Any, recorder: Any, iterations: int) -> dict[str, Any]:
    """How the solve before the diagnosis ended when the clock stopped it (``recorder``: its iteration
    recorder; ``iterations``: its iterations, the pre-solve's included; the iterations of every solve under
    the wall points, the library's start included, are stated if more), for :func:`wall_stopped_text`."""
    start = diagnose.get("command_start") if isinstance(diagnose, dict) else None
    n_all = max(int(getattr(type(recorder), "stall_wall_iterations", 0)), int(iterations))
    return {"iterations": n_all, "least_infeasibility": float(recorder.best_inf),
            "stall_inf": float(recorder.stall_inf),
            "elapsed_s": float("nan") if start is None else time.perf_counter() - float(start)}


def wall_stopped_text(diagnosis: dict[str, Any], first: dict[str, Any]) -> None:
    """The verdict of a diagnosis whose solve as written was stopped by the clock (:data:`FIRST_SOLVE_WALL`),
    not shown infeasible: ``diagnosis["first_solve"]`` records how that solve ended (``first``: ``iterations``,
    ``least_infeasibility``, ``elapsed_s``), and the text says that the maneuver was not shown infeasible;
    the elastic re-solve's findings (the limits that must move, checked or not) follow as its own."""
    diagnosis["first_solve"] = dict(first, wall_stopped=True)
    head = (f"NOT shown infeasible: the solve of the file as written was stopped at the verdict's wall-time deadline "
            f"({first['elapsed_s']:.1f} s after the start, {first['iterations']} iterations, no iterate within "
            f"{first['stall_inf']:.0e} of feasibility: least infeasibility {first['least_infeasibility']:.1e}), "
            "which is no evidence either way")
    text = str(diagnosis.get("text", ""))
    for lead in ("infeasible as written; ", "no feasible trajectory found as written, but NOT shown infeasible: "):
        if text.startswith(lead):
            text = "per the elastic re-solve, " + text[len(lead):] if lead.startswith("infeasible") else text[len(lead):]
            break
    diagnosis["text"] = f"{head}; {text}"


#: environment variable: the run's wall-time target in seconds instead of :data:`TARGET_WALL_S` (the
#: deadline moves with it, 2 s before), or ``off`` (no wall deadline: the CPU budgets alone, as for the
#: slow corpus tests, which judge the verdicts, not the time, on a shared machine)
WALL_ENV = "TJFF_OCP_DIAGNOSIS_WALL_S"


def run_wall_target() -> float | None:
    """The run's wall-time target (:data:`TARGET_WALL_S`, or :data:`WALL_ENV`; ``None``: off).

    Raises
    ------
    UsageError
        :data:`WALL_ENV` is neither a number of seconds >= 0 nor ``off``.
    """
    import os

    from tjff_ocp.errors import UsageError

    raw = os.environ.get(WALL_ENV, "").strip()
    if not raw:
        return TARGET_WALL_S
    if raw.lower() == "off":
        return None
    try:
        v = float(raw)
    except ValueError:
        v = float("nan")
    if not (math.isfinite(v) and v >= 0.0):
        raise UsageError(WALL_ENV, f"expected a number of seconds >= 0 or 'off' (got {raw[:60]!r})")
    return v


#: margins of the check at the shipped mesh: each named limit moved by its slack times ``1 + m``,
#: in turn until one solves (the elastic estimate comes from a coarse mesh; the fine one may need more)
VERIFY_MARGINS: tuple[float, ...] = (0.02, 0.15, 0.5, 1.0)

#: CPU seconds the relaxed solves of a maneuver's diagnosis may always take (past the run's deadline
#: when the failed solve before it took most of the budget): ~230 iterations of the dive's relaxed
#: problem on 5 intervals per phase at ~25 ms each on a quiet machine, 300 near a threshold (the dive
#: at 3.47 deg/s: 305 iterations, 10 s CPU on the shared machine)
ELASTIC_MIN_S: float = 10.0

#: CPU seconds the check on the coarse mesh of the diagnosis (when the file's mesh confirmed
#: nothing) may take beyond the run's deadline
COARSE_CHECK_S: float = 2.0

#: CPU seconds of the whole diagnosis after which no further margin is tried (the verdict then
#: states the values as lower bounds, not confirmed)
VERIFY_BUDGET_S: float = 18.0

#: CPU seconds from :func:`maneuver_diagnosis_options` (called just before the solve) after which
#: no further margin is tried either: the failed solve before the diagnosis counts, so that a run
#: of ``tjff-ocp solve`` on an impossible maneuver (~3 s of imports and build before, ~1-2 s of
#: writing after) ends within 30 s on a quiet 2-core machine
VERIFY_RUN_BUDGET_S: float = 22.0

#: a ``no_limit`` verdict whose coarse trajectory re-simulates at this error or more (the maximum over
#: the phases, relative to the states' scales: 100 % of a scale) is no evidence of feasibility: the coarse
#: mesh admits a motion the vehicle cannot fly (the dive near its tilt-rate threshold re-simulates at
#: 1e1-8e2 on 5 intervals per phase; BENCHMARKS.md, s14-diag7)
NO_EVIDENCE_RESIM: float = 1.0

#: wall seconds from the command's start (``maneuver_diagnosis_options(started=...)``) after which every
#: stage of the diagnosis stops (the relaxed solves, the checks, the bracket, the resumed solve),
#: whatever its CPU budget (:data:`ELASTIC_MIN_S`, :data:`BRACKET_MIN_S`, ...): the 30 s target is wall
#: time for the whole ``tjff-ocp solve``, ~1-2 s of writing the outputs after it
RUN_WALL_S: float = 28.0

#: wall seconds from the command's start within which ``tjff-ocp solve`` on an impossible maneuver ends
#: (issue 14: a verdict in <= 30 s on 2 cores); the diagnosis' deadline keeps :data:`TAIL_CPU_S` times
#: the machine's load clear of it (``elastic_diagnosis(wall_tail=...)``)
TARGET_WALL_S: float = 30.0

#: CPU seconds of a run after the diagnosis' deadline: the stopped IPOPT iteration, the re-simulation of
#: the result, summary.json, trajectory.csv, solution.npz and waiting for the plots (1.1-1.4 s of wall time
#: on a quiet machine, s14-budget6; 3-4 s on a machine shared 12-17 deep, s14-diag7)
TAIL_CPU_S: float = 1.2

#: the largest load factor (wall over CPU seconds) the reserve counts: at most 8 x TAIL_CPU_S
WALL_LOAD_CAP: float = 8.0


#: a cut relaxed solve's iterate violating its own constraints by more than this: its slacks are not even
#: candidates of a relaxed solution (:func:`hedge_text` says so)
VIOLATION_AT_STOP_TOL: float = 1e-3

#: the separator before :func:`hedge_text`'s sentence in a diagnosis' text (so that it is replaced, not repeated)
_HEDGE_SEP = " -- NOT checked for lack of time: "


def _cpu_share(wall_tail: dict[str, Any] | None) -> dict[str, float] | None:
    """CPU and wall seconds of the run since its solve started (``wall_tail``'s ``t`` and ``cpu``)."""
    if not wall_tail or "t" not in wall_tail or "cpu" not in wall_tail:
        return None
    wall = time.perf_counter() - float(wall_tail["t"])
    cpu = time.process_time() - float(wall_tail["cpu"])
    return {"cpu_s": cpu, "wall_s": wall, "load": wall / max(cpu, 1e-3)}


def hedge_text(diagnosis: dict[str, Any], wall_tail: dict[str, Any] | None = None) -> None:
    """When the run's deadline cut a stage of the diagnosis (``wall_cut``, ``out_of_time``, a first solve
    stopped by the clock), say in ``diagnosis["text"]`` what was NOT checked, and how much CPU the run had:
    ``diagnosis["not_checked"]`` lists it (each an item of the sentence), ``diagnosis["cpu_share"]`` the run's
    CPU and wall seconds since its solve started (``wall_tail``: :func:`maneuver_diagnosis_options`' record
    of that start) and their ratio (the machine's load as this run saw it). Idempotent: a second call
    replaces the sentence (the text after :func:`resumed_outcome` or :func:`wall_stopped_text`). A
    diagnosis that nothing cut is left as it is."""
    cut = list(diagnosis.get("wall_cut") or [])
    ver = diagnosis.get("verification") or {}
    items: list[str] = []
    if diagnosis.get("status") == "failed" and diagnosis.get("out_of_time"):
        at_stop = diagnosis.get("slacks_at_stop") or []
        cand = "; ".join(f"{d['key']} {d['current']:.4g} -> {d['required']:.4g}" +
                         (f" {d['unit']}" if d.get("unit") else "") for d in at_stop[:3])
        n = diagnosis.get("iterations", 0)
        items.append("which limits must move, and whether the maneuver is infeasible at all (the relaxed solve "
                     + (f"stopped unconverged after {n} iterations" if n else
                        "was stopped at its starting point" if cand else "did not start") +
                     (f"; its largest slacks when it stopped, candidates only, no evidence: {cand}" if cand else "")
                     + (f"; that iterate still violated the relaxed problem's own constraints by "
                        f"{diagnosis['violation_at_stop']:.1e}, so even these mean little"
                        if cand and diagnosis.get("violation_at_stop", 0.0) > VIOLATION_AT_STOP_TOL else "")
                     + ")")
    if diagnosis.get("status") in ("diagnosed", "solved_as_written") and ver and not ver.get("solves"):
        if ver.get("out_of_time") or "check" in cut:
            n_try = len(ver.get("tried") or [])
            items.append("that the stated values suffice: " +
                         ("the re-solve with them moved at the file's mesh did not start" if not n_try else
                          f"the re-solve with them moved at the file's mesh was stopped ({ver.get('iterations', 0)} "
                          f"iterations{', IPOPT converged there' if ver.get('converges') else ''}, not re-simulated "
                          "within tolerance)"))
        coarse = ver.get("coarse") or {}
        if "coarse" in cut or "time budget" in str(coarse.get("ipopt_status", "")):
            items.append("the same on the coarse mesh of the diagnosis")
    br = diagnosis.get("bracket") or {}
    if br.get("skipped") or br.get("out_of_time") or "bracket" in cut:
        items.append("whether a value nearer the one written suffices, or the file as written solves (the bisection "
                     "between the written and the checked value was " + ("skipped" if br.get("skipped") else "cut") + ")")
    res = diagnosis.get("resumed") or {}
    if res.get("out_of_time") or "resumed" in cut:
        items.append("whether the maneuver is feasible as written (the solve resumed from the elastic trajectory was "
                     f"stopped after {res.get('iterations', 0)} iterations)")
    text = str(diagnosis.get("text", "")).split(_HEDGE_SEP)[0]
    if not items:
        diagnosis["text"] = text
        return
    share = _cpu_share(wall_tail) or diagnosis.get("cpu_share")
    if share is not None:
        diagnosis["cpu_share"] = share
    diagnosis["not_checked"] = items
    how = ""
    wall_on = diagnosis.get("wall_deadline") is not None
    if share is not None:
        how = (f"; this run had {share['cpu_s']:.1f} s of CPU in the {share['wall_s']:.1f} s of wall time since its "
               f"solve started" + (f" (the machine shared about {share['load']:.1f} deep)" if share["load"] > 1.3 else ""))
    diagnosis["text"] = (text + _HEDGE_SEP + "; ".join(items) + how +
                         (f"; with {WALL_ENV}=off the diagnosis runs on its CPU budgets alone, whatever the load"
                          if wall_on else "; the diagnosis' CPU budgets ran out"))
