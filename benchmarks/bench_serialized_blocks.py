"""Would an on-disk cache of the *serialized* (not compiled) block derivatives pay? (issue 14, item 4)

The symbolic build of a transcription derives, per block type, the nonzeros of the Jacobian, the
objective gradient and the Lagrangian Hessian (:func:`tjff_ocp.ocp.blocks._block_derivatives`).
A cache of those SX functions on disk would replace the derivation by a load. This benchmark
measures both in one process on the water exit's pre-solve transcription (the first build of a
run, which derives every block type): CPU of deriving all block types, of writing them
(``Function.save``, binary, one file per function, and ``Function.serialize``, text), of loading
them back (``Function.load`` / ``Function.deserialize``), the size on disk, and whether the loaded
functions give the same numbers to the bit.

    python3 -m benchmarks.bench_serialized_blocks --runs 3
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _block_functions_of(spec: str, intervals: int) -> list[ca.Function]:
    """The block functions of the problem's transcription on ``intervals`` per phase."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp import blocks
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.transcription import Transcription
    from tjff_ocp.params import load_vehicle

    m, vp = load_maneuver(ROOT / spec, [])
    params = load_vehicle(vp)
    built = build_problem(m, build_model(params), params)
    funs: list[ca.Function] = []
    orig = blocks._block_functions

    def spy(fs):  # type: ignore[no-untyped-def]
        funs.extend(fs)
        return orig(fs)

    blocks._block_functions = spy
    try:
        Transcription(built.problem, built.method, [np.full(intervals, 1.0 / intervals) for _ in built.problem.phases])
    finally:
        blocks._block_functions = orig
    return funs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="problems/water_exit.yaml")
    ap.add_argument("--intervals", type=int, default=10)
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    os.environ.setdefault("TJFF_OCP_COMPILE", "0")
    from tjff_ocp.ocp import blocks

    funs = _block_functions_of(a.spec, a.intervals)
    keys = [blocks._block_key(f) for f in funs]
    uniq = dict(zip(keys, funs))
    rec: dict[str, list[float]] = {k: [] for k in ("derive", "save", "load", "serialize", "deserialize")}
    size_bin = size_txt = 0
    same = True
    for _ in range(a.runs):
        blocks._DERIVATIVES.clear()
        c0 = time.process_time()
        ders = {k: blocks._block_derivatives(f, k) for k, f in uniq.items()}
        rec["derive"].append(time.process_time() - c0)
        with tempfile.TemporaryDirectory() as tmp:
            c0 = time.process_time()
            paths = []
            for k, d in ders.items():
                for j, (F, _) in enumerate(d):
                    if F is not None:
                        p = Path(tmp) / f"{k}_{j}.casadi"
                        F.save(str(p))
                        paths.append((k, j, p))
            rec["save"].append(time.process_time() - c0)
            size_bin = sum(p.stat().st_size for _, _, p in paths)
            c0 = time.process_time()
            loaded = {(k, j): ca.Function.load(str(p)) for k, j, p in paths}
            rec["load"].append(time.process_time() - c0)
        c0 = time.process_time()
        texts = {(k, j): F.serialize() for k, d in ders.items() for j, (F, _) in enumerate(d) if F is not None}
        rec["serialize"].append(time.process_time() - c0)
        size_txt = sum(len(t) for t in texts.values())
        c0 = time.process_time()
        for t in texts.values():
            ca.Function.deserialize(t)
        rec["deserialize"].append(time.process_time() - c0)
        rng = np.random.default_rng(0)
        for (k, j), G in loaded.items():
            F = ders[k][j][0]
            args = [rng.standard_normal(F.size_in(i)) for i in range(F.n_in())]
            same = same and all(np.array_equal(np.array(x), np.array(y)) for x, y in
                                zip(F.call(args), G.call(args)))
    print(f"{a.spec}, {a.intervals} intervals per phase: {len(uniq)} block types, "
          f"{sum(F is not None for d in ders.values() for F, _ in d)} derivative functions; medians of {a.runs}, CPU s")
    for k, v in rec.items():
        print(f"  {k:12s} {statistics.median(v):.3f}  ({', '.join(f'{x:.3f}' for x in v)})")
    print(f"  on disk: {size_bin / 1e6:.1f} MB binary (save), {size_txt / 1e6:.1f} MB text (serialize); "
          f"loaded functions give the same bits: {same}")
    print(f"  a cached second run would save derive - load = "
          f"{statistics.median(rec['derive']) - statistics.median(rec['load']):.3f} s CPU")


if __name__ == "__main__":
    main()
