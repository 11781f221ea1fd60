"""Result files of a maneuver solve: summary.json, trajectory.csv, the solution file and plots."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tjff_ocp.ocp.solution import Solution

__all__ = ["trajectory_columns", "write_outputs", "plot_crossing"]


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


def plot_crossing(sol: Solution, model, params, path: Path, refine: int = 8) -> Path:
    """Depth, submerged fraction and rotor media against time with the phase boundaries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, sigma, _ = sol.sample(model.output("submerged_fraction"), grid="uniform", refine=refine)
    _, medium, _ = sol.sample(model.output("rotor_medium"), grid="uniform", refine=refine)
    _, xu, _ = sol.sample(None, grid="uniform", refine=refine)
    z = xu[list(sol.phases[0].state_names).index("z_n")]
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    axs[0].axhspan(params.z_surface, max(z.max(), 0) + 0.1, color="tab:blue", alpha=0.12, label="water")
    axs[0].axhline(params.z_surface, color="tab:blue")
    axs[0].plot(t, z, "k", label="z_n (body origin)")
    axs[0].set_ylim(max(z.max(), 0) + 0.1, min(z.min(), 0) - 0.1)
    axs[0].set_ylabel("depth z_n [m] (down +)")
    axs[1].plot(t, sigma[0], "k", label="hull submerged fraction")
    for i in range(medium.shape[0]):
        axs[1].plot(t, medium[i], "--", lw=1, label=f"rotor {i + 1} in water")
    axs[1].set_ylabel("fraction [-]")
    axs[1].set_xlabel("time [s]")
    for ax in axs:
        for p in sol.phases[1:]:
            ax.axvline(p.t0, color="tab:red", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[0].set_title("surface crossing (dotted: phase boundaries " +
                     " | ".join(p.name for p in sol.phases) + ")")
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.09, top=0.94, hspace=0.12)  # fixed: no tight_layout pass
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(sol: Solution, out: Path, model, params, extra: dict[str, Any] | None = None,
                  samples_per_interval: int = 4, plots: bool = True) -> list[Path]:
    """Write ``summary.json``, ``trajectory.csv``, ``solution.npz`` and (optionally) PNG plots to ``out``."""
    from tjff_ocp.results import write_csv, write_json

    out.mkdir(parents=True, exist_ok=True)
    files = []
    summary = sol.summary()
    summary.update(extra or {})
    files.append(write_json(out / "summary.json", summary))
    files.append(write_csv(out / "trajectory.csv", trajectory_columns(sol, samples_per_interval)))
    files.append(sol.save(out / "solution.npz"))
    if plots:
        from tjff_ocp.plotting import plot_all

        t, v, _ = sol.sample(None, grid="uniform", refine=samples_per_interval)
        nx = len(sol.phases[0].state_names)
        files += plot_all(t, v[:nx], v[nx:], sol.phases[0].state_names, sol.phases[0].input_names, out,
                          params.z_surface, params.hull_height, (params.tilt_min, params.tilt_max))
        files.append(plot_crossing(sol, model, params, out / "crossing.png"))
    return files
