"""Benchmark: the whole identification pipeline on 60 s of 100 Hz data (IMU + depth and full state).

Run: ``python3 benchmarks/bench_ident.py [--repeats N] [--sensors full_state,imu_depth]``. Prints the
median wall time of repeated runs of synth-free identification (data synthesized once), decimated to
the 25 Hz fit rate, and the ratio to a single base output-error fit in the same process (the
baseline).
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from tjff_ocp.ident.data import decimate
from tjff_ocp.ident.fit import fit_output_error
from tjff_ocp.ident.pipeline import IdentOptions, identify, split_segments
from tjff_ocp.ident.synth import DEFAULT_VALUES, SynthConfig, synthesize
from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle


def main(repeats: int = 3, sensor_sets: tuple[str, ...] = ("full_state", "imu_depth")) -> None:
    params = load_vehicle()
    for sensors in sensor_sets:
        r = synthesize(SynthConfig(duration=60, rate=100, effects={"current": DEFAULT_VALUES["current"]},
                                   sensors=sensors, seed=5))
        sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
        ds = decimate(r.data, 4)
        model = build_model(params)
        train, _ = split_segments(ds.n, 0.3)
        tb = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fit_output_error(model, ds, IdentOptions().free, model.p_nominal, train, sig)
            tb.append(time.perf_counter() - t0)
        tp = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = identify(ds, params, IdentOptions(), sigma=sig)
            tp.append(time.perf_counter() - t0)
        mb, mp = statistics.median(tb), statistics.median(tp)
        print(f"{sensors:10s}: 60 s @ 100 Hz -> {ds.n} samples @ 25 Hz; pipeline median {mp:.1f} s of {tp} "
              f"(verdict {res.verdict}, effects {[a['name'] for a in res.accepted]}); base fit median {mb:.1f} s; "
              f"ratio {mp / mb:.1f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sensors", default="full_state,imu_depth")
    a = ap.parse_args()
    main(a.repeats, tuple(a.sensors.split(",")))
