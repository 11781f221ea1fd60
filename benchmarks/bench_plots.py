"""Cost of the solve command's plots: fixed margins against matplotlib's ``tight_layout`` (issue 14).

Draws the five trajectory plots and the crossing plot of a saved solution ``--runs`` times per
variant, interleaved in one process, and reports the median CPU time (``time.process_time``;
matplotlib is single-threaded, so CPU time is what a quiet machine's wall time would be).

Run: ``python3 -m tjff_ocp.cli solve problems/water_exit.yaml --out out/water_exit`` once, then
``python3 -m benchmarks.bench_plots --solution out/water_exit/solution.npz --runs 3``.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import tjff_ocp.plotting as plotting
from tjff_ocp.model import build_model
from tjff_ocp.ocp.output import plot_crossing
from tjff_ocp.ocp.solution import load_solution
from tjff_ocp.params import load_vehicle


def draw(sol, model, params, out: Path) -> float:
    """CPU seconds to draw every plot of ``sol`` into ``out``."""
    c0 = time.process_time()
    t, v, _ = sol.sample(None, grid="uniform", refine=4)
    nx = len(sol.phases[0].state_names)
    plotting.plot_all(t, v[:nx], v[nx:], sol.phases[0].state_names, sol.phases[0].input_names, out,
                      params.z_surface, params.hull_height, (params.tilt_min, params.tilt_max))
    plot_crossing(sol, model, params, out / "crossing.png")
    return time.process_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solution", required=True)
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    params = load_vehicle()
    model = build_model(params)
    sol = load_solution(a.solution)
    fixed_layout = plotting._layout

    def tight(fig, top=0.92):
        fig.tight_layout()

    # (the crossing plot has fixed margins in both variants)
    variants = {"fixed margins (now)": fixed_layout, "tight_layout (before)": tight}
    res: dict[str, list[float]] = {k: [] for k in variants}
    with tempfile.TemporaryDirectory() as tmp:
        draw(sol, model, params, Path(tmp))  # warm-up: fonts, caches
        for _ in range(a.runs):
            for name, layout in variants.items():
                plotting._layout = layout
                res[name].append(draw(sol, model, params, Path(tmp)))
    plotting._layout = fixed_layout
    base = statistics.median(res["tight_layout (before)"])
    for name, v in res.items():
        print(f"{name:24s} CPU {statistics.median(v):.2f} s (runs {', '.join(f'{x:.2f}' for x in v)}), "
              f"ratio {statistics.median(v) / base:.2f}")


if __name__ == "__main__":
    main()
