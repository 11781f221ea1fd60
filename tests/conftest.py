"""Shared fixtures: the nominal vehicle parameters and model (built once per session).

Also registers ``benchmarks/blind`` as the package ``tjff_blind`` (loaded by path: ``tests/benchmarks`` is a
package of the same top-level name as ``benchmarks``), so test modules import its independent truth with
``from tjff_blind.truth import ...``.
"""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle

# the suite never starts background compilers (tjff_ocp.ocp.compiled: ``auto``, the default, compiles a new
# problem structure's hot blocks after a ``tjff-ocp solve``); subprocesses inherit it. Tests of the background
# compile set the mode themselves.
os.environ.setdefault("TJFF_OCP_COMPILE", "cached")

#: The blind evaluation's folder (benchmarks/blind), imported as ``tjff_blind``.
BLIND_DIR = Path(__file__).resolve().parents[1] / "benchmarks" / "blind"
if "tjff_blind" not in sys.modules:
    _spec = importlib.util.spec_from_file_location("tjff_blind", BLIND_DIR / "__init__.py",
                                                   submodule_search_locations=[str(BLIND_DIR)])
    sys.modules["tjff_blind"] = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(sys.modules["tjff_blind"])


@pytest.fixture(scope="session")
def params():
    return load_vehicle()


@pytest.fixture(scope="session")
def model(params):
    return build_model(params)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
