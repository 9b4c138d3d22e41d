"""From a channel run's snapshots to the study's table: profile, steady state, H, R, V, q, n, ks.

All inputs are in the physical frame (bed surface at z = 0, flow along +x), SI units.
2D masses are per unit width, so 2D forces are per unit width (N/m).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .cavity import cavity_exchange
from ..hydraulic_laws import DEPTH, DEPTHS, GRAVITY, ks_from_n_loglaw, ks_from_n_strickler
from .hydraulics import channel_section, energy_slope, flow_regime, froude_number, manning_n
from .intervals import LEVEL, block_interval, loglaw_fit_intervals
from .loglaw import fit_log_law, fit_parabola
from .verdict import WATER_VISCOSITY, Verdict, profile_verdict


class Profile(NamedTuple):
    """Time-averaged streamwise velocity in z bins of the control volume."""

    z: np.ndarray          # mean height of the samples in each bin, m
    velocity: np.ndarray   # mean u, m/s
    spread: np.ndarray     # standard deviation of u in the bin (particles and time), m/s
    count: np.ndarray      # particle samples per bin


class SteadyState(NamedTuple):
    """Relative drift of the bulk velocity and kinetic energy over the averaging window."""

    velocity_drift: float
    energy_drift: float
    tolerance: float

    @property
    def steady(self) -> bool:
        return self.velocity_drift < self.tolerance and self.energy_drift < self.tolerance


def control_volume_mask(position, length, breadth=None, cv_length=None, cv_breadth=None):
    """Particles inside the control volume: centred in x (and y in 3D) (boolean, (..., N)).

    2D default: the whole periodic length. 3D default: the study's prism, 0.5 m long and
    0.1 m wide, centred (the whole length if it is shorter than 0.5 m).
    """
    x = position[..., 0]
    cv_length = length if cv_length is None else min(cv_length, length)
    inside = np.abs(x - 0.5 * length) <= 0.5 * cv_length
    if position.shape[-1] == 3:
        cv_breadth = 0.1 if cv_breadth is None else cv_breadth
        inside &= np.abs(position[..., 1] - 0.5 * breadth) <= 0.5 * cv_breadth
    return inside


def velocity_profile(position, velocity, mask, bin_width, top) -> Profile:
    """Time- and space-averaged u(z) over the masked samples ((T, N, d) arrays)."""
    edges = np.arange(0.0, top + bin_width, bin_width)
    z = position[..., -1][mask]
    u = velocity[..., 0][mask]
    which = np.digitize(z, edges) - 1
    centres, means, spreads, counts = [], [], [], []
    for k in range(len(edges) - 1):
        sel = which == k
        if sel.sum() >= 3:
            centres.append(z[sel].mean())   # not the bin's centre: particles sit anywhere in it
            means.append(u[sel].mean())
            spreads.append(u[sel].std())
            counts.append(int(sel.sum()))
    return Profile(np.array(centres), np.array(means), np.array(spreads), np.array(counts))


def steady_state(time, bulk_velocity, kinetic_energy, tolerance=0.02) -> SteadyState:
    """Drift = |linear trend over the window| x window / mean, for V and kinetic energy."""

    def drift(y):
        slope = np.polyfit(time, y, 1)[0]
        return float(abs(slope) * (time[-1] - time[0]) / max(abs(np.mean(y)), 1e-30))

    return SteadyState(drift(bulk_velocity), drift(kinetic_energy), tolerance)


def volume_depth(mass, length, breadth=None, rest_density=1000.0) -> float:
    """The depth the fluid's mass fills at rest density, m: M / (rho0 L B) (2D: masses per
    unit width, B = 1)."""
    return float(np.sum(mass) / (rest_density * length * (breadth or 1.0)))


def free_surface_level(position, spacing, length):
    """Mean over x-columns and snapshots of the highest particle's z plus dx/2 (m)."""
    n_columns = max(int(length / (2 * spacing)), 1)
    levels = []
    for snapshot in position:
        column = np.minimum((snapshot[:, 0] / length * n_columns).astype(int), n_columns - 1)
        tops = [snapshot[column == c, -1].max() for c in range(n_columns) if np.any(column == c)]
        levels.append(np.mean(tops) + 0.5 * spacing)
    return float(np.mean(levels))


# the numbers of the table that mean something only under a log-law verdict
LOGLAW_NUMBERS = ("ks_fit", "zero_plane_displacement", "ks_loglaw_from_n", "ks_strickler_from_n",
                  "ks_plus")
# the numbers with intervals, "<key>_fit_<low|high>" from the log-law fit and
# "<key>_blocks_<low|high>" from the time blocks
FIT_INTERVAL_NUMBERS = ("ks_fit", "zero_plane_displacement", "friction_velocity")
BLOCK_INTERVAL_NUMBERS = FIT_INTERVAL_NUMBERS + ("manning_n", "ks_loglaw_from_n",
                                                 "ks_strickler_from_n")
INTERVAL_COLUMNS = tuple(
    [f"{key}_fit_{end}" for key in FIT_INTERVAL_NUMBERS for end in ("low", "high")]
    + [f"{key}_blocks_{end}" for key in BLOCK_INTERVAL_NUMBERS for end in ("low", "high")])
TIME_BLOCKS = 4
# a fitted u* further than this (relative) from sqrt(g R S) gets a warning
FRICTION_VELOCITY_MISMATCH = 0.2


def analyze_channel(time, position, velocity, mass, wall_force, *, slope, length, spacing,
                    breadth=None, rest_density=1000.0, window=None, band=None,
                    friction_velocity=None, fit_friction_velocity=False, tolerance=0.02,
                    wall_impulse=None, depth=DEPTH, fit_from=0.0,
                    kinematic_viscosity=WATER_VISCOSITY, blocks=TIME_BLOCKS,
                    level=LEVEL, bed_offset=0.0, bed_origin="origin at the bed surface",
                    rows=None, cavity_top=None, shear_impulse=None) -> dict:
    """The study's quantities from snapshots of a channel run (see module docstring).

    time (T,), position/velocity (T, N, d) physical frame, mass (N,), wall_force (T, d).
    wall_impulse (T, d), if given, is the integrated wall force: the bed shear then comes
    from its change over the window (the exact time average) instead of the mean of the
    instantaneous snapshot forces. ``shear_impulse`` (T, d), if given, is the part of it a
    wall-shear law exerted (the log-law wall's, ``State.shear_impulse``): the table then
    splits ``bed_shear_stress`` into ``wall_law_shear_stress`` (the law's, Pa) and
    ``rows_and_repulsion_shear_stress`` (the rest: the rows' drag and the repulsion's, Pa),
    which add up to it; both are None without it.
    ``window`` (s): average over the last ``window`` seconds (default: the last half).
    ``band`` = (z_min, z_max) of the log-law and parabola fits (default: from ``fit_from``,
    the top of the roughness layer in m above the bed, to 0.9 H: the log law holds above
    the roughness, which the study expressed by shifting its profiles to the pseudo-bottom;
    below it the fluid trapped between rows is nearly at rest).
    ``depth``: the depth the hydraulic quantities use (R, n, u*, Fr and the ks-n
    relations): "volume" (the default, ``hydraulic_laws.DEPTH``, as the calibration
    measures n), the depth the fluid's mass fills at rest density, or "surface", the free
    surface's level as the study measured it (DEPTHS). The table's ``depth`` is the
    surface level and ``volume_depth`` the other in both cases, and ``manning_n_volume``
    and ``manning_n_surface`` are n with each (``manning_n`` is the chosen one's); the
    velocity profile and the fit band stay in the particles' own z. ``energy_slope`` is
    ``hydraulics.energy_slope``, the drag against the fluid's weight: the same whichever
    depth is chosen.
    u* of the log law: ``friction_velocity`` if given, else fitted with
    ``fit_friction_velocity``, else sqrt(g R S) (``friction_velocity_source`` says which).
    ``profile_shape`` is the verdict of ``verdict.profile_verdict`` ("log-law",
    "parabolic" or "neither", its reasons in ``profile_verdict_reasons``), with ks+ from
    ``kinematic_viscosity`` (m^2/s). ks_fit, d and the ks-n numbers (LOGLAW_NUMBERS) are
    None unless the verdict is "log-law", ``ks_absent_reason`` saying why; the fits
    themselves stay in ``loglaw`` and ``parabola`` for diagnosis.
    Intervals at ``level`` (``intervals``): ``<number>_fit_low/high`` from the log-law
    fit (ks, d, and u* when fitted) and ``<number>_blocks_low/high`` from ``blocks``
    consecutive time blocks of the window (FIT_INTERVAL_NUMBERS, BLOCK_INTERVAL_NUMBERS);
    None where they cannot
    be made (``intervals_note``).
    ``bed_offset`` (m): the wall model's effective bed above the bed surface z = 0 (the
    plane where a laminar film's velocity extrapolates to zero, experiments/
    effective_bed.py, ``bed.effective_bed``): heights, the depth and ``fit_from`` are
    then measured from it (``bed_offset`` and ``bed_origin``, its note, in the table).
    ``rows``: the roughness rows' streamwise positions (m, physical frame; an empty list for
    a smooth bed): the table then holds the cavity regime over the window
    (``cavity.cavity_exchange``, columns ``cavity_*``: ``cavity_regime``,
    ``cavity_residence_time``, ``cavity_exchange_rate`` ...), its cavities below
    ``cavity_top`` (m above the bed surface; default ``fit_from``, the roughness layer's
    top, below which moving fluid does not reach over the rows).
    """
    if depth not in DEPTHS:
        raise ValueError(f"depth must be one of {', '.join(DEPTHS)}, not {depth!r}")
    time = np.asarray(time, float)
    window = 0.5 * (time[-1] - time[0]) if window is None else window
    late = time >= time[-1] - window - 1e-12
    if late.sum() < 2:
        raise ValueError(f"the averaging window {window:g} s holds {late.sum()} snapshots; "
                         "at least 2 are needed")
    t, x, u, f = time[late], np.array(position[late], float), velocity[late], wall_force[late]
    cavity = None if rows is None else cavity_exchange(
        t, x, rows, length=length, top=fit_from if cavity_top is None else cavity_top)
    x[..., -1] -= bed_offset
    fit_from = max(fit_from - bed_offset, 0.0)
    dim = x.shape[-1]
    section_breadth = None if dim == 2 else breadth
    surface = free_surface_level(x, spacing, length)
    # the depth the fluid's mass fills at rest density: a free surface standing higher
    # (particles spreading apart at high Froude numbers while their continuity density
    # stays near rho0) shows as dilation > 1; manning_n_volume is n with that depth's R
    # (V times the volume depth is the unit discharge exactly: sum(m u) / (rho0 L B))
    h_vol = volume_depth(mass, length, section_breadth, rest_density)
    reference = surface if depth == "surface" else h_vol
    hydraulic_radius, wetted = channel_section(reference, section_breadth)
    bulk = (u[..., 0] * mass).sum(axis=1) / mass.sum()
    energy = 0.5 * (mass * (u**2).sum(axis=-1)).sum(axis=1)
    steady = steady_state(t, bulk, energy, tolerance)
    v = float(bulk.mean())
    width = 1.0 if dim == 2 else breadth
    if wall_impulse is not None:
        impulse = np.asarray(wall_impulse)[late]
        mean_force = (impulse[-1, 0] - impulse[0, 0]) / (t[-1] - t[0])
    else:
        mean_force = f[:, 0].mean()
    shear = float(-mean_force / (length * wetted))              # Pa (N/m^2)
    law_shear = None
    if shear_impulse is not None and wall_impulse is not None:
        law = np.asarray(shear_impulse)[late]
        law_shear = float(-(law[-1, 0] - law[0, 0]) / (t[-1] - t[0]) / (length * wetted))
    friction_slope = float(energy_slope(-mean_force, mass.sum() * GRAVITY * slope, slope))
    n = float(manning_n(hydraulic_radius, slope, v))
    mask = control_volume_mask(x, length, breadth)
    band = band or (fit_from, 0.9 * surface)
    fit_u_star = friction_velocity is None and fit_friction_velocity
    source = ("given" if friction_velocity is not None else
              "fitted" if fit_u_star else "set to sqrt(g R S)")

    def u_star_of(radius):
        if friction_velocity is not None:
            return friction_velocity
        return None if fit_u_star else float(np.sqrt(GRAVITY * radius * slope))

    profile = velocity_profile(x, u, mask, spacing, surface)
    loglaw = fit_log_law(profile.z, profile.velocity, friction_velocity=u_star_of(hydraulic_radius),
                         band=band)
    parabola = fit_parabola(profile.z, profile.velocity, band=band)
    in_band = (profile.z >= band[0]) & (profile.z <= band[1])
    verdict = profile_verdict(loglaw, parabola, depth=surface, slope=slope,
                              band_bottom=float(profile.z[in_band].min()),
                              roughness_top=fit_from, friction_velocity_fitted=fit_u_star,
                              kinematic_viscosity=kinematic_viscosity)
    u_star = loglaw.friction_velocity
    froude = float(froude_number(v, reference))
    volume_radius, _ = channel_section(h_vol, section_breadth)
    surface_radius, _ = channel_section(surface, section_breadth)
    table = dict(
        depth=surface, bed_offset=float(bed_offset), bed_origin=bed_origin, volume_depth=h_vol,
        dilation=surface / h_vol, reference_depth=depth,
        manning_n_volume=float(manning_n(volume_radius, slope, v)),
        manning_n_surface=float(manning_n(surface_radius, slope, v)),
        hydraulic_radius=hydraulic_radius, bulk_velocity=v,
        unit_discharge=v * h_vol, discharge=v * h_vol * width, froude=froude,
        regime=flow_regime(froude), friction_velocity=u_star,
        friction_velocity_source=source, bed_shear_stress=shear,
        wall_law_shear_stress=law_shear,
        rows_and_repulsion_shear_stress=None if law_shear is None else shear - law_shear,
        energy_slope=friction_slope, bed_slope=slope, manning_n=n,
        ks_loglaw_from_n=float(ks_from_n_loglaw(n, hydraulic_radius)),
        ks_strickler_from_n=float(ks_from_n_strickler(n)),
        ks_fit=loglaw.ks, zero_plane_displacement=loglaw.displacement,
        ks_plus=verdict.ks_plus,
        laminar_viscosity=verdict.laminar_viscosity if verdict.shape == "parabolic" else None,
        loglaw_r_squared=loglaw.r_squared, loglaw_rms=loglaw.rms_residual,
        parabola_r_squared=parabola.r_squared, parabola_rms=parabola.rms_residual,
        loglaw_aic=verdict.loglaw_aic, parabola_aic=verdict.parabola_aic,
        profile_shape=verdict.shape, profile_verdict_reasons="; ".join(verdict.reasons),
        steady=steady.steady, velocity_drift=steady.velocity_drift,
        energy_drift=steady.energy_drift, window=float(window),
    )
    if cavity is not None:
        table.update(cavity.columns())

    def block_numbers(c):
        """The interval numbers measured on the snapshots ``c`` of the window alone."""
        level_c = free_surface_level(x[c], spacing, length)
        radius, _ = channel_section(level_c if depth == "surface" else h_vol, section_breadth)
        v_c = float(((u[c][..., 0] * mass).sum(axis=1) / mass.sum()).mean())
        n_c = float(manning_n(radius, slope, v_c))
        numbers = dict(manning_n=n_c, ks_loglaw_from_n=float(ks_from_n_loglaw(n_c, radius)),
                       ks_strickler_from_n=float(ks_from_n_strickler(n_c)),
                       ks_fit=np.nan, zero_plane_displacement=np.nan, friction_velocity=np.nan)
        p = velocity_profile(x[c], u[c], mask[c], spacing, level_c)
        try:
            fit = fit_log_law(p.z, p.velocity, friction_velocity=u_star_of(radius), band=band)
        except ValueError:
            return numbers
        numbers.update(ks_fit=fit.ks, zero_plane_displacement=fit.displacement,
                       friction_velocity=fit.friction_velocity)
        return numbers

    chunks = [c for c in np.array_split(np.arange(len(t)), blocks) if len(c)]
    table.update(_intervals(
        table, loglaw_fit_intervals(profile.z[in_band], profile.velocity[in_band], loglaw,
                                    friction_velocity_fitted=fit_u_star, level=level),
        [block_numbers(c) for c in chunks] if len(chunks) >= 2 else [], level))
    if verdict.shape != "log-law":
        table["ks_absent_reason"] = (f"the profile verdict is {verdict.shape!r}, not a log "
                                     "law (see profile_verdict_reasons)")
        for key in LOGLAW_NUMBERS:
            table[key] = None
            for column in [c for c in table if c.startswith(key + "_") and
                           c.rsplit("_", 2)[-2] in ("fit", "blocks")]:
                table[column] = None
    else:
        table["ks_absent_reason"] = ""
    table["warnings"] = " | ".join(table_warnings(table, verdict, tolerance))
    table.update(profile=profile, loglaw=loglaw, parabola=parabola)
    return table


def table_warnings(table: dict, verdict: Verdict, tolerance: float) -> list[str]:
    """What a reader of the channel ``table`` must know before using its numbers."""
    out = []
    if verdict.shape == "parabolic":
        out.append("the profile is a laminar parabola (nu = g S / (-2 c) = "
                   f"{verdict.laminar_viscosity:.3g} m^2/s): the resistance is viscous "
                   "(laminar or numerical), not set by the wall roughness; ks, d and the "
                   "ks-n numbers are not reported")
    elif verdict.shape == "neither":
        out.append("the profile is neither a log law nor a laminar parabola; ks, d and the "
                   "ks-n numbers are not reported (see profile_verdict_reasons)")
    elif table["friction_velocity_source"] == "fitted":
        balance = np.sqrt(GRAVITY * table["hydraulic_radius"] * table["bed_slope"])
        ratio = table["friction_velocity"] / balance
        if abs(ratio - 1.0) > FRICTION_VELOCITY_MISMATCH:
            out.append(f"the fitted u* is {ratio:.2f} sqrt(g R S): the log law's slope "
                       "disagrees with the force balance")
    if table.get("cavity_regime") == "flushing":
        out.append(f"the fluid between the rows is flushed ({table['cavity_exchanges']:.2g} "
                   "replacements per cavity particle over the window): a flow passes "
                   "through the cavities, and a run of the same layout whose cavities stay "
                   "confined can settle at another n")
    if not table["steady"]:
        out.append(f"not steady over the window (drift above {tolerance:g}); run longer")
    return out


def _intervals(table: dict, from_fit: dict, per_block: list[dict], level: float) -> dict:
    """The table's interval columns (``analyze_channel``): ``from_fit`` the log-law fit's
    intervals (``intervals.loglaw_fit_intervals``), ``per_block`` the numbers measured on
    each time block (none: no block intervals)."""
    out = dict.fromkeys(INTERVAL_COLUMNS)
    notes = []
    names = {"ks": "ks_fit", "zero_plane_displacement": "zero_plane_displacement",
             "friction_velocity": "friction_velocity"}
    for name, interval in from_fit.items():
        out[f"{names[name]}_fit_low"], out[f"{names[name]}_fit_high"] = interval.low, interval.high
    if not from_fit:
        notes.append("no fit intervals: the log-law fit is degenerate")
    elif "friction_velocity" not in from_fit:
        notes.append(f"no fit interval on u*: {table['friction_velocity_source']}")
    if len(per_block) < 2:
        notes.append("no block intervals: the window holds fewer than 2 snapshots a block")
    else:
        for key in BLOCK_INTERVAL_NUMBERS:
            interval = block_interval(table[key], [b[key] for b in per_block], level=level,
                                      logarithmic=key.startswith("ks"))
            if interval is not None:
                out[f"{key}_blocks_low"], out[f"{key}_blocks_high"] = interval.low, interval.high
        notes.append(f"block intervals from {len(per_block)} consecutive blocks of the window")
    out["intervals_note"] = f"{level:.0%} intervals; " + "; ".join(notes)
    return out
