"""Where a calibration starts from an atlas (``sphks calibrate CONFIG --start-from
ATLAS.h5``): the layout, bounds and first gradient, as config overrides.

From the atlas's lookup (``analysis.atlas_map``) at the calibration's depth and slope: the
candidate layout of the target n (preferring one at a spacing of the atlas's grid, which
divides the cell), the bounds kept inside the run of one-flow grid points around it (and,
for s, inside the layout cell's stretch range 0.75-1.5 s0), and the interpolant's dn/de
and dn/ds as the loop's first gradient (``calibration.initial_gradient``) instead of a
first central difference. The overrides are appended to the calibration's own, so its
report records them and a resumed calibration starts alike.
"""

from __future__ import annotations

import math

from ..analysis.atlas_map import AtlasMap
from ..config import ConfigError, loads
from ..io.atlas_file import read_finished_atlas

SAME_CELL = ("case", "model", "physics")   # the sections an atlas and its calibration share
STRETCH = (0.75, 1.5)                       # the layout cell's spacing range around s0


class OutsideAtlas(ConfigError):
    """The target lies outside the atlas's one-flow range at the calibration's depth and
    slope (``sphks calibrate`` exits 4 with the range)."""


def _same_cell(path: str, atlas_cfg: dict, cfg: dict) -> None:
    for section in SAME_CELL:
        for key, value in cfg[section].items():
            if atlas_cfg[section].get(key) != value:
                raise ConfigError("--start-from", path, f"an atlas of another cell: its "
                                  f"{section}.{key} = {atlas_cfg[section].get(key)!r}, this "
                                  f"config's {value!r}")


def _axis_value(values, value: float, tolerance: float = 1e-6) -> bool:
    return any(math.isclose(v, value, rel_tol=tolerance) for v in values)


def atlas_start(path: str, cfg: dict, target_n: float, several: bool) -> tuple[list, list]:
    """(overrides, log lines) that start the calibration of ``cfg`` at ``target_n`` from
    the atlas ``path``; ``BadFile`` for a file that is no finished atlas, ``ConfigError``
    for an atlas of another cell, depth or slope, ``OutsideAtlas`` when no one-flow layout
    of the atlas meets the target."""
    data = read_finished_atlas(path)
    if several:
        raise ConfigError("--start-from", path, "one depth and slope (a calibration of "
                          "several conditions starts from its config's layout)")
    _same_cell(path, loads(data["config"], data["overrides"], source=path), cfg)
    atlas = AtlasMap(data["points"])
    geo = cfg["geometry"]
    depth, slope = float(geo["depth"]), float(geo["slope"])
    if not _axis_value(atlas.depths, depth):
        raise ConfigError("--start-from", path, f"an atlas of the depths "
                          f"{[float(h) for h in atlas.depths]} m; geometry.depth = {depth:g}")
    try:
        sheet = atlas.sheet(depth, slope)
    except ValueError as err:
        raise ConfigError("--start-from", path, f"{err} (geometry.slope)") from None
    found = atlas.candidates(target_n, slope=slope, depth=depth)
    if not found:
        low, high = atlas.reachable(depth, slope)
        span = "none" if math.isnan(low) else f"{low:.4f} - {high:.4f}"
        raise OutsideAtlas("--start-from", path, f"no one-flow layout of the atlas meets "
                           f"target n = {target_n:g} at H = {depth:g} m, S = {slope:g}; its "
                           f"n with one flow there: {span}")
    on_grid = [c for c in found if _axis_value(atlas.spacings, c.spacing)]
    start = (on_grid or found)[0]
    e0, s0 = start.elevation, start.spacing
    (e_lo, e_hi), (s_lo, s_hi) = atlas.region(sheet, e0, s0)
    s_lo, s_hi = max(s_lo, STRETCH[0] * s0), min(s_hi, STRETCH[1] * s0)
    moved = [p for p, (lo, hi) in (("elevation", (e_lo, e_hi)), ("spacing", (s_lo, s_hi)))
             if hi > lo]
    if not moved:
        raise OutsideAtlas("--start-from", path, f"the layout e = {e0 * 1e3:.3g} mm, s = "
                           f"{s0 * 1e3:.3g} mm meets the target on its own, with no one-flow "
                           "neighbour to move towards: run it (sphks run) or refine the atlas")
    gradient = atlas.gradient(sheet, e0, s0)
    rows = max(1, round(float(geo["length"]) / s0))
    overrides = ["geometry.roughness=\"custom\"", f"geometry.roughness_elevation={e0!r}",
                 f"geometry.roughness_spacing={s0!r}", f"geometry.length={rows * s0!r}",
                 "calibration.control=\"rows\"",
                 f"calibration.optimise={moved!r}".replace("'", '"')]
    if "elevation" in moved:
        overrides.append(f"calibration.elevation_bounds={[e_lo, e_hi]!r}")
    if "spacing" in moved:
        overrides.append(f"calibration.spacing_bounds={[s_lo, s_hi]!r}")
    bounds = ", ".join(f"{p} in [{lo * 1e3:.4g}, {hi * 1e3:.4g}] mm" for p, lo, hi in
                       (("e", e_lo, e_hi), ("s", s_lo, s_hi)) if hi > lo)
    lines = [f"start from {path}: e = {e0 * 1e3:.4g} mm, s = {s0 * 1e3:.4g} mm ({rows} rows "
             f"in {rows * s0:.4g} m), its interpolated n = {start.manning_n:.4f} +- "
             f"{start.half_width:.4f}; bounds inside the one-flow region: {bounds}"]
    if all(math.isfinite(gradient[p]) for p in moved):
        full = [gradient["elevation"] if "elevation" in moved else 0.0,
                gradient["spacing"] if "spacing" in moved else 0.0]
        overrides.append(f"calibration.initial_gradient={full!r}")
        lines.append("first gradient from the atlas: " + ", ".join(
            f"dn/d{p[0]} = {gradient[p]:.4g} /m" for p in moved))
    return overrides, lines
