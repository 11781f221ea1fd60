"""Randomized sweep of the shipped maneuvers: does the planner converge on every sensible variant?

Each family (``problems/water_exit.yaml``, ``dive.yaml``, ``surface_dive.yaml``,
``underwater_transit.yaml``) gets ``--per-family`` variants drawn with a fixed seed. A variant is
the shipped file plus ``--set`` overrides (printed, so any variant reruns with
``tjff-ocp solve problems/<family>.yaml --set ...``); what varies (issue 14):

* start depth 0.5-3 m (water starts) or start altitude 0.5-2 m (air starts);
* end altitude 0.5-2 m (air ends) or end depth 0.5-3 m (water ends);
* horizontal offset 0-3 m of the end point, in a random direction;
* initial yaw -180..180 deg;
* tilt limits (+-120..180 deg) and tilt-rate limits (90..172 deg/s);
* rotor-speed ranges (upper limit 85-100 % of the gear's);
* phase duration bounds (upper bounds 70-100 % of the shipped ones).

Every variant is solved with the default settings as ``tjff-ocp solve`` solves it (the file's own
transcription and solver options, the library of solved neighbours when the file leaves
``solver.guess_library`` on, the diagnosis' early stop; each in a fresh symbolic cache), then **checked from its trajectory.csv** (not from the summary): controls inside their
bounds, tilt, roll, pitch and depth inside the phase limits, the water phases' rotors at least
``medium_band/2`` under water and the air phases' rotors as far above it (sampled between nodes,
so a tolerance of 2 mm applies to the rotors' rule, 1e-6 to the state bounds, which the Bernstein
rows hold between the nodes), and the start and end targets met; and from its summary.json: the
control and state polynomials inside their bounds between the nodes too (the csv's controls are
limited to the bounds, so an overshoot would only show there).

    python3 benchmarks/bench_planner_sweep.py                         # 13 per family, seed 14
    python3 benchmarks/bench_planner_sweep.py --families dive --per-family 3 --intervals 8
    python3 benchmarks/bench_planner_sweep.py --list                  # print the variants only
    python3 benchmarks/bench_planner_sweep.py --json benchmarks/results/planner_sweep.json
    python3 benchmarks/bench_planner_sweep.py --seed 16 --per-family 25 --interleave --json A.json
    python3 benchmarks/bench_planner_sweep.py --seed 16 --per-family 25 --set solver.guess_library=false --json B.json
    python3 benchmarks/bench_planner_sweep.py --report A.json --report-cold B.json   # the markdown tables
    python3 benchmarks/bench_planner_sweep.py --report A.json --report-cold B.json --report-other C.json  # + best known
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FAMILIES = ("water_exit", "dive", "surface_dive", "underwater_transit")
SEED = 14


def _fmt(v: float) -> str:
    return f"{v:.3f}".rstrip("0").rstrip(".") if v != int(v) else str(int(v))


def variants(seed: int = SEED, per_family: int = 13, families: tuple[str, ...] = FAMILIES) -> list[dict[str, Any]]:
    """The randomized variants: ``[{family, index, overrides: [KEY.PATH=VALUE, ...]}]``.

    One generator per family, seeded with ``seed`` and the family's position in :data:`FAMILIES`,
    so a family's variants do not depend on which other families are drawn.
    """
    out = []
    for fam in families:
        rng = np.random.default_rng([seed, FAMILIES.index(fam)])
        for i in range(per_family):
            out.append({"family": fam, "index": i, "overrides": _draw(fam, rng)})
    return out


def _draw(fam: str, rng: np.random.Generator) -> list[str]:
    """One variant of a family as ``--set`` overrides."""
    s: list[str] = []
    r, ang = rng.uniform(0.0, 3.0), rng.uniform(0.0, 2 * math.pi)
    ex, ey = r * math.cos(ang), r * math.sin(ang)
    yaw0 = rng.uniform(-180.0, 180.0)
    tilt = rng.uniform(120.0, 180.0)
    rate = rng.uniform(90.0, 172.0)
    w_water = 50.0 * rng.uniform(0.85, 1.0)
    w_air = 950.0 * rng.uniform(0.85, 1.0)
    dur = rng.uniform(0.7, 1.0)

    def common(phases: list[str], media: list[str], dmax: list[float]) -> None:
        for name, med, dm in zip(phases, media, dmax):
            s.append(f"phases.{name}.tilt_min_deg={_fmt(-tilt)}")
            s.append(f"phases.{name}.tilt_max_deg={_fmt(tilt)}")
            s.append(f"phases.{name}.tilt_rate_max_deg_s={_fmt(rate)}")
            s.append(f"phases.{name}.omega_max={_fmt(w_air if med == 'air' else w_water)}")
            s.append(f"phases.{name}.duration.max={_fmt(dm * dur)}")

    if fam == "water_exit":
        s += [f"phases.submerged.start.depth={_fmt(rng.uniform(0.5, 3.0))}",
              f"phases.submerged.start.yaw_deg={_fmt(yaw0)}",
              f"phases.airborne.end.altitude={_fmt(rng.uniform(0.5, 2.0))}",
              f"phases.airborne.end.x={_fmt(ex)}", f"phases.airborne.end.y={_fmt(ey)}"]
        common(["submerged", "breach", "airborne"], ["water", "surface", "air"], [6.0, 1.5, 6.0])
    elif fam == "dive":
        s += [f"phases.airborne.start.altitude={_fmt(rng.uniform(0.5, 2.0))}",
              f"phases.airborne.start.yaw_deg={_fmt(yaw0)}",
              f"phases.submerged.end.depth={_fmt(rng.uniform(0.5, 3.0))}",
              f"phases.submerged.end.x={_fmt(ex)}", f"phases.submerged.end.y={_fmt(ey)}"]
        common(["airborne", "entry", "submerged"], ["air", "surface", "water"], [6.0, 3.0, 6.0])
    elif fam == "surface_dive":
        s += [f"phases.surface.start.yaw_deg={_fmt(yaw0)}",
              f"phases.submerged.end.depth={_fmt(rng.uniform(0.5, 3.0))}",
              f"phases.submerged.end.x={_fmt(ex)}", f"phases.submerged.end.y={_fmt(ey)}"]
        common(["surface", "submerged"], ["surface", "water"], [4.0, 6.0])
    elif fam == "underwater_transit":
        d0, d1 = rng.uniform(0.5, 3.0), rng.uniform(0.5, 3.0)
        yaw1 = rng.uniform(-180.0, 180.0)
        s += [f"phases.transit.start.depth={_fmt(d0)}", f"phases.transit.end.depth={_fmt(d1)}",
              f"phases.transit.depth.max={_fmt(max(2.0, d0, d1) + 0.5)}",
              f"phases.transit.start.yaw_deg={_fmt(yaw0)}", f"phases.transit.end.yaw_deg={_fmt(yaw1)}",
              f"phases.transit.end.x={_fmt(ex)}", f"phases.transit.end.y={_fmt(ey)}"]
        common(["transit"], ["water"], [10.0])
    else:
        raise ValueError(f"unknown family {fam!r}")
    return s


# ------------------------------------------------------------------------------------------------
# checks from trajectory.csv
# ------------------------------------------------------------------------------------------------
def read_trajectory(path: Path) -> tuple[dict[str, np.ndarray], list[str]]:
    """Columns of a trajectory.csv by bare name (units stripped) and the phase column."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(r for r in fh if not r.startswith("#")))
    head = [h.split(" [")[0].split("[")[0].strip() for h in rows[0]]
    body = rows[1:]
    cols: dict[str, np.ndarray] = {}
    phase: list[str] = []
    for j, h in enumerate(head):
        if h == "phase":
            phase = [r[j] for r in body]
        else:
            cols[h] = np.array([float(r[j]) for r in body])
    return cols, phase


def check_trajectory(csv_path: Path, spec, params, model, path_tol: float = 2e-3,
                     end_tol: float = 2e-3, state_tol: float = 1e-6) -> list[str]:
    """What the trajectory in ``csv_path`` violates (empty: it does what the spec asks).

    The state bounds (tilt, roll, pitch, depth) are checked to ``state_tol`` [rad, m]: the state
    polynomials are bounded between the nodes by their Bernstein coefficients (rows
    ``state_hull_bound``), so only IPOPT's tolerances remain; the rotors' medium rule (a
    nonlinear path constraint, held at the nodes) to ``path_tol`` between them."""
    from tjff_ocp.ocp.maneuver import _gear

    cols, phase = read_trajectory(csv_path)
    phase_arr = np.array(phase)
    problems: list[str] = []
    X = np.vstack([cols[n] for n in model.state_names])
    U = np.vstack([cols[n] for n in model.input_names])
    depth_rotors = np.array(model.output("depth_rotors").map(X.shape[1])(X, U))
    zs = params.z_surface
    d2r = math.pi / 180
    for ps in spec.phases:
        sel = phase_arr == ps.name
        if not sel.any():
            problems.append(f"{ps.name}: no rows")
            continue
        g = _gear(params, ps.medium)
        w_lo = g.omega_min if ps.omega_min is None else ps.omega_min
        w_hi = g.omega_max if ps.omega_max is None else ps.omega_max
        rate = params.tilt_rate_max if ps.tilt_rate_max_deg_s is None else ps.tilt_rate_max_deg_s * d2r
        t_lo = params.tilt_min if ps.tilt_min_deg is None else ps.tilt_min_deg * d2r
        t_hi = params.tilt_max if ps.tilt_max_deg is None else ps.tilt_max_deg * d2r

        def within(name: str, lo: float, hi: float, tol: float) -> None:
            v = cols[name][sel]
            ex = max(float(np.max(lo - v)), float(np.max(v - hi)))
            if ex > tol:
                problems.append(f"{ps.name}: {name} leaves [{lo:.4g}, {hi:.4g}] by {ex:.3g}")

        for i in range(1, 5):
            within(f"omega_{i}", w_lo, w_hi, 1e-9 * w_hi)  # controls: never outside
            within(f"beta_dot_{i}", -rate, rate, 1e-9 * rate)
            within(f"beta_{i}", t_lo, t_hi, state_tol)
        within("phi", -ps.roll_max_deg * d2r, ps.roll_max_deg * d2r, state_tol)
        within("theta", -ps.pitch_max_deg * d2r, ps.pitch_max_deg * d2r, state_tol)
        d_lo, d_hi = ps.depth_range()
        if ps.medium == "water":
            d_lo = max(d_lo, 0.5 * params.hull_height)
        within("z_n", zs + d_lo, zs + d_hi, state_tol)
        dr = depth_rotors[:, sel]
        if ps.medium == "water" and float(np.min(dr)) < 0.5 * params.medium_band - path_tol:
            problems.append(f"{ps.name}: a rotor at {np.min(dr) * 1e3:.1f} mm depth (water phase needs "
                            f">= {0.5e3 * params.medium_band:.0f} mm)")
        if ps.medium == "air" and float(np.max(dr)) > -0.5 * params.medium_band + path_tol:
            problems.append(f"{ps.name}: a rotor at {np.max(dr) * 1e3:.1f} mm depth (air phase needs "
                            f"<= {-0.5e3 * params.medium_band:.0f} mm)")
        idx = np.nonzero(sel)[0]
        for where, j in (("start", idx[0]), ("end", idx[-1])):
            pt = getattr(ps, where)
            targets = {"x_n": pt.x, "y_n": pt.y, "phi": pt.roll_deg, "theta": pt.pitch_deg, "psi": pt.yaw_deg}
            for n, rg in targets.items():
                if rg is None:
                    continue
                lo, hi = rg.pair()
                sc = d2r if n in ("phi", "theta", "psi") else 1.0
                v = cols[n][j]
                if v < lo * sc - end_tol or v > hi * sc + end_tol:
                    problems.append(f"{ps.name}: {where} {n} = {v:.4g} not in [{lo * sc:.4g}, {hi * sc:.4g}]")
            dp = pt.depth_pair()
            if dp is not None:
                v = cols["z_n"][j] - zs
                if v < dp[0] - end_tol or v > dp[1] + end_tol:
                    problems.append(f"{ps.name}: {where} depth = {v:.4g} not in [{dp[0]:.4g}, {dp[1]:.4g}]")
            if pt.hover or pt.at_rest:
                vmax = max(abs(cols[n][j]) for n in ("u", "v", "w", "p", "q", "r"))
                if vmax > end_tol:
                    problems.append(f"{ps.name}: {where} not at rest (max body rate {vmax:.3g})")
    return problems


def check_between_nodes(summary: dict[str, Any], spec, params, u_tol: float = 1e-6,
                        x_tol: float = 1e-6) -> list[str]:
    """What ``summary.json``'s ``max_excess_between_nodes`` says the control and state polynomials
    do between the nodes: trajectory.csv limits the controls to their bounds, so an overshoot the
    writer removed shows here (the polynomials are bounded by their Bernstein coefficients, so only
    IPOPT's bound relaxation, ~1e-8 relative, may remain; ``u_tol`` is relative to the bound,
    ``x_tol`` absolute for the states [rad, m])."""
    from tjff_ocp.ocp.maneuver import _gear

    problems: list[str] = []
    excess = summary.get("max_excess_between_nodes") or {}
    for ps in spec.phases:
        g = _gear(params, ps.medium)
        w_hi = g.omega_max if ps.omega_max is None else ps.omega_max
        for key, e in (excess.get(ps.name) or {}).items():
            if key.startswith("state.") and e["max_excess"] > x_tol:
                problems.append(f"{ps.name}: {key} polynomial leaves its bound by {e['max_excess']:.3g} "
                                f"{e['unit']} between nodes (t = {e['time_s']:.3f} s)")
            if not key.startswith("input."):
                continue
            scale = w_hi if key.startswith("input.omega") else params.tilt_rate_max
            if e["max_excess"] > u_tol * scale:
                problems.append(f"{ps.name}: {key} polynomial leaves its bound by {e['max_excess']:.3g} "
                                f"{e['unit']} between nodes (t = {e['time_s']:.3f} s)")
    return problems


# ------------------------------------------------------------------------------------------------
# runner
# ------------------------------------------------------------------------------------------------
def run_variant(v: dict[str, Any], intervals: int | None = None, out_dir: Path | None = None,
                extra: list[str] | None = None, compare_cold: bool = False) -> dict[str, Any]:
    """Solve one variant as ``tjff-ocp solve`` does with the default settings (:func:`solve_default`:
    the library of solved neighbours unless the file or ``extra`` sets ``solver.guess_library=false``,
    the infeasibility diagnosis with its early stop), write its outputs, check its trajectory.csv.
    With ``compare_cold``, a variant whose default solve went through the library is also solved
    cold (``solver.guess_library=false``, the symbolic cache cleared first), and ``cold`` records it."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.output import write_outputs
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    over = list(v["overrides"]) + ([f"transcription.intervals={intervals}"] if intervals else []) + list(extra or [])
    spec, vehicle = load_maneuver(ROOT / "problems" / f"{v['family']}.yaml", over)
    params = load_vehicle(vehicle)
    model = _model_cache(vehicle, params, build_model)
    built = build_problem(spec, model, params)
    nearest = _nearest_entry(built.problem, built.method)
    from tjff_ocp.ocp.transcription import clear_cache

    clear_cache()  # as in a fresh ``tjff-ocp solve`` process: no symbolic build of another variant
    t0, c0 = time.perf_counter(), time.process_time()
    sol, guess = solve_default(spec, params, built)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    tmp = None
    if out_dir is None:
        tmp = tempfile.TemporaryDirectory()
        out = Path(tmp.name)
    else:
        out = out_dir / f"{v['family']}_{v['index']:02d}"
    write_outputs(sol, out, model, params, {"overrides": over, "guess": guess}, spec.outputs.samples_per_interval,
                  plots=False)
    problems = check_trajectory(out / "trajectory.csv", spec, params, model)
    summary = json.loads((out / "summary.json").read_text())
    problems += check_between_nodes(summary, spec, params)
    if tmp is not None:
        tmp.cleanup()
    ok = sol.status == "solved" and not problems
    between = {f"{ph}.{k}": e["max_excess"] for ph, d in (summary.get("max_excess_between_nodes") or {}).items()
               for k, e in d.items() if e["max_excess"] > 0}
    r = {"family": v["family"], "index": v["index"], "overrides": over, "status": sol.status,
         "max_excess_between_nodes": between,
         "ok": ok, "csv_problems": problems, "iterations": sol.iterations, "refinements": sol.refinements,
         "resim_error": sol.resim_error, "wall_s": wall, "cpu_s": cpu, "objective": sol.objective,
         "guess": _jsonable(guess), "nearest": nearest,
         "history": [{k: h[k] for k in ("intervals", "ipopt_status", "iterations", "resim_error")}
                     for h in sol.history]}
    if compare_cold and (guess.get("source") == "library" or guess.get("library", {}).get("used")):
        spec_c, _ = load_maneuver(ROOT / "problems" / f"{v['family']}.yaml", over + ["solver.guess_library=false"])
        built_c = build_problem(spec_c, model, params)
        clear_cache()
        t1, c1 = time.perf_counter(), time.process_time()
        sol_c, _ = solve_default(spec_c, params, built_c)
        r["cold"] = {"status": sol_c.status, "objective": sol_c.objective, "iterations": sol_c.iterations,
                     "refinements": sol_c.refinements, "resim_error": sol_c.resim_error,
                     "wall_s": time.perf_counter() - t1, "cpu_s": time.process_time() - c1}
    return r


def solve_default(spec, params, built):
    """``(solution, guess record)`` of a built maneuver solved as ``tjff-ocp solve`` solves it
    (``tjff_ocp.ocp.cli``): the file's solver options, the diagnosis options of a maneuver file
    (whose early stop applies to the first solve), and the library of solved neighbours when
    ``solver.guess_library`` is on (the default)."""
    from tjff_ocp.ocp.diagnose import maneuver_diagnosis_options
    from tjff_ocp.ocp.solve import solve

    t = spec.transcription
    kw = dict(guess=spec.solver.guess, ipopt_options=dict(spec.solver.ipopt), solver=spec.solver.name,
              fatrop_options=dict(spec.solver.fatrop), resim_tol=t.resim_tol, refine=t.refine,
              max_refinements=t.max_refinements, presolve=t.presolve_intervals, verbose=False,
              diagnose=maneuver_diagnosis_options(spec, params, started=time.perf_counter()),
              warm_predictor=spec.solver.warm_predictor)
    if spec.solver.guess_library and spec.solver.name == "ipopt":
        from tjff_ocp.ocp.diagnose import first_solve_wall
        from tjff_ocp.ocp.library import solve_with_library

        with first_solve_wall(kw["diagnose"]):  # as the CLI: the library's pre-solve ends at the verdict's wall points too
            return solve_with_library(built.problem, built.method, candidates=spec.solver.guess_library_candidates, **kw)
    return solve(built.problem, built.method, **kw), {"source": "cold", "library": {"used": False,
                                                                                  "reason": "guess_library off"}}


def _nearest_entry(problem, method) -> dict[str, Any] | None:
    """The library's nearest entry to a problem (whether or not the solve uses it): name, distance,
    objective and the entry's own sweep overrides (to see whether a variant is a near-copy)."""
    from tjff_ocp.ocp.library import default_library

    e, d, _ = default_library().nearest(problem, method)
    if e is None:
        return None
    return {"entry": e.name, "distance": d, "objective": e.objective, "seed": e.meta.get("seed"),
            "local": e.meta.get("local")}


def _jsonable(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _jsonable(x) for k, x in d.items()}
    if isinstance(d, (list, tuple)):
        return [_jsonable(x) for x in d]
    if isinstance(d, (np.floating, np.integer)):
        return d.item()
    return d


_MODELS: dict[str, Any] = {}


def _model_cache(vehicle: Path, params, build_model):
    key = str(vehicle)
    if key not in _MODELS:
        _MODELS[key] = build_model(params)
    return _MODELS[key]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--per-family", type=int, default=13)
    ap.add_argument("--families", nargs="+", default=list(FAMILIES), choices=FAMILIES)
    ap.add_argument("--only", nargs="+", type=int, default=None, help="variant indices to run")
    ap.add_argument("--intervals", type=int, default=None, help="override the mesh (exploration only)")
    ap.add_argument("--set", action="append", default=[], help="extra override for every variant")
    ap.add_argument("--list", action="store_true", help="print the variants and exit")
    ap.add_argument("--interleave", action="store_true", help="run the families' variants in turn")
    ap.add_argument("--out", type=Path, default=None, help="keep each variant's output folder here")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--library", type=Path, default=None,
                    help="solve from the library in this folder instead of the shipped one")
    ap.add_argument("--compare-cold", action="store_true",
                    help="also solve cold (solver.guess_library=false) every variant that went through the library")
    ap.add_argument("--library-path-of", type=Path, default=None,
                    help="only the variants whose solve in this --json file went through the library (a library "
                         "start, or a library attempt before the cold path): the others were solved cold already")
    ap.add_argument("--report", nargs="+", type=Path, default=None,
                    help="print the markdown table of these --json files and exit")
    ap.add_argument("--report-cold", nargs="+", type=Path, default=None,
                    help="with --report: the same variants run with --set solver.guess_library=false")
    ap.add_argument("--report-other", nargs="+", type=Path, default=None,
                    help="with --report: the same variants solved from other starts (e.g. --set "
                         "solver.guess_library_candidates=3): more minima for the best known one")
    args = ap.parse_args()
    if args.report:
        print(report(args.report, args.report_cold))
        print()
        print(timing_report(args.report))
        if args.report_cold or args.report_other:
            print()
            print(honesty_report(args.report, list(args.report_cold or []) + list(args.report_other or [])))
        return
    if args.library is not None:  # every solve of this process from that library (and its nearest entry reported)
        from tjff_ocp.ocp import library as L

        L._DEFAULT["lib"] = L.Library.load(args.library)
    vs = variants(args.seed, args.per_family, tuple(args.families))
    if args.only is not None:
        vs = [v for v in vs if v["index"] in args.only]
    if args.library_path_of is not None:
        went = {(r["family"], r["index"]) for r in json.loads(args.library_path_of.read_text())["results"]
                if (r.get("guess") or {}).get("source") == "library"
                or ((r.get("guess") or {}).get("library") or {}).get("used")}
        vs = [v for v in vs if (v["family"], v["index"]) in went]
    if args.interleave:  # variant 0 of every family, then variant 1, ...: partial runs cover all families
        vs.sort(key=lambda v: (v["index"], FAMILIES.index(v["family"])))
    if args.list:
        for v in vs:
            print(f"{v['family']}[{v['index']}]: " + " ".join(f"--set {o}" for o in v["overrides"]))
        return
    results = []
    for v in vs:
        r = run_variant(v, args.intervals, args.out, args.set, args.compare_cold)
        results.append(r)
        hist = " -> ".join(f"{h['intervals']}:{h['resim_error']:.1e}" for h in r["history"])
        print(f"{r['family']}[{r['index']:2d}] {'OK ' if r['ok'] else 'BAD'} {r['status']:10s} "
              f"it {r['iterations']:4d} ref {r['refinements']} {r['wall_s']:6.1f} s  {_guess_text(r)}  {hist}"
              + (f"  csv: {r['csv_problems'][:2]}" if r["csv_problems"] else ""), flush=True)
        if args.json:
            _write(args, results)
    print("\nfamily                 solved / variants")
    for fam in args.families:
        rr = [r for r in results if r["family"] == fam]
        if rr:
            n_ok = sum(r["ok"] for r in rr)
            print(f"{fam:22s} {n_ok:3d} / {len(rr):3d}  ({100 * n_ok / len(rr):.1f} %)")
    if args.json:
        _write(args, results)


def _guess_text(r: dict[str, Any]) -> str:
    """The start a variant's solve took, in a few words."""
    g = r.get("guess") or {}
    near = r.get("nearest") or {}
    if g.get("source") == "library":
        text = f"lib {g.get('entry')} d {g.get('distance', 0):.2f}"
    elif (g.get("library") or {}).get("used"):
        text = f"cold after lib {g['library'].get('entry')} ({g['library'].get('fallback', '')[:40]})"
    else:
        text = f"cold (nearest {near.get('entry')} d {near.get('distance', float('nan')):.2f})"
    if "cold" in r:
        text += f"; cold J {r['cold']['objective']:.6g} vs {r['objective']:.6g}, it {r['cold']['iterations']}"
    return text


def report(paths: list[Path], cold_paths: list[Path] | None = None) -> str:
    """A markdown table of sweep results (``--json`` files): per family solved and clean, refinements,
    IPOPT iterations, the start (library / cold after a library attempt / cold), errors, between-node
    excess; with ``cold_paths`` (the same variants run with ``--set solver.guess_library=false``) the
    objectives of the library solves against the cold ones."""
    res = [r for p in paths for r in json.loads(Path(p).read_text())["results"]]
    cold = {(r["family"], r["index"]): r for p in (cold_paths or []) for r in json.loads(Path(p).read_text())["results"]}
    head = ("| family | solved and clean | refinements 0/1/2/3/4+ | IPOPT iterations median (min-max) | "
            "start: library / cold after a library attempt / cold (none within reach or file's choice) | "
            "nearest entry distance min (median) | max resim error | max between-node excess: inputs (rotor speeds "
            "relative to their bound, tilt rates in rad/s), states [rad, m], path rows (the rotors' depth rule, m) |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    jl: list[str] = []
    for fam in FAMILIES:
        rr = [r for r in res if r["family"] == fam]
        if not rr:
            continue
        ok = sum(r["ok"] for r in rr)
        refs = [sum(min(r["refinements"], 4) == k for r in rr) for k in range(5)]
        it = np.array([r["iterations"] for r in rr])
        lib = sum((r.get("guess") or {}).get("source") == "library" for r in rr)
        fb = sum(((r.get("guess") or {}).get("library") or {}).get("used", False) for r in rr)
        dist = [r["nearest"]["distance"] for r in rr if r.get("nearest")]
        ex_x, ex_p = 0.0, 0.0
        for r in rr:
            for k, e in r["max_excess_between_nodes"].items():
                kind = k.split(".")[1]
                if kind == "state":
                    ex_x = max(ex_x, e)
                else:
                    ex_p = max(ex_p, e)
        ex_u = max((max((e / _input_scale(r, k) for k, e in r["max_excess_between_nodes"].items()
                         if k.split(".")[1] == "input"), default=0.0) for r in rr), default=0.0)
        lines.append(f"| {fam} | **{ok} / {len(rr)}** | {' / '.join(map(str, refs))} | {int(np.median(it))} "
                     f"({it.min()}-{it.max()}) | {lib} / {fb} / {len(rr) - lib - fb} | "
                     + (f"{min(dist):.2f} ({np.median(dist):.2f})" if dist else "-")
                     + f" | {max(r['resim_error'] for r in rr):.1e} | {ex_u:.1e}, {ex_x:.1e}, {ex_p:.1e} |")
        pairs = [(r, cold[(fam, r["index"])]) for r in rr if (fam, r["index"]) in cold
                 and (r.get("guess") or {}).get("source") == "library"]
        pairs = [(r, c) for r, c in pairs if r["status"] == "solved" and c["status"] == "solved"]
        if pairs:
            rel = np.array([r["objective"] / c["objective"] - 1.0 for r, c in pairs])
            its = np.array([(r["iterations"], c["iterations"]) for r, c in pairs])
            cpu = np.array([(r.get("cpu_s", np.nan), c.get("cpu_s", np.nan)) for r, c in pairs])
            worst = pairs[int(np.argmax(rel))][0]["index"]
            jl.append(f"| {fam} | {len(pairs)} | {int((rel > 1e-3).sum())} / {int((abs(rel) <= 1e-3).sum())} / "
                      f"{int((rel < -1e-3).sum())} | {rel.max():+.1e} ([{worst}]), {rel.min():+.1e} | "
                      f"{int((rel > 1e-2).sum())} | {int(np.median(its[:, 0]))} / {int(np.median(its[:, 1]))} | "
                      f"{np.nansum(cpu[:, 0]):.0f} / {np.nansum(cpu[:, 1]):.0f} |")
    if jl:
        h2 = ("| family | variants solved from the library and cold | J_lib/J_cold - 1 > +1e-3 / within 1e-3 / "
              "< -1e-3 | max (variant), min | > +1 % | IPOPT iterations median, library / cold | CPU s sum, library / cold |")
        lines += ["", h2, "|" + "---|" * h2.count(" | ") + "---|"] + jl
    return "\n".join(lines)


def timing_report(paths: list[Path]) -> str:
    """A markdown table of the sweep's cost per family: IPOPT iterations, CPU and wall seconds per
    variant (median, 90th percentile, max; the CPU of the solving process, ``time.process_time``)."""
    res = [r for p in paths for r in json.loads(Path(p).read_text())["results"]]
    head = ("| family | variants | IPOPT iterations median / p90 / max (sum) | CPU s median / p90 / max (sum) | "
            "wall s median / p90 / max (sum) |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]

    def dist(a: np.ndarray, fmt: str) -> str:
        return (f"{np.median(a):{fmt}} / {np.percentile(a, 90):{fmt}} / {a.max():{fmt}} ({a.sum():{fmt}})")

    for fam in FAMILIES + ("all",):
        rr = [r for r in res if fam in ("all", r["family"])]
        if not rr:
            continue
        it = np.array([r["iterations"] for r in rr], float)
        cpu = np.array([r["cpu_s"] for r in rr], float)
        wall = np.array([r["wall_s"] for r in rr], float)
        lines.append(f"| {fam} | {len(rr)} | {dist(it, '.0f')} | {dist(cpu, '.1f')} | {dist(wall, '.1f')} |")
    return "\n".join(lines)


def honesty_report(paths: list[Path], alt_paths: list[Path], tol: float = 1e-2) -> str:
    """How often the default solve's optimum lies more than ``tol`` above the best known one: the
    lowest objective any of the runs in ``paths`` and ``alt_paths`` (the same variants solved cold or
    from other starts) reached on that variant, over the variants solved in the default run and at
    least one other."""
    res = {(r["family"], r["index"]): r for p in paths for r in json.loads(Path(p).read_text())["results"]}
    alt: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for p in alt_paths:
        for r in json.loads(Path(p).read_text())["results"]:
            alt.setdefault((r["family"], r["index"]), []).append(r)
    head = ("| family | variants compared (default solved, another start solved) | default > 1 % above the best "
            "known (variants: excess) | > 0.1 % above | default the best known (to 0.1 %) | mean excess |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for fam in FAMILIES + ("all",):
        rows = []
        for (f, i), r in sorted(res.items()):
            if fam not in ("all", f) or r["status"] != "solved":
                continue
            others = [a["objective"] for a in alt.get((f, i), []) if a["status"] == "solved"]
            if not others:
                continue
            best = min([r["objective"]] + others)
            rows.append((f, i, r["objective"] / best - 1.0))
        if not rows:
            continue
        ex = np.array([x for _, _, x in rows])
        worst = ", ".join(f"{f if fam == 'all' else ''}[{i}] +{100 * x:.1f} %" for f, i, x in rows if x > tol)
        lines.append(f"| {fam} | {len(rows)} | {int((ex > tol).sum())}" + (f": {worst}" if worst else "")
                     + f" | {int((ex > 1e-3).sum())} | {int((ex <= 1e-3).sum())} | {100 * ex.mean():.2f} % |")
    return "\n".join(lines)


def _input_scale(r: dict[str, Any], key: str) -> float:
    """The bound an input's between-node excess is relative to: the variant's rotor-speed limit of
    that phase (``omega_max`` override), else 1 rad/s (tilt rates: their limit is ~2-3 rad/s)."""
    phase = key.split(".")[0]
    if ".omega" in key:
        for o in r["overrides"]:
            k, val = o.split("=", 1)
            if k == f"phases.{phase}.omega_max":
                return float(val)
    return 1.0


def _write(args, results) -> None:
    summary = {}
    for fam in args.families:
        rr = [r for r in results if r["family"] == fam]
        if rr:
            summary[fam] = {"ok": sum(r["ok"] for r in rr), "n": len(rr)}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"seed": args.seed, "per_family": args.per_family, "intervals": args.intervals,
                                     "library": str(args.library) if args.library else None, "summary": summary, "results": results}, indent=1, default=float))


if __name__ == "__main__":
    main()
