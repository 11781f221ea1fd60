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

Every variant is solved with the default settings (the file's own transcription and solver
options), then **checked from its trajectory.csv** (not from the summary): controls inside their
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
                extra: list[str] | None = None) -> dict[str, Any]:
    """Solve one variant with the default settings, write its outputs, check its trajectory.csv."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.output import write_outputs
    from tjff_ocp.ocp.solve import solve
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    over = list(v["overrides"]) + ([f"transcription.intervals={intervals}"] if intervals else []) + list(extra or [])
    spec, vehicle = load_maneuver(ROOT / "problems" / f"{v['family']}.yaml", over)
    params = load_vehicle(vehicle)
    model = _model_cache(vehicle, params, build_model)
    built = build_problem(spec, model, params)
    t = spec.transcription
    t0 = time.perf_counter()
    sol = solve(built.problem, built.method, guess=spec.solver.guess, ipopt_options=dict(spec.solver.ipopt),
                solver=spec.solver.name, resim_tol=t.resim_tol, refine=t.refine,
                max_refinements=t.max_refinements, presolve=t.presolve_intervals, verbose=False)
    wall = time.perf_counter() - t0
    tmp = None
    if out_dir is None:
        tmp = tempfile.TemporaryDirectory()
        out = Path(tmp.name)
    else:
        out = out_dir / f"{v['family']}_{v['index']:02d}"
    write_outputs(sol, out, model, params, {"overrides": over}, spec.outputs.samples_per_interval, plots=False)
    problems = check_trajectory(out / "trajectory.csv", spec, params, model)
    summary = json.loads((out / "summary.json").read_text())
    problems += check_between_nodes(summary, spec, params)
    if tmp is not None:
        tmp.cleanup()
    ok = sol.status == "solved" and not problems
    between = {f"{ph}.{k}": e["max_excess"] for ph, d in (summary.get("max_excess_between_nodes") or {}).items()
               for k, e in d.items() if e["max_excess"] > 0}
    return {"family": v["family"], "index": v["index"], "overrides": over, "status": sol.status,
            "max_excess_between_nodes": between,
            "ok": ok, "csv_problems": problems, "iterations": sol.iterations, "refinements": sol.refinements,
            "resim_error": sol.resim_error, "wall_s": wall, "objective": sol.objective,
            "history": [{k: h[k] for k in ("intervals", "ipopt_status", "iterations", "resim_error")}
                        for h in sol.history]}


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
    args = ap.parse_args()
    vs = variants(args.seed, args.per_family, tuple(args.families))
    if args.only is not None:
        vs = [v for v in vs if v["index"] in args.only]
    if args.interleave:  # variant 0 of every family, then variant 1, ...: partial runs cover all families
        vs.sort(key=lambda v: (v["index"], FAMILIES.index(v["family"])))
    if args.list:
        for v in vs:
            print(f"{v['family']}[{v['index']}]: " + " ".join(f"--set {o}" for o in v["overrides"]))
        return
    results = []
    for v in vs:
        r = run_variant(v, args.intervals, args.out, args.set)
        results.append(r)
        hist = " -> ".join(f"{h['intervals']}:{h['resim_error']:.1e}" for h in r["history"])
        print(f"{r['family']}[{r['index']:2d}] {'OK ' if r['ok'] else 'BAD'} {r['status']:10s} "
              f"it {r['iterations']:4d} ref {r['refinements']} {r['wall_s']:6.1f} s  {hist}"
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


def _write(args, results) -> None:
    summary = {}
    for fam in args.families:
        rr = [r for r in results if r["family"] == fam]
        if rr:
            summary[fam] = {"ok": sum(r["ok"] for r in rr), "n": len(rr)}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"seed": args.seed, "per_family": args.per_family, "intervals": args.intervals,
                                     "summary": summary, "results": results}, indent=1, default=float))


if __name__ == "__main__":
    main()
