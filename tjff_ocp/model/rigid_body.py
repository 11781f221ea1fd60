"""Rigid-body mass and Coriolis-centripetal matrices.

Fossen (2021), sec. 3.3: M_RB (eq. 3.44), C_RB from M_RB by Theorem 3.2 ("m2c"). The paper's eq. 8
is corrected to the symmetric form (errata 2) and its eq. 13 to the skew-symmetric form (errata 3).
"""
from __future__ import annotations

import casadi as ca

from tjff_ocp.model.kinematics import skew

__all__ = ["inertia_about_origin", "M_RB", "m2c", "C_RB"]


def inertia_about_origin(m, I_cg, r_g) -> ca.SX:
    """Inertia matrix about the body origin, I_o = I_g - m S(r_g)^2 [kg m^2] (Fossen eq. 3.37).

    Parameters
    ----------
    m : mass [kg]
    I_cg : (3,) principal inertias about the CG [kg m^2] (body axes)
    r_g : (3,) CG position in the body frame [m]
    """
    S = skew(r_g)
    return ca.diag(ca.vertcat(I_cg[0], I_cg[1], I_cg[2])) - m * (S @ S)


def M_RB(m, I_cg, r_g) -> ca.SX:
    """Rigid-body mass matrix about the body origin, 6x6 [kg, kg m, kg m^2] (Fossen eq. 3.44).

    ``M_RB = [[m I3, -m S(r_g)], [m S(r_g), I_o]]``: symmetric, with M(1,5) = M(5,1) = m z_G and
    M(2,4) = M(4,2) = -m z_G for r_g = [0, 0, z_G] (errata 2).
    """
    S = skew(r_g)
    I_o = inertia_about_origin(m, I_cg, r_g)
    return ca.vertcat(ca.horzcat(m * ca.SX.eye(3), -m * S), ca.horzcat(m * S, I_o))


def m2c(M, nu) -> ca.SX:
    """Coriolis-centripetal matrix from a symmetric 6x6 mass matrix (Fossen Theorem 3.2, eq. 3.46).

    ``C = [[0, -S(M11 nu1 + M12 nu2)], [-S(M11 nu1 + M12 nu2), -S(M21 nu1 + M22 nu2)]]``, which
    satisfies nu^T C(nu) nu = 0. Unlike Fossen's ``gnc.m2c`` it does not symmetrize M: an
    unsymmetric added-mass matrix must be fixed in the parameter file, not silently averaged
    (errata 5).
    """
    nu1, nu2 = nu[0:3], nu[3:6]
    M11, M12 = M[0:3, 0:3], M[0:3, 3:6]
    M21, M22 = M[3:6, 0:3], M[3:6, 3:6]
    a = M11 @ nu1 + M12 @ nu2
    b = M21 @ nu1 + M22 @ nu2
    Z = ca.SX.zeros(3, 3)
    return ca.vertcat(ca.horzcat(Z, -skew(a)), ca.horzcat(-skew(a), -skew(b)))


def C_RB(M_rb, nu) -> ca.SX:
    """Rigid-body Coriolis-centripetal matrix C_RB(nu) [SI] (Fossen eq. 3.46 applied to M_RB).

    Skew-symmetric; for r_g = [0, 0, z_G] and diagonal inertia its lower-right block is
    -S(I_o omega) (errata 3).
    """
    return m2c(M_rb, nu)
