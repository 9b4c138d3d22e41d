"""Uniform-flow hydraulics: Manning n, the ks-n relations of the reference study, Froude.

SI units: depths, radii and ks in m, velocities in m/s, g in m/s^2; n in s/m^(1/3).
"""

from __future__ import annotations

import numpy as np

KARMAN = 0.41
GRAVITY = 9.81
LOG_LAW_CONSTANT = 8.5  # rough-wall log law: u/u* = ln(z/ks)/kappa + 8.5 (study eq. 6)


def manning_n(hydraulic_radius, slope, bulk_velocity):
    """n = R^(2/3) S^(1/2) / V."""
    return np.asarray(hydraulic_radius) ** (2 / 3) * np.sqrt(slope) / np.asarray(bulk_velocity)


def n_from_ks_loglaw(ks, depth, kappa=KARMAN, g=GRAVITY):
    """n from ks by equating Manning with the depth-averaged rough log law (study eq. 7).

    V/u* = R^(1/6)/(n sqrt g) = ln(H/ks)/kappa + 8.5 - 1/kappa (wide channel, R = H).
    """
    ratio = np.log(np.asarray(depth) / np.asarray(ks)) / kappa + LOG_LAW_CONSTANT - 1.0 / kappa
    return np.asarray(depth) ** (1 / 6) / (np.sqrt(g) * ratio)


def ks_from_n_loglaw(n, depth, kappa=KARMAN, g=GRAVITY):
    """ks = H / exp[kappa H^(1/6)/(n sqrt g) + 1 - 8.5 kappa], the inverse of ``n_from_ks_loglaw``."""
    depth = np.asarray(depth)
    return depth / np.exp(kappa * depth ** (1 / 6) / (np.asarray(n) * np.sqrt(g))
                          + 1.0 - LOG_LAW_CONSTANT * kappa)


def n_from_ks_strickler(ks, g=GRAVITY):
    """Manning-Strickler (study eq. 8): n = ks^(1/6) / (8.1 sqrt g)."""
    return np.asarray(ks) ** (1 / 6) / (8.1 * np.sqrt(g))


def ks_from_n_strickler(n, g=GRAVITY):
    """The inverse of ``n_from_ks_strickler``: ks = (8.1 sqrt(g) n)^6."""
    return (8.1 * np.sqrt(g) * np.asarray(n)) ** 6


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
