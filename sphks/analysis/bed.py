"""Each wall model's effective bed: the plane where the tangential velocity of a laminar
film extrapolates to zero, measured once (experiments/effective_bed.py; docs/analysis.md) and
used as the default origin of a smooth channel's profile and depth.

A film over the wall at the reference study's resolution (dx = 0.02 m, h_c = dx/2,
H = 15 dx, nu = 0.05 m^2/s, S = 0.01) runs to steady state; the lower root of the
parabola fitted to its time-averaged profile is the effective bed b, in dx above the
bed surface z = 0 (the wall row of a repulsive wall, the surface of the Adami wall).
``MEASURED_BEDS`` holds the measured wall parameters only; elsewhere the origin stays at
z = 0 and ``effective_bed`` says so. Over roughness rows the origin stays at z = 0 too:
there the rows, not the smooth wall, set where the velocity vanishes, which the log law's
zero-plane displacement d measures.

Over its plane the Adami wall's film is the analytic one to 0.7 % (bulk velocity) and the
Monaghan-Kos wall's (with wall_viscous; a partial slip, its plane below the row) to 0.8 %.
The Lennard-Jones bed's is not, whatever the origin: 10-19 % slow, its curvature that of
1.3-2.2 times the fluid's viscosity (growing with D). Its first fluid layers lock into
the row's bumps and carry stress as a near-solid, so it does more than move the no-slip
plane, and no choice of origin brings it within 3 % of the analytic film.
"""

from __future__ import annotations

# (wall, wall_viscous, r0 / dx, D in m^2/s^2) -> b / dx; None: the film slides over the
# wall (no plane where it stops: a free-slip wall). r0 and D are ignored (None) where the
# wall does not use them.
MEASURED_BEDS = {
    ("no_slip", False, None, None): -0.04,
    ("lennard_jones", False, 1.0, 10.0): 0.75,
    ("lennard_jones", True, 1.0, 10.0): 0.78,
    ("lennard_jones", False, 1.0, 40.0): 1.05,
    ("lennard_jones", False, 1.5, 10.0): None,
    ("monaghan_kos", False, 1.0, 10.0): None,
    ("monaghan_kos", True, 1.0, 10.0): -0.69,
}


def effective_bed(model, *, spacing: float, wall_range: float, wall_strength: float,
                  rough: bool = False) -> tuple[float, str]:
    """(b in m above the bed surface, a note saying where it comes from) for a smooth bed
    of ``model``'s wall (a ``case.Model``) at fluid spacing ``spacing`` (m), range r0
    ``wall_range`` (m) and strength D ``wall_strength`` (m^2/s^2); 0 with the reason
    where no measurement applies or ``rough`` (a bed with roughness rows)."""
    if rough:
        return 0.0, "origin at the bed surface: over roughness rows d measures the pseudo-bottom"
    if model.wall == "no_slip":
        key = ("no_slip", False, None, None)
    else:
        key = (model.wall, bool(model.wall_viscous), round(float(wall_range) / spacing, 3),
               round(float(wall_strength), 3))
    if key not in MEASURED_BEDS:
        return 0.0, (f"origin at the bed surface: no effective bed measured for {key[0]} "
                     f"walls with wall_viscous = {key[1]}, r0 = {key[2]} dx, D = {key[3]}")
    b = MEASURED_BEDS[key]
    if b is None:
        return 0.0, "origin at the bed surface: a laminar film slides over this wall"
    return b * spacing, f"origin at the measured effective bed, {b:+.2f} dx above the bed surface"
