"""The water exit's pre-solve from guesses off the mirror symmetry (issue 14, item 4, lever 1).

The shipped pre-solve (10/10/10) reaches the mirror-symmetric saddle (J = 2.0528) in 22 IPOPT
iterations and then needs 34 more after the saddle escape. This runs the whole solve (pre-solve,
saddle check, the fine 30/40/30 mesh) in one process from guesses that break the symmetry before
the first iteration, and prints the iterations, the saddle checks, the objective and the CPU:

* ``yaw=PSI[,kind=smooth|linear]``: the interpolated guess with the yaw ramped from 0 to PSI [rad]
  over the maneuver (smoothstep or linear in time, yaw rate consistent); the optimum turns by
  -4.8 rad;
* ``pretilt=E``: the water phase's tilt guess pre-tilted by E rad
  (:data:`tjff_ocp.ocp.maneuver.EXIT_PRETILT`, shipped 0.3).

    python3 -m benchmarks.bench_presolve_guess base= yaw-4.8=yaw=-4.8 yaw-2=yaw=-2 yawlin=yaw=-4.8,kind=linear \\
        pt0.15=pretilt=0.15 pt0.45=pretilt=0.45
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _yaw_guess(psi_end: float, kind: str):  # type: ignore[no-untyped-def]
    from tjff_ocp.ocp.guess import interpolated_guess

    def guess(tr):  # type: ignore[no-untyped-def]
        base = interpolated_guess(tr)
        total = sum(T for T, _, _ in base)
        out, t0 = [], 0.0
        for (T, X, U), ph, lay in zip(base, tr.problem.phases, tr.layouts):
            s = (t0 + tr.method.node_tau(lay.fractions, "x") * T) / total
            X = X.copy()
            i, j = ph.state_index("psi"), ph.state_index("r")
            if kind == "linear":
                X[i], X[j] = psi_end * s, psi_end / total
            else:
                X[i], X[j] = psi_end * s * s * (3 - 2 * s), psi_end * 6 * s * (1 - s) / total
            out.append((T, X, U))
            t0 += T
        return tr.pack(out)

    return guess


def main() -> None:
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import maneuver
    import importlib

    solve_mod = importlib.import_module("tjff_ocp.ocp.solve")  # (the package's ``solve`` is the function)
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    spec, vp = load_maneuver(ROOT / "problems/water_exit.yaml", [])
    params = load_vehicle(vp)
    model = build_model(params)
    shipped_pretilt = maneuver.EXIT_PRETILT
    orig_presolve = solve_mod.presolve_coarse
    for arg in sys.argv[1:] or ["base="]:
        name, _, body = arg.partition("=")
        kw = dict(kv.split("=", 1) for kv in body.split(",") if kv)
        maneuver.EXIT_PRETILT = float(kw.get("pretilt", shipped_pretilt))
        built = maneuver.build_problem(spec, model, params)
        if "yaw" in kw:
            g = _yaw_guess(float(kw["yaw"]), kw.get("kind", "smooth"))
            solve_mod.presolve_coarse = lambda p, m, n, start, *a, **k: orig_presolve(p, m, n, {"guess": g}, *a, **k)
        else:
            solve_mod.presolve_coarse = orig_presolve
        c0 = time.process_time()
        sol = solve_mod.solve(built.problem, built.method, ipopt_options={"max_iter": 1500, "print_level": 0},
                              presolve=spec.transcription.presolve_intervals, verbose=False)
        cpu = time.process_time() - c0
        pre = sol.history[0].get("presolve") or {}
        checks = [(round(c.get("objective", float("nan")), 5), float(f"{min(c.get('eigenvalues', [np.nan])):.2e}"))
                  for c in pre.get("saddle_checks", [])]
        print(f"{name:10s} {kw}: {sol.status}, J {sol.objective:.8f}, pre-solve {pre.get('iterations')} it "
              f"(saddle checks (J, least curvature) {checks}), meshes {[h.get('iterations') for h in sol.history]} it, "
              f"CPU {cpu:.2f} s", flush=True)
    maneuver.EXIT_PRETILT = shipped_pretilt
    solve_mod.presolve_coarse = orig_presolve


if __name__ == "__main__":
    main()
