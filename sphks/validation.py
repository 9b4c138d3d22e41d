"""Analytic reference solutions used by the tests, the experiments and the benchmarks."""

from __future__ import annotations

import numpy as np


def hydrostatic_pressure(z, surface_level, rest_density=1000.0, gravity=9.81):
    """p = rho g (H - z) (Pa) below a free surface at ``surface_level`` (m)."""
    return rest_density * gravity * (np.asarray(surface_level) - np.asarray(z))


def poiseuille_velocity(z, t, channel_width, body_force, kinematic_viscosity, terms=200):
    """Start-up plane Poiseuille flow between plates at z = 0 and z = W (m/s).

    Morris, Fox & Zhu (1997), eq. 21: a body force F (m/s^2) drives fluid from rest at
    t = 0; u(z, t) = F z (W - z) / (2 nu)
    - sum_n 4 F W^2 / (nu pi^3 (2n+1)^3) sin(pi z (2n+1) / W) exp(-(2n+1)^2 pi^2 nu t / W^2).
    """
    z = np.asarray(z, float)
    w, f, nu = channel_width, body_force, kinematic_viscosity
    u = f * z * (w - z) / (2.0 * nu)
    for n in range(terms):
        k = 2 * n + 1
        u = u - (4.0 * f * w**2 / (nu * np.pi**3 * k**3) * np.sin(np.pi * z * k / w)
                 * np.exp(-(k**2) * np.pi**2 * nu * t / w**2))
    return u
