"""The atlas's grid: its points (depth, slope, e, s), their members (start x replica) and
the batches they run in, with every check of the grid against the cell made before any work.

A point is one row layout at one bed slope and depth. Its members are each start (uniform
initial velocity, ``AtlasSettings.starts``) times ``calibration.replicas`` seeded replicas
(``calibration.ensemble.perturb``). All the layouts of one depth run in one layout cell
(``geometry.cell``) whose length is geometry.length and whose row slots are those of the
smallest spacing: a spacing s = L / k uses k of them and parks the others below the bed
(``geometry.cell.fits_cell``), so every member of a depth shares one compiled chunk.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

from ..atlas_settings import AtlasSettings
from ..config import ConfigError
from ..geometry.roughness import PRESETS, row_count


class Point(NamedTuple):
    """One grid point (SI units): flow depth H (m), bed slope S, row elevation e (m) and
    spacing s (m)."""

    depth: float
    slope: float
    elevation: float
    spacing: float


class AtlasMember(NamedTuple):
    """One member of the atlas: its point (index into the grid's points), its start (index
    into the point's starts) and initial velocity (m/s), and its replica number."""

    point: int
    start: int
    velocity: float
    replica: int


def points_of(settings: AtlasSettings) -> list[Point]:
    """Every (depth, slope, e, s) of the grid, depth slowest, spacing fastest."""
    return [Point(h, slope, e, s) for h in settings.depth for slope in settings.slope
            for e in settings.elevation for s in settings.spacing]


def members_of(settings: AtlasSettings, points: list[Point], replicas: int) -> list[AtlasMember]:
    """Each point's starts x replicas, in point order."""
    return [AtlasMember(k, j, v, r) for k, p in enumerate(points)
            for j, v in enumerate(settings.starts(p.slope, p.depth)) for r in range(replicas)]


def batches_of(members: list[AtlasMember], points: list[Point], size: int) -> list[list[int]]:
    """The members' indices in batches of at most ``size``, one depth per batch (a depth is
    its own cell), in member order: the same list for the same grid, so that a resumed
    atlas runs the batches it had not finished exactly as the first run would have."""
    batches, current, depth = [], [], None
    for k, m in enumerate(members):
        h = points[m.point].depth
        if current and (len(current) == size or h != depth):
            batches.append(current)
            current = []
        current.append(k)
        depth = h
    if current:
        batches.append(current)
    return batches


def cell_config(cfg: dict, settings: AtlasSettings, depth: float) -> dict:
    """The config of the cell of ``depth``: rows of the grid's smallest spacing (the most row
    slots), at the config's elevation held inside the grid's range (the fluid is placed for
    it; every member's rows rise from the bed over the ramp)."""
    out = copy.deepcopy(cfg)
    geo = out["geometry"]
    own = (geo["roughness_elevation"] if geo["roughness"] == "custom" else
           PRESETS[geo["roughness"]][0] if geo["roughness"] in PRESETS else None)
    elevation = min(settings.elevation) if own is None else own
    geo.update(depth=float(depth), roughness="custom", roughness_spacing=min(settings.spacing),
               roughness_elevation=min(max(elevation, min(settings.elevation)),
                                       max(settings.elevation)))
    return out


def check_grid(cfg: dict, settings: AtlasSettings) -> None:
    """Refuse a grid the cell cannot hold (``ConfigError`` naming the key): a channel with
    evenly spaced rows is needed; each spacing divides geometry.length into a whole number
    of rows and is at least the boundary spacing; each elevation is below half of the
    shallowest depth."""
    case, geo = cfg["case"], cfg["geometry"]
    if case["geometry"] != "channel" or "roughness" not in geo:
        raise ConfigError("case.geometry", case["geometry"], "an atlas needs a channel")
    length = geo["length"]
    h_c = case["boundary_spacing"] or 0.5 * case["spacing"]
    for s in settings.spacing:
        try:
            row_count(s, length)
        except ValueError:
            divisors = ", ".join(f"{length / k:.4g}" for k in range(1, 9))
            raise ConfigError("atlas.spacing", list(settings.spacing),
                              f"spacings that divide geometry.length = {length:g} m into a "
                              f"whole number of rows (L / k: {divisors}, ... m)") from None
        if s < h_c - 1e-12:
            raise ConfigError("atlas.spacing", list(settings.spacing),
                              f"spacings >= the boundary spacing {h_c:g} m")
    shallowest = min(settings.depth)
    if max(settings.elevation) > 0.5 * shallowest:
        raise ConfigError("atlas.elevation", list(settings.elevation),
                          f"elevations <= half the shallowest depth ({0.5 * shallowest:g} m)")
