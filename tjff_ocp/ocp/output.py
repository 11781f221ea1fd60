"""Result files of a maneuver solve: summary.json, trajectory.csv, the solution file and plots."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np

from tjff_ocp.ocp.solution import Solution

__all__ = ["trajectory_columns", "write_outputs", "plot_crossing", "plot_jobs", "crossing_job"]


def trajectory_columns(sol: Solution, samples_per_interval: int = 4) -> dict[str, tuple[str, Any]]:
    """Columns ``{name: (unit, values)}`` of the trajectory sampled from the collocation polynomials.

    Controls are limited to their bounds: the NLP bounds the control polynomials between the nodes
    too (their Bernstein coefficients), so the limit removes only IPOPT's bound relaxation (~1e-8
    relative); any larger overshoot shows in ``summary.json`` under ``max_excess_between_nodes``. Angles are written in the model's units (rad); a phase boundary appears twice (end of one phase,
    start of the next), which keeps the control jump of a gear change visible.
    """
    t, v, k = sol.sample(None, grid="uniform", refine=samples_per_interval)
    ph0 = sol.phases[0]
    nx = len(ph0.state_names)
    for j, ph in enumerate(sol.phases):  # the control polynomials between nodes, limited to the bounds
        sel = k == j
        v[nx:, sel] = np.clip(v[nx:, sel], ph.u_lb[:, None], ph.u_ub[:, None])
    cols: dict[str, tuple[str, Any]] = {"time": ("s", t), "phase": ("", [sol.phases[i].name for i in k])}
    names = list(ph0.state_names) + list(ph0.input_names)
    units = list(ph0.state_units) + list(ph0.input_units)
    for i, (n, unit) in enumerate(zip(names, units)):
        cols[n] = (unit, v[i])
    return cols


def crossing_job(sol: Solution, model, params, path: Path, refine: int = 8) -> tuple[str, dict[str, Any]]:
    """The crossing plot of ``sol`` as a job of :func:`tjff_ocp.plotting.run_jobs` (the model's
    outputs are sampled here; only the drawing is left)."""
    t, sigma, _ = sol.sample(model.output("submerged_fraction"), grid="uniform", refine=refine)
    _, medium, _ = sol.sample(model.output("rotor_medium"), grid="uniform", refine=refine)
    _, xu, _ = sol.sample(None, grid="uniform", refine=refine)
    z = xu[list(sol.phases[0].state_names).index("z_n")]
    return ("plot_crossing", {"t": t, "z_n": z, "submerged": sigma[0], "rotor_in_water": medium, "path": Path(path),
                              "z_surface": params.z_surface, "boundaries": [p.t0 for p in sol.phases[1:]],
                              "phase_names": [p.name for p in sol.phases]})


def plot_crossing(sol: Solution, model, params, path: Path, refine: int = 8) -> Path:
    """Depth, submerged fraction and rotor media against time with the phase boundaries."""
    from tjff_ocp.plotting import run_jobs

    return run_jobs([crossing_job(sol, model, params, path, refine)])[0]


def plot_jobs(sol: Solution, out: Path, model, params, samples_per_interval: int = 4) -> list[tuple[str, dict[str, Any]]]:
    """Every plot of a solve (states, tilts, rotor speeds, depth, side view, crossing) as jobs."""
    from tjff_ocp.plotting import all_jobs

    t, v, _ = sol.sample(None, grid="uniform", refine=samples_per_interval)
    nx = len(sol.phases[0].state_names)
    return all_jobs(t, v[:nx], v[nx:], sol.phases[0].state_names, sol.phases[0].input_names, out,
                    params.z_surface, params.hull_height, (params.tilt_min, params.tilt_max)) + \
        [crossing_job(sol, model, params, out / "crossing.png")]


def write_outputs(sol: Solution, out: Path, model, params, extra: dict[str, Any] | None = None,
                  samples_per_interval: int = 4, plots: bool = True, plotter=None,
                  before_wait: Callable[[], Any] | None = None) -> list[Path]:
    """Write ``summary.json``, ``trajectory.csv``, ``solution.npz`` and (optionally) PNG plots to ``out``.

    ``plotter``: a :class:`tjff_ocp.plotting.PlotWorkers` started earlier; the plots are handed to
    it first, drawn while the other files are written, and waited for (the files exist when this
    returns). Without it the plots are drawn in this process. ``before_wait``: called once the other
    files are written, while the plot workers draw (``tjff-ocp solve`` starts its background compile
    there, in time this process would spend waiting).
    """
    from tjff_ocp.plotting import PlotWorkers
    from tjff_ocp.results import write_csv, write_json

    out.mkdir(parents=True, exist_ok=True)
    workers = None
    if plots:
        workers = plotter if plotter is not None else PlotWorkers(0)
        workers.submit(plot_jobs(sol, out, model, params, samples_per_interval))
    files = []
    summary = sol.summary()
    summary.update(extra or {})
    files.append(write_json(out / "summary.json", summary))
    files.append(write_csv(out / "trajectory.csv", trajectory_columns(sol, samples_per_interval)))
    files.append(sol.save(out / "solution.npz"))
    if before_wait is not None:
        before_wait()
    if workers is not None:
        files += workers.wait()
    return files
