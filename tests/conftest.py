"""Shared fixtures: the nominal vehicle parameters and model (built once per session)."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.model import build_model
from tjff_ocp.params import load_vehicle


@pytest.fixture(scope="session")
def params():
    return load_vehicle()


@pytest.fixture(scope="session")
def model(params):
    return build_model(params)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
