"""The transfer block and the layout's particle file: what another SPH code needs to carry a
calibrated layout (or a log-law wall's k_s) over.

A calibrated e and s give the target n only together with everything else the cell ran
with: the particle spacings and smoothing length, the wall law and its parameters, the
viscosity and turbulence closure, c0 and the rest density, and the depth and slope.
``transfer_block`` collects these from a built channel case (``config.build_case``) and
a layout as plain data (SI units, ``UNITS``; e and s also in units of h_f and r0), with
what a row is in 2D and 3D and how far n moved when h_f was halved (``RESOLUTION``).
``transfer_text`` prints it; ``layout_rows`` and ``write_layout_csv`` give one periodic
cell's row particles, placed by the channel builder's own functions
(``geometry.roughness.rows_of``, ``roughness_particles``), for another code's boundary
file.
"""

from __future__ import annotations

import json
import os

import jax
import numpy as np

from ..case import Case
from ..geometry.channel import ChannelInfo
from ..geometry.common import NO_SLIP_LAYERS
from ..geometry.roughness import RoughnessLayout, roughness_particles, row_count, rows_of
from ..hydraulic_laws import KARMAN
from ..physics.eos import GAMMA
from ..physics.wall_models import log_law
from .checks import BadFile
from .table import write_csv

LOG_LAW_WALL = "lennard_jones+log_law"
LENNARD_JONES = ("lennard_jones", LOG_LAW_WALL)

# Measured in the study's 2D cell (S = 0.01, H = 0.3 m) when h_f was halved, by date.
RESOLUTION = {
    "rows": "n is not converged in the particle spacing: the study's R4 rows (S = 0.01, "
            "SPS) gave n = 0.026 at h_f = 0.02 m and 0.015 at h_f = 0.01 m, -42 % (the "
            "table's 0.0258 and 0.0146, the finer flow still accelerating; with the "
            "layer-mean mixing length 0.0557 and 0.0385, -31 %), 2026-12-15 (71db573, "
            "experiments/README.md, 'Resolution'). Calibrated rows give the target n at "
            "this h_f only: another code at another spacing must recalibrate them",
    "log_law_wall": "the log-law wall's n moved -0.7 % when h_f was halved (study cell, "
                    "k_s = 0.5 mm, mixing length, n_f 0.01223 at h_f = 0.02 m and 0.01215 "
                    "at 0.01 m over t = 1-2 s; -1.0 % at k_s = 3 mm), 2026-12-21 "
                    "(docs/wall_shear.md): its k_s carries over between spacings far better "
                    "than the rows do",
}

M, DIMENSIONLESS = "m", "-"
UNITS = {
    "fluid_spacing": M, "boundary_spacing": M, "smoothing_length": M,
    "smoothing_ratio": DIMENSIONLESS, "time_step": "s",
    "length": M, "breadth": M, "elevation": M, "spacing": M,
    "elevation_per_fluid_spacing": DIMENSIONLESS, "spacing_per_fluid_spacing": DIMENSIONLESS,
    "elevation_per_wall_range": DIMENSIONLESS, "spacing_per_wall_range": DIMENSIONLESS,
    "rows_per_cell": DIMENSIONLESS, "particles_per_row": DIMENSIONLESS,
    "strength": "m^2/s^2", "range": M, "p1": DIMENSIONLESS, "p2": DIMENSIONLESS,
    "roughness": M, "kappa": DIMENSIONLESS, "smooth_E": DIMENSIONLESS,
    "roughness_per_z0": DIMENSIONLESS, "log_min": DIMENSIONLESS,
    "height_min_per_h": DIMENSIONLESS, "layers": DIMENSIONLESS,
    "rest_density": "kg/m^3", "sound_speed": "m/s", "tait_gamma": DIMENSIONLESS,
    "alpha": DIMENSIONLESS, "kinematic_viscosity": "m^2/s", "delta": DIMENSIONLESS,
    "smagorinsky": DIMENSIONLESS, "blin": DIMENSIONLESS, "filter_width": M,
    "mixing_length_cap": M, "mixing_length_origin": M,
    "depth": M, "slope": DIMENSIONLESS, "target_n": "s/m^(1/3)",
}
CSV_COLUMNS = {2: ("x", "z", "row"), 3: ("x", "y", "z", "row")}
COORDINATE_DIGITS = 12   # significant digits of the CSV's coordinates (placed in float64)


def _value(x, digits: int) -> float:
    """``x`` as a float of ``digits`` significant digits (7: a float32 case's values)."""
    return float(f"{float(x):.{digits}g}")


def transfer_block(case: Case, layout: RoughnessLayout | None = None, *,
                   wall_roughness: float | None = None, conditions=None) -> dict:
    """The transfer block of the channel ``case`` with the rows of ``layout`` (e, s in m;
    ``rows`` the rows in the cell, None: the case's row count, its cell stretched to
    s; default the rows the case was built with; spacing 0 or e = 0: no raised rows,
    ``rows`` None in the block), the log-law wall's k_s ``wall_roughness`` (m, default the
    case's), and ``conditions``, a list of {"depth", "slope"[, "target_n"]} (default the
    case's depth and slope). Plain data, SI units (``UNITS``); a float32 case's numbers
    to 7 significant digits."""
    info = case.info
    if not isinstance(info, ChannelInfo):
        raise ValueError("a transfer block needs a channel case")
    digits = 7 if case.dtype == np.float32 else 15
    p, model = case.params, case.model
    v = lambda x: _value(x, digits)  # noqa: E731
    r0 = v(p.wall_range) if model.repulsive_wall else None
    rows = _rows(info, layout, r0, v)
    block = dict(
        dimension=model.dimension,
        resolution=dict(fluid_spacing=v(info.spacing), boundary_spacing=v(info.boundary_spacing),
                        smoothing_length=v(p.smoothing_length),
                        smoothing_ratio=v(float(p.smoothing_length) / float(info.spacing)),
                        kernel=model.kernel, time_step=v(p.dt)),
        # a calibrated spacing that stretched the cell: its rows_per_cell rows s apart
        cell=dict(length=v(rows["rows_per_cell"] * rows["spacing"]) if rows else v(info.length),
                  breadth=v(info.breadth) if model.dimension == 3 else None,
                  periodic="x (along the flow)", bed="z = 0, the rows on it; "
                  + ("side walls at y = 0 and y = breadth, without rows"
                     if model.dimension == 3 else "a 2D vertical slice")),
        rows=rows,
        wall=_wall(case, wall_roughness, v),
        fluid=dict(rest_density=v(p.rest_density), sound_speed=v(p.sound_speed),
                   equation_of_state=f"Tait, gamma = {GAMMA}", tait_gamma=GAMMA,
                   viscosity=model.viscosity, alpha=v(p.alpha),
                   kinematic_viscosity=v(p.kinematic_viscosity),
                   density_scheme=model.density_scheme,
                   density_diffusion=model.density_diffusion, delta=v(p.delta)),
        turbulence=_turbulence(case, v),
        conditions=[dict(c) for c in conditions] if conditions is not None else
        [dict(depth=v(info.depth), slope=v(info.slope))],
    )
    block["resolution_caveat"] = [RESOLUTION[k] for k, present in (
        ("rows", block["rows"] is not None), ("log_law_wall", model.wall == LOG_LAW_WALL))
        if present]
    return block


def _rows(info: ChannelInfo, layout, r0, v) -> dict | None:
    """The rows' part of the block (None: no raised rows)."""
    layout = info.layout if layout is None and info.layout is not None else layout
    if layout is None or float(layout.spacing) == 0.0 or float(layout.elevation) <= 0.0:
        return None
    e, s = v(layout.elevation), v(layout.spacing)
    rows = (layout.rows if layout.rows is not None else
            info.layout.rows if info.layout is not None else row_count(s, info.length))
    h_f, h_c = float(info.spacing), float(info.boundary_spacing)
    three_d = info.breadth > 0.0
    across = int(round(info.breadth / h_c)) if three_d else 1
    return dict(
        elevation=e, spacing=s,
        elevation_per_fluid_spacing=v(e / h_f), spacing_per_fluid_spacing=v(s / h_f),
        elevation_per_wall_range=v(e / r0) if r0 else None,
        spacing_per_wall_range=v(s / r0) if r0 else None,
        rows_per_cell=int(rows), particles_per_row=across,
        what_a_row_is=(
            f"a line of {across} boundary particles h_c apart across the breadth, at "
            "(x_k, y_j, z) = ((k + 1/2) s, (j + 1/2) h_c, e), k < rows_per_cell, "
            "j < breadth / h_c (one layer, normals +z)" if three_d else
            "one boundary particle per row at (x_k, z) = ((k + 1/2) s, e), k < "
            "rows_per_cell (a line across the channel in the 2D slice; normal +z)"),
        bed="the flat bed's particles are not in the rows (nor in the layout file): with "
            "repulsive walls sphks lays one layer of them at x = (i + 1/2) h_c, z = 0")


def _wall(case: Case, wall_roughness, v) -> dict:
    """The wall law's part of the block: its form and parameters."""
    p, model = case.params, case.model
    wall = dict(model=model.wall, wall_viscous=model.wall_viscous)
    if model.wall in LENNARD_JONES:
        wall.update(
            form="a = D [(r0/r)^p1 - (r0/r)^p2] r_ij / r^2 (per unit mass) from each "
                 "boundary particle within r < r0 (Monaghan 1994)"
                 + (", projected on the boundary particle's normal (no shear from it)"
                    if model.wall == LOG_LAW_WALL else ""),
            strength=v(p.wall_strength), range=v(p.wall_range), p1=v(p.wall_p1),
            p2=v(p.wall_p2))
    if model.wall == LOG_LAW_WALL:
        wall.update(
            shear_law="u/u* = (1/kappa) ln(y/z0), z0 = k_s/30 + nu/(9 u*), tau_w = rho u*^2, "
                      "at each boundary particle from the kernel-weighted mean height y and "
                      "tangential velocity of the fluid in reach, over an area h_c^(d-1); "
                      "tau_w at least rho nu u / y",
            roughness=v(p.wall_roughness if wall_roughness is None else wall_roughness),
            kappa=log_law.KAPPA, smooth_E=log_law.SMOOTH_E, roughness_per_z0=log_law.NIKURADSE,
            log_min=log_law.LOG_MIN, height_min_per_h=log_law.HEIGHT_MIN)
    elif model.wall == "monaghan_kos":
        wall.update(form="Monaghan & Kos (1999) repulsion over r0 and h_c",
                    range=v(p.wall_range))
    elif model.wall == "no_slip":
        wall.update(form="Adami et al. (2012) generalised no-slip wall",
                    layers=NO_SLIP_LAYERS)
    return wall


def _turbulence(case: Case, v) -> dict:
    """The closure's part of the block: its constants."""
    p, model = case.params, case.model
    out = dict(closure=model.turbulence)
    if model.turbulence == "sps":
        out.update(form="Smagorinsky sub-particle stress (Dalrymple & Rogers 2006)",
                   smagorinsky=v(p.smagorinsky), blin=v(p.blin), filter_width=v(p.filter_width))
    elif model.turbulence == "mixing_length":
        out.update(form="nu_t = min(kappa (z - z_bed - origin), l_cap)^2 |S|",
                   strain=model.mixing_length_strain, kappa=KARMAN,
                   mixing_length_cap=v(p.mixing_length_cap),
                   mixing_length_origin=v(p.mixing_length_origin))
    return out


def layout_rows(block: dict) -> tuple[tuple[str, ...], list[tuple]]:
    """One periodic cell's row particles of ``block`` (m, the bed at z = 0, placed by
    ``roughness_particles`` in float64 from the block's e, s and h_c): the CSV's columns
    (x, z, row in 2D; x, y, z, row in 3D; row: the row's index k) and one tuple per
    particle. ValueError for a block without rows."""
    rows = block["rows"]
    if rows is None:
        raise ValueError("this bed has no raised rows")
    layout = RoughnessLayout(np.float64(rows["elevation"]), np.float64(rows["spacing"]))
    breadth = block["cell"]["breadth"] if block["dimension"] == 3 else None
    with jax.enable_x64(True):   # placed in double precision, then rounded once
        position, _ = roughness_particles(
            rows_of(layout, rows["rows_per_cell"]), bed_level=0.0,
            boundary_spacing=block["resolution"]["boundary_spacing"], breadth=breadth)
        position = np.asarray(position, dtype=np.float64)
    index = np.repeat(np.arange(rows["rows_per_cell"]), rows["particles_per_row"])
    return CSV_COLUMNS[block["dimension"]], [
        (*(_value(c, COORDINATE_DIGITS) for c in point), int(k))
        for point, k in zip(position, index)]


def no_rows_reason(block: dict) -> str:
    """Why ``block`` has no rows, in words (a smooth bed; the log-law wall's k_s)."""
    wall = block["wall"]
    ks = (f"; the wall's roughness is the log-law k_s = {wall['roughness'] * 1e3:.4g} mm"
          if wall["model"] == LOG_LAW_WALL else "")
    return f"a smooth bed: no rows, or rows at e = 0{ks}"


def write_layout_csv(path: str, block: dict) -> None:
    """``layout_rows(block)`` as CSV at ``path`` (header with units), atomically."""
    columns, rows = layout_rows(block)
    write_csv(path, columns, rows)


SECTIONS = ("dimension", "resolution", "cell", "rows", "wall", "fluid", "turbulence",
            "conditions", "resolution_caveat")
CALIBRATION_JSON = "a calibration report STEM.json (from sphks calibrate)"


def read_transfer(path: str) -> dict:
    """The transfer block of the calibration report ``path`` (its JSON's "transfer");
    ``BadFile`` for a missing file, one that is not JSON, or JSON without the block."""
    if not os.path.isfile(path):
        raise BadFile(path, f"no such file (expected {CALIBRATION_JSON})")
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise BadFile(path, f"is not JSON ({err}; expected {CALIBRATION_JSON})") from None
    block = data.get("transfer") if isinstance(data, dict) else None
    if not isinstance(block, dict) or set(block) != set(SECTIONS):
        raise BadFile(path, "holds no transfer block (a \"transfer\" key with "
                      f"{', '.join(SECTIONS)}): expected {CALIBRATION_JSON} written since "
                      "2026-12-22; give its config instead")
    return block


def transfer_text(block: dict) -> str:
    """The block as text, one quantity a line with its unit."""
    lines = []
    for section, values in block.items():
        if section == "resolution_caveat":
            lines += ["resolution caveat:"] + [f"  - {text}" for text in values]
        elif section == "conditions":
            lines.append("conditions: " + "; ".join(", ".join(
                f"{k} = {c[k]:g}{' ' + UNITS[k] if UNITS[k] != DIMENSIONLESS else ''}"
                for k in c) for c in values))
        elif isinstance(values, dict):
            lines.append(f"{section}:")
            lines += [f"  {k:<28s} {_shown(k, x)}" for k, x in values.items() if x is not None]
        elif values is None:
            lines.append(f"{section}: none (no raised rows)")
        else:
            lines.append(f"{section}: {values}")
    return "\n".join(lines) + "\n"


def _shown(key: str, value) -> str:
    """``value`` with its unit (none for a dimensionless number or words)."""
    unit = UNITS.get(key)
    if isinstance(value, float):
        return f"{value:.6g}" + (f" {unit}" if unit not in (None, DIMENSIONLESS) else "")
    return str(value)
