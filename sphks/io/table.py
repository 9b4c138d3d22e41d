"""CSV tables (``sphks analyze``'s RUN.csv, ``sphks sweep``'s STEM.csv, a layout's particles)
and their units.

The header carries each column's unit in brackets, ``manning_n [s/m^(1/3)]``,
``bulk_velocity [m/s]``, ``froude [-]`` (dimensionless); a column of words or flags
(``profile_shape``, ``steady``) has none. ``read_csv`` gives the names without the units.
"""

from __future__ import annotations

import csv
import io
import re

from ..geometry.common import SWEPT_PHYSICS, PhysicsOptions
from ..parameters import declarations
from .atomic import write_text

# the unit of each numeric column, SI (the channel table, the sweep's member columns, the
# cavity columns); an interval column ``KEY_fit_low``, ``KEY_blocks_high`` ... has KEY's.
# The swept physical parameters' units are their declarations' (``PhysicsOptions``).
M, DIMENSIONLESS = "m", "-"
UNITS = {
    **{name: declarations(PhysicsOptions)[name].unit for name in SWEPT_PHYSICS},
    "slope": DIMENSIONLESS, "elevation": M, "spacing": M, "initial_velocity": "m/s",
    "depth": M, "bed_offset": M, "volume_depth": M, "dilation": DIMENSIONLESS,
    "hydraulic_radius": M, "bulk_velocity": "m/s",
    "unit_discharge": "m^2/s", "discharge": "m^3/s", "froude": DIMENSIONLESS,
    "friction_velocity": "m/s", "bed_shear_stress": "Pa", "wall_law_shear_stress": "Pa",
    "rows_and_repulsion_shear_stress": "Pa", "energy_slope": DIMENSIONLESS,
    "bed_slope": DIMENSIONLESS, "manning_n": "s/m^(1/3)", "manning_n_volume": "s/m^(1/3)",
    "manning_n_surface": "s/m^(1/3)", "ks_fit": M, "zero_plane_displacement": M,
    "ks_loglaw_from_n": M, "ks_strickler_from_n": M, "ks_plus": DIMENSIONLESS,
    "laminar_viscosity": "m^2/s", "loglaw_r_squared": DIMENSIONLESS, "loglaw_rms": "m/s",
    "parabola_r_squared": DIMENSIONLESS, "parabola_rms": "m/s",
    "loglaw_aic": DIMENSIONLESS, "parabola_aic": DIMENSIONLESS,
    "velocity_drift": DIMENSIONLESS, "energy_drift": DIMENSIONLESS, "window": "s",
    "cavity_residence_time": "s", "cavity_exchange_rate": "1/s",
    "cavity_exchanges": DIMENSIONLESS, "cavity_replaced_fraction": DIMENSIONLESS,
    "cavity_mean_count": DIMENSIONLESS, "cavity_exits": DIMENSIONLESS, "cavity_window": "s",
    "cavity_top": M,
    # the atlas's members and points (sphks atlas)
    "depth_nominal": M, "friction_n": "s/m^(1/3)", "manning_error": DIMENSIONLESS,
    "friction_error": DIMENSIONLESS, "bed_shear": "Pa", "simulated": "s",
    "elevation_over_range": DIMENSIONLESS, "spacing_over_elevation": DIMENSIONLESS,
    "elevation_over_fluid_spacing": DIMENSIONLESS, "members": DIMENSIONLESS,
    "manning_half_width": "s/m^(1/3)", "friction_half_width": "s/m^(1/3)",
    "start_velocities": "m/s", "start_n": "s/m^(1/3)", "start_half_width": "s/m^(1/3)",
    "hysteresis": DIMENSIONLESS,
    "x": M, "y": M, "z": M,   # particle positions (a layout's row particles, io.transfer)
}
_INTERVAL = re.compile(r"^(.*)_(fit|blocks)_(low|high)$")
_HEADED = re.compile(r"^(.*?) \[[^\]]*\]$")


def unit_of(column: str) -> str | None:
    """The unit of ``column`` ("-": dimensionless), or None (words, flags, notes)."""
    if column in UNITS:
        return UNITS[column]
    interval = _INTERVAL.match(column)
    return UNITS.get(interval.group(1)) if interval else None


def headed(column: str) -> str:
    """``column`` as the CSV header names it: ``manning_n [s/m^(1/3)]``."""
    unit = unit_of(column)
    return column if unit is None else f"{column} [{unit}]"


def bare(header: str) -> str:
    """A header's column name without its unit: ``manning_n [s/m^(1/3)]`` -> manning_n."""
    match = _HEADED.match(header)
    return match.group(1) if match else header


def write_csv(path: str, columns, rows) -> None:
    """A header of ``columns`` with their units (``headed``) and one line per row (a dict
    or a sequence), atomically."""
    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer)
    writer.writerow([headed(c) for c in columns])
    for row in rows:
        writer.writerow([row[k] for k in columns] if isinstance(row, dict) else row)
    write_text(path, buffer.getvalue())


def read_csv(path: str) -> list[dict]:
    """The rows of a CSV written by ``write_csv`` (or one without units) as dicts keyed by
    the bare column names, the values as text."""
    with open(path, newline="") as f:
        reader = csv.reader(f)
        names = [bare(h) for h in next(reader)]
        return [dict(zip(names, row)) for row in reader]
