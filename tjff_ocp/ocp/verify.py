"""Verification of a solution by re-integration, and h-mesh refinement driven by it.

Each phase is re-integrated with CVODES (adaptive BDF, relative and absolute tolerance 1e-10 on
the scaled state) under the interpolated controls (the collocation polynomials, clipped to the
input bounds; the transcription bounds the polynomials between the nodes through their Bernstein
coefficients, so the clip removes only IPOPT's bound relaxation, ~1e-8: before, a clipped
overshoot of 6e-3 rad/s at the start of a rotor-speed bang arc re-simulated at 1.45e-3 where the
unclipped polynomial gave 2e-5, a floor no mesh refinement lowered), interval by interval because
the control polynomials jump at mesh points:

* the **global** error of a phase: start from the solution's state at the phase start, chain the
  intervals, and compare with the collocation polynomial at check points in every interval;
* the **local** error of each interval: start from the solution's state at the interval start.
  It drives h-refinement (as GPOPS-II and Dymos do with their error estimates): intervals whose
  local error is largest are split and the problem is re-solved, warm-started.

Errors are normalized by each state's nominal magnitude ``x_scale`` (so 1e-3 means 1 mm for a
1 m position scale) and the maximum over states and check points is reported.

BDF stays (issue 14): Adams-Moulton with functional iteration at the same tolerance cost 0.38 x
the CPU and agreed to 2e-8 on the water exit, but on a refined underwater transit (97 intervals)
it reported 3.79e-4 where BDF at 1e-10 and at 1e-13 both give 9.45e-3: a false "solved".
The chained re-simulation is one ``mapaccum`` call and the local errors run on two threads (the
same numbers as separate calls).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from tjff_ocp.ocp.methods import lagrange_basis
from tjff_ocp.ocp.solution import PhaseSolution

__all__ = ["resimulate_phase", "resimulate_phases", "refine_mesh", "check_tau", "bound_excess"]

_INTEGRATOR_CACHE: dict[tuple, ca.Function] = {}


def check_tau(method) -> np.ndarray:
    """Local check points of an interval: six equally spaced points, the state and control nodes
    (all in (0, 1])."""
    pts = np.concatenate([np.linspace(0.0, 1.0, 7)[1:], method.tau_x[1:], method.tau_u])
    pts = np.array(sorted(set(np.round(pts, 12).tolist())))  # (np.unique imports numpy.ma: 11 ms)
    return pts[pts > 0]


def _integrator(f: ca.Function, method, x_scale: np.ndarray, u_lb: np.ndarray, u_ub: np.ndarray,
                tau_out: np.ndarray, tol: float) -> ca.Function:
    """CVODES integrator over one interval in normalized time, controls as polynomial parameters."""
    nx, nu = f.size1_in(0), f.size1_in(1)
    n_c = len(method.tau_u)
    key = (f.serialize(), method.signature(), x_scale.tobytes(), u_lb.tobytes(), u_ub.tobytes(),
           tau_out.tobytes(), tol)
    if key in _INTEGRATOR_CACHE:
        return _INTEGRATOR_CACHE[key]
    xs = ca.SX.sym("xs", nx)  # scaled state
    tau = ca.SX.sym("tau")
    Ub = ca.SX.sym("Ub", nu, n_c)  # control node values of the interval
    h = ca.SX.sym("h")
    coeffs = ca.mtimes(Ub, ca.DM(lagrange_basis(method.tau_u)))  # (nu, n_c) polynomial coefficients
    u = coeffs[:, 0]
    for j in range(1, n_c):
        u = u * tau + coeffs[:, j]
    lb = ca.DM(np.where(np.isfinite(u_lb), u_lb, -1e20))
    ub = ca.DM(np.where(np.isfinite(u_ub), u_ub, 1e20))
    u = ca.fmin(ca.fmax(u, lb), ub)
    sc = ca.DM(x_scale)
    xdot = h * f(xs * sc, u) / sc
    dae = {"x": ca.vertcat(xs, tau), "p": ca.vertcat(ca.vec(Ub), h), "ode": ca.vertcat(xdot, 1.0)}
    opts = {"reltol": tol, "abstol": tol, "max_num_steps": 200000}
    F = ca.integrator("resim", "cvodes", dae, 0.0, [float(t) for t in tau_out], opts)
    _INTEGRATOR_CACHE[key] = F
    _CHAINS.pop(key, None)
    if len(_INTEGRATOR_CACHE) > 32:
        old = next(iter(_INTEGRATOR_CACHE))
        _INTEGRATOR_CACHE.pop(old)
        _CHAINS.pop(old, None)
    return F


#: Chained and parallel forms of the cached integrators, per (integrator key, N).
_CHAINS: dict[tuple, dict[int, tuple[ca.Function, ca.Function]]] = {}
#: Threads of the local-error map (the intervals are independent; 2 cores in CI).
_THREADS = 2


def _chained(F: ca.Function, N: int) -> tuple[ca.Function, ca.Function]:
    """``(global, local)`` for ``N`` intervals: ``global(x0, P)`` integrates interval after interval
    (each from the end state of the previous one, as the Python loop did: one call instead of N);
    ``local(X0, P)`` integrates every interval from its own start, on ``_THREADS`` threads.
    Both call the same CVODES integrator ``F`` with the same inputs, so the numbers are those of
    separate calls."""
    key = next((k for k, v in _INTEGRATOR_CACHE.items() if v is F), None)
    per = _CHAINS.setdefault(key, {}) if key is not None else {}
    if N in per:
        return per[N]
    nx1 = F.size1_in(F.index_in("x0"))
    xs = ca.MX.sym("x0", nx1)
    p = ca.MX.sym("p", F.size1_in(F.index_in("p")))
    xf = F(x0=xs, p=p)["xf"]
    step = ca.Function("resim_step", [xs, p], [ca.vertcat(xf[:-1, -1], 0.0), xf])  # the end state, tau reset
    out = (step.mapaccum("resim_chain", N), F.map(N, "thread", _THREADS))
    if key is not None:
        per[N] = out
    return out


def resimulate_phase(ph: PhaseSolution, f: ca.Function, tol: float = 1e-10,
                     local: bool = True) -> dict[str, np.ndarray | float]:
    """Re-integrate one phase under its interpolated controls.

    Parameters
    ----------
    ph
        The phase result.
    f
        Its dynamics ``f(x, u) -> xdot``.
    tol
        CVODES relative and absolute tolerance (on the scaled state).
    local
        Also compute the per-interval local errors (for mesh refinement).

    Returns
    -------
    dict with ``error`` (max normalized global error), ``interval_errors`` (local, (N,)) if
    ``local``, ``t`` and ``x_sim`` (the chained re-simulation at the check points) and ``x_col``
    (the collocation polynomial there).
    """
    return _integrate(_prepare(ph, f, tol), local)


def resimulate_phases(phases: list[PhaseSolution], fs: list[ca.Function], tol: float = 1e-10,
                      local: bool = True) -> list[dict[str, np.ndarray | float]]:
    """:func:`resimulate_phase` for every phase of a solution, two phases at a time on two threads.

    The integrators (symbolic: CasADi's symbolic construction is not thread-safe) are built here
    one after the other; the integrations then run concurrently (CasADi evaluates without the
    GIL). Each phase's integrations are the same calls with the same inputs as
    :func:`resimulate_phase`'s, so the numbers are the same to the bit.
    """
    preps = [_prepare(ph, f, tol) for ph, f in zip(phases, fs)]
    if len(preps) < 2 or _THREADS < 2:
        return [_integrate(pr, local) for pr in preps]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=_THREADS, thread_name_prefix="tjff-resim") as pool:
        return list(pool.map(lambda pr: _integrate(pr, local), preps))


def _prepare(ph: PhaseSolution, f: ca.Function, tol: float) -> dict:
    """The integrators of a phase's re-simulation (built here) and their inputs."""
    m = ph.method
    tau_out = check_tau(m)
    F = _integrator(f, m, np.asarray(ph.x_scale, float), np.asarray(ph.u_lb, float), np.asarray(ph.u_ub, float),
                    tau_out, tol)
    chain, local_map = _chained(F, ph.N)
    return {"ph": ph, "F": F, "chain": chain, "local_map": local_map, "n_out": tau_out.size, "tau_out": tau_out}


def _integrate(pr: dict, local: bool) -> dict[str, np.ndarray | float]:
    """The re-simulation of :func:`resimulate_phase` from :func:`_prepare`'s integrators."""
    ph, F, chain, local_map, n_out, tau_out = (pr[k] for k in ("ph", "F", "chain", "local_map", "n_out", "tau_out"))
    m = ph.method
    N = ph.N
    h = ph.duration * ph.fractions
    sc = np.asarray(ph.x_scale, float)[:, None]
    mesh = ph.t_mesh
    P = np.vstack([np.column_stack([ph.u[:, m.u_block(i)].ravel(order="F") for i in range(N)]), h[None, :]])
    # collocation polynomial at the check points
    t_chk = (mesh[:-1, None] + np.diff(mesh)[:, None] * tau_out[None, :]).ravel()
    itv = np.repeat(np.arange(N), tau_out.size)
    x_col = ph.state(t_chk, interval=itv)
    # chained (global) re-simulation
    x_sim = np.zeros_like(x_col)
    x0 = ph.x[:, 0] / sc[:, 0]
    ok = True
    try:  # all intervals in one call
        x_sim[:] = np.array(chain(np.append(x0, 0.0), P)[1])[:-1, :] * sc
    except RuntimeError:  # an interval failed: find which, interval by interval
        for i in range(N):
            try:
                res = F(x0=np.append(x0, 0.0), p=P[:, i])
            except RuntimeError:
                ok = False
                x_sim[:, i * n_out:] = np.nan
                break
            xf = np.array(res["xf"])[:-1, :]
            x_sim[:, i * n_out:(i + 1) * n_out] = xf * sc
            x0 = xf[:, -1]
    err = np.abs(x_sim - x_col) / sc
    g_err = float(np.max(err)) if ok and np.all(np.isfinite(err)) else float("inf")
    out: dict[str, np.ndarray | float] = {"error": g_err, "t": t_chk, "x_sim": x_sim, "x_col": x_col}
    if local:
        X0 = np.column_stack([ph.x[:, m.x_block(i)][:, 0] for i in range(N)]) / sc
        try:
            res = local_map(x0=np.vstack([X0, np.zeros((1, N))]), p=P)
            xf = np.array(res["xf"])[:-1, :] * sc
            e_loc = np.abs(xf - x_col) / sc
            out["interval_errors"] = np.max(e_loc.reshape(-1, N, n_out), axis=(0, 2))
        except RuntimeError:
            out["interval_errors"] = np.full(N, np.inf)
    return out


def refine_mesh(fractions: np.ndarray, interval_errors: np.ndarray, tol: float, order: int,
                max_intervals: int = 400, global_error: float | None = None) -> np.ndarray | None:
    """Split the intervals whose local error is too large for the global tolerance.

    The local target is ``tol / 4``, tightened by the phase's error amplification
    ``A = global_error / max(local errors)`` when the open-loop re-simulation amplifies local
    errors (unstable or marginally stable modes): ``target = tol / (4 A)``. An interval with local
    error ``e > target`` is split into ``n = ceil((e/target)^(1/(order+1)))`` equal pieces (2..4);
    if none exceeds it the worst quarter is halved. Returns the new fractions, or ``None`` if
    nothing can be split (``max_intervals`` reached).
    """
    e = np.asarray(interval_errors, dtype=float)
    e = np.where(np.isfinite(e), e, 1e300)
    target = tol / 4.0
    e_max = float(np.max(e)) if e.size else 0.0
    if global_error is not None and np.isfinite(global_error) and e_max > 0 and global_error > e_max:
        target = target / (global_error / e_max)
    n = np.ones(e.size, dtype=int)
    bad = e > target
    if not bad.any():
        k = max(1, e.size // 4)
        bad = np.zeros(e.size, dtype=bool)
        bad[np.argsort(e)[-k:]] = True
    ratio = np.maximum(e[bad] / target, 1.0)
    n[bad] = np.clip(np.ceil(ratio ** (1.0 / (order + 1))), 2, 4).astype(int)
    if e.size >= max_intervals:
        return None
    while n.sum() > max_intervals:
        # keep the splits of the worst intervals only
        j = np.argmin(np.where(n > 1, e, np.inf))
        n[j] = 1
        if (n > 1).sum() == 0:
            return None
    return np.concatenate([np.full(k, fr / k) for fr, k in zip(fractions, n)])


def bound_excess(ps: PhaseSolution, phase, samples: int = 20) -> dict[str, dict]:
    """How far the collocation polynomials leave each bound between the nodes, sampled densely.

    The NLP imposes bounds and path constraints at the nodes only; between them the state and
    control polynomials may overshoot. Each interval is sampled at ``samples`` equally spaced points
    (plus the phase end) and every finite state bound, input bound and path constraint of
    ``phase`` (a :class:`~tjff_ocp.ocp.problem.Phase`) is evaluated there.

    Returns
    -------
    dict
        ``{"path.rotors_in_water": {"max_excess": e, "component": "rotor_2", "time_s": t, "unit": "m"},
        "state.z_n": ..., "input.omega_1": ...}``: ``e >= 0`` in the constraint's own units
        (0: the polynomial stays inside); only constraints with a finite bound are listed.
    """
    t, itv = ps.grid("uniform", refine=max(int(samples), 1))
    X = ps.state(t, interval=itv)
    U = ps.control(t, interval=itv)
    out: dict[str, dict] = {}

    def put(key: str, vals: np.ndarray, lb: np.ndarray, ub: np.ndarray, labels, unit: str) -> None:
        vals = np.atleast_2d(vals)
        ex = np.maximum(np.where(np.isfinite(lb)[:, None], lb[:, None] - vals, -np.inf),
                        np.where(np.isfinite(ub)[:, None], vals - ub[:, None], -np.inf))
        if not np.isfinite(ex).any():
            return
        r, c = np.unravel_index(int(np.argmax(ex)), ex.shape)
        out[key] = {"max_excess": float(max(ex[r, c], 0.0)), "component": str(labels[r]),
                    "time_s": float(t[c]), "unit": unit}

    for i, n in enumerate(ps.state_names):
        put(f"state.{n}", X[i], np.array([phase.x_lb[i]]), np.array([phase.x_ub[i]]), [n], ps.state_units[i])
    for i, n in enumerate(ps.input_names):
        put(f"input.{n}", U[i], np.array([phase.u_lb[i]]), np.array([phase.u_ub[i]]), [n], ps.input_units[i])
    for c in phase.path:
        vals = np.array(c.fun.map(t.size)(X, U)).reshape(-1, t.size)
        put(f"path.{c.name}", vals, np.asarray(c.lb, float), np.asarray(c.ub, float), c.labels, "")
    return out
