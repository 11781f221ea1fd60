"""Solve an :class:`~tjff_ocp.ocp.problem.OcpProblem`: transcribe, IPOPT, verify by re-simulation,
refine the mesh until the re-simulation error is within tolerance, and report honestly.

A solve is ``"solved"`` only if the NLP solver (IPOPT, or FATROP on the stage-wise layout of
:mod:`tjff_ocp.ocp.stagewise`) converged **and** every phase re-simulates within ``resim_tol``. Otherwise the status says what went wrong (``"inaccurate"``, ``"infeasible"``,
``"failed"``), the worst violated constraints are listed by name and phase, and the returned
solution holds the best (least infeasible) iterate.
"""
from __future__ import annotations

import contextlib
import functools
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from tjff_ocp.ocp.guess import interpolated_guess, simulated_guess, solution_guess
from tjff_ocp.ocp.methods import Method, Radau
from tjff_ocp.ocp.diagnose import CpuDeadline, first_solve_wall, first_solve_wall_pending, first_stop_record, resumed_outcome
from tjff_ocp.ocp.diagnose import hedge_text, wall_stopped_text
from tjff_ocp.ocp.presolve import PRESOLVE_START_OPTIONS, mapped_start, predicted_meshes, presolve_coarse, refined_start
from tjff_ocp.ocp.presolve import ipopt_inertia_correct
from tjff_ocp.ocp.problem import OcpProblem
from tjff_ocp.ocp.progress import Progress
from tjff_ocp.ocp.solution import PhaseSolution, Solution, load_solution
from tjff_ocp.ocp.transcription import Transcription, _IterationRecorder, _default_meshes, transcribe
from tjff_ocp.ocp.verify import bound_excess, refine_mesh, resimulate_phases
from tjff_ocp.ocp.warm import (PREDICTOR_OPTIONS, WARM_PREDICTORS, homotopy_predictor, shift_onto_boundaries,
                               tangent_predictor)

__all__ = ["solve", "CONVERGED", "WARM_START_OPTIONS", "WARM_RESOLVE_OPTIONS", "SOLVERS"]

#: NLP solvers: ``"ipopt"`` (MUMPS, the engine's own layout) and ``"fatrop"`` (stage-wise layout).
SOLVERS = ("ipopt", "fatrop")

#: IPOPT return statuses counted as converged.
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_INFEASIBLE = ("Infeasible_Problem_Detected",)

#: IPOPT options used when primal and dual values of a previous solve are given.
WARM_START_OPTIONS: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "mu_init": 1e-6,
    # adaptive mu from a warm point: a bound that cuts the previous optimum slightly is handled in
    # 6 iterations on the underwater transit (monotone from mu_init: 16); see BENCHMARKS.md
    "mu_strategy": "adaptive",
}

#: IPOPT options of a re-solve warm-started from a previous solution on the same layout (over
#: :data:`WARM_START_OPTIONS`, every round of that re-solve; not the cold path's warm-started
#: rounds): the equality multipliers take the step that minimizes the dual infeasibility instead of
#: the primal step length, which the hull rows' active-set changes cut (26 small changes of the four
#: shipped maneuvers: 427 -> 391 iterations, within 10 and no refinement 12 -> 14 of 26;
#: BENCHMARKS.md, planner robustness, warm re-solve s14-warm5)
WARM_RESOLVE_OPTIONS: dict[str, Any] = {"alpha_for_y": "min-dual-infeas"}

#: IPOPT iterations allowed from the tangential predictor's point before the warm start falls back
#: to the stretched previous optimum (from the predictor: 5-17 where it went well, 54-131 where not;
#: a cap of 15 cut two good ones, BENCHMARKS.md, warm re-solve)
_PREDICTOR_MAX_ITER = 25

#: IPOPT options for a re-solve on a refined mesh started from the interpolated previous solution.
_REFINE_OPTIONS: dict[str, Any] = {"mu_init": 1e-4, "bound_push": 1e-6, "bound_frac": 1e-6}
#: in a refinement round, phases whose re-simulation error exceeds this fraction of the tolerance
#: are refined too (not only those above it)
_MARGIN = 0.8
#: a converged pre-solve whose least infeasibility is at most this (IPOPT's default ``constr_viol_tol``,
#: which its convergence test holds; seed 19 surface_dive[23]: 8.5e-6 at tol 1e-5) exempts the first mesh
#: from the verdict's wall points (diagnose.FIRST_SOLVE_WALL): the maneuver has been shown feasible
WALL_EXEMPT_INF = 1e-4
#: FATROP options for a start from a previous solution (refined mesh, or a primal warm start).
_REFINE_FATROP: dict[str, Any] = {"mu_init": 1e-4, "bound_push": 1e-6, "bound_frac": 1e-6}


def _under_first_solve_wall(fn: Callable[..., Solution]) -> Callable[..., Solution]:
    """Run ``fn`` (:func:`solve`) inside :func:`~tjff_ocp.ocp.diagnose.first_solve_wall` when its
    ``diagnose`` has wall points not yet in force: the solve before a maneuver's diagnosis then ends at the
    verdict's wall points too (the pre-solves and the first mesh)."""
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Solution:
        diagnose = kwargs.get("diagnose", False)
        if first_solve_wall_pending(diagnose):
            with first_solve_wall(diagnose):
                return fn(*args, **kwargs)
        return fn(*args, **kwargs)
    return wrapper


@_under_first_solve_wall
def solve(problem: OcpProblem, method: Method | None = None, *,
          guess: str | Solution | list[tuple[float, np.ndarray, np.ndarray]] = "interpolate",
          warm_start: Solution | str | Path | None = None, ipopt_options: dict[str, Any] | None = None,
          solver: str = "ipopt", fatrop_options: dict[str, Any] | None = None, resim_tol: float = 1e-3,
          refine: bool = True, max_refinements: int = 8, max_intervals: int = 400,
          meshes: list[np.ndarray] | None = None, verbose: bool = True, cache: bool = True,
          progress: Progress | None = None, diagnose: bool | dict[str, Any] = False,
          stall_iterations: int = 80, presolve: int | None = None, warm_predictor: bool | str = "homotopy",
          presolved: tuple | None = None) -> Solution:
    """Solve a multi-phase optimal-control problem.

    Parameters
    ----------
    problem
        The declarative problem.
    method
        Transcription; default ``Radau(N=20, degree=3)``.
    guess
        ``"interpolate"`` (linear in the boundary values), ``"simulate"`` (forward simulation of the
        control guess), a :class:`Solution` to interpolate from, or node values: per phase an
        unscaled ``(T, X, U)`` on the transcription's nodes (``X`` (nx, N d + 1), ``U`` (nu, N d)
        for Radau of degree d on N intervals), as :meth:`Transcription.unpack` returns them.
    warm_start
        A previous solution (or its ``.npz`` file). On the same layout its primal and dual values
        are used (IPOPT ``warm_start_init_point``, :data:`WARM_START_OPTIONS` and
        :data:`WARM_RESOLVE_OPTIONS`); otherwise it is interpolated as a primal guess.
    ipopt_options
        IPOPT options overriding :data:`~tjff_ocp.ocp.transcription.DEFAULT_IPOPT`.
    solver
        ``"ipopt"`` (default) or ``"fatrop"``: the structure-exploiting solver on the stage-wise
        layout (Radau only; raises :class:`~tjff_ocp.ocp.stagewise.StagewiseUnsupported`, one line,
        for a problem it cannot lay out). With FATROP a warm start uses the previous primal values
        only.
    fatrop_options
        FATROP options overriding :data:`~tjff_ocp.ocp.stagewise.DEFAULT_FATROP`; the key ``layout``
        (``"stagewise"`` default, or ``"condensed"``) chooses the stage layout
        (:data:`~tjff_ocp.ocp.stagewise.LAYOUTS`) and is not passed to FATROP.
    resim_tol
        Tolerance on the max normalized re-simulation error of every phase.
    refine, max_refinements, max_intervals
        h-refinement until ``resim_tol`` is met: at most this many re-solves and intervals per phase.
        Error-driven: intervals are split where the local error is large; a phase whose error fell
        by less than 30 % in the last round is split uniformly; two rounds in a row that make the
        error grow stop the refinement.
    meshes
        Initial interval fractions per phase (default uniform).
    verbose
        Without ``progress``: show IPOPT's iteration log (``print_level`` 5) and refinement progress
        on stdout; ``False``: silent (``print_level`` 0).
    cache
        Reuse the symbolic build of a problem with the same structure.
    progress
        A :class:`~tjff_ocp.ocp.progress.Progress` view: the solver's log goes through it (to its
        log file, and compact or raw to its stream) and the stages (mesh, refinement) are shown;
        ``verbose`` is then ignored.
    diagnose
        On an infeasible or failed solve, run the elastic re-solve of :mod:`tjff_ocp.ocp.diagnose`
        (``True``, or keyword arguments of :func:`~tjff_ocp.ocp.diagnose.elastic_diagnosis` such as
        :func:`~tjff_ocp.ocp.diagnose.maneuver_diagnosis_options` for a maneuver file's keys):
        ``solution.diagnosis`` names the limits that must move. With it, the first (cold) solve
        stops early when no iterate has come within 1e-3 of feasibility after ``stall_iterations``
        iterations (or within 1e-6 after three times as many); if the elastic re-solve then needs no limit moved, the solve resumes from its
        (feasible) trajectory instead of reporting failure.
    stall_iterations
        The early-stop budget above (IPOPT only).
    warm_predictor
        With a warm start on the same layout (IPOPT), where IPOPT starts: ``"homotopy"`` (the
        default) from :func:`~tjff_ocp.ocp.warm.homotopy_predictor`, two SQP steps from the previous
        optimum to the changed bounds, each QP solved exactly by a parametric active-set method
        (26 small changes of the shipped maneuvers: 24 within 10 IPOPT iterations against 14 from
        the stretch, 0.7 x its CPU, the homotopy's own CPU included; BENCHMARKS.md, warm re-solve
        round 8); ``"tangent"`` (or ``True``) from the tangential predictor of
        :func:`~tjff_ocp.ocp.warm.tangent_predictor`; ``"stretch"`` (or ``False``) from the
        stretched previous optimum (:func:`~tjff_ocp.ocp.warm.shift_onto_boundaries`).
        Needs a solution saved with its bounds (this version); otherwise the stretch is used. A
        predicted start that has not converged after 25 IPOPT iterations is abandoned for the
        stretch (``history[0]["predictor"]["fallback"]``; its iterations are counted).
    presolve
        Intervals per phase of a coarse pre-solve (IPOPT, a cold start from ``guess`` only): its
        optimum, primal and dual values mapped onto the first mesh, warm-starts the solve there
        (:func:`tjff_ocp.ocp.presolve.presolve_coarse`, :func:`~tjff_ocp.ocp.presolve.mapped_start`). With ``refine``, the coarse optimum's
        re-simulation first sizes the first mesh: a phase it predicts above the tolerance is refined
        before its first solve (:func:`tjff_ocp.ocp.presolve.predicted_meshes`; the numbers in
        ``history[0]["presolve"]["predicted_mesh"]``). ``None``: no pre-solve.
    presolved
        ``(coarse transcription, coarse solution or None, info)`` of a pre-solve done elsewhere (the
        library of solved neighbours, :mod:`tjff_ocp.ocp.library`), used in place of
        :func:`~tjff_ocp.ocp.presolve.presolve_coarse` (with ``presolve`` set to its intervals).

    Returns
    -------
    Solution
        Check ``solution.success``; :meth:`Solution.report` says what failed.
    """
    method = method or Radau(N=20, degree=3)
    if solver not in SOLVERS:
        raise _stagewise().StagewiseUnsupported(f"unknown solver {solver!r}; expected one of {', '.join(SOLVERS)}")
    fatrop = solver == "fatrop"
    user_opts = dict((fatrop_options if fatrop else ipopt_options) or {})
    condensed = fatrop and _fatrop_layout(user_opts.pop("layout", "stagewise")) == "condensed"
    if not verbose and progress is None:
        user_opts.setdefault("print_level", 0)
    if progress is not None and not fatrop:
        user_opts.setdefault("print_user_options", "yes")  # the log file records the options IPOPT used
    name = "FATROP" if fatrop else "IPOPT"
    if isinstance(warm_start, (str, Path)):
        warm_start = load_solution(warm_start)

    if warm_start is not None and meshes is None and len(warm_start.phases) == len(problem.phases) and \
            all(w.name == ph.name and w.method.signature() == method.signature()
                for w, ph in zip(warm_start.phases, problem.phases)):
        meshes = [np.asarray(w.fractions, dtype=float) for w in warm_start.phases]  # reuse its (refined) mesh
    pre: dict[str, Any] | None = None
    coarse = None
    # a solve under the verdict's wall points was stopped by the clock already (the library's pre-solve): a cold
    # pre-solve would stop at its first iteration, after its build (2.6 s of wall time at load ~19, s14-diag9)
    skip_pre = bool(diagnose) and presolved is None and _IterationRecorder.stall_wall is not None and \
        _IterationRecorder.wall_stop_seen
    if skip_pre and presolve and progress is not None:
        progress.note("pre-solve skipped: the solve before was stopped at the verdict's wall-time deadline")
    if presolve and not fatrop and warm_start is None and isinstance(guess, str) and not skip_pre and \
            max(fr.size for fr in _default_meshes(problem, method, meshes)) > presolve:
        # the coarse solve first: its solution may refine the first mesh before it is built
        tr_c, sol_c, pre = presolved if presolved is not None else presolve_coarse(
            problem, method, int(presolve), {"guess": lambda t: _start_point(t, guess, None)["w"]}, user_opts,
            cache, progress, stall_iterations)
        if getattr(tr_c.recorder, "wall_stalled", False):
            pre["wall_stalled"] = True  # stopped by the clock (diagnose.FIRST_SOLVE_WALL): the first mesh stops at once
        if sol_c is not None:
            coarse = (tr_c, sol_c)
            # a converged pre-solve shows the maneuver feasible: the clock (the verdict's wall points) no
            # longer stops the first mesh, which only takes time on a loaded machine (seed 19 of the sweep,
            # load ~15: 4 of 100 feasible variants stopped after 13-20 first-mesh iterations and ended
            # ``failed``, BENCHMARKS.md, s14-sweep9)
            pre["feasible_seen"] = float(getattr(tr_c.recorder, "best_inf", np.inf)) <= WALL_EXEMPT_INF
            if refine:
                meshes0 = _default_meshes(problem, method, meshes)
                meshes, pre["predicted_mesh"] = predicted_meshes(problem, meshes0, sol_c, resim_tol, max_intervals)
                if progress is not None and any(a.size != b.size for a, b in zip(meshes, meshes0)):
                    progress.note(f"pre-solve: re-simulation error {max(pre['predicted_mesh']['coarse_error']):.2e} "
                                  f"predicts the first mesh above {resim_tol:.1e}; intervals "
                                  f"{[a.size for a in meshes0]} -> {[a.size for a in meshes]}")
    if progress is not None:
        progress.stage(f"build the NLP ({method}, {len(problem.phases)} phases)")
    tr = _transcribe(problem, method, meshes, cache, fatrop, condensed)
    history: list[dict[str, Any]] = []
    total_build = tr.graph_time
    total_solve = 0.0
    total_iter = 0
    # the pre-solve's optimum mapped onto the first mesh; without one (or if it did not converge), the guess
    start: dict[str, Any] = (_start_point(tr, guess, warm_start, False if fatrop else warm_predictor) if coarse is None
                             else {**mapped_start(tr, *coarse), "presolved": True})
    # a re-solve from a previous solution's primal and dual values (the warm-start path)
    warm_resolve = warm_start is not None and not fatrop and start.get("lam_x") is not None
    if pre is not None:
        if pre["stalled"]:  # no progress towards feasibility on the coarse mesh: a shorter budget here
            stall_iterations = max(10, stall_iterations // 4)
        total_iter, total_solve = pre["iterations"], pre["solve_time_s"]
        total_build += pre["build_time_s"]
    sol: Solution | None = None
    n_ref = 0
    diagnosis: dict[str, Any] | None = None
    prev_errs: tuple[float, list[float]] | None = None  # (max, per phase) of the previous refinement round
    n_grow = 0
    stall = bool(diagnose) and not fatrop and warm_start is None
    resume_deadline: float | None = None  # after a ``no_limit`` diagnosis: the diagnosis' CPU deadline
    resume_wall: float | None = None  # ... and its hard wall deadline (diagnose.RUN_WALL_S from the command's start)
    resumed_at: int | None = None  # the history index of the first resumed solve
    first_stop: dict[str, Any] | None = None  # the solve before the diagnosis, stopped by the clock
    while True:
        opts = dict(user_opts)
        if fatrop:
            if start.pop("lam_x", None) is not None or start.get("refined") or warm_start is not None:
                for k, v in _REFINE_FATROP.items():  # FATROP: primal warm start only, small barrier
                    opts.setdefault(k, v)
        if start.get("lam_x") is not None:
            tangent = start.get("predictor") and start["predictor"].get("method") != "homotopy"
            for k, v in ({**WARM_START_OPTIONS, **PREDICTOR_OPTIONS} if tangent else
                         {**WARM_START_OPTIONS, **PRESOLVE_START_OPTIONS} if start.get("presolved") else
                         WARM_START_OPTIONS).items():
                opts.setdefault(k, v)
            if start.get("predictor"):
                opts["max_iter"] = min(int(opts.get("max_iter", 3000)), _PREDICTOR_MAX_ITER)
        elif start.get("refined") and not fatrop:
            for k, v in _REFINE_OPTIONS.items():
                opts.setdefault(k, v)
        if warm_resolve:
            for k, v in WARM_RESOLVE_OPTIONS.items():
                opts.setdefault(k, v)
        lbx, ubx, lbg, ubg = tr.bounds()
        sb0 = tr.solver_build_time
        nlp_solver = tr.solver(opts, equality=lbg == ubg) if fatrop else tr.solver(opts)
        total_build += tr.solver_build_time - sb0
        x0 = np.clip(start["w"], lbx, ubx)
        args: dict[str, Any] = {"x0": x0, "p": tr.parameters(), "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if start.get("lam_x") is not None:
            args["lam_x0"], args["lam_g0"] = start["lam_x"], start["lam_g"]
        if tr.recorder is not None:
            tr.recorder.stall_after = stall_iterations if stall else None
            tr.recorder.reset(lbg, ubg, lbx, ubx)
            tr.recorder.wall_exempt = bool(pre is not None and pre.get("feasible_seen"))
        if progress is not None:
            progress.stage(f"solve with {name} on mesh {n_ref + 1}: {'/'.join(str(lay.N) for lay in tr.layouts)} "
                           f"intervals, {tr.n_w} variables" + (" (warm start)" if "lam_x0" in args else ""))
        t0 = time.perf_counter()
        try:
            with progress.capture() if progress is not None else contextlib.nullcontext(), \
                    CpuDeadline(resume_deadline, resume_wall) as clock:
                res = nlp_solver(**args)
        except RuntimeError as exc:  # e.g. an option FATROP does not know
            if not fatrop:
                raise
            lines = [ln for ln in str(exc).splitlines() if ln.strip()]
            raise _stagewise().StagewiseUnsupported(f"solver fatrop: {lines[-1].split(': ', 1)[-1] if lines else exc}") from None
        dt = time.perf_counter() - t0
        stats = nlp_solver.stats()
        if fatrop:
            sw = _stagewise()
            ipopt_status, converged = sw.fatrop_status(stats, int(opts.get("max_iter", sw.DEFAULT_FATROP["max_iter"])))
        else:
            ipopt_status = str(stats.get("return_status", "unknown"))
            converged = ipopt_status in CONVERGED
        iters = int(stats.get("iter_count", 0))
        total_solve += dt
        total_iter += iters
        pred = start.pop("predictor", None)
        if pred is not None:
            total_solve += pred["cpu_s"]  # its linear solves are part of this solve's cost
        w = np.array(res["x"]).ravel()
        lam_x, lam_g = np.array(res["lam_x"]).ravel(), np.array(res["lam_g"]).ravel()
        g = np.array(res["g"]).ravel()
        f_val = float(res["f"])
        if not converged and tr.recorder is not None and tr.recorder.best is not None and \
                tr.recorder.best_inf < _infeasibility(w, g, lbx, ubx, lbg, ubg):
            best = tr.recorder.best
            w, g, f_val, lam_x, lam_g = best["x"], best["g"], best["f"], best["lam_x"], best["lam_g"]
        phases = _phase_solutions(tr, w)
        t_v = time.perf_counter()
        errs = []
        for ph_sol, r in zip(phases, resimulate_phases(phases, [ph.f for ph in problem.phases], local=True)):
            ph_sol.resim_error = float(r["error"])
            ph_sol.interval_errors = np.asarray(r["interval_errors"])
            errs.append(ph_sol.resim_error)
        verify_time = time.perf_counter() - t_v
        resim_err = float(max(errs))
        if progress is not None:
            reg = (f", inertia corrected in {progress.n_regularized} of {progress.n_iter_lines}"
                   if progress.n_iter_lines else "")
            progress.note(f"{name} {ipopt_status}: {iters} iterations in {dt:.1f} s{reg}, J = {f_val:.6g}; "
                          f"re-simulation error {resim_err:.2e} (tolerance {resim_tol:.1e}, "
                          f"{verify_time:.1f} s)")
        viol, max_viol = _violations(tr, w, g, lbx, ubx, lbg, ubg, phases)
        history.append({"solver": solver, "intervals": [p.N for p in phases], "ipopt_status": ipopt_status,
                        "iterations": iters,
                        "objective": f_val, "solve_time_s": dt, "verify_time_s": verify_time,
                        "resim_error": resim_err, "resim_error_per_phase": errs})
        if not fatrop:  # iterations whose primal step the fraction-to-the-boundary rule cut below 0.5
            history[-1]["short_steps"] = int(sum(a < 0.5 for a in stats.get("iterations", {}).get("alpha_pr", [])[1:]))
            # IPOPT's last factorizations had the right inertia unshifted: no saddle of the barrier
            # problem (False: it shifted the Hessian at the end, as at a saddle; not checked further)
            history[-1]["inertia_correct"] = ipopt_inertia_correct(stats.get("iterations", {}).get("regularization_size"))
        if pred is not None:
            history[-1]["predictor"] = pred
        out_of_time = (resume_deadline is not None or resume_wall is not None) and clock.hit
        if out_of_time:
            history[-1]["time_budget"] = True
            if not converged and sol is not None and sol.status == "inaccurate":
                break  # a refinement stopped at the deadline: the converged previous mesh stands
        stalled = tr.recorder is not None and tr.recorder.stalled
        if stalled and tr.recorder.wall_stalled:  # the clock, not the iterations: no evidence of infeasibility
            stalled = False
            first_stop = first_stop_record(diagnose, tr.recorder, total_iter)
            ipopt_status = f"{ipopt_status} (stopped at the verdict's wall-time deadline: least infeasibility " \
                           f"{tr.recorder.best_inf:.1e} after {first_stop['iterations']} iterations)"
        elif stalled:
            ipopt_status = f"{ipopt_status} (stalled: least infeasibility {tr.recorder.best_inf:.1e} after " \
                           f"{iters} iterations)"
        stall = False
        if converged and resim_err <= resim_tol:
            status = "solved"
        elif converged:
            status = "inaccurate"
        elif ipopt_status in _INFEASIBLE or stalled:
            status = "infeasible"
        else:
            status = "failed"
        if pred is not None and not converged:
            # the predicted start went astray (not converged within _PREDICTOR_MAX_ITER; the surface
            # dive, end depth +0.1 m: 131 iterations without this): start again from the stretched
            # previous optimum (iterations counted)
            pred["fallback"] = True
            start = _start_point(tr, guess, warm_start, False)
            continue
        sol = Solution(phases=phases, status=status, ipopt_status=ipopt_status, objective=f_val,
                       iterations=total_iter, build_time=total_build, solve_time=total_solve,
                       resim_error=resim_err, resim_tol=resim_tol, max_violation=max_viol, violations=viol,
                       refinements=n_ref, history=history,
                       nlp={"w": w, "lam_x": lam_x, "lam_g": lam_g, "layout_key": tr.layout_key(),
                            "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg})
        if status in ("infeasible", "failed") and diagnose and diagnosis is None:
            from tjff_ocp.ocp.diagnose import elastic_diagnosis

            if progress is not None:
                progress.note(f"{status} ({ipopt_status}): elastic re-solve over the limits")
            elif verbose:
                print(f"[tjff-ocp] {status} ({ipopt_status}): elastic re-solve over the limits", flush=True)
            kw = dict(diagnose) if isinstance(diagnose, dict) else {}
            for k in ("first_solve_wall", "command_start"):  # the solve's own (maneuver_diagnosis_options)
                kw.pop(k, None)
            kw.setdefault("ipopt_options", {k: v for k, v in user_opts.items() if k == "linear_solver"})
            with progress.capture() if progress is not None else contextlib.nullcontext():
                diagnosis = elastic_diagnosis(problem, **kw)
            if diagnosis["status"] == "no_limit":  # feasible after all: resume from the relaxed trajectory
                meshes_r = diagnosis.pop("resume_meshes", None)  # sized from its re-simulation (an option)
                if meshes_r is not None and any(m.size != lay.N for m, lay in zip(meshes_r, tr.layouts)):
                    tr = _transcribe(problem, method, meshes_r, cache, fatrop, condensed)
                    total_build += tr.graph_time
                start = {"w": tr.pack(solution_guess(tr, diagnosis.pop("solution"))), "refined": True}
                history[-1]["elastic"] = {k: v for k, v in diagnosis.items() if k != "solution"}
                # the resumed solve and its refinements end at the diagnosis' deadline (a feasible
                # spec near its threshold may otherwise take minutes)
                resume_deadline = diagnosis.get("cpu_deadline")
                resume_wall = diagnosis.get("wall_deadline")
                resumed_at = len(history)
                continue
            if diagnosis.get("as_written") is not None:  # near the threshold: the file as written solved
                sol_w = diagnosis.pop("as_written")
                diagnosis.pop("solution", None)
                history[-1]["elastic"] = dict(diagnosis)
                sol_w.history = history + sol_w.history
                sol_w.iterations += total_iter
                sol_w.solve_time += total_solve
                sol_w.build_time += total_build
                sol = sol_w
                break
            diagnosis.pop("solution", None)
            sol.diagnosis = diagnosis
            break
        if status != "inaccurate" or not refine or n_ref >= max_refinements:
            break
        if (resume_deadline is not None and time.process_time() >= resume_deadline) or \
                (resume_wall is not None and time.perf_counter() >= resume_wall):
            history[-1]["time_budget"] = True  # no time left for a refinement of the resumed solve
            break
        # error-driven policy: another round while the error still falls; two rounds in a row with a
        # growing error stop it; a phase whose error fell by less than 30 % since the last round
        # (the local estimates missed what drives the global error) is split uniformly
        if prev_errs is not None and resim_err > prev_errs[0]:
            n_grow += 1
            if n_grow >= 2:
                break
        else:
            n_grow = 0
        new_meshes = []
        grew = False
        for kph, (ph_sol, lay) in enumerate(zip(phases, tr.layouts)):
            # a phase within _MARGIN of the tolerance is refined in the same round (it costs no
            # extra round): otherwise a small change of the problem pushes it over and its warm
            # re-solve refines (water exit, end altitude +0.1 m: the breach at 0.94e-3 -> 1.08e-3)
            if ph_sol.resim_error > _MARGIN * resim_tol:
                stalled_ph = prev_errs is not None and ph_sol.resim_error > 0.7 * prev_errs[1][kph]
                if stalled_ph and 2 * lay.fractions.size <= max_intervals:
                    fr = np.repeat(lay.fractions / 2.0, 2)
                else:
                    fr = refine_mesh(lay.fractions, ph_sol.interval_errors, resim_tol, method.order, max_intervals,
                                     global_error=ph_sol.resim_error)
                if fr is not None:
                    new_meshes.append(fr)
                    grew = True
                    continue
            new_meshes.append(lay.fractions)
        if not grew:
            break
        prev_errs = (resim_err, list(errs))
        n_ref += 1
        if progress is not None:
            progress.note(f"mesh refinement {n_ref}: re-simulation error {resim_err:.2e} > {resim_tol:.1e}; "
                          f"intervals {[p.N for p in phases]} -> {[len(m) for m in new_meshes]}")
        elif verbose:
            print(f"[tjff-ocp] mesh refinement {n_ref}: re-simulation error {resim_err:.2e} > {resim_tol:.1e}; "
                  f"intervals {[p.N for p in phases]} -> {[len(m) for m in new_meshes]}", flush=True)
        tr_old, tr = tr, _transcribe(problem, method, new_meshes, cache, fatrop, condensed)
        total_build += tr.graph_time
        start = refined_start(tr, tr_old, sol, fatrop)

    assert sol is not None
    if pre is not None:
        history[0]["presolve"] = pre
    sol.bound_excess = {p.name: bound_excess(p, ph) for p, ph in zip(sol.phases, problem.phases)}
    if diagnosis is not None and not sol.diagnosis and not sol.success:
        sol.diagnosis = {k: v for k, v in diagnosis.items() if k != "solution"}
        if sol.diagnosis["status"] == "no_limit" and resumed_at is not None:
            resumed_outcome(sol.diagnosis, sol, history[resumed_at:])
    if first_stop is not None and sol.diagnosis:
        wall_stopped_text(sol.diagnosis, first_stop)
    if sol.diagnosis:  # what the run's deadline left unchecked (after the resumed solve's and the clock's texts)
        hedge_text(sol.diagnosis, diagnose.get("wall_tail") if isinstance(diagnose, dict) else None)
    sol.message = _message(sol, name)
    if sol.diagnosis:
        sol.message += f"; {sol.diagnosis['text']}"
    return sol


def _stagewise():  # type: ignore[no-untyped-def]
    """:mod:`tjff_ocp.ocp.stagewise` (FATROP's layouts), imported when a solve needs it: its 1500
    lines cost ~30 ms of every IPOPT run's start-up to compile and load (BENCHMARKS.md, main job, round 5)."""
    from tjff_ocp.ocp import stagewise

    return stagewise


def _transcribe(problem: OcpProblem, method: Method, meshes, cache: bool, fatrop: bool, condensed: bool = False):
    """The engine's transcription, or its stage-wise layout for FATROP."""
    if fatrop:
        return _stagewise().transcribe_stagewise(problem, method, meshes, cache=cache, condensed=condensed)
    return transcribe(problem, method, meshes, cache=cache)


def _fatrop_layout(value: Any) -> str:
    """The FATROP option ``layout`` checked (one line naming the choices)."""
    sw = _stagewise()
    if value not in sw.LAYOUTS:
        raise sw.StagewiseUnsupported(f"solver fatrop: option layout must be one of {', '.join(sw.LAYOUTS)} (got {value!r})")
    return str(value)


def _start_point(tr: Transcription, guess: str | Solution | list, warm: Solution | None,
                 predictor: bool | str = False) -> dict[str, Any]:
    if warm is not None:
        if warm.nlp.get("layout_key") == tr.layout_key() and "lam_g" in warm.nlp and \
                np.size(warm.nlp["w"]) == tr.n_w:
            old = tuple(warm.nlp.get(k) for k in ("lbx", "ubx", "lbg", "ubg"))
            kind = {True: "tangent", False: "stretch"}.get(predictor, predictor) if isinstance(predictor, bool) \
                else predictor
            if kind not in WARM_PREDICTORS:
                raise ValueError(f"unknown warm_predictor {predictor!r}; expected one of {', '.join(WARM_PREDICTORS)}")
            if kind != "stretch" and isinstance(tr, Transcription) and warm.ipopt_status in CONVERGED and \
                    all(b is not None for b in old):
                pr = (homotopy_predictor if kind == "homotopy" else tangent_predictor)(
                    tr, np.asarray(warm.nlp["w"], float), np.asarray(warm.nlp["lam_x"], float),
                    np.asarray(warm.nlp["lam_g"], float), old, tr.bounds())
                if pr is not None:
                    return {"w": pr.pop("w"), "lam_x": pr.pop("lam_x"), "lam_g": pr.pop("lam_g"), "predictor": pr}
            return {"w": shift_onto_boundaries(tr, warm.nlp["w"]), "lam_x": np.asarray(warm.nlp["lam_x"], float),
                    "lam_g": np.asarray(warm.nlp["lam_g"], float)}
        return {"w": tr.pack(solution_guess(tr, warm))}
    if isinstance(guess, Solution):
        return {"w": tr.pack(solution_guess(tr, guess))}
    if isinstance(guess, (list, tuple)):
        return {"w": tr.pack(_node_guess(tr, guess))}
    if guess == "simulate":
        return {"w": tr.pack(simulated_guess(tr))}
    if guess == "interpolate":
        return {"w": tr.pack(interpolated_guess(tr))}
    raise ValueError(f"unknown guess {guess!r}; expected 'interpolate', 'simulate', a Solution or node values")


def _node_guess(tr: Transcription, guess: list) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Node values checked against the transcription's layout (one line naming the phase and shape)."""
    if len(guess) != len(tr.layouts):
        raise ValueError(f"node guess has {len(guess)} phases; the problem has {len(tr.layouts)}")
    out = []
    for k, ((T, X, U), lay) in enumerate(zip(guess, tr.layouts)):
        X, U = np.asarray(X, float), np.asarray(U, float)
        if X.shape != lay.idx_X.shape or U.shape != lay.idx_U.shape:
            raise ValueError(f"node guess, phase {k}: X {X.shape} and U {U.shape}; expected "
                             f"{lay.idx_X.shape} and {lay.idx_U.shape} on this mesh")
        out.append((float(T), X, U))
    return out


def _phase_solutions(tr: Transcription, w: np.ndarray) -> list[PhaseSolution]:
    out = []
    t0 = 0.0
    for (T, X, U), ph, lay in zip(tr.unpack(w), tr.problem.phases, tr.layouts):
        ps = PhaseSolution(name=ph.name, t0=t0, duration=T, fractions=lay.fractions.copy(), method=tr.method,
                           x=X, xdot=np.zeros_like(X), u=U, state_names=ph.state_names,
                           input_names=ph.input_names, state_units=ph.state_units, input_units=ph.input_units,
                           x_scale=lay.x_scale.copy(), u_scale=lay.u_scale.copy(), u_lb=ph.u_lb.copy(),
                           u_ub=ph.u_ub.copy())
        t_x, itv = ps.grid("x")
        Ux = ps.control(t_x, interval=itv)
        ps.xdot = np.array(ph.f.map(X.shape[1])(X, Ux))
        out.append(ps)
        t0 += T
    return out


def _infeasibility(w, g, lbx, ubx, lbg, ubg) -> float:
    vg = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
    vx = np.maximum(np.maximum(lbx - w, w - ubx), 0.0)
    return float(max(np.max(vg, initial=0.0), np.max(vx, initial=0.0)))


def _violations(tr: Transcription, w, g, lbx, ubx, lbg, ubg, phases: list[PhaseSolution],
                n_max: int = 25) -> tuple[list[dict[str, Any]], float]:
    """The worst violated constraints (scaled by their nominal magnitudes), with names."""
    vg = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
    vx = np.maximum(np.maximum(lbx - w, w - ubx), 0.0)
    max_v = float(max(np.max(vg, initial=0.0), np.max(vx, initial=0.0)))
    items: list[dict[str, Any]] = []
    for r in np.argsort(-vg)[:n_max]:
        if vg[r] <= 1e-6:
            break
        k = tr.rows.phase[r]
        ps = phases[k]
        t = ps.t0 + ps.duration * tr.rows.tau[r]
        s = tr.g_scale[r]
        items.append({"phase": ps.name, "constraint": tr.rows.name[r], "component": tr.rows.label[r],
                      "time_s": t, "value": g[r] * s, "lower": lbg[r] * s, "upper": ubg[r] * s,
                      "violation": float(vg[r]),
                      "text": f"phase '{ps.name}': {tr.rows.name[r]}[{tr.rows.label[r]}] at t = {t:.3f} s: "
                              f"{g[r] * s:.4g} not in [{lbg[r] * s:.4g}, {ubg[r] * s:.4g}] "
                              f"(scaled violation {vg[r]:.2e})"})
    for j in np.argsort(-vx)[:n_max]:
        if vx[j] <= 1e-6:
            break
        items.append(_bound_item(tr, j, w, lbx, ubx, vx[j], phases))
    items.sort(key=lambda d: -d["violation"])
    return items[:n_max], max_v


def _bound_item(tr: Transcription, j: int, w, lbx, ubx, v: float, phases: list[PhaseSolution]) -> dict[str, Any]:
    s = tr.w_scale[j]
    for k, lay in enumerate(tr.layouts):
        ph = tr.problem.phases[k]
        if j == lay.idx_T:
            name, t = "duration", phases[k].t_end
            break
        hit = np.argwhere(lay.idx_X == j)
        if hit.size:
            i, c = hit[0]
            name, t = f"state {ph.state_names[i]}", phases[k].t_x[c]
            break
        hit = np.argwhere(lay.idx_U == j)
        if hit.size:
            i, c = hit[0]
            name, t = f"input {ph.input_names[i]}", phases[k].t_u[c]
            break
    else:  # a copy of a node value in the stage-wise layout (tied to it by a gap row)
        name, t = "stage-wise copy variable", phases[-1].t_end
    return {"phase": ph.name, "constraint": "bound", "component": name, "time_s": float(t),
            "value": w[j] * s, "lower": lbx[j] * s, "upper": ubx[j] * s, "violation": float(v),
            "text": f"phase '{ph.name}': bound on {name} at t = {t:.3f} s: {w[j] * s:.4g} not in "
                    f"[{lbx[j] * s:.4g}, {ubx[j] * s:.4g}] (scaled violation {v:.2e})"}


def _message(sol: Solution, name: str = "IPOPT") -> str:
    if sol.status == "solved":
        return (f"solved: {name} converged and every phase re-simulates within {sol.resim_tol:.1e} "
                f"(max error {sol.resim_error:.2e})")
    if sol.status == "inaccurate":
        worst = max(sol.phases, key=lambda p: p.resim_error)
        return (f"not solved: {name} converged but phase '{worst.name}' re-simulates with error "
                f"{worst.resim_error:.2e} > {sol.resim_tol:.1e} after {sol.refinements} mesh refinements")
    head = (f"not solved: {name} found the problem locally infeasible" if sol.status == "infeasible"
            else f"not solved: {name} stopped with {sol.ipopt_status}")
    if sol.violations:
        v = sol.violations[0]
        head += f"; worst violated: {v['text']}"
    return head
