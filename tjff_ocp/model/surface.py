"""The water-surface crossing: submerged fraction of the hull and the medium of each rotor.

The hull is treated as a vertical prism of height h centred on the body origin (the centre of
buoyancy): its submerged fraction is a C2 quintic smoothstep of the origin depth relative to the
surface, exactly 0 above z_w - h/2 and exactly 1 below z_w + h/2 (attitude is neglected in the
fraction; documented simplification). Each rotor's medium is the same smoothstep of its own
depth over the band +-medium_band/2. The fluid scale k = sigma + (1 - sigma) rho_air / rho_water
mixes buoyancy, added mass and damping between water and air.
"""
from __future__ import annotations

import casadi as ca

__all__ = ["smoothstep5", "submerged_fraction", "fluid_scale"]


def smoothstep5(s) -> ca.SX:
    """C2 quintic smoothstep: 0 for s <= 0, 1 for s >= 1, 6 s^5 - 15 s^4 + 10 s^3 between."""
    c = ca.fmin(ca.fmax(s, 0), 1)
    return c * c * c * (c * (6 * c - 15) + 10)


def submerged_fraction(depth, height) -> ca.SX:
    """Submerged fraction [-] of a body of vertical extent ``height`` [m] centred at ``depth``
    [m below the surface, NED]: 0 in air, 1 fully under water, C2 in between."""
    return smoothstep5(depth / height + 0.5)


def fluid_scale(sigma, rho_water, rho_air) -> ca.SX:
    """Effective density ratio k = sigma + (1 - sigma) rho_air / rho_water [-]."""
    return sigma + (1 - sigma) * (rho_air / rho_water)
