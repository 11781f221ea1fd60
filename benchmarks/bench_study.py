"""Benchmark of studies (not a test): the local pool against serial, and the continuation saving.

1. Speed-up of the local process pool (2 spawned workers) over serial (one process, the same
   cases in order) on a sweep of the small transit (problems/studies/small_transit.yaml): wall
   time of the whole study, the pool's including its workers' start-up (spawn, imports).
2. Continuation: the water-exit design sweep (problems/studies/water_exit_design.yaml, a 2 x 3
   subset at a reduced mesh) run serially with continuation (warm start from the nearest solved
   neighbour) and without: IPOPT iterations, wall time, statuses and objectives per case.

    python3 benchmarks/bench_study.py                      # both parts
    python3 benchmarks/bench_study.py --part pool --repeats 2
    python3 benchmarks/bench_study.py --part pool --pool-problem water_exit --intervals 8 --repeats 1
    python3 benchmarks/bench_study.py --part warm --intervals 12 --json benchmarks/results/bench_study.json
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from tjff_ocp.study import load_study, read_results, run_study

ROOT = Path(__file__).resolve().parent.parent
STUDIES = ROOT / "problems" / "studies"


def _study(text: str, name: str) -> Path:
    d = Path(tempfile.mkdtemp(prefix="bench_study_"))
    path = d / f"{name}.yaml"
    path.write_text(text)
    return path


def _water_exit_text(intervals: int, rates: list[float], depths: list[float], name: str) -> str:
    base = (STUDIES / "water_exit_design.yaml").read_text()
    text = base.replace("spec: ../water_exit.yaml", f"spec: {ROOT / 'problems' / 'water_exit.yaml'}")
    text = text.replace("set: {outputs.plots: false}", f"set: {{outputs.plots: false, transcription.intervals: {intervals}}}")
    text = text.replace("values: [1.0, 2.0, 3.0, 4.0]", f"values: {rates}")
    text = text.replace("values: [0.6, 0.8, 1.0, 1.2, 1.4]", f"values: {depths}")
    return text.replace("name: water_exit_design", f"name: {name}")


def bench_pool(repeats: int, n_distances: int, problem: str = "small_transit", intervals: int = 8,
               rates: list[float] | None = None, depths: list[float] | None = None) -> dict:
    """Wall time of the same sweep serially and on the pool of 2, interleaved repeats. ``problem``:
    the small transit (about a second a case: the pool's start-up dominates) or the water exit
    (tens of seconds a case, as real studies)."""
    if problem == "water_exit":
        text = _water_exit_text(intervals, rates or [2.0, 3.0], depths or [0.8, 1.0, 1.2], "bench_pool")
        text += "continuation: {enabled: false}\n"
        return _bench_pool_text(text, repeats, problem)
    xs = ", ".join(f"{x:.3f}" for x in np.linspace(0.3, 0.8, n_distances))
    text = f"""
name: bench_pool
base: {{kind: solve, spec: {STUDIES / 'small_transit.yaml'}}}
vary:
  method: grid
  parameters:
    - {{key: spec.phases.move.end.x, name: distance, values: [{xs}]}}
    - {{key: spec.phases.move.tilt_rate_max_deg_s, name: tilt_rate_max, values: [60, 120]}}
outputs: [objective, final_time]
continuation: {{enabled: false}}
"""
    return _bench_pool_text(text, repeats, problem)


def _bench_pool_text(text: str, repeats: int, problem: str) -> dict:
    study = load_study(_study(text, "bench_pool"))
    walls: dict[str, list[float]] = {"serial": [], "pool2": []}
    objs: dict[str, list] = {}
    for _ in range(repeats):
        for mode, workers in (("serial", 1), ("pool2", 2)):
            out = Path(tempfile.mkdtemp(prefix=f"bench_{mode}_"))
            t0 = time.perf_counter()
            run_study(study, out, workers=workers, stream=None, plots=False)
            walls[mode].append(time.perf_counter() - t0)
            t = read_results(out)
            objs[mode] = sorted(zip(t["case_id"], t["objective"]))
            print(f"  {mode}: {walls[mode][-1]:.1f} s for {len(t['case_id'])} cases", flush=True)
    same = all(abs(a[1] - b[1]) <= 1e-7 * abs(a[1]) for a, b in zip(objs["serial"], objs["pool2"]))
    med = {k: statistics.median(v) for k, v in walls.items()}
    return {"problem": problem, "cases": len(objs["serial"]), "repeats": repeats, "wall_s": walls, "median_wall_s": med,
            "speedup_pool2_over_serial": med["serial"] / med["pool2"], "same_objectives": same}


def bench_warm(intervals: int, rates: list[float], depths: list[float]) -> dict:
    """The water-exit design subset serially with and without continuation."""
    study = load_study(_study(_water_exit_text(intervals, rates, depths, "bench_warm"), "bench_warm"))
    res = {}
    for mode, cont in (("cold", False), ("continuation", True)):
        out = Path(tempfile.mkdtemp(prefix=f"bench_{mode}_"))
        t0 = time.perf_counter()
        rep = run_study(study, out, workers=1, continuation=cont, stream=None, plots=False)
        wall = time.perf_counter() - t0
        t = read_results(out)
        rows = {cid: {"status": str(t["status"][i]), "iterations": float(t["iterations"][i]),
                      "wall_time_s": float(t["wall_time"][i]), "objective": float(t["objective"][i]),
                      "final_time_s": float(t["final_time"][i]), "warm_start_from": str(t["warm_start_from"][i]),
                      "cold_retry": bool(t["cold_retry"][i]),
                      "tilt_rate_max": float(t["tilt_rate_max"][i]), "start_depth": float(t["start_depth"][i])}
                for i, cid in enumerate(t["case_id"])}
        res[mode] = {"wall_s": wall, "order": rep.ran, "rows": rows,
                     "total_iterations": float(np.nansum(t["iterations"])),
                     "solved": int(np.sum(t["success"]))}
        print(f"  {mode}: {wall:.1f} s, {res[mode]['total_iterations']:.0f} iterations, "
              f"{res[mode]['solved']}/{len(rows)} solved", flush=True)
    return {"intervals": intervals, "rates_rad_s": rates, "depths_m": depths, **res,
            "iteration_ratio": res["continuation"]["total_iterations"] / max(res["cold"]["total_iterations"], 1),
            "wall_ratio": res["continuation"]["wall_s"] / res["cold"]["wall_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=["pool", "warm", "both"], default="both")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--distances", type=int, default=6, help="pool part: distances x 2 tilt rates = cases")
    ap.add_argument("--pool-problem", choices=["small_transit", "water_exit"], default="small_transit",
                    help="pool part: the sweep to time (water_exit: the rates x depths subset at --intervals)")
    ap.add_argument("--intervals", type=int, default=12, help="water exit: mesh intervals per phase")
    ap.add_argument("--rates", type=float, nargs="+", default=[2.0, 3.0])
    ap.add_argument("--depths", type=float, nargs="+", default=[0.8, 1.0, 1.2])
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    out: dict = {}
    if args.part in ("pool", "both"):
        print("pool vs serial:", flush=True)
        out["pool"] = bench_pool(args.repeats, args.distances, args.pool_problem, args.intervals, args.rates,
                                 args.depths)
        p = out["pool"]
        print(f"pool of 2 over serial: median {p['median_wall_s']['serial']:.1f} s / {p['median_wall_s']['pool2']:.1f} s"
              f" = {p['speedup_pool2_over_serial']:.2f}x ({p['cases']} cases, same objectives: {p['same_objectives']})")
    if args.part in ("warm", "both"):
        print("continuation vs cold:", flush=True)
        out["warm"] = bench_warm(args.intervals, args.rates, args.depths)
        w = out["warm"]
        print(f"continuation / cold: iterations {w['continuation']['total_iterations']:.0f} / "
              f"{w['cold']['total_iterations']:.0f} = {w['iteration_ratio']:.2f}, wall {w['wall_ratio']:.2f}")
        for cid, r in w["cold"]["rows"].items():
            c = w["continuation"]["rows"][cid]
            print(f"  rate {r['tilt_rate_max']:.1f} depth {r['start_depth']:.1f}: cold {r['status']} {r['iterations']:.0f} it "
                  f"J={r['objective']:.4f} | warm {c['status']} {c['iterations']:.0f} it J={c['objective']:.4f}"
                  f"{' (cold retry)' if c['cold_retry'] else ''}{' from ' + c['warm_start_from'][:6] if c['warm_start_from'] else ''}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
