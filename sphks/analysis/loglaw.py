"""Velocity-profile fits: the rough-wall log law with a zero-plane displacement, and a parabola.

The log law (study eq. 6, shifted to the pseudo-bottom):

    u(z) = (u*/kappa) ln((z - d)/ks) + 8.5 u*

with z measured from the bed (m), d the zero-plane displacement (m; the pseudo-bottom
the repulsive wall creates, which the study put near 2.5 r0: measured here, never
assumed), ks the Nikuradse roughness (m) and u* the friction velocity (m/s). For a given
d the model is linear in ln(z - d), so ks (and u*, if fitted) follow by least squares;
d is found by a bounded 1-D search. The parabola u = a + b z + c z^2 is the laminar
(viscous-dominated) alternative; ``verdict.profile_verdict`` says which one, if either,
the data follow.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..hydraulic_laws import KARMAN, LOG_LAW_CONSTANT

# d is searched below this fraction of the lowest fitted height (ln(z - d) stays finite)
DISPLACEMENT_SEARCH = 0.99


class LogLawFit(NamedTuple):
    """Fitted log law: ks (m), d (m), u* (m/s), R^2 and RMS residual (m/s) over the band."""

    ks: float
    displacement: float
    friction_velocity: float
    r_squared: float
    rms_residual: float
    n_points: int


class ParabolaFit(NamedTuple):
    """u = a + b z + c z^2 (SI), with R^2 and RMS residual (m/s)."""

    coefficients: tuple[float, float, float]
    r_squared: float
    rms_residual: float


def _loglaw_for_displacement(z, u, d, friction_velocity, kappa):
    """Best ks (and u*, if None) for a fixed d; returns (ks, u*, residuals)."""
    x = np.log(z - d)
    if friction_velocity is None:
        slope, intercept = np.polyfit(x, u, 1)
        u_star = slope * kappa
    else:
        u_star = friction_velocity
        intercept = np.mean(u - u_star / kappa * x)
    if u_star <= 0:
        return np.nan, u_star, np.full_like(u, np.inf)
    # intercept = 8.5 u* - (u*/kappa) ln ks
    with np.errstate(over="ignore"):
        ks = np.exp((LOG_LAW_CONSTANT * u_star - intercept) * kappa / u_star)
    if not 0.0 < ks < np.inf:   # a profile with (almost) no shear: no finite ks
        return np.nan, u_star, np.full_like(u, np.inf)
    model = u_star / kappa * (x - np.log(ks)) + LOG_LAW_CONSTANT * u_star
    return ks, u_star, u - model


def _residual_sum(z, u, displacements, friction_velocity, kappa):
    """Least-squares RSS ((m/s)^2) of the log law at each displacement d (m), (G,): the
    model is linear in ln(z - d) (ks in the intercept), so each is a closed form."""
    x = np.log(z[None, :] - np.asarray(displacements, float)[:, None])
    if friction_velocity is None:
        xc = x - x.mean(axis=1, keepdims=True)
        uc = u - u.mean()
        slope = (xc @ uc) / np.sum(xc**2, axis=1)
        res = uc[None, :] - slope[:, None] * xc
        return np.where(slope > 0, np.sum(res**2, axis=1), np.inf)
    res = u[None, :] - friction_velocity / kappa * x
    return np.sum((res - res.mean(axis=1, keepdims=True)) ** 2, axis=1)


def _search_displacement(z, u, upper, friction_velocity, kappa):
    """The d in [0, upper] (m) of least squared residual: a 201-point grid, then a
    golden-section refinement between the best point's neighbours."""

    def cost(d):
        return float(_residual_sum(z, u, [d], friction_velocity, kappa)[0])

    grid = np.linspace(0.0, upper, 201)
    costs = _residual_sum(z, u, grid, friction_velocity, kappa)
    best = int(np.argmin(costs))
    a, b = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    golden = (np.sqrt(5) - 1) / 2
    for _ in range(60):
        c1, c2 = b - golden * (b - a), a + golden * (b - a)
        if cost(c1) < cost(c2):
            b = c2
        else:
            a = c1
    d = 0.5 * (a + b)
    return float(grid[best]) if costs[best] < cost(d) else float(d)


def fit_log_law(z, u, *, friction_velocity=None, band=None, max_displacement=None,
                kappa=KARMAN) -> LogLawFit:
    """Fit ks, d (and u* if ``friction_velocity`` is None) to a profile u(z).

    z: heights above the bed (m); u: streamwise velocity (m/s). ``band`` = (z_min, z_max)
    restricts the fit to those heights (default: all points). d is searched in
    [0, min(max_displacement, 0.99 z_min)] (``DISPLACEMENT_SEARCH``).
    """
    z, u = np.asarray(z, float), np.asarray(u, float)
    if band is not None:
        keep = (z >= band[0]) & (z <= band[1])
        z, u = z[keep], u[keep]
    if len(z) < 3:
        raise ValueError(f"the fitting band holds {len(z)} points; at least 3 are needed")
    upper = DISPLACEMENT_SEARCH * z.min()
    if max_displacement is not None:
        upper = min(upper, max_displacement)
    d = _search_displacement(z, u, upper, friction_velocity, kappa)
    ks, u_star, res = _loglaw_for_displacement(z, u, d, friction_velocity, kappa)
    total = np.sum((u - u.mean()) ** 2)
    return LogLawFit(float(ks), float(d), float(u_star),
                     float(1.0 - np.sum(res**2) / total) if total > 0 else float("nan"),
                     float(np.sqrt(np.mean(res**2))), int(len(z)))


def fit_parabola(z, u, band=None) -> ParabolaFit:
    """Least-squares parabola u = a + b z + c z^2 over the band."""
    z, u = np.asarray(z, float), np.asarray(u, float)
    if band is not None:
        keep = (z >= band[0]) & (z <= band[1])
        z, u = z[keep], u[keep]
    c, b, a = np.polyfit(z, u, 2)
    res = u - (a + b * z + c * z**2)
    total = np.sum((u - u.mean()) ** 2)
    return ParabolaFit((float(a), float(b), float(c)),
                       float(1.0 - np.sum(res**2) / total) if total > 0 else float("nan"),
                       float(np.sqrt(np.mean(res**2))))
