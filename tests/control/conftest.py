"""Shared fixtures of the control tests: the model, trims and LQR designs (built once per session)."""
from __future__ import annotations

import numpy as np
import pytest

from tjff_ocp.control.closed_loop import LinearFeedback, saturation_bounds
from tjff_ocp.control.linearize import linearize
from tjff_ocp.control.lqr import design_lqr, weights
from tjff_ocp.control.trim import TrimCondition, find_trim


# `params` and `model` come from tests/conftest.py.


@pytest.fixture(scope="session")
def water_trim(model):
    return find_trim(model, TrimCondition("hover_water", z_n=1.0))


@pytest.fixture(scope="session")
def air_trim(model):
    return find_trim(model, TrimCondition("hover_air", z_n=-2.0))


def _design(model, trim):
    sys = linearize(model, trim)
    Q, R = weights(model, omega_range=trim.omega_range)
    des = design_lqr(sys, Q, R)
    lo, hi = saturation_bounds(model, trim.omega_range)
    return sys, des, LinearFeedback.about_trim(trim, des.K, lo, hi), (lo, hi)


@pytest.fixture(scope="session")
def water_design(model, water_trim):
    return _design(model, water_trim)


@pytest.fixture(scope="session")
def air_design(model, air_trim):
    return _design(model, air_trim)

