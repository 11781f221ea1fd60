"""Discovery beyond the library (``tjff_ocp.ident.discovery``) alone, on records of the blind evaluation's
independent truth (``benchmarks/blind/truth.py``) or on any record CSV: the residual of the *nominal* model
regressed on the dictionary, as ``identify`` does after the library (there at the fitted base parameters; the
free base parameters are nuisance regressors either way). A quick check of what discovery names, in seconds
instead of a whole ``identify`` run.

Run::

    python3 -m benchmarks.discovery_on_truth                        # tether, drift, twisting cable, hull, none
    python3 -m benchmarks.discovery_on_truth --csv out/blind/case_001/train.csv

Records: 60 s at 100 Hz, full state unless the name ends in ``_imu``, random steps unless ``_ms`` (multisine)
or ``_db`` (doublets), decimated to 25 Hz as ``identify`` does; written to ``--out`` (reused if there).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.blind.truth import Effect, TruthConfig, simulate_record
from tjff_ocp.ident.cli import _prepare
from tjff_ocp.ident.data import read_data_csv
from tjff_ocp.ident.discovery import discover
from tjff_ocp.ident.pipeline import DEFAULT_FREE, _model, split_segments
from tjff_ocp.params import load_vehicle

#: name -> effects of the truth (magnitudes fixed here, inside the blind draws' ranges)
CASES = {
    "tether": (Effect("tether", {"k": 1.2, "c": 0.5, "dx": 1.0}, in_library=False),),
    "drift": (Effect("drift_force", {"F1": 0.6, "dir": -2.77}, in_library=False),),
    "yawcable": (Effect("yaw_cable", {"k": 0.12, "psi0": 0.2}, in_library=False),),
    "yawcable_ms": (Effect("yaw_cable", {"k": 0.12, "psi0": 0.2}, in_library=False),),
    "hull": (Effect("hull_compression", {"kappa": 0.07}, in_library=False),),
    "hull_imu": (Effect("hull_compression", {"kappa": 0.07}, in_library=False),),
    "none": (), "none_ms": (), "none_db": (),
    # IMU + depth (attitude, rates, specific force, depth): the yaw spring is observable (psi, r), the
    # tether's horizontal springs and the horizontal drift are not (no horizontal position or velocity)
    "yawcable_imu": (Effect("yaw_cable", {"k": 0.12, "psi0": 0.2}, in_library=False),),
    "yawcable_ms_imu": (Effect("yaw_cable", {"k": 0.12, "psi0": 0.2}, in_library=False),),
    "tether_imu": (Effect("tether", {"k": 1.2, "c": 0.5, "dx": 1.0}, in_library=False),),
    "drift_imu": (Effect("drift_force", {"F1": 0.6, "dir": -2.77}, in_library=False),),
    "none_imu": (), "none_ms_imu": (), "none_db_imu": (),
}


def run_csv(path: Path) -> str:
    """Discovery on one record CSV; a few lines of text (status, reason, claimed terms, base parameters)."""
    ds = read_data_csv(path, verbose=False)
    data, sig = _prepare(ds, 25.0)
    model = _model(load_vehicle())
    train, hold = split_segments(data.n, 0.3)
    t0 = time.process_time()
    r = discover(model, data, model.p_nominal, train, hold, np.maximum(sig, 1e-6), DEFAULT_FREE)
    lines = [f"{path.name}: {r.status}: {r.reason} (residual/noise energy {r.excess_factor:.3g}; "
             f"{time.process_time() - t0:.1f} s CPU)"]
    lines += [f"  claimed: {a['words']}" for a in r.accepted]
    if r.p_base is not None and r.accepted:
        lines.append("  base parameters / nominal: " + ", ".join(
            f"{n} {r.p_base[model.param_names.index(n)] / model.p_nominal[model.param_names.index(n)]:.3g}"
            for n in DEFAULT_FREE))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=list(CASES), help=f"of {', '.join(CASES)}")
    ap.add_argument("--csv", nargs="*", default=[], help="record CSVs to run on instead")
    ap.add_argument("--out", default="out/discovery_on_truth")
    a = ap.parse_args(argv)
    if a.csv:
        for p in a.csv:
            print(run_csv(Path(p)), flush=True)
        return 0
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in a.cases:
        p = out / f"{name}.csv"
        if not p.exists():
            base = name[:-4] if name.endswith("_imu") else name
            exc = "multisine" if base.endswith("_ms") else "doublets" if base.endswith("_db") else "steps"
            rec = simulate_record(TruthConfig(effects=CASES[name], duration=60.0, rate=100.0, seed=5, excitation=exc,
                                              sensors="imu_depth" if name.endswith("_imu") else "full_state"))
            rec.write_csv(p)
        print(f"[{name}] " + run_csv(p), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
