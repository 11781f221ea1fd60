"""CPU time the triple screening (``tjff_ocp.ident.triple``) adds to ``identify`` on a blind case.

Runs ``identify`` in process on one case of the blind draws (as the command line runs it: noise floor at the
native rate, decimation to the fit rate) with the triple screening's two entry points wrapped by a timer: the CPU
spent inside them (this process and its forked fits) against the whole run's, and whether the gate opened.
Single-threaded BLAS is advised when comparing (``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1``).

Run::

    python3 -m benchmarks.blind.triple_cost --kind cases --seed 22 --id 11     # a pair record (current + servo lag)
    python3 -m benchmarks.blind.triple_cost --kind negative --seed 22 --id 1000
    python3 -m benchmarks.blind.triple_cost --kind triples --seed 22 --id 3000
"""
from __future__ import annotations

import argparse
import json
import resource
import time

from tjff_ocp.ident import triple
from tjff_ocp.ident.cli import _prepare
from tjff_ocp.ident.data import dataset_from_columns
from tjff_ocp.ident.pipeline import IdentOptions, identify
from tjff_ocp.params import load_vehicle

from .run import draw_cases, draw_negative
from .triples import draw_triples
from .truth import TruthConfig, simulate_record


def _cpu() -> float:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", choices=("cases", "negative", "triples"), required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--id", type=int, required=True)
    ap.add_argument("--sensors", default=None, help="override the drawn sensor set")
    ap.add_argument("--fit-rate", type=float, default=25.0)
    a = ap.parse_args(argv)
    draw = {"cases": lambda: draw_cases(24, a.seed), "negative": lambda: draw_negative(6, a.seed),
            "triples": lambda: draw_triples(8, a.seed)}[a.kind]
    case = next(c for c in draw() if c["id"] == a.id)
    rec = simulate_record(TruthConfig(effects=case["effects"], duration=60.0, rate=100.0,
                                      sensors=a.sensors or case["sensors"], amplitude=case["amplitude"],
                                      depth=case["depth"], excitation=case["excitation"], seed=case["seed"]))
    # the two entry points (pipeline._screen_pairs calls one or the other; the second calls the first): the CPU of
    # the outermost call only
    spent = {"screen_triples": 0.0, "triples_after_near_pair": 0.0}
    calls = {k: 0 for k in spent}
    opened: list[str] = []
    depth = [0]
    for name in spent:
        orig = getattr(triple, name)

        def wrapped(*args, _orig=orig, _name=name, **kw):
            c0, log = _cpu(), args[-2]
            n_log = len(log)
            depth[0] += 1
            try:
                return _orig(*args, **kw)
            finally:
                depth[0] -= 1
                calls[_name] += 1
                if depth[0] == 0:
                    spent[_name] += _cpu() - c0
                    opened.extend(m for m in log[n_log:] if "triples fitted jointly" in m)
        setattr(triple, name, wrapped)
    ds = dataset_from_columns(rec.columns, source="<truth>")
    ds, sigma = _prepare(ds, a.fit_rate)
    c0, t0 = _cpu(), time.time()
    res = identify(ds, load_vehicle(), IdentOptions(), sigma=sigma, verbose=False)
    out = {"case": {"kind": a.kind, "seed": a.seed, "id": a.id, "sensors": a.sensors or case["sensors"],
                    "truth": " + ".join(e.name for e in case["effects"]) or "none"},
           "verdict": res.verdict, "accepted": [e["name"] for e in res.accepted],
           "identify_cpu_s": round(_cpu() - c0, 2), "identify_wall_s": round(time.time() - t0, 1),
           "triple_cpu_s": {k: round(v, 4) for k, v in spent.items()}, "triple_calls": calls,
           "gate_opened": bool(opened)}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
