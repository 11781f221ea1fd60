"""Thrust allocation reproduces the paper's eqs. 24-29 under the errata-6 geometry."""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tjff_ocp.model.propulsion import tau_p

S2 = np.sqrt(2) / 2


def paper_eqs_24_29(T, Q, b, L):
    s, c = np.sin(b), np.cos(b)
    Tx = S2 * (-T[0] * s[0] + T[1] * s[1] + T[2] * s[2] - T[3] * s[3])
    Ty = S2 * (T[0] * s[0] - T[1] * s[1] + T[2] * s[2] - T[3] * s[3])
    Tz = -T[0] * c[0] - T[1] * c[1] - T[2] * c[2] - T[3] * c[3]
    Mx = S2 * L * (-T[0] * c[0] + T[1] * c[1] + T[2] * c[2] - T[3] * c[3]) + S2 * (-Q[0] * s[0] + Q[1] * s[1] - Q[2] * s[2] + Q[3] * s[3])
    My = S2 * L * (T[0] * c[0] - T[1] * c[1] + T[2] * c[2] - T[3] * c[3]) + S2 * (Q[0] * s[0] - Q[1] * s[1] - Q[2] * s[2] + Q[3] * s[3])
    Mz = L * (T[0] * s[0] + T[1] * s[1] + T[2] * s[2] + T[3] * s[3]) - Q[0] * c[0] - Q[1] * c[1] + Q[2] * c[2] + Q[3] * c[3]
    return np.array([Tx, Ty, Tz, Mx, My, Mz])


def wrench(T, Q, b, L=0.19, spin=(1, 1, -1, -1)):
    return np.array(ca.DM(tau_p(ca.DM(T), ca.DM(Q), ca.DM(b), L, spin))).ravel()


def test_allocation_equals_paper_on_random_inputs(rng):
    for _ in range(200):
        T = rng.uniform(-5, 20, 4)
        Q = rng.uniform(-0.5, 0.5, 4)
        b = rng.uniform(-np.pi, np.pi, 4)
        L = rng.uniform(0.1, 0.3)
        np.testing.assert_allclose(wrench(T, Q, b, L), paper_eqs_24_29(T, Q, b, L), atol=1e-13)


def test_hover_wrench_is_pure_upward_force():
    T = np.full(4, 4.0)
    Q = np.full(4, 0.06)
    w = wrench(T, Q, np.zeros(4))
    np.testing.assert_allclose(w, [0, 0, -16.0, 0, 0, 0], atol=1e-13)


def test_pure_heave_down_with_units_turned_down():
    w = wrench(np.full(4, 2.0), np.full(4, 0.03), np.full(4, np.pi))
    np.testing.assert_allclose(w, [0, 0, 8.0, 0, 0, 0], atol=1e-13)


def test_pure_yaw_from_tangential_thrust():
    """All units at +90 deg: tangential thrusts sum to zero force and a yaw moment 4 L T."""
    T, L = 3.0, 0.19
    w = wrench(np.full(4, T), np.zeros(4), np.full(4, np.pi / 2), L)
    np.testing.assert_allclose(w, [0, 0, 0, 0, 0, 4 * L * T], atol=1e-13)


def test_pure_yaw_from_reaction_torque_imbalance():
    """Upright units, rotors 3, 4 torque more than 1, 2: yaw moment -Q1 - Q2 + Q3 + Q4."""
    Q = np.array([0.05, 0.05, 0.08, 0.08])
    w = wrench(np.full(4, 4.0), Q, np.zeros(4))
    np.testing.assert_allclose(w[[0, 1, 3, 4]], 0, atol=1e-13)
    assert w[5] == pytest.approx(0.06, abs=1e-13)
