"""Start-up cost of ``tjff-ocp solve``: imports, measured in fresh interpreters (issue 14, item 4).

Each case runs ``python3 -c CODE`` in a new process, ``--runs`` times interleaved; we report the
median wall time and the median CPU time (user + system of the child, which other jobs on a
shared machine disturb less than wall time).

Cases: the modules the ``solve`` subcommand imports (``solve path``); the same plus
``scipy.integrate`` (what ``tjff_ocp.ocp.guess`` imported at module level before it was made
lazy); the full console-script parser (``tjff_ocp.cli.build_parser``: every subcommand module);
matplotlib with pyplot (what the plots add).

Run: ``python3 -m benchmarks.bench_startup --runs 5 [--json FILE]``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time

SOLVE_PATH = ("import tjff_ocp.ocp.cli, tjff_ocp.ocp.solve, tjff_ocp.ocp.maneuver, tjff_ocp.ocp.output, "
              "tjff_ocp.model, tjff_ocp.params")
CASES = {
    "python3 -c pass": "pass",
    "solve path": SOLVE_PATH,
    "solve path + scipy.integrate (before)": SOLVE_PATH + "; import scipy.integrate",
    "tjff_ocp.cli.build_parser() (all subcommands)": "import tjff_ocp.cli as c; c.build_parser()",
    "matplotlib.pyplot (Agg)": "import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot",
}


def run_once(code: str) -> tuple[float, float]:
    """Wall and CPU seconds of ``python3 -c code`` in a fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--json")
    a = ap.parse_args()
    res: dict[str, list[tuple[float, float]]] = {k: [] for k in CASES}
    for _ in range(a.runs):
        for name, code in CASES.items():
            res[name].append(run_once(code))
    print(f"load average {os.getloadavg()}; medians of {a.runs} fresh interpreters\n")
    print("| case | wall [s] | CPU [s] |\n|---|---|---|")
    out = {}
    for name, v in res.items():
        w, c = statistics.median(x[0] for x in v), statistics.median(x[1] for x in v)
        out[name] = {"wall_s": [x[0] for x in v], "cpu_s": [x[1] for x in v], "wall_median_s": w, "cpu_median_s": c}
        print(f"| {name} | {w:.2f} | {c:.2f} |")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
