"""Initial guesses: linear interpolation of the boundary conditions, forward simulation, or a
previous solution interpolated onto a new mesh.

Each returns, per phase, unscaled ``(T, X, U)`` on the transcription's nodes.
"""
from __future__ import annotations

import numpy as np

from tjff_ocp.ocp.problem import OcpProblem, Phase
from tjff_ocp.ocp.solution import Solution
from tjff_ocp.ocp.transcription import Transcription

__all__ = ["interpolated_guess", "simulated_guess", "solution_guess"]

Guess = list[tuple[float, np.ndarray, np.ndarray]]


def _known(lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """Value where a boundary is fixed (lb == ub), the finite one-sided bound, or NaN."""
    out = np.full(lb.size, np.nan)
    fixed = np.isfinite(lb) & (lb == ub)
    out[fixed] = lb[fixed]
    both = np.isfinite(lb) & np.isfinite(ub) & ~fixed
    out[both] = 0.5 * (lb[both] + ub[both])
    only_l = np.isfinite(lb) & ~np.isfinite(ub)
    out[only_l] = lb[only_l]
    only_u = np.isfinite(ub) & ~np.isfinite(lb)
    out[only_u] = ub[only_u]
    return out


def _endpoints(problem: OcpProblem) -> list[tuple[np.ndarray, np.ndarray]]:
    """Known (start, end) state values per phase: boundary conditions, propagated through the
    linkages, then the phases' guesses where still unknown, propagated again."""
    ends = [(_known(ph.x0_lb, ph.x0_ub), _known(ph.xf_lb, ph.xf_ub)) for ph in problem.phases]
    _propagate(problem, ends)
    for ph, (s, e) in zip(problem.phases, ends):
        for name, (a, b) in ph.x_guess.items():
            i = ph.state_index(name)
            if np.isnan(s[i]):
                s[i] = a
            if np.isnan(e[i]):
                e[i] = b
    _propagate(problem, ends)
    for s, e in ends:
        m1, m2 = np.isnan(s) & ~np.isnan(e), np.isnan(e) & ~np.isnan(s)
        s[m1], e[m2] = e[m1], s[m2]
    return ends


def _propagate(problem: OcpProblem, ends: list[tuple[np.ndarray, np.ndarray]]) -> None:
    for _ in range(len(problem.phases) + 1):
        changed = False
        for lk in problem.linkages:
            pa, pb = problem.phases[lk.a], problem.phases[lk.b]
            for st, off in zip(lk.states, lk.offset):
                ia, ib = pa.state_index(st), pb.state_index(st)
                ea, sb = ends[lk.a][1], ends[lk.b][0]
                if np.isnan(sb[ib]) and not np.isnan(ea[ia]):
                    sb[ib] = ea[ia] + off
                    changed = True
                elif np.isnan(ea[ia]) and not np.isnan(sb[ib]):
                    ea[ia] = sb[ib] - off
                    changed = True
        if not changed:
            break


def _fallback(lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """Midpoint of finite bounds, else 0 clipped into the bounds."""
    both = np.isfinite(lb) & np.isfinite(ub)
    mid = np.zeros(lb.size)
    mid[both] = 0.5 * (lb[both] + ub[both])
    return np.clip(mid, lb, ub)


def _control_guess(ph: Phase, tau: np.ndarray) -> np.ndarray:
    base = _fallback(ph.u_lb, ph.u_ub)
    U = np.repeat(base[:, None], tau.size, 1)
    for name, (a, b) in ph.u_guess.items():
        U[ph.input_index(name)] = a + (b - a) * tau
    return U


def interpolated_guess(tr: Transcription) -> Guess:
    """States ramp linearly between the boundary values; controls at their guess or mid-range."""
    out = []
    for ph, lay, (s, e) in zip(tr.problem.phases, tr.layouts, _endpoints(tr.problem)):
        tau_x = tr.method.node_tau(lay.fractions, "x")
        tau_u = tr.method.node_tau(lay.fractions, "u")
        fb = _fallback(ph.x_lb, ph.x_ub)
        s = np.where(np.isnan(s), fb, s)
        e = np.where(np.isnan(e), fb, e)
        X = s[:, None] + (e - s)[:, None] * tau_x[None, :]
        X = np.clip(X, ph.x_lb[:, None], ph.x_ub[:, None])
        out.append((ph.duration.initial_guess, X, _control_guess(ph, tau_u)))
    return out


def simulated_guess(tr: Transcription) -> Guess:
    """Forward-simulate each phase under the control guess from the (linked) start state.

    States leaving their bounds are clipped; a phase whose simulation fails falls back to the
    interpolated guess.
    """
    base = interpolated_guess(tr)
    out = []
    x_prev_end = None
    for k, (ph, lay) in enumerate(zip(tr.problem.phases, tr.layouts)):
        T, X_lin, U = base[k]
        x0 = X_lin[:, 0].copy()
        if x_prev_end is not None:
            for lk in tr.problem.linkages:
                if lk.b == k and lk.a == k - 1:
                    pa = tr.problem.phases[lk.a]
                    for st, off in zip(lk.states, lk.offset):
                        x0[ph.state_index(st)] = x_prev_end[pa.state_index(st)] + off
        fixed = np.isfinite(ph.x0_lb) & (ph.x0_lb == ph.x0_ub)
        x0[fixed] = ph.x0_lb[fixed]
        tau_x = tr.method.node_tau(lay.fractions, "x")
        tau_u = tr.method.node_tau(lay.fractions, "u")

        def u_of(t: float) -> np.ndarray:
            return np.array([np.interp(t / T, tau_u, U[i]) for i in range(ph.nu)])

        def rhs(t: float, x: np.ndarray) -> np.ndarray:
            return np.asarray(ph.f(x, u_of(t))).ravel()

        from scipy.integrate import solve_ivp  # here, not at import: the solve path needs it only for this guess

        try:
            sol = solve_ivp(rhs, (0.0, T), x0, t_eval=tau_x * T, rtol=1e-6, atol=1e-8)
            ok = sol.success and sol.y.shape[1] == tau_x.size and np.all(np.isfinite(sol.y))
        except (RuntimeError, ValueError):
            ok = False
        X = np.clip(sol.y, ph.x_lb[:, None], ph.x_ub[:, None]) if ok else X_lin
        out.append((T, X, U))
        x_prev_end = X[:, -1]
    return out


def solution_guess(tr: Transcription, sol: Solution) -> Guess:
    """Interpolate a previous solution (matched by phase name, else by position) onto ``tr``'s nodes."""
    base = interpolated_guess(tr)
    out = []
    for k, (ph, lay) in enumerate(zip(tr.problem.phases, tr.layouts)):
        try:
            ps = sol.phase(ph.name)
        except KeyError:
            ps = sol.phases[k] if k < len(sol.phases) else None
        if ps is None or ps.state_names != ph.state_names or ps.input_names != ph.input_names:
            out.append(base[k])
            continue
        T = float(np.clip(ps.duration, *ph.duration.bounds))
        t_x = ps.t0 + ps.duration * tr.method.node_tau(lay.fractions, "x")
        t_u = ps.t0 + ps.duration * tr.method.node_tau(lay.fractions, "u")
        X = ps.state(t_x)
        # controls: evaluate inside the interval a node belongs to (Radau nodes sit at interval ends)
        U = ps.control(np.clip(t_u - 1e-12 * max(ps.duration, 1.0), ps.t0, ps.t_end))
        out.append((T, X, U))
    return out
