"""Benchmark: the whole identification pipeline on 60 s of 100 Hz data (IMU + depth and full state).

Run: ``python3 benchmarks/bench_ident.py [--repeats N] [--sensors full_state,imu_depth] [--json FILE]``.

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
"""
from __future__ import annotations

import argparse
import json
import os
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


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sensors", default="full_state,imu_depth")
    ap.add_argument("--json", default="", help="also write the timings to this JSON file")
    ap.add_argument("--cases", default="", help=f"instead: run these cases once ({', '.join(CASES)}; 'all')")
    ap.add_argument("--budget", type=float, default=60.0, help="time budget of each case [s]")
    a = ap.parse_args()
    if a.cases:
        res = cases(tuple(CASES) if a.cases == "all" else tuple(a.cases.split(",")), a.budget)
        if a.json:
            with open(a.json, "w") as fh:
                json.dump(res, fh, indent=1)
    else:
        main(a.repeats, tuple(a.sensors.split(",")), a.json)
