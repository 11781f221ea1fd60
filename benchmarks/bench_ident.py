"""Benchmark: the whole identification pipeline on 60 s of 100 Hz data (IMU + depth and full state).

Run: ``python3 benchmarks/bench_ident.py [--repeats N] [--sensors full_state,imu_depth] [--json FILE]``, or
``python3 -m benchmarks.bench_ident --compare /tmp/base --out /tmp/bench [--only NAMES] [--records CSV,..] [--json FILE]``
(each run's stderr is kept with the wall time, the CPU with workers and the CPU of the process alone at every line:
the stage split and a quiet 2-core estimate, :func:`stage_split`, :func:`quiet_wall_estimate`; ``--stages LOG`` prints
them for a kept log).

Data are synthesized once per sensor set (a constant-ish water current, seed 5) and decimated to
the 25 Hz fit rate; then, interleaved and repeated, three timings are taken in the same process:

* ``pipeline``: ``identify(data, params, IdentOptions(), sigma=...)``, the whole loop as the CLI
  runs it (fit, residual, trace, refits, error tables before and after);
* ``base fit``: one output-error fit of the default parameters from the nominal values (a cold
  start of the cached functions is *not* forced: the pipeline's own first fit pays that);
* ``reference``: a fixed CasADi workload independent of the identification code (the nominal
  model's state Jacobian at 20000 points), which measures how fast the shared machine is right
  now. ``pipeline / reference`` is comparable across machine loads and code versions.

Medians over the repeats are printed with the 1-minute load average before and after.

``--compare SRC`` (issue 12, item 5): ``tjff-ocp identify`` as a user runs it (a subprocess, imports,
data loading and the report included) on 60 s / 100 Hz records of the independent blind truth
(:mod:`benchmarks.blind.truth`: effects in forms of their own, closed-loop excitation, both sensor
sets; seeds unlike the blind evaluation's and the tests'), once with the code in ``SRC`` (a checkout
of the baseline, e.g. ``git archive BASE | tar -x -C /tmp/base``) and once with this checkout,
interleaved per case. The child's CPU time (user + sys of the process and its threads, from
``getrusage``) is the measure on a shared machine; the ratio baseline / this is per case, with the
median. ``--budget S`` adds ``--time-budget S`` to this checkout's runs (wall time, exit code and
whether the verdict was final are reported).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import time

import casadi as ca
import numpy as np

from tjff_ocp.ident.data import decimate
from tjff_ocp.ident.fit import fit_output_error
from tjff_ocp.ident.pipeline import IdentOptions, identify, split_segments
from tjff_ocp.ident.synth import DEFAULT_VALUES, SynthConfig, synthesize
from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle


def _reference(model) -> callable:
    """A fixed CasADi VM workload (the model's df/dx at 20000 random states): the load gauge."""
    x, u, p = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("p", model.np)
    J = ca.Function("J", [x, u, p], [ca.jacobian(model.f_p(x, u, p), x)]).map(20000)
    rng = np.random.default_rng(0)
    X = np.tile(model.state_vector(z_n=1.0)[:, None], (1, 20000)) + 0.01 * rng.standard_normal((model.nx, 20000))
    U = np.tile(np.r_[np.full(4, 400.0), np.zeros(model.nu - 4)][:, None], (1, 20000))
    P = np.tile(model.p_nominal[:, None], (1, 20000))

    def run() -> float:
        t0 = time.perf_counter()
        J(X, U, P)
        return time.perf_counter() - t0

    return run


#: Cases unlike the tests' (``--cases``): combined effects, a wave force (not in the library), a
#: slow closed loop, a 60 s record each; per case the wall time, the verdict and whether it is final
#: under the 60 s time budget (issue 12, item 5).
CASES = {
    "lag+cg": {"effects": {"rotor_lag": (0.095,), "cg_offset": (-0.0018, 0.0024)}},
    "wave": {"effects": {"wave": (0.6,)}},
    "current+imu": {"effects": {"current": (0.15, 0.0, 0.0)}, "sensors": "imu_depth"},
    "none+imu": {"effects": {}, "sensors": "imu_depth"},
}


def cases(names: tuple[str, ...], budget: float = 60.0) -> dict:
    """Each case of :data:`CASES` once with ``IdentOptions(time_budget=budget)``: wall time and verdict."""
    params = load_vehicle()
    out = {}
    for name in names:
        c = CASES[name]
        r = synthesize(SynthConfig(duration=60, rate=100, effects=c["effects"], sensors=c.get("sensors", "full_state"),
                                   seed=9, amplitude=c.get("amplitude", 1.0)))
        sig = np.array([r.noise_sigma[k] for k in r.data.output_names])
        ds = decimate(r.data, 4)
        t0 = time.perf_counter()
        res = identify(ds, params, IdentOptions(time_budget=budget), sigma=sig)
        dt = time.perf_counter() - t0
        out[name] = {"wall_s": dt, "verdict": res.verdict, "final": res.final, "accepted": [a["name"] for a in res.accepted],
                     "partial": [a["name"] for a in res.partial], "reason": res.reason}
        print(f"case {name:12s}: {dt:6.1f} s  verdict {res.verdict}{'' if res.final else ' (not final)'}  effects "
              f"{out[name]['accepted']}  partial {out[name]['partial']}  {res.reason}", flush=True)
    return out


def quiet_wall_estimate(stages: list[dict], cores: int = 2) -> float:
    """A model of the wall time on an idle machine with ``cores`` cores from a run's stage split (taken on a shared
    one): each stage takes the longer of the main process's own CPU (its serial path; its mapped CasADi evaluations
    use a second thread, not counted) and the stage's CPU with its worker processes spread over the cores. On seed
    8 case 10 at b0c1bab it gives 63.2 s (load 14); the lead measured 65.0 s on a quiet 2-core machine."""
    tot = 0.0
    for st in stages:
        own = st["cpu_own_s"] if np.isfinite(st["cpu_own_s"]) else 0.0
        tot += max(own, st["cpu_s"] / cores)
    return tot


def main(repeats: int = 3, sensor_sets: tuple[str, ...] = ("full_state", "imu_depth"), json_path: str = "") -> dict:
    params = load_vehicle()
    model = build_model(params)
    ref = _reference(model)
    ref()                                                     # warm up
    out = {"repeats": repeats, "load_before": os.getloadavg(), "cases": {}}
    for sensors in sensor_sets:
        r = synthesize(SynthConfig(duration=60, rate=100, effects={"current": DEFAULT_VALUES["current"]},
                                   sensors=sensors, seed=5))
        sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
        ds = decimate(r.data, 4)
        train, _ = split_segments(ds.n, 0.3)
        tp, tb, tr, res = [], [], [], None
        for _ in range(repeats):
            tr.append(ref())
            t0 = time.perf_counter()
            res = identify(ds, params, IdentOptions(), sigma=sig)
            tp.append(time.perf_counter() - t0)
            tr.append(ref())
            t0 = time.perf_counter()
            fit_output_error(model, ds, IdentOptions().free, model.p_nominal, train, sig)
            tb.append(time.perf_counter() - t0)
        mp, mb, mr = statistics.median(tp), statistics.median(tb), statistics.median(tr)
        acc = [{"name": a["name"], "parameters": {p["name"]: [p["estimate"], *p["ci95"]] for p in a["parameters"]}}
               for a in res.accepted]
        out["cases"][sensors] = {"samples": ds.n, "pipeline_s": tp, "base_fit_s": tb, "reference_s": tr,
                                 "pipeline_median_s": mp, "base_fit_median_s": mb, "reference_median_s": mr,
                                 "pipeline_over_reference": mp / mr, "verdict": res.verdict, "accepted": acc}
        print(f"{sensors:10s}: 60 s @ 100 Hz -> {ds.n} samples @ 25 Hz; pipeline median {mp:.1f} s "
              f"{[round(v, 1) for v in tp]} (verdict {res.verdict}, effects {[a['name'] for a in acc]}); "
              f"base fit from nominal median {mb:.1f} s; reference median {mr:.3f} s; "
              f"pipeline / reference {mp / mr:.0f}", flush=True)
        for a in acc:
            print("            " + ", ".join(f"{k} {v[0]:.4g} [{v[1]:.4g}, {v[2]:.4g}]" for k, v in a["parameters"].items()))
    out["load_after"] = os.getloadavg()
    print(f"load average (1, 5, 15 min) before {np.round(out['load_before'], 2).tolist()}, "
          f"after {np.round(out['load_after'], 2).tolist()} on {os.cpu_count()} cores")
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(out, fh, indent=1)
    return out


#: Blind-truth cases of ``--compare``: (name, effects, sensors, excitation, seed); 60 s at 100 Hz each.
def _blind_cases() -> list[tuple]:
    from benchmarks.blind.truth import Effect
    return [
        ("tether+imu", (Effect("tether", {"k": 1.4, "c": 0.5, "dx": -1.0}, in_library=False),), "imu_depth", "steps", 101),
        ("damaged_prop+full", (Effect("damaged_prop", {"rotor": 3.0, "eta": 0.75}),), "full_state", "multisine", 102),
        ("payload+imu", (Effect("payload", {"m": 0.15, "dz": 0.03}),), "imu_depth", "doublets", 103),
        ("lag+cg+full", (Effect("rotor_lag", {"tau": 0.095}), Effect("cg_shift", {"dx": -0.0018, "dy": 0.0024})),
         "full_state", "steps", 104),
        ("none+imu", (), "imu_depth", "multisine", 105),
    ]


def _proc_cpu(pid: int) -> tuple[float, float]:
    """(CPU of process ``pid`` itself, CPU of it with its reaped and live children) [s], from ``/proc`` (nan if gone)."""
    tck = os.sysconf("SC_CLK_TCK")
    try:
        f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        own = (int(f[11]) + int(f[12])) / tck
        tot = own + (int(f[13]) + int(f[14])) / tck
        try:
            for c in open(f"/proc/{pid}/task/{pid}/children").read().split():
                g = open(f"/proc/{c}/stat").read().rsplit(")", 1)[1].split()
                tot += (int(g[11]) + int(g[12])) / tck
        except OSError:
            pass
        return own, tot
    except (OSError, IndexError, ValueError):
        return float("nan"), float("nan")


def _identify_timed(cmd: list[str], env: dict, cwd: str) -> tuple[int, str]:
    """Run ``cmd`` (an identify), each stderr line prefixed with the wall time since the start, the CPU of the
    process with its worker processes and the CPU of the process alone [s] (the stage split: ``[1/3] base fit``,
    ``[2/3] round k``, the fits' lines; :func:`stage_split`); (exit code, stamped stderr)."""
    import subprocess

    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)
    lines = []
    for line in proc.stderr:
        own, tot = _proc_cpu(proc.pid)
        lines.append(f"{time.perf_counter() - t0:8.2f} {tot:8.2f} {own:8.2f} {line}")
    proc.stdout.read()
    return proc.wait(), "".join(lines)


#: Stage markers of identify's progress lines (:func:`stage_split`), in the order they appear.
STAGES = (("load", None), ("base fit", r"identify: \[1/3\] base fit"),
          ("ranking", r"identify: \[2/3\] round \d+: ranking"),
          ("screens", r"identify: \[2/3\] round 1: base fit implausible, screening"),
          ("refits", r"identify: \[2/3\] round \d+: refits? with"),
          ("pairs", r"identify: \[2/3\] round 1: no single effect passes"),
          ("backward", r"identify: \[2/3\] backward elimination"),
          ("discovery", r"discovery"),
          ("report", r"identify: \[3/3\] verdict"))


#: The varying-current test's line (:func:`stage_split`: the stage "varying" ends there).
VARYING_END = r"trace: slow residual"


def stage_split(stamped: str, wall: float | None = None, cpu: float | None = None) -> list[dict]:
    """A stamped stderr (:func:`_identify_timed`) cut at the stage markers of :data:`STAGES` (consecutive lines of
    one stage merged; the varying-current test, :data:`VARYING_END`, a stage of its own, then "final" to the
    verdict): ``[{"stage", "round", "wall_s", "cpu_s", "cpu_own_s"}]``; ``wall``/``cpu``: the whole
    command's, closing the last stage ("report": the verdict line to the end, the report and plots)."""
    marks, rnd, last = [], 0, None
    for line in stamped.splitlines():
        parts = line.split(None, 3)
        if len(parts) < 4:
            continue
        try:
            w, c, o = (float(v) for v in parts[:3])
        except ValueError:
            continue
        text = parts[3]
        if re.match(VARYING_END, text) and last is not None:
            # the varying-current test logs at its end only: it ran from the line before (ident/varying.py);
            # what follows it up to the verdict (the intervals' folds, discovery) is "final"
            marks += [(("varying", rnd), *last), (("final", rnd), w, c, o)]
            continue
        last = (w, c, o)
        m = re.search(r"round (\d+)", text)
        rnd = int(m.group(1)) if m and text.startswith("identify:") else rnd
        for name, pat in STAGES[1:]:
            if pat and re.match(pat, text) if name != "discovery" else text.startswith("discovery"):
                if not marks or marks[-1][0] != (name, rnd):
                    marks.append(((name, rnd), w, c, o))
                break
    out, prev = [], (("load", 0), 0.0, 0.0, 0.0)
    for mk in marks + [(("end", rnd), wall if wall is not None else float("nan"),
                        cpu if cpu is not None else float("nan"), float("nan"))]:
        (name, r), w0, c0, o0 = prev
        out.append({"stage": name, "round": r, "wall_s": round(mk[1] - w0, 2), "cpu_s": round(mk[2] - c0, 2),
                    "cpu_own_s": round(mk[3] - o0, 2)})
        prev = mk
    return out


def compare(src: str, names: tuple[str, ...], out: str, budget: float | None = None, duration: float = 60.0,
            records: tuple[str, ...] = ()) -> dict:
    """``identify`` CPU time on blind-truth records, baseline checkout ``src`` vs this one (module text; ``src``
    empty: this checkout only).
    ``records``: CSV records to run instead of the built-in cases (e.g. ``train.csv`` of a blind case)."""
    import resource
    import sys
    from pathlib import Path

    from benchmarks.blind.truth import TruthConfig, simulate_record

    here = str(Path(__file__).resolve().parents[1])
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    res = {"load_before": os.getloadavg(), "cases": {}}
    cases = _blind_cases() if not records else [(Path(r).parent.name or Path(r).stem, (), "", "", 0) for r in records]
    for k, (name, effects, sensors, excitation, seed) in enumerate(cases):
        if names and name not in names:
            continue
        csv = Path(records[k]) if records else root / f"{name}.csv"
        if not csv.exists():
            simulate_record(TruthConfig(effects=effects, duration=duration, rate=100.0, sensors=sensors,
                                        excitation=excitation, seed=seed)).write_csv(csv)
        row = {}
        for label, path in ((("baseline", src),) if src else ()) + (("this", here),):
            extra = ["--time-budget", f"{budget:g}"] if (budget and label == "this") else []
            env = {**os.environ, "PYTHONPATH": path, "MPLBACKEND": "Agg"}
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            code, stderr = _identify_timed([sys.executable, "-m", "tjff_ocp.cli", "identify", str(csv), "--out",
                                            str(root / f"{name}_{label}"), "--force", *extra], env, path)
            wall = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            (root / f"{name}_{label}.log").write_text(stderr)
            stages = stage_split(stderr, wall, cpu)
            rep = root / f"{name}_{label}" / "report.json"
            verdict, acc, final, est = "none", [], None, {}
            if rep.exists():
                js = json.loads(rep.read_text())
                verdict, final = js.get("verdict"), js.get("final")
                acc = [a.get("name") for a in js.get("accepted_effects", [])]
                # every reported estimate with its 95 % interval (the final model's)
                est = {k: [v.get("estimate"), *(v.get("ci95") or [None, None])]
                       for k, v in (js.get("intervals") or {}).get("parameters", {}).items()}
            # the CPU of fits that ran beside another one (fit.parallel_calls): on an idle 2-core machine all but
            # the longest of each batch overlap it, so cpu - overlap bounds the single-thread critical path
            overlap = 0.0
            for m in re.finditer(r"independent fits in \d+ processes: .* CPU per fit ([0-9., ]+) s", stderr):
                c = [float(v) for v in m.group(1).split(", ")]
                overlap += sum(c) - max(c)
            row[label] = {"cpu_s": cpu, "wall_s": wall, "exit": code, "verdict": verdict,
                          "accepted": acc, "final": final, "estimates": est, "parallel_overlap_cpu_s": overlap,
                          "stages": stages}
            print(f"{name:18s} {label:8s}: cpu {cpu:6.1f} s (overlapped in parallel fits {overlap:5.1f} s)  wall "
                  f"{wall:6.1f} s  exit {code}  verdict {verdict}{'' if final in (None, True) else ' (not final)'} "
                  f"{acc}", flush=True)
            for k, v in est.items():
                print(f"{'':29s}{k} {v[0]:.6g} [{v[1]:.6g}, {v[2]:.6g}]", flush=True)
            row[label]["quiet_wall_estimate_s"] = quiet_wall_estimate(stages)
            print(f"{'':29s}stages (wall / CPU / own CPU s): " + ", ".join(
                f"{st['stage']}{st['round'] or ''} {st['wall_s']:.1f}/{st['cpu_s']:.1f}/{st['cpu_own_s']:.1f}"
                for st in stages) + f"; quiet 2-core estimate {quiet_wall_estimate(stages):.1f} s", flush=True)
        res["cases"][name] = row
        if not src:
            continue
        row["cpu_ratio"] = row["baseline"]["cpu_s"] / max(row["this"]["cpu_s"], 1e-9)
        print(f"{name:18s} cpu baseline / this {row['cpu_ratio']:.2f}", flush=True)
    ratios = [r["cpu_ratio"] for r in res["cases"].values() if "cpu_ratio" in r]
    res["cpu_ratio_median"] = statistics.median(ratios) if ratios else None
    res["this_cpu_median_s"] = statistics.median([r["this"]["cpu_s"] for r in res["cases"].values()]) if res["cases"] else None
    res["load_after"] = os.getloadavg()
    print(f"median cpu ratio baseline / this {res['cpu_ratio_median']}; this checkout's median cpu "
          f"{res['this_cpu_median_s']} s; load {np.round(res['load_before'], 1).tolist()} -> "
          f"{np.round(res['load_after'], 1).tolist()} on {os.cpu_count()} cores")
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sensors", default="full_state,imu_depth")
    ap.add_argument("--json", default="", help="also write the timings to this JSON file")
    ap.add_argument("--cases", default="", help=f"instead: run these cases once ({', '.join(CASES)}; 'all')")
    ap.add_argument("--budget", type=float, default=60.0, help="time budget of each case [s]")
    ap.add_argument("--compare", default="", metavar="SRC",
                    help="instead: identify on blind-truth records, the checkout SRC vs this one (CPU time)")
    ap.add_argument("--single", action="store_true",
                    help="instead of --compare: this checkout only (same records, logs and stage split), e.g. to "
                         "interleave runs of two checkouts by hand")
    ap.add_argument("--only", default="", help="with --compare: these cases only (comma-separated)")
    ap.add_argument("--out", default="out/bench_ident", help="with --compare: records and reports")
    ap.add_argument("--compare-budget", type=float, default=0.0, help="with --compare: --time-budget of this checkout's runs")
    ap.add_argument("--duration", type=float, default=60.0, help="with --compare: record length [s]")
    ap.add_argument("--records", default="", help="with --compare: these CSV records (comma-separated; e.g. a blind "
                                                   "case's train.csv) instead of the built-in cases")
    ap.add_argument("--stages", default="", metavar="LOG",
                    help="instead: the stage split and quiet 2-core estimate of a stamped stderr (a --compare run's "
                         "NAME_LABEL.log); give --wall and --cpu of the run to close the last stage")
    ap.add_argument("--wall", type=float, default=None)
    ap.add_argument("--cpu", type=float, default=None)
    a = ap.parse_args()
    if a.stages:
        with open(a.stages) as fh:
            split = stage_split(fh.read(), a.wall, a.cpu)
        for st in split:
            print(f"{st['stage']:10s} {st['round'] or '':>2} wall {st['wall_s']:7.1f} s  CPU {st['cpu_s']:6.1f} s  "
                  f"own CPU {st['cpu_own_s']:6.1f} s")
        print(f"quiet 2-core estimate {quiet_wall_estimate(split):.1f} s")
    elif a.compare or a.single:
        res = compare("" if a.single else a.compare, tuple(n for n in a.only.split(",") if n), a.out, a.compare_budget or None, a.duration,
                      tuple(r for r in a.records.split(",") if r))
        if a.json:
            with open(a.json, "w") as fh:
                json.dump(res, fh, indent=1)
    elif a.cases:
        res = cases(tuple(CASES) if a.cases == "all" else tuple(a.cases.split(",")), a.budget)
        if a.json:
            with open(a.json, "w") as fh:
                json.dump(res, fh, indent=1)
    else:
        main(a.repeats, tuple(a.sensors.split(",")), a.json)
