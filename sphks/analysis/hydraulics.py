"""Uniform-flow hydraulics of a measured flow: Manning n, the energy slope, Froude, the
section (the study's constants and ks-n relations: ``sphks.hydraulic_laws``).

SI units: depths, radii and ks in m, velocities in m/s, g in m/s^2; n in s/m^(1/3).
"""

from __future__ import annotations

import numpy as np

from ..hydraulic_laws import GRAVITY

def manning_n(hydraulic_radius, slope, bulk_velocity):
    """n = R^(2/3) S^(1/2) / V."""
    return np.asarray(hydraulic_radius) ** (2 / 3) * np.sqrt(slope) / np.asarray(bulk_velocity)


def energy_slope(drag, weight_along, slope):
    """The energy slope S_f = S F / W_x of a reach (dimensionless), from its momentum balance.

    drag F: the walls' mean drag on the fluid along the flow over a window, N (N/m per
    unit width in 2D); weight_along W_x = M g_x: the fluid's weight component along the
    flow (its mass M times the body force per unit mass g_x = g S), N (N/m in 2D); slope:
    the bed slope S. S_f = F / (M g): the slope whose weight component the drag balances,
    exactly S in uniform flow and below it while the flow still accelerates. It uses the
    fluid's mass, not a depth: the free surface standing above the depth the mass fills at
    rest density (a WCSPH surface dilation) does not change it, whichever depth R and n
    use (``tau_b / (rho g R)`` with the free-surface R would be smaller by the dilation).
    ``sphks analyze`` (``analysis.channel_run``), the sweep's tables and the calibrator's
    steady flows (``calibration.steady``) all report this one.
    """
    return slope * drag / weight_along


def froude_number(bulk_velocity, depth, g=GRAVITY):
    """Fr = V / sqrt(g H)."""
    return np.asarray(bulk_velocity) / np.sqrt(g * np.asarray(depth))


def flow_regime(froude) -> str:
    """"subcritical" (Fr < 1), "critical" (Fr = 1 within 1 %) or "supercritical"."""
    if abs(froude - 1.0) < 0.01:
        return "critical"
    return "subcritical" if froude < 1.0 else "supercritical"


def channel_section(depth, breadth=None):
    """(hydraulic radius R, wetted perimeter P) of a rectangular section, m: the 2D
    wide-channel limit (``breadth`` None: R = H, P = 1 per unit width) or breadth b with
    side walls (R = b H / (b + 2 H), P = b + 2 H)."""
    if breadth is None:
        return depth, 1.0
    return breadth * depth / (breadth + 2 * depth), breadth + 2 * depth
