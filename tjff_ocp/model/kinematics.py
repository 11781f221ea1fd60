"""Kinematics: rotation matrix, Euler-rate transform and the 6-DOF transform J(eta).

Fossen (2021), sec. 2.2; paper eqs. 3-6 with the garbled eq. 6 corrected (errata 4).
All functions accept CasADi SX/MX or numbers and return CasADi expressions.
"""
from __future__ import annotations

import casadi as ca

__all__ = ["skew", "Rzyx", "Tzyx", "J_eta"]


def skew(a) -> ca.SX:
    """Skew-symmetric cross-product matrix S(a), with S(a) b = a x b (Fossen eq. 2.10)."""
    return ca.vertcat(
        ca.horzcat(0, -a[2], a[1]),
        ca.horzcat(a[2], 0, -a[0]),
        ca.horzcat(-a[1], a[0], 0),
    )


def Rzyx(phi, theta, psi) -> ca.SX:
    """Rotation matrix R_nb from body (FRD) to NED, zyx convention (Fossen eq. 2.18; paper eq. 5)."""
    cphi, sphi = ca.cos(phi), ca.sin(phi)
    cth, sth = ca.cos(theta), ca.sin(theta)
    cpsi, spsi = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(
        ca.horzcat(cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth),
        ca.horzcat(spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi),
        ca.horzcat(-sth, cth * sphi, cth * cphi),
    )


def Tzyx(phi, theta) -> ca.SX:
    """Euler-angle rate matrix T(Theta): Theta_dot = T omega_b (Fossen eq. 2.29; errata 4).

    Singular at theta = +-90 deg: keep pitch away from it with a bound.
    """
    cphi, sphi = ca.cos(phi), ca.sin(phi)
    cth, tth = ca.cos(theta), ca.tan(theta)
    return ca.vertcat(
        ca.horzcat(1, sphi * tth, cphi * tth),
        ca.horzcat(0, cphi, -sphi),
        ca.horzcat(0, sphi / cth, cphi / cth),
    )


def J_eta(eta) -> ca.SX:
    """6-DOF kinematic transform eta_dot = J(eta) nu (Fossen eq. 2.40; paper eqs. 3-4)."""
    R = Rzyx(eta[3], eta[4], eta[5])
    T = Tzyx(eta[3], eta[4])
    Z = ca.SX.zeros(3, 3)
    return ca.vertcat(ca.horzcat(R, Z), ca.horzcat(Z, T))
