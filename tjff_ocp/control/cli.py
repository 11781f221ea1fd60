"""``tjff-ocp linearize SPEC.yaml --out DIR``: trim, linearization, modes, LQR, closed-loop check.

Writes ``DIR/lqr.json`` (trim state and input, A, B, K, Q, R, open- and closed-loop eigenvalues with
the open-loop modes' meaning and controllability, state and input names and units) and, if the spec
has a ``closed_loop`` section, ``DIR/closed_loop.csv`` (the nonlinear response from the stated
perturbation, units in the header); prints a readable summary. Exits non-zero if the closed loop
does not converge from the stated perturbation.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

# numpy, casadi, scipy and python-control are imported when the command runs, so that registering
# it (every start of the tjff-ocp command line, --help) stays cheap.
if TYPE_CHECKING:
    import numpy as np

    from tjff_ocp.control.spec import ControllerSpec
    from tjff_ocp.model.vehicle import VehicleModel

__all__ = ["register", "run", "design"]


def _eigs(values: "np.ndarray") -> list[dict[str, float]]:
    import numpy as np

    return [{"re": float(v.real), "im": float(v.imag)} for v in sorted(np.asarray(values, complex),
                                                                      key=lambda z: (z.real, z.imag))]


def design(spec: "ControllerSpec", model: "VehicleModel", progress: Any = print) -> tuple[dict[str, Any], Any]:
    """Run the whole design of a spec: returns (summary dict for lqr.json, closed-loop result or None).

    Raises
    ------
    TrimError, SolveError
        if no trim exists or the linearization is not stabilizable.
    """
    import numpy as np

    from tjff_ocp.control.closed_loop import (LinearFeedback, converged, perturbation_tolerance,
                                              saturation_bounds, simulate_closed_loop)
    from tjff_ocp.control.linearize import format_modes, linearize
    from tjff_ocp.control.lqr import default_max_deviation, design_lqr, weights
    from tjff_ocp.control.trim import find_trim

    trim = find_trim(model, spec.trim.condition(model.params.z_surface))
    progress(trim.summary())
    sys = linearize(model, trim)
    lq = spec.lqr
    dev = {**default_max_deviation(model), **lq.max_deviation}
    Q, R = weights(model, lq.max_deviation, lq.max_input, lq.Q, lq.R,
                   None if lq.Q_matrix is None else np.array(lq.Q_matrix),
                   None if lq.R_matrix is None else np.array(lq.R_matrix), omega_range=trim.omega_range)
    des = design_lqr(sys, Q, R)
    progress("open-loop modes (PBH controllability):")
    progress(format_modes(des.modes))
    cl = des.closed_loop_eigenvalues
    progress(f"closed-loop eigenvalues: real parts in [{cl.real.min():.3f}, {cl.real.max():.3f}] 1/s, "
             f"slowest time constant {1 / des.stability_margin:.3g} s")
    out: dict[str, Any] = {
        "vehicle": model.params.source_file, "trim_mode": spec.trim.mode,
        "state_names": list(model.state_names), "state_units": list(model.state_units),
        "input_names": list(model.input_names), "input_units": list(model.input_units),
        "trim": {"x": trim.x, "u": trim.u, "max_residual": trim.max_residual, "power_W": trim.power,
                 "omega_range_rad_s": list(trim.omega_range), "ipopt_iterations": trim.iterations},
        "A": np.asarray(sys.A), "B": np.asarray(sys.B), "K": des.K, "Q": des.Q, "R": des.R,
        "open_loop_eigenvalues": _eigs(des.open_loop_eigenvalues),
        "closed_loop_eigenvalues": _eigs(cl),
        "open_loop_modes": [{"re": m.eigenvalue.real, "im": m.eigenvalue.imag, "meaning": m.meaning,
                             "controllable": m.controllable, "stabilizable": m.stabilizable}
                            for m in des.modes],
        "stabilizable": all(m.stabilizable for m in des.modes),
        "closed_loop_stable": bool(des.stability_margin > 0),
    }
    res = None
    if spec.closed_loop is not None:
        c = spec.closed_loop
        lo, hi = saturation_bounds(model, trim.omega_range)
        law = LinearFeedback.about_trim(trim, des.K, lo, hi)
        d = np.zeros(model.nx)
        for n, v in c.perturbation.items():
            d[model.state_names.index(n)] = v
        dev_vec = np.array([dev[n] for n in model.state_names])
        res = simulate_closed_loop(model, law, trim.x + d, c.duration)
        ok = converged(res, trim.x, dev_vec, c.settle_fraction)
        final = np.abs(res.x[:, -1] - trim.x) / dev_vec if res.success else np.full(model.nx, np.nan)
        progress(f"nonlinear closed loop from the stated perturbation: {'converged' if ok else 'DID NOT CONVERGE'} "
                 f"in {c.duration:g} s (worst final |dx_i| / max_dev_i = {np.nanmax(final):.3g}, "
                 f"saturated in {law.n_saturated} of {law.n_calls} evaluations)")
        out["closed_loop"] = {"perturbation": d, "duration_s": c.duration, "converged": ok,
                              "simulation_success": res.success, "message": res.message,
                              "final_deviation": res.x[:, -1] - trim.x, "settle_fraction": c.settle_fraction,
                              "saturated_fraction": law.n_saturated / max(law.n_calls, 1)}
        if c.search is not None and ok:
            progress(f"searching the tolerated perturbation scale (bisection, up to {c.search.max_scale:g}x):")
            tol = perturbation_tolerance(model, law, trim.x, d, dev_vec, c.duration, c.settle_fraction,
                                         c.search.max_scale, c.search.iterations, progress)
            progress(f"tolerated perturbation: {tol.scale:.3g} x the stated one"
                     + ("" if np.isinf(tol.failed_scale) else f" (fails at {tol.failed_scale:.3g} x)"))
            out["closed_loop"]["tolerated_scale"] = tol.scale
            out["closed_loop"]["failed_scale"] = None if np.isinf(tol.failed_scale) else tol.failed_scale
            out["closed_loop"]["tolerated_perturbation"] = tol.perturbation
    return out, res


def run(args: argparse.Namespace) -> int:
    """Run ``linearize``: returns 0 on success, 1 if the closed loop did not converge."""
    from tjff_ocp.control.spec import load_controller_spec
    from tjff_ocp.outdir import OUTPUT_NAMES, check_out_dir
    from tjff_ocp.results import write_json

    out_dir = check_out_dir(args.out, OUTPUT_NAMES["linearize"], getattr(args, "force", False))
    spec, model = load_controller_spec(args.spec)
    summary, res = design(spec, model)
    summary["spec"] = str(Path(args.spec))
    path = write_json(out_dir / "lqr.json", summary)
    print(f"wrote {path}")
    if res is not None:
        print(f"wrote {res.to_csv(out_dir / 'closed_loop.csv')}")
        if not summary["closed_loop"]["converged"]:
            print("error: the nonlinear closed loop did not return to the trim from the stated perturbation")
            return 1
    return 0


def register(subparsers: Any) -> None:
    """Add the ``linearize`` subcommand."""
    p = subparsers.add_parser("linearize", help="trim, exact linearization, modes and LQR from a controller YAML spec",
                              description="Find the trim of a controller YAML file, linearize the model exactly "
                                          "about it, design an LQR and check the nonlinear closed loop.")
    p.add_argument("spec", help="controller YAML file (e.g. problems/hover_underwater.yaml)")
    p.add_argument("--out", required=True, help="output directory (lqr.json, closed_loop.csv)")
    p.add_argument("--force", action="store_true", help="replace lqr.json / closed_loop.csv already in --out")
    p.set_defaults(func=run)
