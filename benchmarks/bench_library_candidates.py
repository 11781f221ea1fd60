"""The shipped maneuvers from the library of solved neighbours with 1 and 2 pre-solve candidates.

``tjff_ocp.ocp.library.CANDIDATES`` set to 1 and 2 in turn, interleaved, each solve from an empty
symbolic cache, as ``tjff-ocp solve`` solves the file (``bench_planner_sweep.solve_default``); per run
the CPU time of this process (``time.process_time``), IPOPT iterations (the other candidate's
included), the objective, the entry that went on and the candidates' pre-solves.

    python3 benchmarks/bench_library_candidates.py --json benchmarks/results/library_candidates_shipped_s14-sweep7.json
    python3 benchmarks/bench_library_candidates.py --seed 17 --only 10 11 12 13 --repeats 1 --json OUT.json
    python3 benchmarks/bench_library_candidates.py --modes c1 lib --library DIR ...   # another library, 1 candidate

``--modes``: ``c1`` (the shipped library, 1 candidate), ``c2`` (2 candidates), ``lib`` (the library in
``--library``, 1 candidate), ``cold`` (``solver.guess_library=false``), in turn per problem.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("bench_planner_sweep", ROOT / "benchmarks" / "bench_planner_sweep.py")
bps = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", nargs="+", default=["dive", "surface_dive", "underwater_transit"])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=None,
                    help="instead of the shipped files: the planner sweep's variants of this seed (--only)")
    ap.add_argument("--only", nargs="+", type=int, default=[0], help="with --seed: variant indices")
    ap.add_argument("--modes", nargs="+", default=["c1", "c2"], choices=["c1", "c2", "lib", "cold"])
    ap.add_argument("--library", type=Path, default=None, help="the library folder of mode lib")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="the library folder of modes c1 and c2 (default: the shipped library)")
    ap.add_argument("--changed-only", action="store_true",
                    help="only the problems whose nearest entry differs between --baseline and --library (in name "
                         "or stored minimum); for the others mode lib is mode c1 exactly")
    ap.add_argument("--reuse-same", action="store_true",
                    help="mode lib copies mode c1's row where both libraries have the same nearest entry (the same "
                         "start, the same solve) instead of solving again")
    ap.add_argument("--families", nargs="+", default=None, help="with --seed: the families (default --problems)")
    args = ap.parse_args()
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import library as L
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.transcription import clear_cache
    from tjff_ocp.params import load_vehicle

    shipped_lib = L.Library.load(args.baseline) if args.baseline else L.default_library()
    other_lib = L.Library.load(args.library) if args.library else None
    rows = []
    jobs = [(name, name, []) for name in args.problems]
    if args.seed is not None:
        vs = bps.variants(args.seed, max(args.only) + 1, tuple(args.families or args.problems))
        jobs = [(v["family"], f"{v['family']}[{v['index']}]", v["overrides"]) for v in
                sorted(vs, key=lambda v: (v["index"], v["family"])) if v["index"] in args.only]
    for fam, name, over in jobs:
        spec, veh = load_maneuver(ROOT / "problems" / f"{fam}.yaml", over)
        params = load_vehicle(veh)
        built = build_problem(spec, build_model(params), params)
        same = None
        if other_lib is not None:  # the nearest entries of both libraries: the same one, as stored?
            a, _, _ = shipped_lib.nearest(built.problem, built.method)
            b, _, _ = other_lib.nearest(built.problem, built.method)
            same = (a is None and b is None) or (a is not None and b is not None and a.name == b.name and
                                                 a.objective == b.objective)
            if args.changed_only and same:
                print(json.dumps({"problem": name, "skipped": "the same nearest entry in both libraries"}), flush=True)
                continue
        for rep in range(args.repeats):
            for mode in args.modes:
                if mode == "lib" and same and args.reuse_same:
                    prev = next((r for r in rows if r["problem"] == name and r["mode"] == "c1" and r["rep"] == rep), None)
                    if prev is not None:
                        rows.append({**prev, "mode": "lib", "reused": "c1"})
                        print(json.dumps(rows[-1]), flush=True)
                        continue
                k = 2 if mode == "c2" else 1
                L.CANDIDATES = k
                L._DEFAULT["lib"] = other_lib if mode == "lib" else shipped_lib
                spec_m = spec.model_copy(update={"solver": spec.solver.model_copy(
                    update={"guess_library": spec.solver.guess_library and mode != "cold"})})
                clear_cache()
                c0 = time.process_time()
                sol, g = bps.solve_default(spec_m, params, built)
                r = {"problem": name, "mode": mode, "candidates": k, "rep": rep, "cpu_s": time.process_time() - c0,
                     "iterations": sol.iterations, "objective": sol.objective, "status": sol.status,
                     "entry": g.get("entry"), "source": g.get("source"), "same_nearest": same,
                     "tried": [(c["entry"], c["iterations"], c["objective"]) for c in g.get("candidates", [])]}
                rows.append(r)
                print(json.dumps(r), flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
