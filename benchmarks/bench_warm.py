"""Warm re-solves after small changes of every shipped maneuver (issue 14, item 4).

For each maneuver the shipped file is solved cold as ``tjff-ocp solve`` solves it; then every small
change (one ``--set`` override: a start or end depth/altitude +-0.1 m, a horizontal end offset
+0.1 m, a tilt limit -2 deg, a yaw +3 deg) is re-solved from that optimum (primal and dual values,
its mesh, refinement on as in the file) as ``tjff-ocp solve --warm-start`` re-solves it (mode
``warm``: the file's ``solver.warm_predictor``, by default ``homotopy``: two SQP steps, each QP solved
by :func:`tjff_ocp.ocp.warm.qp_homotopy`, :func:`tjff_ocp.ocp.warm.homotopy_predictor`; its CPU is in
the re-solve's, its breakpoints and KKT solves are recorded apart; ``--ipopt`` adds IPOPT options to the
warm re-solves, a lever to measure); with ``--predictor`` the stretched previous optimum
(:func:`tjff_ocp.ocp.warm.shift_onto_boundaries`, mode ``stretch``, the default before round 8) and the
tangential predictor (:func:`tjff_ocp.ocp.warm.tangent_predictor`, mode ``predictor``) are also measured;
with ``--cold``, once cold as the CLI solves it (the reference objective: another local minimum in
most cases); with ``--qp-step`` (mode ``qp``, a lever measured by s14-warm7) from the exact QP step:
the QP of the KKT conditions linearized at the previous optimum with the new bounds, the inequality
set free to change, solved by IPOPT (:func:`qp_step`), then the NLP re-solved from the QP's primal
and dual solution as ``--warm-start`` re-solves it (the QP's IPOPT iterations counted apart and in
the total); with ``--homotopy`` (mode ``homotopy``) the same QP solved exactly by
:func:`tjff_ocp.ocp.warm.qp_homotopy` (a parametric active-set method; its breakpoints are KKT
solves, counted apart). Recorded per re-solve: IPOPT iterations (every round), refinements, status, objective,
CPU time (``time.process_time``; the machine may be shared), the iterations whose primal step the
fraction-to-the-boundary rule cut below 0.5 (``short_steps``), the re-simulation error per phase of
the first solve against the cold optimum's, and which bounds change activity between the two optima
(``activity``: counts per phase and constraint), and the variables that moved most (``moves``). Printed per maneuver and mode: median / max
iterations and the fraction of changes with <= 10 iterations and no refinement.

    python3 benchmarks/bench_warm.py --json benchmarks/results/bench_warm.json
    python3 benchmarks/bench_warm.py --problems water_exit dive --predictor --cold
    python3 benchmarks/bench_warm.py --qp-step --json benchmarks/results/bench_warm_qp_s14warm7.json
    python3 benchmarks/bench_warm.py --homotopy --json benchmarks/results/bench_warm_homotopy_s14warm7.json
    python3 benchmarks/bench_warm.py --predictor --cold --json benchmarks/results/bench_warm_s14warm8.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

CHANGES: dict[str, list[str]] = {
    "water_exit": ["phases.submerged.start.depth=1.1", "phases.submerged.start.depth=0.9",
                   "phases.airborne.end.altitude=1.1", "phases.airborne.end.altitude=0.9",
                   "phases.airborne.end.x=0.1", "phases.submerged.pitch_max_deg=28",
                   "phases.submerged.start.yaw_deg=3"],
    "dive": ["phases.airborne.start.altitude=1.1", "phases.airborne.start.altitude=0.9",
             "phases.submerged.end.depth=1.1", "phases.submerged.end.depth=0.9",
             "phases.submerged.end.x=0.1", "phases.submerged.pitch_max_deg=28",
             "phases.airborne.start.yaw_deg=3"],
    "surface_dive": ["phases.submerged.end.depth=1.1", "phases.submerged.end.depth=0.9",
                     "phases.submerged.end.x=0.1", "phases.submerged.pitch_max_deg=28",
                     "phases.surface.start.yaw_deg=3"],
    "underwater_transit": ["phases.transit.start.depth=1.1", "phases.transit.start.depth=0.9",
                           "phases.transit.end.depth=1.1", "phases.transit.end.depth=0.9",
                           "phases.transit.end.x=3.1", "phases.transit.pitch_max_deg=18",
                           "phases.transit.end.yaw_deg=3"],
}


def _names(tr) -> np.ndarray:
    """``phase:variable`` of every entry of ``tr``'s decision vector."""
    names_x = np.empty(tr.n_w, dtype=object)
    for k, lay in enumerate(tr.layouts):
        ph = tr.problem.phases[k]
        names_x[lay.idx_T] = f"{ph.name}:duration"
        for i in range(ph.nx):
            names_x[lay.idx_X[i]] = f"{ph.name}:{ph.state_names[i]}"
        for i in range(ph.nu):
            names_x[lay.idx_U[i]] = f"{ph.name}:{ph.input_names[i]}"
    return names_x


def largest_moves(sol, base, n: int = 4) -> dict[str, float]:
    """The ``n`` variables (``phase:variable``) whose scaled values moved most between the optima
    ``base`` and ``sol`` (same layout): the max over their nodes of ``|w_sol - w_base|``."""
    from tjff_ocp.ocp import transcribe

    tr = transcribe(sol_problem(sol), sol_method(sol), [p.fractions for p in sol.phases], cache=True)
    d = np.abs(np.asarray(sol.nlp["w"], dtype=float) - np.asarray(base.nlp["w"], dtype=float))
    best: dict[str, float] = {}
    for name, v in zip(_names(tr), d):
        best[name] = max(best.get(name, 0.0), float(v))
    return dict(sorted(best.items(), key=lambda t: -t[1])[:n])


def activity_changes(sol, base, tol: float = 1e-6) -> dict[str, int]:
    """Bounds (simple bounds and inequality rows, equality rows and fixed variables excluded) whose
    activity (the sign of a multiplier above ``tol``) differs between the optima ``base`` and ``sol``
    (same layout), counted per ``phase:constraint``."""
    from tjff_ocp.ocp import transcribe

    tr = transcribe(sol_problem(sol), sol_method(sol), [p.fractions for p in sol.phases], cache=True)
    names_x = _names(tr)
    names_g = [f"{tr.problem.phases[tr.rows.phase[r]].name}:{tr.rows.name[r]}" for r in range(len(tr.rows.name))]

    def act(lam):
        lam = np.asarray(lam, dtype=float)
        return np.sign(lam) * (np.abs(lam) > tol)

    fixed = np.asarray(sol.nlp["lbx"]) == np.asarray(sol.nlp["ubx"])
    eq = np.asarray(sol.nlp["lbg"]) == np.asarray(sol.nlp["ubg"])
    cx = (act(base.nlp["lam_x"]) != act(sol.nlp["lam_x"])) & ~fixed
    cg = (act(base.nlp["lam_g"]) != act(sol.nlp["lam_g"])) & ~eq
    return dict(Counter(list(names_x[cx]) + [names_g[r] for r in np.nonzero(cg)[0]]).most_common())


def qp_step(tr, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray, ipopt: dict[str, Any] | None = None) -> dict[str, Any]:
    """The exact QP step of a warm re-solve (one SQP step with the inequality set free to change).

    The QP ``min grad f' dw + dw' H dw / 2`` subject to ``lbg - g <= J dw <= ubg - g`` and
    ``lbx - w <= dw <= ubx - w`` (``H`` the Hessian of the Lagrangian at the previous optimum ``(w,
    lam_g)``, ``J`` the constraint Jacobian; scaled, ``tr``'s new bounds) is solved by IPOPT
    (constant derivatives, the warm-start options, started at the stretched previous optimum and its
    multipliers). The wheel's active-set QP solvers do not take it: ``qrqp`` (sparse QR: 26.5 M + 38 M
    factor entries on the dive) crashed, ``highs`` returned "Not Set" at once (indefinite ``H``),
    ``proxqp`` crashed, ``osqp`` (``H + 1e-3 I``) took 6.8 s CPU and its point 19 NLP iterations.

    Returns ``w``, ``lam_x``, ``lam_g`` (the QP's multipliers: those of the linearized KKT
    conditions, the NLP's multiplier estimate), ``status``, ``iterations`` and ``cpu_s``."""
    import casadi as ca
    import scipy.sparse as sp

    from tjff_ocp.ocp.solve import WARM_START_OPTIONS
    from tjff_ocp.ocp.warm import _csc, shift_onto_boundaries

    c0 = time.process_time()
    w, lam_x, lam_g = (np.asarray(v, dtype=float) for v in (w, lam_x, lam_g))
    p, d = tr.parameters(), tr._derivatives
    _, gf = d["grad_f"](w, p)
    g, Jc = d["jac_g"](w, p)
    gf, g = np.asarray(gf, dtype=float).ravel(), np.asarray(g, dtype=float).ravel()
    Hu = _csc(d["hess_lag"](w, p, 1.0, lam_g))

    def dm(M):
        M = M.tocsc()
        M.sort_indices()
        return ca.DM(ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data.tolist())

    H, J = dm(Hu + sp.triu(Hu, 1).T), dm(_csc(Jc))
    lbx, ubx, lbg, ubg = tr.bounds()
    dw = ca.MX.sym("dw", w.size)
    nlp = {"x": dw, "f": ca.dot(ca.DM(gf), dw) + 0.5 * ca.dot(dw, ca.mtimes(H, dw)), "g": ca.mtimes(J, dw)}
    opts = {"hessian_constant": "yes", "jac_c_constant": "yes", "jac_d_constant": "yes", "print_level": 0,
            "tol": 1e-8, **WARM_START_OPTIONS, **(ipopt or {})}
    S = ca.nlpsol("qp_step", "ipopt", nlp, {"ipopt": opts, "print_time": False})
    x0 = np.clip(shift_onto_boundaries(tr, w), lbx, ubx) - w
    r = S(x0=x0, lbx=lbx - w, ubx=ubx - w, lbg=lbg - g, ubg=ubg - g, lam_x0=lam_x, lam_g0=lam_g)
    st = S.stats()
    return {"w": w + np.array(r["x"]).ravel(), "lam_x": np.array(r["lam_x"]).ravel(),
            "lam_g": np.array(r["lam_g"]).ravel(), "status": str(st["return_status"]),
            "iterations": int(st["iter_count"]), "cpu_s": time.process_time() - c0}


_BUILT: dict[int, Any] = {}


def sol_problem(sol):
    return _BUILT[id(sol)][0]


def sol_method(sol):
    return _BUILT[id(sol)][1]


def run(problems: list[str], predictor: bool = False, cold: bool = False,
        ipopt: dict[str, Any] | None = None, qp: bool = False, homotopy: bool = False,
        cold_only: bool = False) -> list[dict[str, Any]]:
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import solve
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    params = load_vehicle(ROOT / "problems" / "vehicles" / "tjff.yaml")
    model = build_model(params)

    def cli_solve(name: str, overrides: list[str], **kw: Any):
        spec, _ = load_maneuver(ROOT / "problems" / f"{name}.yaml", overrides)
        built = build_problem(spec, model, params)
        t = spec.transcription
        opts = dict(spec.solver.ipopt)
        if "warm_start" in kw:
            opts.update(ipopt or {})  # a lever measured on the warm re-solves only
        c0 = time.process_time()
        sol = solve(built.problem, built.method, verbose=False, ipopt_options=opts,
                    resim_tol=t.resim_tol, refine=t.refine, max_refinements=t.max_refinements,
                    presolve=None if "warm_start" in kw else t.presolve_intervals, **kw)
        _BUILT[id(sol)] = (built.problem, built.method)
        return sol, time.process_time() - c0

    # "warm": as the CLI re-solves with --warm-start (the file's solver.warm_predictor, by default the
    # homotopy); with --predictor also "stretch" and "predictor" (the tangential one) forced (the one
    # the file names is the "warm" run itself)
    modes = [] if cold_only else [("warm", None)] + (
        [("stretch", {"warm_predictor": "stretch"}), ("predictor", {"warm_predictor": "tangent"})] if predictor else [])
    cold = cold or cold_only
    rows = []
    for name in problems:
        base, cpu = cli_solve(name, [])
        print(f"{name}: cold {base.status}, {base.iterations} it, J = {base.objective:.9f}, errors "
              f"{[float(f'{p.resim_error:.2e}') for p in base.phases]}, {cpu:.1f} s CPU", flush=True)
        file_pred = load_maneuver(ROOT / "problems" / f"{name}.yaml", [])[0].solver.warm_predictor
        if isinstance(file_pred, bool):
            file_pred = "tangent" if file_pred else "stretch"
        for ov in CHANGES[name]:
            row: dict[str, Any] = {"problem": name, "change": ov, "file_warm_predictor": file_pred,
                                   "cold_errors": [p.resim_error for p in base.phases]}
            for mode, kw in modes:
                if kw is not None and kw["warm_predictor"] == file_pred:
                    row[mode] = row["warm"]  # the file's own choice: the "warm" run
                    continue
                sol, cpu = cli_solve(name, [ov], warm_start=base, warm_predictor=file_pred if kw is None
                                     else kw["warm_predictor"])
                pred = [h.get("predictor") for h in sol.history if h.get("predictor")]
                row[mode] = {"status": sol.status, "iterations": sol.iterations, "refinements": sol.refinements,
                             "rounds": [h["iterations"] for h in sol.history],
                             "short_steps": [h.get("short_steps") for h in sol.history],
                             "first_errors": sol.history[0]["resim_error_per_phase"],
                             "objective": sol.objective, "cpu_s": cpu,
                             "predictor_sweeps": pred[0].get("sweeps", 0) if pred else 0,
                             "predictor_breakpoints": pred[0].get("breakpoints") if pred else None,
                             "predictor_solves": pred[0].get("solves") if pred else None,
                             "predictor_fallback": bool(pred and pred[0].get("fallback")),
                             "predictor_cpu_s": pred[0]["cpu_s"] if pred else 0.0}
                if mode == "warm" and sol.refinements == 0:
                    row["activity"] = activity_changes(sol, base)
                    row["moves"] = largest_moves(sol, base)
            if qp:
                import copy

                from tjff_ocp.ocp import transcribe

                spec, _ = load_maneuver(ROOT / "problems" / f"{name}.yaml", [ov])
                built = build_problem(spec, model, params)
                tr = transcribe(built.problem, built.method, [np.asarray(p.fractions, dtype=float) for p in base.phases])
                step = qp_step(tr, base.nlp["w"], base.nlp["lam_x"], base.nlp["lam_g"])
                start = copy.copy(base)  # the previous solution with its NLP point replaced by the QP's
                start.nlp = {**base.nlp, "w": step["w"], "lam_x": step["lam_x"], "lam_g": step["lam_g"]}
                sol, cpu = cli_solve(name, [ov], warm_start=start, warm_predictor="stretch")
                row["qp"] = {"status": sol.status, "iterations": step["iterations"] + sol.iterations,
                             "nlp_iterations": sol.iterations, "qp_iterations": step["iterations"],
                             "qp_status": step["status"], "qp_cpu_s": step["cpu_s"], "refinements": sol.refinements,
                             "rounds": [h["iterations"] for h in sol.history],
                             "short_steps": [h.get("short_steps") for h in sol.history],
                             "objective": sol.objective, "cpu_s": cpu + step["cpu_s"]}
            if homotopy:
                import copy

                from tjff_ocp.ocp import transcribe
                from tjff_ocp.ocp.warm import qp_homotopy

                spec, _ = load_maneuver(ROOT / "problems" / f"{name}.yaml", [ov])
                built = build_problem(spec, model, params)
                tr = transcribe(built.problem, built.method, [np.asarray(p.fractions, dtype=float) for p in base.phases])
                hom = qp_homotopy(tr, base.nlp["w"], base.nlp["lam_x"], base.nlp["lam_g"],
                                  tuple(base.nlp[k] for k in ("lbx", "ubx", "lbg", "ubg")), tr.bounds())
                start = copy.copy(base)
                if hom is not None:
                    start.nlp = {**base.nlp, "w": hom["w"], "lam_x": hom["lam_x"], "lam_g": hom["lam_g"]}
                sol, cpu = cli_solve(name, [ov], warm_start=start, warm_predictor="stretch")
                row["homotopy"] = {"status": sol.status, "iterations": sol.iterations, "refinements": sol.refinements,
                                   "rounds": [h["iterations"] for h in sol.history],
                                   "qp_status": hom["status"] if hom else "failed",
                                   "breakpoints": hom["breakpoints"] if hom else 0,
                                   "homotopy_cpu_s": hom["cpu_s"] if hom else 0.0,
                                   "objective": sol.objective, "cpu_s": cpu + (hom["cpu_s"] if hom else 0.0)}
            if cold:
                sol, cpu = cli_solve(name, [ov])
                row["cold"] = {"status": sol.status, "iterations": sol.iterations, "refinements": sol.refinements,
                               "objective": sol.objective, "cpu_s": cpu}
            rows.append(row)
            if cold_only:
                print(f"  {ov:40s} cold {row['cold']['iterations']:3d} it ({row['cold']['refinements']} ref, "
                      f"{row['cold']['cpu_s']:.1f} s) J {row['cold']['objective']:.9f}", flush=True)
                continue
            w = row["warm"]
            line = (f"  {ov:40s} warm {w['iterations']:3d} it {w['rounds']} ({w['refinements']} ref, "
                    f"short steps {w['short_steps']}, {w['cpu_s']:.1f} s) J {w['objective']:.9f}")
            line = line.replace(" warm ", f" warm ({file_pred}) ", 1)
            if w["predictor_breakpoints"] is not None:
                line += f" [homotopy {w['predictor_breakpoints']} breakpoints, {w['predictor_cpu_s']:.2f} s]"
            if predictor:
                p, q = row["predictor"], row["stretch"]
                line += (f" | stretch {q['iterations']:3d} it ({q['cpu_s']:.1f} s) | tangent {p['iterations']:3d} it "
                         f"({p['refinements']} "
                         f"ref, {p['predictor_sweeps']} solves {p['predictor_cpu_s']:.1f} s, total {p['cpu_s']:.1f} s)")
            if qp:
                q = row["qp"]
                line += (f" | QP step {q['qp_iterations']} it ({q['qp_cpu_s']:.1f} s) + {q['nlp_iterations']} it "
                         f"{q['rounds']} ({q['refinements']} ref) J {q['objective']:.9f}")
            if homotopy:
                q = row["homotopy"]
                line += (f" | homotopy {q['qp_status']} {q['breakpoints']} breakpoints ({q['homotopy_cpu_s']:.1f} s) + "
                         f"{q['iterations']} it {q['rounds']} ({q['refinements']} ref) J {q['objective']:.9f}")
            if cold:
                c = row["cold"]
                line += f" | cold {c['iterations']:3d} it J {c['objective']:.9f}"
            if "activity" in row:
                line += f" | activity changes {sum(row['activity'].values())}"
                line += " | moved most " + ", ".join(f"{k} {v:.2f}" for k, v in list(row["moves"].items())[:2])
            print(line, flush=True)
    for mode, _ in modes + ([("qp", None)] if qp else []) + ([("homotopy", None)] if homotopy else []) + \
            ([("cold", None)] if cold else []):
        for name in sorted(problems) + ["all"]:
            sel = [r[mode] for r in rows if name in ("all", r["problem"])]
            if not sel:
                continue
            its = [s["iterations"] for s in sel]
            ok = sum(s["iterations"] <= 10 and s["refinements"] == 0 and s["status"] == "solved" for s in sel)
            print(f"{mode:9s} {name:18s}: iterations median {statistics.median(its)}, max {max(its)}; "
                  f"<= 10 and no refinement in {ok} of {len(sel)}; refinements {sum(s['refinements'] for s in sel)}; "
                  f"solved {sum(s['status'] == 'solved' for s in sel)}; iterations in all {sum(its)}; CPU median "
                  f"{statistics.median(s['cpu_s'] for s in sel):.2f} s", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=sorted(CHANGES), choices=sorted(CHANGES))
    ap.add_argument("--predictor", action="store_true", help="also re-solve with warm_predictor=True")
    ap.add_argument("--cold", action="store_true", help="also solve every changed problem cold (the reference)")
    ap.add_argument("--json", type=Path, help="write the rows here")
    ap.add_argument("--ipopt", type=json.loads, default={},
                    help='extra IPOPT options of the warm re-solves (a lever), e.g. \'{"alpha_for_y": "min-dual-infeas"}\'')
    ap.add_argument("--qp-step", action="store_true",
                    help="also re-solve from the exact QP step (QP solved by IPOPT; its iterations counted)")
    ap.add_argument("--homotopy", action="store_true",
                    help="also re-solve from the QP step solved by the parametric active-set homotopy")
    ap.add_argument("--cold-only", action="store_true",
                    help="only the cold solves of the changed files (the reference)")
    args = ap.parse_args()
    rows = run(args.problems, predictor=args.predictor, cold=args.cold, ipopt=args.ipopt, qp=args.qp_step,
               homotopy=args.homotopy, cold_only=args.cold_only)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
