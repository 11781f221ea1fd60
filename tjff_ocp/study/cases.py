"""One case of a study, evaluated in a worker process: a solve, an LQR design or a TVLQR tracking run.

:func:`evaluate_case` takes a self-contained payload (the base spec's and the vehicle file's parsed
data with the case's values set, so a Dask worker on another machine needs no files) and returns
the case's row and, for a solved maneuver, its solution (the warm start of its neighbours). It never
raises: a failed, infeasible or crashing case is a row with its status and the reason.
"""
from __future__ import annotations

import json
import os
import socket
import time
import traceback
from typing import Any

import numpy as np

__all__ = ["evaluate_case", "vehicle_from_data", "plan_reference", "summary_value"]

#: Per-process cache of tracking plans (reference and gains) by the plan's spec data.
_PLANS: dict[str, Any] = {}


def vehicle_from_data(data: dict, source: str = "<study>"):
    """VehicleParams from a vehicle file's parsed data, with the study factors applied."""
    from tjff_ocp.errors import ParameterFileError
    from tjff_ocp.params import VehicleFile, vehicle_params_from_file
    from tjff_ocp.yamlio import validate_data

    data = dict(data)
    factors = data.pop("_study_factors", {}) or {}
    vf = validate_data(data, VehicleFile, source, None, ParameterFileError)
    p = vehicle_params_from_file(vf, source)
    k = factors.get("damping.scale")
    if k is not None:
        p = p.replace(damping_linear=p.damping_linear * k, damping_quadratic=p.damping_quadratic * k,
                      damping_coupling=p.damping_coupling * k)
    k = factors.get("added_mass.scale")
    if k is not None:
        p = p.replace(added_mass=p.added_mass * k)
    return p


def summary_value(summary: dict, path: str) -> Any:
    """A scalar from a summary by dotted path (``phase_durations_s.breach``, ``history[0].iterations``);
    None if absent or not a scalar."""
    from tjff_ocp.results import to_jsonable
    from tjff_ocp.study.spec import get_path

    try:
        v = get_path(summary, path)
    except (KeyError, IndexError, TypeError):
        return None
    v = to_jsonable(v)
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str):
        return v
    return None


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"{type(exc).__name__}: {text}"[:400]


def evaluate_case(payload: dict[str, Any]) -> dict[str, Any]:
    """Run one case; returns ``{"row": {...}, "solution": Solution | None}``. Never raises."""
    t0 = time.perf_counter()
    kind = payload["kind"]
    row: dict[str, Any] = {"status": "error", "success": False, "reason": "", "iterations": None,
                           "warm_start_from": payload.get("warm_start_from") or "", "cold_retry": False,
                           "worker": f"{socket.gethostname()}:{os.getpid()}"}
    outputs: dict[str, Any] = {}
    summary: dict[str, Any] = {}
    solution = None
    try:
        if kind == "solve":
            solution, summary = _solve_case(payload, row, outputs)
        elif kind == "linearize":
            summary = _linearize_case(payload, row, outputs)
        elif kind == "track":
            summary = _track_case(payload, row, outputs)
        else:
            raise ValueError(f"unknown study kind {kind!r}")
    except Exception as exc:  # noqa: BLE001 - a case that raises is a row, never a crash of the study
        from tjff_ocp.errors import SolveError, TjffError, TrimError

        row["status"] = ("no_trim" if isinstance(exc, TrimError) else "failed" if isinstance(exc, SolveError)
                         else "invalid" if isinstance(exc, TjffError) else "error")
        row["success"] = False
        row["reason"] = _one_line(exc)
        if row["status"] == "error":
            tb = traceback.extract_tb(exc.__traceback__)
            if tb:
                row["reason"] += f" (at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno})"
    for name in payload["outputs"]:
        if name.startswith("summary."):
            row[name] = summary_value(summary, name[len("summary."):]) if summary else None
        else:
            row[name] = outputs.get(name)
    row["wall_time"] = time.perf_counter() - t0
    keep = solution if (solution is not None and row["success"] and payload.get("return_solution")) else None
    return {"row": row, "solution": keep}


# ------------------------------------------------------------------------------------------------
def _maneuver(data: dict, name: str):
    from tjff_ocp.errors import SpecError
    from tjff_ocp.ocp.spec import ManeuverSpec
    from tjff_ocp.yamlio import validate_data

    return validate_data(data, ManeuverSpec, name, None, SpecError)


def _solve(spec, params, warm=None):
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.solve import solve

    model = build_model(params)
    built = build_problem(spec, model, params)
    t = spec.transcription
    sol = solve(built.problem, built.method, guess=spec.solver.guess, warm_start=warm,
                ipopt_options=dict(spec.solver.ipopt), solver=spec.solver.name,
                fatrop_options=dict(spec.solver.fatrop), resim_tol=t.resim_tol, refine=t.refine,
                max_refinements=t.max_refinements, presolve=t.presolve_intervals, verbose=False)
    return sol, model


def _solve_case(payload: dict, row: dict, outputs: dict):
    spec = _maneuver(payload["base"], payload["base_name"])
    params = vehicle_from_data(payload["vehicle"], payload["vehicle_name"])
    warm = payload.get("warm")
    sol, _ = _solve(spec, params, warm)
    iters = sol.iterations
    if warm is not None and not sol.success and payload.get("cold_retry", True):
        row["cold_retry"] = True
        sol, _ = _solve(spec, params, None)
        iters += sol.iterations
    row["status"], row["success"] = sol.status, bool(sol.success)
    row["reason"] = "" if sol.success else " ".join(sol.message.split())[:400]
    row["iterations"] = float(iters)
    outputs.update({"objective": sol.objective, "final_time": sol.final_time, "resim_error": sol.resim_error,
                    "max_violation": sol.max_violation, "refinements": float(sol.refinements),
                    "build_time": sol.build_time, "solve_time": sol.solve_time})
    return sol, sol.summary()


def _linearize_case(payload: dict, row: dict, outputs: dict) -> dict:
    from tjff_ocp.control.cli import design
    from tjff_ocp.control.spec import ControllerSpec
    from tjff_ocp.errors import SpecError
    from tjff_ocp.model import build_model
    from tjff_ocp.yamlio import validate_data

    params = vehicle_from_data(payload["vehicle"], payload["vehicle_name"])
    model = build_model(params)
    ctx = {"state_names": model.state_names, "state_units": model.state_units,
           "input_names": model.input_names, "input_units": model.input_units}
    spec = validate_data(payload["base"], ControllerSpec, payload["base_name"], None, SpecError, context=ctx)
    summary, _ = design(spec, model, progress=lambda *_: None)
    cl = summary.get("closed_loop")
    if cl is not None:
        ok = bool(cl["converged"])
        row["status"] = "converged" if ok else "not_converged"
        if not ok:
            row["reason"] = "the nonlinear closed loop did not return to the trim from the stated perturbation"
    else:
        ok = bool(summary["closed_loop_stable"])
        row["status"] = "stable" if ok else "unstable"
        if not ok:
            row["reason"] = "the LQR closed loop is not stable (not stabilizable)"
    row["success"] = ok
    row["iterations"] = float(summary["trim"]["ipopt_iterations"])
    eig = summary["closed_loop_eigenvalues"]
    outputs.update({"trim_power": summary["trim"]["power_W"], "trim_residual": summary["trim"]["max_residual"],
                    "stability_margin": -max(e["re"] for e in eig),
                    "closed_loop_converged": None if cl is None else float(cl["converged"]),
                    "tolerated_scale": None if cl is None else cl.get("tolerated_scale"),
                    "saturated_fraction": None if cl is None else cl["saturated_fraction"],
                    "trim_iterations": float(summary["trim"]["ipopt_iterations"])})
    return summary


def plan_reference(base: dict, nominal_vehicle: dict, tracking: dict, base_name: str = "<study>") -> dict[str, Any]:
    """Plan the maneuver on the nominal vehicle (rotor speeds within ``omega_margin`` of each gear's
    maximum) and design the TVLQR along it. Returns ``{"reference", "gains", "plan"}`` where ``plan``
    summarises the solve; ``reference`` is None if the plan was not solved. Cached per process."""
    from tjff_ocp.control.lqr import weights
    from tjff_ocp.control.tvlqr import TvlqrGains, tvlqr
    from tjff_ocp.ocp.spec import apply_overrides

    key = json.dumps([base, nominal_vehicle, tracking], sort_keys=True, default=str)
    if key in _PLANS:
        return _PLANS[key]
    params = vehicle_from_data(nominal_vehicle)
    m = float(tracking.get("omega_margin", 0.85))
    w_max, a_max = params.thruster_water.omega_max * m, params.thruster_air.omega_max * m
    spec = _maneuver(base, base_name)
    sets = []
    for ph in spec.phases:
        cap = a_max if ph.medium == "air" else w_max
        if ph.omega_max is None or ph.omega_max > cap:
            sets.append(f"phases.{ph.name}.omega_max={cap}")
    spec = _maneuver(apply_overrides(base, sets, base_name), base_name)
    t0 = time.perf_counter()
    sol, model = _solve(spec, params)
    plan = {"status": sol.status, "objective": sol.objective, "final_time_s": sol.final_time,
            "iterations": sol.iterations, "wall_time_s": time.perf_counter() - t0, "message": sol.message}
    out: dict[str, Any] = {"reference": None, "gains": None, "plan": plan}
    if sol.success:
        from tjff_ocp.control.tvlqr import reference_from_solution

        ref = reference_from_solution(sol, params, int(tracking.get("points_per_interval", 4)))
        Q, R = weights(model, omega_range=(params.thruster_air.omega_min, params.thruster_air.omega_max))
        g = tvlqr(model, ref, Q, R)
        empty = np.empty(0)
        # only K is needed to track; dropping P, A, B keeps the payload shipped to workers small
        out["reference"] = ref
        out["gains"] = TvlqrGains(t=g.t, K=g.K, P=empty, A=empty, B=empty, n_steps=g.n_steps)
    _PLANS[key] = out
    return out


def _track_case(payload: dict, row: dict, outputs: dict) -> dict:
    from tjff_ocp.control.tvlqr import tracking_law
    from tjff_ocp.model import build_model
    from tjff_ocp.simulate import simulate

    tracking = payload["tracking"]
    planned = payload.get("plan") or plan_reference(payload["base"], payload["nominal_vehicle"], tracking,
                                                    payload["base_name"])
    plan = planned["plan"]
    outputs.update({"plan_objective": plan["objective"], "plan_final_time": plan["final_time_s"],
                    "plan_iterations": float(plan["iterations"])})
    summary: dict[str, Any] = {"plan": plan}
    if planned["reference"] is None:
        row["status"], row["success"] = "plan_failed", False
        row["reason"] = "the nominal plan was not solved: " + " ".join(str(plan["message"]).split())[:300]
        return summary
    ref, gains = planned["reference"], planned["gains"]
    true = build_model(vehicle_from_data(payload["vehicle"], payload["vehicle_name"]))
    law = tracking_law(ref, gains)
    closed = simulate(true, ref.x[:, 0], law, ref.t, rtol=1e-7, atol=1e-9)
    n = closed.x.shape[1]
    err = np.linalg.norm(closed.x[0:3] - ref.x[0:3, :n], axis=0)
    e_max = float(np.max(err)) if closed.success else float("inf")
    axis = np.max(np.abs(closed.x[0:3] - ref.x[0:3, :n]), axis=1)
    e_ol = None
    if tracking.get("open_loop", True):
        replay = simulate(true, ref.x[:, 0], np.clip(ref.u, ref.u_lb, ref.u_ub), ref.t, interp="zoh",
                          rtol=1e-7, atol=1e-9)
        m = replay.x.shape[1]
        e_ol = float(np.max(np.linalg.norm(replay.x[0:3] - ref.x[0:3, :m], axis=0))) if replay.success else float("inf")
    limit = float(tracking.get("max_position_error", 0.1))
    if not closed.success:
        row["status"], row["reason"] = "sim_failed", " ".join(str(closed.message).split())[:300]
    elif e_max > limit:
        row["status"], row["reason"] = "lost", f"worst position error {e_max:.3g} m > {limit:g} m"
    else:
        row["status"] = "tracked"
    row["success"] = row["status"] == "tracked"
    sat = law.n_saturated / max(law.n_calls, 1)
    outputs.update({"tracking_error": e_max if closed.success else None,
                    "final_position_error": float(err[-1]) if closed.success else None,
                    "open_loop_error": e_ol, "saturated_fraction": sat})
    summary.update({"tracking_error_m": e_max, "final_position_error_m": float(err[-1]), "open_loop_error_m": e_ol,
                    "simulation_success": bool(closed.success), "saturated_fraction": sat,
                    "max_error_per_axis_m": {"x_n": float(axis[0]), "y_n": float(axis[1]), "z_n": float(axis[2])},
                    "tracked": row["success"]})
    return summary
