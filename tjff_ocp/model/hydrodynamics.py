"""Hydrodynamic terms: added mass M_A, its Coriolis matrix C_A, and damping D.

Fossen (2021), secs. 6.3-6.4 and 7.1; paper eqs. 14-19 and 35 with errata 1, 5 and 8.
Everything acts on the velocity relative to the fluid, nu_r = nu - [R_nb^T v_c_n; 0].
The surface crossing enters as a fluid scale ``k`` in [rho_air/rho_water, 1]: 1 fully submerged.
"""
from __future__ import annotations

import casadi as ca

from tjff_ocp.model.rigid_body import m2c

__all__ = ["M_A", "C_A", "D"]


def M_A(M_A_full, k) -> ca.SX:
    """Added-mass matrix [kg, kg m, kg m^2] scaled by the fluid scale ``k`` (paper eq. 35, errata 5).

    ``M_A_full`` is the symmetric positive-definite matrix of the fully submerged vehicle.
    """
    return k * M_A_full


def C_A(M_a, nu_r) -> ca.SX:
    """Added-mass Coriolis-centripetal matrix C_A(nu_r) (Fossen eq. 6.43 via Theorem 3.2; paper eq. 16).

    Skew-symmetric. Contains the Munk moment (a22 - a11) u v in yaw (errata 5).
    """
    return m2c(M_a, nu_r)


def D(d_lin, d_quad, coupling, nu_r, k) -> ca.SX:
    """Damping matrix D(nu_r) = k (D_L + diag(d_Q |nu_r|)) [SI] (paper eqs. 18-19; errata 1, 8).

    Parameters
    ----------
    d_lin : (6,) linear damping d_L >= 0 [N s/m | N m s/rad]
    d_quad : (6,) quadratic damping d_Q >= 0 [N s^2/m^2 | N m s^2/rad^2]
    coupling : (2,) symmetric linear couplings sway-roll D(2,4) = D(4,2) and surge-pitch
        D(1,5) = D(5,1) [N s | N m s/m]; zero in the nominal model
    nu_r : (6,) relative velocity [m/s, rad/s]
    k : fluid scale (1 under water, rho_air/rho_water in air)

    Positive semi-definite for d >= 0 and small couplings: damping removes energy.
    """
    diag = ca.vertcat(*[d_lin[i] + d_quad[i] * ca.fabs(nu_r[i]) for i in range(6)])
    Dm = ca.diag(diag)
    Dm[1, 3] = coupling[0]
    Dm[3, 1] = coupling[0]
    Dm[0, 4] = coupling[1]
    Dm[4, 0] = coupling[1]
    return k * Dm
