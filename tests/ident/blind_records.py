"""Records of the blind evaluation's independent truth (``benchmarks/blind/truth.py``) for the loop's tests.

The truth integrates the model's state derivative with its own RK4, actuators (rate-limited servo) and
effect forms; nothing is shared with ``tjff_ocp.ident``. :func:`identify_truth` runs the loop in process
the way ``tjff-ocp identify`` does (noise floor at the native rate, decimation to the fit rate). The
cases of the tests use seeds other than the blind benchmark's (seed 7), so the benchmark stays blind.
"""
from __future__ import annotations

from typing import Sequence

from tjff_ocp.ident.cli import _prepare
from tjff_ocp.ident.data import dataset_from_columns
from tjff_ocp.ident.pipeline import IdentOptions, IdentResult, identify
from tjff_ocp.params import load_vehicle

from tjff_blind.truth import Effect, TruthConfig, simulate_record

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
