"""Confidence intervals on fitted numbers, two ways.

**From the fit**: the log law u = (u*/kappa) ln((z - d)/ks) + 8.5 u* linearised at the
least-squares solution; the parameters (ln ks, d and, if fitted, u*) get the covariance
s^2 (J^T J)^-1, s^2 = RSS / (n - k), and Student-t intervals with n - k degrees of
freedom; ks's interval is exp of ln ks's (ks is positive and its error multiplicative).
It assumes independent residuals of one size: it measures the scatter of the profile
about the fitted shape, not the time-averaging error.

**From the time blocks** (batch means): the averaging window cut into consecutive
blocks, every number measured on each block; the interval is the full-window estimate
+- t(B - 1) s_B / sqrt(B), s_B the blocks' standard deviation (of ln ks for ks). It
measures how much the number moves over the window (turbulence, sloshing, drift) and
needs blocks longer than the flow's correlation time.

Both are at ``LEVEL`` (95 %) by default.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import stats  # a dependency of jax

from ..hydraulic_laws import KARMAN, LOG_LAW_CONSTANT
from .loglaw import LogLawFit

LEVEL = 0.95


class Interval(NamedTuple):
    """[low, high] (the number's unit) at confidence ``level``."""

    low: float
    high: float
    level: float

    def covers(self, value: float) -> bool:
        return bool(self.low <= value <= self.high)


def student_t(level: float, dof: int) -> float:
    """The two-sided Student-t quantile t such that P(|T| <= t) = level with dof degrees
    of freedom."""
    return float(stats.t.ppf(0.5 + 0.5 * level, dof))


def loglaw_fit_intervals(z, u, fit: LogLawFit, *, friction_velocity_fitted: bool,
                         level: float = LEVEL, kappa: float = KARMAN) -> dict:
    """Intervals {"ks", "zero_plane_displacement"[, "friction_velocity"]} from the fit.

    z, u: the band's heights (m) and velocities (m/s) that ``fit`` was made on.
    Empty when the fit is degenerate (k >= n points, ks or u* not positive, or a
    singular J^T J).
    """
    z, u = np.asarray(z, float), np.asarray(u, float)
    ks, d, u_star = fit.ks, fit.displacement, fit.friction_velocity
    k = 3 if friction_velocity_fitted else 2
    if len(z) <= k or not (ks > 0 and u_star > 0 and np.all(z > d)):
        return {}
    log_height = np.log((z - d) / ks)
    columns = [np.full_like(z, -u_star / kappa), -u_star / (kappa * (z - d))]
    if friction_velocity_fitted:
        columns.append(log_height / kappa + LOG_LAW_CONSTANT)
    jacobian = np.stack(columns, axis=1)
    residual = u - (u_star / kappa * log_height + LOG_LAW_CONSTANT * u_star)
    s2 = float(residual @ residual) / (len(z) - k)
    try:
        covariance = s2 * np.linalg.inv(jacobian.T @ jacobian)
    except np.linalg.LinAlgError:
        return {}
    t = student_t(level, len(z) - k)
    se = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    out = {"ks": Interval(float(ks * np.exp(-t * se[0])), float(ks * np.exp(t * se[0])), level),
           "zero_plane_displacement": Interval(float(d - t * se[1]), float(d + t * se[1]),
                                               level)}
    if friction_velocity_fitted:
        out["friction_velocity"] = Interval(float(u_star - t * se[2]),
                                            float(u_star + t * se[2]), level)
    return out


def block_interval(estimate: float, block_values, *, level: float = LEVEL,
                   logarithmic: bool = False) -> Interval | None:
    """The batch-means interval of ``estimate`` from its values on B >= 2 time blocks
    (module docstring); ``logarithmic``: for a positive number with a multiplicative
    error (ks), built on its logarithm. None when fewer than 2 blocks are finite (and
    positive, if logarithmic)."""
    values = np.asarray(block_values, float)
    values = values[np.isfinite(values) & ((values > 0) if logarithmic else True)]
    if len(values) < 2 or not np.isfinite(estimate) or (logarithmic and estimate <= 0):
        return None
    t = student_t(level, len(values) - 1)
    if logarithmic:
        half = t * np.std(np.log(values), ddof=1) / np.sqrt(len(values))
        return Interval(float(estimate * np.exp(-half)), float(estimate * np.exp(half)), level)
    half = t * np.std(values, ddof=1) / np.sqrt(len(values))
    return Interval(float(estimate - half), float(estimate + half), level)
