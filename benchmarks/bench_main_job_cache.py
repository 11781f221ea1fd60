"""The main job on a fresh machine and on the run after it (issue 14, item 4; s14-main9).

Runs ``python3 -m tjff_ocp.cli solve SPEC --out DIR --quiet`` under ``/usr/bin/time`` in fresh
processes, ``--runs`` rounds, interleaved per round:

* ``base``: the checkout ``--against`` (e.g. ``git worktree add --detach /tmp/base_main9 e3cd93d``),
  an empty compiled-code cache (``TJFF_OCP_CACHE_DIR``);
* ``first``: this checkout, an empty cache (a fresh machine's first run; in the default mode it
  starts the background compile of the hot block functions after its results are written); the
  driver then waits for that background compile to end (its ``job-*.json`` gone) and reads its
  ``last_compile.json`` (CPU and wall seconds, blocks compiled);
* ``second``: this checkout again, the cache the background compile filled (the run after).

Per run: wall seconds, user + system CPU seconds of the command and its plot workers (the detached
background compile is not a child the command waits for, so it is not counted), IPOPT iterations,
the objective, and the summary's ``solve_wall_time_s``. Medians per column.

Run: ``python3 -m benchmarks.bench_main_job_cache --against /tmp/base_main9 --runs 5 --json FILE``
(``--variant NAME:K=V,...``: one more column of this checkout with these environment variables and
an empty cache each run).

``--evaluations CACHE`` instead: in one process, the main job's fine mesh (30/40/30) transcribed on
the SX virtual machine and with the compiled blocks a background compile left in ``CACHE``, and the
functions IPOPT calls every iteration timed alternately (CPU ms per call, medians of ``--runs``
blocks of 20 calls; the values compared to the bit), plus each transcription's build CPU.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_cli(checkout: Path, spec: str, cache: Path, env_extra: dict[str, str] | None = None) -> dict:
    """One ``tjff-ocp solve`` of ``checkout``'s code with the compiled-code cache ``cache``."""
    env = dict(os.environ, PYTHONPATH=str(checkout), TJFF_OCP_CACHE_DIR=str(cache), **(env_extra or {}))
    if "TJFF_OCP_COMPILE" not in (env_extra or {}):  # the default mode
        env.pop("TJFF_OCP_COMPILE", None)
    with tempfile.TemporaryDirectory() as tmp:
        tfile = Path(tmp) / "time"
        out = Path(tmp) / "out"
        t0 = time.perf_counter()
        p = subprocess.run(["/usr/bin/time", "-f", "%e %U %S", "-o", str(tfile), sys.executable, "-m", "tjff_ocp.cli",
                            "solve", spec, "--out", str(out), "--quiet"], cwd=checkout, env=env,
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if not (out / "summary.json").is_file():
            raise RuntimeError(f"no summary.json from {checkout}: {p.stderr[-600:]}")
        summary = json.loads((out / "summary.json").read_text())
        e, u, s = map(float, tfile.read_text().split()[-3:])
    return {"wall": e, "cpu": u + s, "driver_wall": wall, "exit": p.returncode,
            "iterations": summary.get("ipopt_iterations"), "objective": summary.get("objective"),
            "solve_wall": summary.get("solve_wall_time_s"), "background": "in the background" in p.stderr}


def wait_background(cache: Path, timeout: float = 900.0) -> dict:
    """Wait until no job file of the background compile is left in ``cache``; its record."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if not list(cache.glob("*/job-*.json")):
            break
        time.sleep(0.5)
    rec: dict = {"waited_wall": time.perf_counter() - t0}
    for f in cache.glob("*/last_compile.json"):
        rec.update(json.loads(f.read_text()))
    return rec


def evaluations(cache: Path, spec_file: str, runs: int) -> dict:
    """Per-call CPU of ``nlp_hess_l``, ``nlp_jac_g``, ``nlp_grad_f`` on the fine mesh: SX against compiled."""
    import numpy as np

    os.environ["TJFF_OCP_CACHE_DIR"] = str(cache)
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import blocks, clear_cache, compiled, transcribe
    from tjff_ocp.ocp.guess import interpolated_guess
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    spec, vehicle = load_maneuver(Path(spec_file), [])
    params = load_vehicle(vehicle)
    built = build_problem(spec, build_model(params), params)
    meshes = [np.full(n, 1.0 / n) for n in (30, 40, 30)]
    trs, builds = {}, {}
    for label, mode in (("sx", "0"), ("compiled", "cached")):
        os.environ["TJFF_OCP_COMPILE"] = mode
        blocks._COMPILED.clear()
        blocks._DERIVATIVES.clear()
        compiled._DIR.clear()
        clear_cache()
        c0 = time.process_time()
        trs[label] = transcribe(built.problem, built.method, meshes, cache=False)
        builds[label] = time.process_time() - c0
    n_compiled = len(blocks._COMPILED)
    calls = {}
    for label, tr in trs.items():
        w = tr.pack(interpolated_guess(tr)) + 0.01 * np.sin(np.arange(tr.n_w))
        p, lam, d = tr.parameters(), np.cos(np.arange(tr.n_g)), tr._derivatives
        calls[label] = {"nlp_hess_l": lambda d=d, w=w, p=p, lam=lam: d["hess_lag"](w, p, 1.0, lam),
                        "nlp_jac_g": lambda d=d, w=w, p=p: d["jac_g"](w, p),
                        "nlp_grad_f": lambda d=d, w=w, p=p: d["grad_f"](w, p)}
    same = {}
    for name in calls["sx"]:
        a, b = calls["sx"][name](), calls["compiled"][name]()
        a, b = (a if isinstance(a, (list, tuple)) else [a]), (b if isinstance(b, (list, tuple)) else [b])
        same[name] = all(np.array_equal(np.array(x), np.array(y)) for x, y in zip(a, b))
    per: dict = {label: {name: [] for name in calls[label]} for label in calls}
    for _ in range(runs):
        for name in calls["sx"]:
            for label in calls:  # alternately: the same load for both
                c0 = time.process_time()
                for _ in range(20):
                    calls[label][name]()
                per[label][name].append((time.process_time() - c0) / 20 * 1e3)
    out = {"blocks_compiled": n_compiled, "build_cpu_s": builds, "same_bits": same,
           "ms_per_call": {label: {k: statistics.median(v) for k, v in d.items()} for label, d in per.items()}}
    for name in calls["sx"]:
        sx, cc = out["ms_per_call"]["sx"][name], out["ms_per_call"]["compiled"][name]
        print(f"{name:11s} SX {sx:6.2f} ms  compiled {cc:6.2f} ms  ({cc / sx:.2f} x)  same bits {same[name]}")
    print(f"build CPU: SX {builds['sx']:.3f} s, compiled {builds['compiled']:.3f} s ({n_compiled} block types loaded)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="problems/water_exit.yaml")
    ap.add_argument("--against", type=Path, help="the base checkout")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:K=V,K=V")
    ap.add_argument("--json")
    ap.add_argument("--evaluations", type=Path, metavar="CACHE", help="per-call CPU, SX against the compiled "
                    "blocks in CACHE (a cache filled by a background compile)")
    a = ap.parse_args()
    if a.evaluations:
        res = evaluations(a.evaluations, a.spec, a.runs)
        if a.json:
            Path(a.json).write_text(json.dumps(dict(res, load_1min=os.getloadavg()[0]), indent=1))
        return
    variants = {}
    for v in a.variant:
        name, kv = v.split(":", 1)
        variants[name] = dict(x.split("=", 1) for x in kv.split(",") if x)
    rows: dict[str, list[dict]] = {}
    compiles: list[dict] = []
    for i in range(a.runs):
        with tempfile.TemporaryDirectory() as tmp:
            if a.against:
                rows.setdefault("base", []).append(run_cli(a.against, a.spec, Path(tmp) / "cb"))
            for name, env in variants.items():
                rows.setdefault(name, []).append(run_cli(ROOT, a.spec, Path(tmp) / f"cv{name}", env))
            cache = Path(tmp) / "c"
            rows.setdefault("first", []).append(run_cli(ROOT, a.spec, cache))
            compiles.append(wait_background(cache))
            rows.setdefault("second", []).append(run_cli(ROOT, a.spec, cache))
        print(f"round {i + 1}: " + "; ".join(f"{k} {v[-1]['wall']:.2f} s wall {v[-1]['cpu']:.2f} s CPU "
                                             f"{v[-1]['iterations']} it J {v[-1]['objective']:.10f}"
                                             for k, v in rows.items())
              + f"; background compile {compiles[-1].get('cpu_s', float('nan')):.1f} s CPU "
                f"{compiles[-1].get('wall_s', float('nan')):.1f} s wall", flush=True)
    med = {k: {c: statistics.median(r[c] for r in v) for c in ("wall", "cpu", "solve_wall")} for k, v in rows.items()}
    for k, m in med.items():
        print(f"{k:8s} median wall {m['wall']:.2f} s, CPU {m['cpu']:.2f} s, solve {m['solve_wall']:.2f} s; "
              f"iterations {sorted({r['iterations'] for r in rows[k]})}, J {sorted({r['objective'] for r in rows[k]})}")
    if compiles:
        print(f"background compile: median {statistics.median(c.get('cpu_s', 0) for c in compiles):.1f} s CPU, "
              f"{statistics.median(c.get('wall_s', 0) for c in compiles):.1f} s wall")
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": rows, "medians": med, "compiles": compiles,
                                            "load_1min": os.getloadavg()[0]}, indent=1))


if __name__ == "__main__":
    main()
