"""Restoring forces: gravity and buoyancy (Fossen (2021) eq. 4.6; paper eqs. 20-22, errata 1)."""
from __future__ import annotations

import casadi as ca

__all__ = ["g_vec"]


def g_vec(R_nb, W, B, r_g, r_b) -> ca.SX:
    """Restoring vector g(eta) [N, N m], on the left-hand side of the equation of motion.

    ``g = -[f_g + f_b; r_g x f_g + r_b x f_b]`` with ``f_g = R_nb^T [0, 0, W]`` and
    ``f_b = -R_nb^T [0, 0, B]`` in the body frame (Fossen eq. 4.6). For r_g = [0, 0, z_G],
    r_b = 0 this is the paper's eq. 20 moved to the left.

    Parameters
    ----------
    R_nb : 3x3 rotation body -> NED
    W : weight m g [N];  B : buoyancy rho g V (times submerged fraction) [N]
    r_g, r_b : (3,) CG and CB in the body frame [m]
    """
    f_g = R_nb.T @ ca.vertcat(0, 0, W)
    f_b = -(R_nb.T @ ca.vertcat(0, 0, B))
    return -ca.vertcat(f_g + f_b, ca.cross(r_g, f_g) + ca.cross(r_b, f_b))
