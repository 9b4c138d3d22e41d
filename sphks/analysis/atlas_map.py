"""A finished atlas read as a map: n over the (e, s) grid of each depth and slope, where the
rows give one flow, and the layouts that meet a target n (``sphks atlas ATLAS.h5
--target-n N``; the calibrator's ``--start-from``).

The interpolant is piecewise linear on the grid: along e linear, along s linear in ln s
(rib roughness changes with the ratio s / e), inside a grid cell bilinear in (e, ln s). It
is used only between one-flow points: a grid edge whose two ends are one flow and whose n
bracket the target gives one candidate layout on that edge; a slope between two of the
atlas's slopes takes each point's n linearly in ln S, one flow where both slopes' are.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..hydraulic_laws import n_from_ks_loglaw

ONE_FLOW = "one flow"


class Candidate(NamedTuple):
    """A layout whose interpolated n meets the target (SI units): e and s (m), its n and
    the 95 % half-width interpolated alike, the grid edge it lies on ((e, s) of its ends),
    and the depth and slope."""

    elevation: float
    spacing: float
    manning_n: float
    half_width: float
    edge: tuple
    depth: float
    slope: float


class Sheet(NamedTuple):
    """One depth and slope of the atlas: the grid axes (m), n and its half-width on the
    grid (E x S, NaN where absent) and where it is one flow (bool, E x S)."""

    depth: float
    slope: float
    elevations: np.ndarray
    spacings: np.ndarray
    n: np.ndarray
    half_width: np.ndarray
    one: np.ndarray


class AtlasMap:
    """The points of an atlas (its /points table: column -> values) as sheets."""

    def __init__(self, points: dict):
        self.points = {k: np.asarray(v) for k, v in points.items()}
        self.elevations = np.unique(self.points["elevation"].astype(float))
        self.spacings = np.unique(self.points["spacing"].astype(float))
        self.slopes = np.unique(self.points["slope"].astype(float))
        self.depths = np.unique(self.points["depth_nominal"].astype(float))

    def _exact(self, depth: float, slope: float) -> Sheet:
        shape = (len(self.elevations), len(self.spacings))
        n, hw, one = np.full(shape, np.nan), np.full(shape, np.nan), np.zeros(shape, bool)
        p = self.points
        pick = np.isclose(p["depth_nominal"].astype(float), depth) & np.isclose(
            p["slope"].astype(float), slope)
        for k in np.flatnonzero(pick):
            i = int(np.argmin(abs(self.elevations - float(p["elevation"][k]))))
            j = int(np.argmin(abs(self.spacings - float(p["spacing"][k]))))
            n[i, j], hw[i, j] = float(p["manning_n"][k]), float(p["manning_half_width"][k])
            one[i, j] = str(p["flow_state"][k]) == ONE_FLOW
        return Sheet(depth, slope, self.elevations, self.spacings, n, hw, one)

    def sheet(self, depth: float, slope: float) -> Sheet:
        """The sheet at ``depth`` (one of the atlas's) and ``slope`` (one of the atlas's or
        between two: linear in ln S); ValueError outside the atlas's slopes."""
        lo, hi = float(self.slopes[0]), float(self.slopes[-1])
        if not lo * (1 - 1e-9) <= slope <= hi * (1 + 1e-9):
            raise ValueError(f"slope {slope:g} outside the atlas's slopes [{lo:g}, {hi:g}]")
        exact = np.flatnonzero(np.isclose(self.slopes, slope, rtol=1e-9))
        if exact.size:
            return self._exact(depth, float(self.slopes[exact[0]]))
        k = int(np.searchsorted(self.slopes, slope))
        a, b = self._exact(depth, float(self.slopes[k - 1])), self._exact(depth, float(self.slopes[k]))
        w = math.log(slope / a.slope) / math.log(b.slope / a.slope)
        return Sheet(depth, slope, a.elevations, a.spacings, (1 - w) * a.n + w * b.n,
                     (1 - w) * a.half_width + w * b.half_width, a.one & b.one)

    def candidates(self, target_n: float | None = None, *, slope: float | None = None,
                   depth: float | None = None, target_ks: float | None = None) -> list[Candidate]:
        """The layouts on one-flow grid edges whose interpolated n equals the target (or the
        eq. 7 n of ``target_ks`` at each depth), nearest the grid's one-flow points first
        (smallest half-width); every slope and depth of the atlas unless given."""
        out, targets = [], {}
        for h in ([depth] if depth is not None else self.depths):
            target = n_from_ks_loglaw(target_ks, h) if target_ks is not None else target_n
            for s in ([slope] if slope is not None else self.slopes):
                targets[(float(h), float(s))] = float(target)
                out += _edge_hits(self.sheet(float(h), float(s)), float(target))
        # the layouts whose interpolated n is the target first (a grid point is a candidate
        # when the target lies within its interval, which can be wide), then the narrowest
        return sorted(out, key=lambda c: (abs(c.manning_n - targets[(c.depth, c.slope)])
                                          / targets[(c.depth, c.slope)],
                                          c.half_width / c.manning_n if c.manning_n else 1.0))

    def reachable(self, depth: float, slope: float) -> tuple[float, float]:
        """(lowest, highest) n of the one-flow points of a sheet (NaN, NaN: none)."""
        sheet = self.sheet(depth, slope)
        n = sheet.n[sheet.one]
        return (float(n.min()), float(n.max())) if n.size else (math.nan, math.nan)

    def region(self, sheet: Sheet, elevation: float, spacing: float) -> tuple:
        """((e_lo, e_hi), (s_lo, s_hi)), m: the largest run of one-flow grid points along e
        at the spacing nearest ``spacing`` around ``elevation``, and along s at the
        elevation nearest ``elevation`` around ``spacing`` (the bounds a calibration
        started from the atlas keeps inside the one-flow region)."""
        i = int(np.argmin(abs(sheet.elevations - elevation)))
        j = int(np.argmin(abs(np.log(sheet.spacings) - math.log(spacing))))
        return (_run(sheet.elevations, sheet.one[:, j], elevation),
                _run(sheet.spacings, sheet.one[i, :], spacing))

    def gradient(self, sheet: Sheet, elevation: float, spacing: float) -> dict:
        """dn/de and dn/ds (1/m) of the interpolant at (e, s): along e on the grid line of
        the spacing nearest s (in ln s), between the two grid elevations around e; along s
        (linear in ln s) on the line of the elevation nearest e, between the two spacings
        around s. NaN for an axis whose two grid points are not both one flow (the
        calibrator then measures that derivative)."""
        e, s = sheet.elevations, sheet.spacings
        near_e = int(np.argmin(abs(e - elevation)))
        near_s = int(np.argmin(abs(np.log(s) - math.log(spacing))))
        out = {"elevation": math.nan, "spacing": math.nan}
        if len(e) > 1:
            i = int(np.clip(np.searchsorted(e, elevation, side="right") - 1, 0, len(e) - 2))
            j = near_s
            if sheet.one[i, j] and sheet.one[i + 1, j]:
                out["elevation"] = float((sheet.n[i + 1, j] - sheet.n[i, j]) / (e[i + 1] - e[i]))
        if len(s) > 1:
            j = int(np.clip(np.searchsorted(s, spacing, side="right") - 1, 0, len(s) - 2))
            i = near_e
            if sheet.one[i, j] and sheet.one[i, j + 1]:
                d_ln_s = math.log(s[j + 1] / s[j])
                out["spacing"] = float((sheet.n[i, j + 1] - sheet.n[i, j]) / d_ln_s / spacing)
        return out


def _run(axis: np.ndarray, one: np.ndarray, value: float) -> tuple[float, float]:
    """The extent of the run of True in ``one`` that holds the grid value nearest ``value``
    ((NaN, NaN) when that value is not one flow)."""
    k = int(np.argmin(abs(axis - value)))
    if not one[k]:
        return (math.nan, math.nan)
    lo = hi = k
    while lo > 0 and one[lo - 1]:
        lo -= 1
    while hi < len(axis) - 1 and one[hi + 1]:
        hi += 1
    return float(axis[lo]), float(axis[hi])


def _edge_hits(sheet: Sheet, target: float) -> list[Candidate]:
    """The candidates of one sheet: one per one-flow edge whose ends' n bracket ``target``
    (a grid point within its interval of the target is its own candidate)."""
    e, s, n, hw, one = sheet.elevations, sheet.spacings, sheet.n, sheet.half_width, sheet.one
    found = []
    for i in range(len(e)):
        for j in range(len(s)):
            if one[i, j] and abs(n[i, j] - target) <= hw[i, j]:
                found.append(Candidate(float(e[i]), float(s[j]), float(n[i, j]),
                                       float(hw[i, j]), ((e[i], s[j]),) * 2, sheet.depth,
                                       sheet.slope))
    edges = [((i, j), (i + 1, j)) for i in range(len(e) - 1) for j in range(len(s))] + \
        [((i, j), (i, j + 1)) for i in range(len(e)) for j in range(len(s) - 1)]
    for a, b in edges:
        if not (one[a] and one[b]) or (n[a] - target) * (n[b] - target) > 0 or n[a] == n[b]:
            continue
        w = (target - n[a]) / (n[b] - n[a])
        if w in (0.0, 1.0):
            continue   # a grid point's own hit (above)
        if a[0] != b[0]:   # along e
            elevation, spacing = e[a[0]] + w * (e[b[0]] - e[a[0]]), s[a[1]]
        else:              # along s, linear in ln s
            elevation = e[a[0]]
            spacing = float(np.exp(np.log(s[a[1]]) + w * np.log(s[b[1]] / s[a[1]])))
        found.append(Candidate(float(elevation), float(spacing), float(target),
                               float((1 - w) * hw[a] + w * hw[b]),
                               ((float(e[a[0]]), float(s[a[1]])), (float(e[b[0]]), float(s[b[1]]))),
                               sheet.depth, sheet.slope))
    return found
