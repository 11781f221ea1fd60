"""The ``tjff-ocp`` command line: ``simulate``, ``solve``, ``linearize``, ``identify``, ``evaluate``,
``synth`` and ``fit-thruster``.

Every subcommand module exposes ``register(subparsers)``; user errors (:class:`TjffError`) are printed
as one line on stderr and the exit code is non-zero.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import numpy as np

from tjff_ocp.errors import SimulationError, TjffError

__all__ = ["main", "build_parser"]

#: Subcommand modules, each with ``register(subparsers)``.
SUBCOMMAND_MODULES = (
    "tjff_ocp.ocp.cli",
    "tjff_ocp.control.cli",
    "tjff_ocp.ident.cli",
    "tjff_ocp.thruster.cli",
    "tjff_ocp.study.cli",
)


def _run_simulate(args: argparse.Namespace) -> int:
    from tjff_ocp.model import build_model
    from tjff_ocp.params import load_vehicle
    from tjff_ocp.plotting import plot_all
    from tjff_ocp.results import write_json
    from tjff_ocp.sim_spec import load_simulation_spec
    from tjff_ocp.simulate import simulate

    spec, vehicle_path = load_simulation_spec(args.spec)
    params = load_vehicle(vehicle_path)
    model = build_model(params)
    t = spec.time_grid()
    print(f"simulating {args.spec}: {spec.duration:g} s, {t.size} samples, vehicle {vehicle_path.name}", file=sys.stderr)
    res = simulate(model, spec.x0(model.state_names), spec.control_samples(t), t,
                   outputs=("submerged_fraction", "buoyancy", "thrust"))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res.to_csv(out / "simulation.csv")
    write_json(out / "summary.json", {
        "status": "success" if res.success else "failed", "message": res.message, "spec": str(args.spec),
        "vehicle": str(vehicle_path), "duration_s": float(t[-1]), "samples": int(t.size), "rhs_evaluations": res.nfev,
        "final_state": dict(zip(model.state_names, res.x[:, -1])),
    })
    if not res.success:
        raise SimulationError(f"simulation of {args.spec} failed: {res.message} (partial results in {out})")
    plot_all(res.t, res.x, res.u, model.state_names, model.input_names, out, params.z_surface, params.hull_height,
             (params.tilt_min, params.tilt_max))
    z = res["z_n"]
    print(f"done: final depth {z[-1]:.3f} m, max |roll| {np.rad2deg(np.abs(res['phi']).max()):.1f} deg; "
          f"wrote {out}/simulation.csv, summary.json and 5 plots", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="tjff-ocp",
        description="Optimal control, trajectory planning and identification for the TJ-FlyingFish "
                    "aerial-aquatic quadrotor.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim = sub.add_parser("simulate", help="simulate a vehicle under piecewise-constant controls from a YAML spec")
    sim.add_argument("spec", help="simulation YAML file")
    sim.add_argument("--out", required=True, help="output directory (CSV, JSON summary, PNG plots)")
    sim.set_defaults(func=_run_simulate)
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and name.startswith(exc.name):
                continue  # subpackage not installed in this checkout
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``tjff-ocp`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except TjffError as err:
        print(f"tjff-ocp {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
