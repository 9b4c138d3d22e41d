"""Tait equation of state for weakly-compressible SPH.

p = B [(rho / rho0)^gamma - 1] with B = c0^2 rho0 / gamma. Units: rho in kg/m^3,
c0 in m/s, p in Pa.
"""

from __future__ import annotations

import jax.numpy as jnp

GAMMA = 7  # an integer power: a few multiplications, not exp(gamma log x)


def tait_pressure(density, rest_density, sound_speed, gamma=GAMMA):
    """Pressure (Pa) from density (kg/m^3)."""
    stiffness = sound_speed**2 * rest_density / gamma
    return stiffness * ((density * (1.0 / rest_density)) ** gamma - 1.0)


def tait_density(pressure, rest_density, sound_speed, gamma=GAMMA):
    """Density (kg/m^3) from pressure (Pa): the inverse of ``tait_pressure``.

    Tension beyond -0.9 B (where the Tait law has no physical root) is clipped.
    """
    stiffness = sound_speed**2 * rest_density / gamma
    ratio = jnp.maximum(1.0 + pressure / stiffness, 0.1)
    return rest_density * ratio ** (1.0 / gamma)
