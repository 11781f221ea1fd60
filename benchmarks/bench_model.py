"""Model build and evaluation speed: expanded SX against MX, medians of repeated runs.

Run: ``python3 benchmarks/bench_model.py``. Prints build time, and the time per evaluation of f and
of its Jacobian for the SX model and for an MX wrapper of the same function (the ratio is what an
expanded SX problem gains).
"""
from __future__ import annotations

import statistics
import time

import casadi as ca
import numpy as np

from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle


def median_time(fn, repeat: int = 7, number: int = 2000) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def main() -> None:
    params = load_vehicle()
    builds = []
    for _ in range(5):
        t0 = time.perf_counter()
        model = build_model(params)
        builds.append(time.perf_counter() - t0)
    x = model.state_vector(z_n=1.0, u=0.2, p=0.1, beta_1=1.6, beta_2=1.6, beta_3=-1.6, beta_4=-1.6)
    u = model.input_vector(20.0)
    xm, um = ca.MX.sym("x", model.nx), ca.MX.sym("u", model.nu)
    f_mx = ca.Function("f_mx", [xm, um], [model.f(xm, um)])
    jac_sx = ca.Function("jac_sx", [model.x_sym, model.u_sym], [ca.jacobian(model.f(model.x_sym, model.u_sym), ca.vertcat(model.x_sym, model.u_sym))])
    jac_mx = ca.Function("jac_mx", [xm, um], [ca.jacobian(f_mx(xm, um), ca.vertcat(xm, um))])
    f_sx_t = median_time(lambda: model.f(x, u))
    f_mx_t = median_time(lambda: f_mx(x, u))
    j_sx_t = median_time(lambda: jac_sx(x, u))
    j_mx_t = median_time(lambda: jac_mx(x, u))
    print(f"build_model: median {statistics.median(builds)*1e3:.1f} ms over {len(builds)} builds")
    print(f"f instructions: {model.f.n_instructions()} (SX)")
    print(f"f evaluation:   SX {f_sx_t*1e6:.1f} us, MX {f_mx_t*1e6:.1f} us, MX/SX = {f_mx_t/f_sx_t:.2f}")
    print(f"Jacobian:       SX {j_sx_t*1e6:.1f} us, MX {j_mx_t*1e6:.1f} us, MX/SX = {j_mx_t/j_sx_t:.2f}")
    print("(times include the Python call overhead of about 5-10 us per call)")


if __name__ == "__main__":
    np.random.seed(0)
    main()
