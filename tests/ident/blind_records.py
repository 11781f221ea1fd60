"""Records of the blind evaluation's independent truth (``benchmarks/blind/truth.py``) for the loop's tests.

The truth integrates the model's state derivative with its own RK4, actuators (rate-limited servo) and
effect forms; nothing is shared with ``tjff_ocp.ident``. :func:`identify_truth` runs the loop in process
the way ``tjff-ocp identify`` does (noise floor at the native rate, decimation to the fit rate). The
cases of the tests use seeds other than the blind benchmark's (seed 7), so the benchmark stays blind.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Sequence

from tjff_ocp.ident.cli import _prepare
from tjff_ocp.ident.data import dataset_from_columns
from tjff_ocp.ident.pipeline import IdentOptions, IdentResult, identify
from tjff_ocp.params import load_vehicle

# benchmarks/blind is loaded by path, as in tests/blind/test_truth.py (tests/benchmarks is a package of the same
# top-level name)
_DIR = Path(__file__).resolve().parents[2] / "benchmarks" / "blind"
if "tjff_blind" not in sys.modules:
    _spec = importlib.util.spec_from_file_location("tjff_blind", _DIR / "__init__.py", submodule_search_locations=[str(_DIR)])
    sys.modules["tjff_blind"] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules["tjff_blind"])
from tjff_blind.truth import Effect, TruthConfig, simulate_record  # noqa: E402

__all__ = ["Effect", "truth_record", "identify_truth"]


def truth_record(effects: Sequence[Effect], sensors: str, excitation: str = "steps", seed: int = 101,
                 duration: float = 60.0, rate: float = 100.0, depth: float = 1.2, amplitude: float = 1.0):
    """One record of the independent truth (see :class:`benchmarks.blind.truth.TruthConfig`)."""
    return simulate_record(TruthConfig(effects=tuple(effects), duration=duration, rate=rate, sensors=sensors,
                                       excitation=excitation, seed=seed, depth=depth, amplitude=amplitude))


def identify_truth(rec, options: IdentOptions = IdentOptions(), fit_rate: float = 25.0,
                   verbose: bool = False) -> IdentResult:
    """``identify`` on a truth record as the command line runs it."""
    ds = dataset_from_columns(rec.columns, source="<truth>")
    ds, sigma = _prepare(ds, fit_rate)
    return identify(ds, load_vehicle(), options, sigma=sigma, verbose=verbose)
