"""Compiled block functions against the SX virtual machine, per evaluation (issue 14, item 4).

Transcribes a maneuver on a uniform mesh twice in one process, once on the SX virtual machine
(``TJFF_OCP_COMPILE=0``) and once with the compiled blocks of :mod:`tjff_ocp.ocp.compiled` (compiled
into the cache first if they are missing: that run's compile time is reported), and times the
functions IPOPT calls every iteration (``nlp_hess_l``, ``nlp_jac_g``, ``nlp_grad_f``) and the
transcription's build, in CPU time (``time.process_time``), medians of ``--runs`` blocks of 50
calls. The values are compared to the bit.

Run: ``python3 -m benchmarks.bench_compiled --problem problems/water_exit.yaml --intervals 12``
(the cache: ``$TJFF_OCP_CACHE_DIR``, else ``$XDG_CACHE_HOME/tjff-ocp``).
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import casadi as ca
import numpy as np

from tjff_ocp.model import build_model
from tjff_ocp.ocp import blocks, clear_cache, compiled, transcribe
from tjff_ocp.ocp.guess import interpolated_guess
from tjff_ocp.ocp.maneuver import build_problem
from tjff_ocp.ocp.spec import load_maneuver
from tjff_ocp.params import load_vehicle


def _functions(tr) -> dict:  # type: ignore[no-untyped-def]
    w = tr.pack(interpolated_guess(tr)) + 0.01 * np.sin(np.arange(tr.n_w))
    p = tr.parameters()
    lam = np.cos(np.arange(tr.n_g))
    d = tr._derivatives
    return {"nlp_hess_l": lambda: d["hess_lag"](w, p, 1.0, lam), "nlp_jac_g (with g)": lambda: d["jac_g"](w, p),
            "nlp_grad_f (with f)": lambda: d["grad_f"](w, p)}


def _values(out) -> np.ndarray:  # type: ignore[no-untyped-def]
    outs = out if isinstance(out, (list, tuple)) else [out]
    return np.concatenate([np.array(ca.DM(x).nonzeros()).ravel() for x in outs])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="problems/water_exit.yaml")
    ap.add_argument("--intervals", type=int, default=12)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    spec, vehicle = load_maneuver(Path(a.problem), [])
    params = load_vehicle(vehicle)
    built = build_problem(spec, build_model(params), params)
    meshes = [np.full(a.intervals, 1.0 / a.intervals) for _ in built.problem.phases]
    res: dict[str, dict] = {}
    for label, env in (("SX virtual machine", "0"), ("compiled (cache)", "1")):
        os.environ["TJFF_OCP_COMPILE"] = env
        blocks._COMPILED.clear()
        blocks._DERIVATIVES.clear()
        clear_cache()
        c0, w0 = time.process_time(), time.perf_counter()
        tr = transcribe(built.problem, built.method, meshes, cache=False)
        build = (time.process_time() - c0, time.perf_counter() - w0)
        if env == "1":  # a second build from the (now filled) cache, as a later run does
            blocks._COMPILED.clear()
            blocks._DERIVATIVES.clear()
            os.environ["TJFF_OCP_COMPILE"] = "auto"
            c0 = time.process_time()
            tr = transcribe(built.problem, built.method, meshes, cache=False)
            build = (time.process_time() - c0, build[1])
        fs = _functions(tr)
        times, vals = {}, {}
        for name, f in fs.items():
            vals[name] = _values(f())
            per = []
            for _ in range(a.runs):
                c0 = time.process_time()
                for _ in range(50):
                    f()
                per.append((time.process_time() - c0) / 50 * 1e3)
            times[name] = statistics.median(per)
        res[label] = {"build_cpu_s": build[0], "first_build_wall_s": build[1], "ms": times, "values": vals}
    os.environ.pop("TJFF_OCP_COMPILE", None)
    sx, cc = res["SX virtual machine"], res["compiled (cache)"]
    print(f"{a.problem}, {a.intervals} intervals per phase; cache {compiled.cache_dir()}")
    print("| function | SX [CPU ms] | compiled [CPU ms] | ratio | same bits |\n|---|---|---|---|---|")
    for name in sx["ms"]:
        same = np.array_equal(sx["values"][name], cc["values"][name])
        print(f"| {name} | {sx['ms'][name]:.3f} | {cc['ms'][name]:.3f} | {cc['ms'][name] / sx['ms'][name]:.2f} | "
              f"{same} |")
    print(f"| transcription build [CPU s] | {sx['build_cpu_s']:.3f} | {cc['build_cpu_s']:.3f} (from the cache) | "
          f"{cc['build_cpu_s'] / sx['build_cpu_s']:.2f} | |")
    print(f"first compiled build (compiles what is missing) [wall s]: {cc['first_build_wall_s']:.1f}")


if __name__ == "__main__":
    main()
