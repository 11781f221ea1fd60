"""Start-up and overhead of ``tjff-ocp solve`` (issue 14, item 4): imports and the main job's steps.

Imports in fresh interpreters, and where the main job's time goes outside IPOPT.

Two parts, each in fresh processes (``--runs`` times, interleaved; medians):

* **imports** (``--imports``): ``python3 -c CODE`` for the modules the ``solve`` command loads,
  the full console-script parser, matplotlib. Wall time and CPU time (user + system of the child,
  which other jobs on a shared machine disturb less than wall time).
* **main job** (``--main-job``): ``python3 -m tjff_ocp.cli solve problems/water_exit.yaml`` run in a
  child that times each step with ``time.process_time`` (CPU of this process) and
  ``time.perf_counter`` (wall): start-up until the solve begins (interpreter, imports, vehicle,
  model, problem), the symbolic builds, IPOPT, the re-simulation checks, the rest of the solve
  loop, the outputs (summary, CSV, npz, and the wait for the plot workers) and the process exit
  (the parent's wall time of the child minus the child's clock at its last line). The plot workers'
  CPU is reported separately (they run on the second core).

The quiet-machine estimate of everything but IPOPT is the main process's CPU outside IPOPT plus
the part of the workers' drawing that did not overlap this process's own work after the plots
were handed over (``max(0, max(worker draw CPU) - CPU between submit and wait)``), plus the exit.

Run: ``python3 -m benchmarks.bench_startup --main-job --imports --runs 3 --json FILE``; with
``--against CHECKOUT`` (e.g. ``git worktree add /tmp/base 615df52``) the baseline's main job is
timed in the same session, run by run interleaved; ``--variant "t2:TJFF_OCP_THREADS=2"`` times this
checkout with the block evaluations on two threads (or any other environment switch), interleaved
too. The plot workers' CPU row counts the worker and the drawer it forks. ``--set KEY=VALUE`` passes
an override to every main job (``--set transcription.presolve_intervals=null``: one mesh from the
guess, no pre-solve and no saddle check, the overhead of a solve that needs no pre-solve).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SOLVE_PATH = ("import tjff_ocp.cli as c; c.build_parser('solve'); import tjff_ocp.ocp.solve, tjff_ocp.ocp.maneuver, "
              "tjff_ocp.ocp.output, tjff_ocp.ocp.spec, tjff_ocp.model, tjff_ocp.params, tjff_ocp.plotting")
CASES = {
    "python3 -c pass": "pass",
    "solve path (what `solve` imports)": SOLVE_PATH,
    "solve path + scipy.optimize (what the vehicle load imported before)": SOLVE_PATH + "; import scipy.optimize",
    "tjff_ocp.cli.build_parser() (all subcommands)": "import tjff_ocp.cli as c; c.build_parser()",
    "matplotlib.pyplot (Agg; in the plot workers)": "import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot",
}


def run_once(code: str) -> tuple[float, float]:
    """Wall and CPU seconds of ``python3 -c code`` in a fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


# ----------------------------------------------------------------------------------------------
# the main job, timed step by step in a child process
# ----------------------------------------------------------------------------------------------
def _process_age() -> float:
    """Seconds since this process started (Linux ``/proc``; the same reading as ``tjff_ocp.clock``,
    repeated here so that ``--against`` can time a checkout that has no such module)."""
    with open("/proc/self/stat", "rb") as fh:
        start_ticks = int(fh.read().rsplit(b")", 1)[1].split()[19])
    return time.clock_gettime(time.CLOCK_BOOTTIME) - start_ticks / os.sysconf("SC_CLK_TCK")


class _Clock:
    def __init__(self) -> None:
        self.start = time.perf_counter() - _process_age()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def _child(out: str, spec: str, sets: list[str] | None = None) -> None:
    """Run the main job with timers around its steps; print one JSON line; exit as the console does."""
    clock = _Clock()
    import importlib
    import importlib.util

    from tjff_ocp import cli

    output = importlib.import_module("tjff_ocp.ocp.output")
    solve_mod = importlib.import_module("tjff_ocp.ocp.solve")  # (the package's ``solve`` is the function)
    transcription = importlib.import_module("tjff_ocp.ocp.transcription")

    rec: dict[str, float] = {"ipopt_cpu": 0.0, "ipopt_wall": 0.0, "build_cpu": 0.0, "verify_cpu": 0.0,
                             "solve_cpu": 0.0, "outputs_cpu": 0.0, "outputs_wall": 0.0, "saddle_cpu": 0.0}
    orig_solver = transcription.Transcription.solver

    class Timed:
        def __init__(self, s):  # type: ignore[no-untyped-def]
            self.s = s

        def __call__(self, **kw):  # type: ignore[no-untyped-def]
            c, w = time.process_time(), time.perf_counter()
            try:
                return self.s(**kw)
            finally:
                rec["ipopt_cpu"] += time.process_time() - c
                rec["ipopt_wall"] += time.perf_counter() - w

        def stats(self):  # type: ignore[no-untyped-def]
            return self.s.stats()

    def solver(self, opts=None):  # type: ignore[no-untyped-def]
        c = time.process_time()
        s = orig_solver(self, opts)
        rec["build_cpu"] += time.process_time() - c
        return Timed(s)

    depth = {"solve_cpu": 0}  # the library's solve calls solve: the outer call counts

    def timed(mod, name, key):  # type: ignore[no-untyped-def]
        f = getattr(mod, name)

        def wrapper(*a, **k):  # type: ignore[no-untyped-def]
            c, w = time.process_time(), time.perf_counter()
            if key == "solve_cpu":
                depth[key] += 1
                if depth[key] > 1:
                    try:
                        return f(*a, **k)
                    finally:
                        depth[key] -= 1
                rec["setup_cpu"], rec["setup_wall"] = c, clock.elapsed()
            try:
                return f(*a, **k)
            finally:
                if key == "solve_cpu":
                    depth[key] -= 1
                rec[key] += time.process_time() - c
                if key in ("outputs_cpu", "saddle_cpu", "verify_cpu"):
                    wk = key.replace("_cpu", "_wall")
                    rec[wk] = rec.get(wk, 0.0) + time.perf_counter() - w

        setattr(mod, name, wrapper)

    transcription.Transcription.solver = solver
    timed(solve_mod, "_transcribe", "build_cpu")
    # the pre-solve's own transcription and saddle check (solve imports coarse_to_fine in older checkouts,
    # presolve_coarse since the first mesh is sized from it)
    if hasattr(solve_mod, "coarse_to_fine") or hasattr(solve_mod, "presolve_coarse"):
        presolve = importlib.import_module("tjff_ocp.ocp.presolve")
        timed(transcription, "transcribe", "build_cpu")  # (solve's own goes through _transcribe)
        if hasattr(presolve, "negative_curvature"):
            timed(presolve, "negative_curvature", "saddle_cpu")
    # (the phases re-simulated two at a time since round 5: resimulate_phases)
    timed(solve_mod, "resimulate_phases" if hasattr(solve_mod, "resimulate_phases") else "resimulate_phase", "verify_cpu")
    timed(solve_mod, "solve", "solve_cpu")
    if importlib.util.find_spec("tjff_ocp.ocp.library") is not None:  # the start from a solved neighbour
        timed(importlib.import_module("tjff_ocp.ocp.library"), "solve_with_library", "solve_cpu")
    timed(output, "write_outputs", "outputs_cpu")
    workers: list = []
    spec_p = importlib.util.find_spec("tjff_ocp.plotting")
    has_workers = spec_p is not None and "class PlotWorkers" in Path(spec_p.origin).read_text()
    # (a checkout without plot workers imports matplotlib with its plotting module: not here)
    plotting = importlib.import_module("tjff_ocp.plotting") if has_workers else None

    orig_init = plotting.PlotWorkers.__init__ if has_workers else None

    def init(self, *a, **k):  # type: ignore[no-untyped-def]
        orig_init(self, *a, **k)
        workers.append(self)

    if has_workers:
        plotting.PlotWorkers.__init__ = init
    code = cli.main(["solve", spec, "--out", out, "--quiet"] + [a for kv in (sets or []) for a in ("--set", kv)])
    rec["end_elapsed"] = clock.elapsed()
    rec["main_cpu"] = time.process_time()
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    rec["workers_cpu"] = ch.ru_utime + ch.ru_stime
    if workers:
        rec["plot_wait_wall"] = workers[0].wait_time
        rec["plot_draw_cpu_max"] = max(workers[0].draw_cpu, default=0.0)
        rec["plot_overlap_cpu"] = workers[0].overlap_cpu
        if hasattr(workers[0], "ahead"):  # plots drawn on figures the worker made ahead
            rec["plot_ahead"] = float(sum(workers[0].ahead))
    summary = json.loads((Path(out) / "summary.json").read_text())
    rec.update(exit_code=code, iterations=summary.get("ipopt_iterations"), objective=summary.get("objective"),
               resim_error=summary.get("max_resimulation_error"), refinements=summary.get("mesh_refinements"))
    print("BENCH " + json.dumps(rec), flush=True)
    sys.stderr.flush()
    if hasattr(cli, "console_main"):  # what the console script of this checkout does after main()
        os._exit(0)


def main_job_once(spec: str, checkout: Path = ROOT, env_extra: dict[str, str] | None = None,
                  sets: list[str] | None = None) -> dict[str, float]:
    """One main job in a fresh interpreter running ``checkout``'s code (with ``env_extra`` in its
    environment and ``sets`` as ``--set`` overrides); the child's record plus the parent's wall time."""
    env = dict(os.environ, PYTHONPATH=str(checkout), **(env_extra or {}))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(Path(tmp) / "o"),
                            "--spec", spec] + [a for kv in (sets or []) for a in ("--set", kv)],
                           capture_output=True, text=True, cwd=checkout, env=env)
        wall = time.perf_counter() - t0
    if "BENCH " not in p.stdout:
        raise RuntimeError(f"the main job failed in {checkout}: {p.stderr.strip()[-600:]}")
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("BENCH "))
    rec = json.loads(line[6:])
    rec["process_wall"] = wall
    rec["exit_wall"] = wall - rec["end_elapsed"]
    rec["other_solve_cpu"] = rec["solve_cpu"] - rec["build_cpu"] - rec["ipopt_cpu"] - rec["verify_cpu"] - \
        rec.get("saddle_cpu", 0.0)
    rec["non_ipopt_cpu"] = rec["main_cpu"] - rec["ipopt_cpu"]
    rec["plot_critical_cpu"] = max(0.0, rec.get("plot_draw_cpu_max", 0.0) - rec.get("plot_overlap_cpu", 0.0))
    rec["quiet_estimate_non_ipopt"] = rec["non_ipopt_cpu"] + rec["plot_critical_cpu"]
    return rec


ROWS = [("setup_cpu", "start-up until the solve begins (interpreter, imports, vehicle, model, problem) [CPU s]"),
        ("build_cpu", "symbolic builds + IPOPT instances, all meshes [CPU s]"),
        ("verify_cpu", "re-simulation checks, all meshes [CPU s, both threads]"),
        ("verify_wall", "... the same [wall s]"),
        ("saddle_cpu", "saddle checks of the pre-solve (negative curvature, scipy import included) [CPU s]"),
        ("saddle_wall", "... the same [wall s]"),
        ("other_solve_cpu", "rest of the solve loop (start point, violations, bound excess, ...) [CPU s]"),
        ("outputs_cpu", "outputs: plot data, summary.json, trajectory.csv, solution.npz, plot wait [CPU s]"),
        ("plot_wait_wall", "... of which waiting for the plot workers [wall s]"),
        ("plot_draw_cpu_max", "plot workers: drawing, the busier worker [CPU s]"),
        ("plot_overlap_cpu", "main process work while the workers draw [CPU s]"),
        ("plot_ahead", "plots drawn on figures the worker made ahead (of 6)"),
        ("workers_cpu", "plot workers in all (imports + drawing, second core) [CPU s]"),
        ("non_ipopt_cpu", "main process outside IPOPT [CPU s]"),
        ("quiet_estimate_non_ipopt", "quiet-machine estimate of everything but IPOPT [s]"),
        ("ipopt_cpu", "IPOPT [CPU s]"),
        ("ipopt_wall", "IPOPT [wall s]"),
        ("end_elapsed", "the tool's own clock at its last line [wall s]"),
        ("process_wall", "the process, as /usr/bin/time sees it [wall s]"),
        ("exit_wall", "after the last line until the process ended [wall s]")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json")
    ap.add_argument("--imports", action="store_true", help="time the imports in fresh interpreters")
    ap.add_argument("--main-job", action="store_true", help="time the main job's steps in fresh interpreters")
    ap.add_argument("--spec", default="problems/water_exit.yaml")
    ap.add_argument("--against", metavar="CHECKOUT", help="also time the main job of this checkout (e.g. a git "
                    "worktree of the baseline), interleaved run by run")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:K=V,K=V",
                    help="also time this checkout's main job with these environment variables (e.g. "
                         "'sx:TJFF_OCP_COMPILE=0'), interleaved run by run; repeatable")
    ap.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE",
                    help="a --set override of the main job, for every checkout and variant (e.g. "
                         "'transcription.presolve_intervals=null': one mesh, no pre-solve); repeatable")
    ap.add_argument("--child", metavar="OUT", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        _child(a.child, a.spec, a.set)
        return
    if not (a.imports or a.main_job):
        a.imports = True
    out: dict = {"load_average_start": os.getloadavg()}
    if a.imports:
        res: dict[str, list[tuple[float, float]]] = {k: [] for k in CASES}
        for _ in range(a.runs):
            for name, code in CASES.items():
                res[name].append(run_once(code))
        print(f"imports: medians of {a.runs} fresh interpreters\n")
        print("| case | wall [s] | CPU [s] |\n|---|---|---|")
        out["imports"] = {}
        for name, v in res.items():
            w, c = statistics.median(x[0] for x in v), statistics.median(x[1] for x in v)
            out["imports"][name] = {"wall_s": [x[0] for x in v], "cpu_s": [x[1] for x in v], "wall_median_s": w,
                                    "cpu_median_s": c}
            print(f"| {name} | {w:.2f} | {c:.2f} |")
    if a.main_job:
        checkouts = {"this checkout": ROOT} | ({"against": Path(a.against).resolve()} if a.against else {})
        envs: dict[str, dict[str, str]] = {k: {} for k in checkouts}
        for v in a.variant:
            name, _, kvs = v.partition(":")
            checkouts[name] = ROOT
            envs[name] = dict(kv.split("=", 1) for kv in kvs.split(",") if kv)
        recs: dict[str, list[dict[str, float]]] = {k: [] for k in checkouts}
        for _ in range(a.runs):
            for name, path in checkouts.items():
                recs[name].append(main_job_once(a.spec, path, envs[name], a.set))
        out["main_job"] = {k: v for k, v in recs.items()}
        print(f"\nmain job {a.spec} {' '.join('--set ' + kv for kv in a.set)}: medians of {a.runs} fresh processes")
        for name, rs in recs.items():
            print(f"  {name} ({checkouts[name]}): iterations {[r['iterations'] for r in rs]}, "
                  f"resim error {[r['resim_error'] for r in rs]}, J {[r['objective'] for r in rs]}")
        print("\n| step | " + " | ".join(checkouts) + " |\n|---|" + "---|" * len(checkouts))
        for key, label in ROWS:
            cells = []
            for name in checkouts:
                vals = [r[key] for r in recs[name] if key in r]
                cells.append(f"{statistics.median(vals):.2f} ({', '.join(f'{v:.2f}' for v in vals)})" if vals else "-")
            print(f"| {label} | " + " | ".join(cells) + " |")
    out["load_average_end"] = os.getloadavg()
    print(f"\nload average at start {out['load_average_start']}, at end {out['load_average_end']}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
