"""The simulation's data: what is chosen once (``Model``, ``Domain``), what may be
differentiated or swept (``Params``), and what evolves (``State``); a ``Case`` bundles them.

Every array is SI: positions in m, velocities in m/s, densities in kg/m^3, masses in kg,
accelerations in m/s^2, times in s. ``State`` and ``Params`` are pytrees (jax-md dataclasses),
so they pass through ``jit``, ``grad``, ``vmap`` and HDF5 round trips unchanged.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np
from jax_md import dataclasses

VISCOSITY_MODELS = ("artificial", "laminar", "artificial+laminar", "none")
DENSITY_SCHEMES = ("continuity", "summation")
DENSITY_DIFFUSIONS = ("fourtakas", "molteni_colagrossi", "none")
WALL_MODELS = ("lennard_jones", "lennard_jones+log_law", "monaghan_kos", "no_slip")
TURBULENCE_MODELS = ("none", "sps", "mixing_length")
MIXING_LENGTH_STRAINS = ("particle", "layer")


@dataclasses.dataclass(frozen=True)
class Model:
    """Physics choices fixed when the step is compiled (never branched on in the hot loop).

    Attributes:
      dimension: 2 or 3.
      kernel: "wendland_c2" or "cubic_spline".
      viscosity: one of VISCOSITY_MODELS. "laminar" is Lo & Shao (2002), which equals
        Morris et al. (1997) for a uniform density.
      density_scheme: "continuity" (the continuity equation) or "summation".
      density_diffusion: "fourtakas" (Fourtakas et al. 2019, dynamic density only),
        "molteni_colagrossi" (2009) or "none"; only used with the continuity scheme.
      wall: one of WALL_MODELS. "no_slip" is the Adami et al. (2012) generalised wall;
        "lennard_jones+log_law" the Lennard-Jones wall plus a log-law wall stress of
        roughness ``Params.wall_roughness`` (``physics.wall_models.log_law``).
      wall_viscous: with repulsive walls (lennard_jones, monaghan_kos), also let boundary
        particles enter the laminar viscous sum as fixed particles at rest. Off by default,
        as in the reference study: repulsive walls then act on the fluid only through the
        repulsion.
      turbulence: one of TURBULENCE_MODELS: "sps" (Smagorinsky sub-particle stress,
        Dalrymple & Rogers 2006) or "mixing_length" (nu_t = l_m^2 |S|, l_m from the bed).
      mixing_length_strain: one of MIXING_LENGTH_STRAINS, the |S| of the mixing length:
        each particle's own strain rate ("particle") or the shear |dU/dz| of the
        layer-mean velocity ("layer", needs a non-periodic last axis).
    """

    dimension: int = 2
    kernel: str = "wendland_c2"
    viscosity: str = "artificial"
    density_scheme: str = "continuity"
    density_diffusion: str = "fourtakas"
    wall: str = "no_slip"
    wall_viscous: bool = False
    turbulence: str = "none"
    mixing_length_strain: str = "particle"

    @property
    def artificial_viscosity(self) -> bool:
        return self.viscosity in ("artificial", "artificial+laminar")

    @property
    def laminar_viscosity(self) -> bool:
        return self.viscosity in ("laminar", "artificial+laminar")

    @property
    def repulsive_wall(self) -> bool:
        return self.wall in ("lennard_jones", "lennard_jones+log_law", "monaghan_kos")


@dataclasses.dataclass(frozen=True)
class Domain:
    """The simulation box [0, box_d) in each axis; ``periodic[d]`` says whether axis d wraps.

    The box is periodic in jax-md's sense in every axis; along a non-periodic axis the box
    is made wider than the particles plus the neighbour cutoff, so nothing interacts
    across it, and the walls inside the box hold the fluid. With ``variable_box`` the
    periodic lengths are read from ``Params.box`` at call time (the neighbour list then
    skips jax-md's cell list, whose grid is fixed: an O(N^2) search, meant for the small
    periodic cells of a calibration); ``box`` is then only the initial size.
    """

    box: tuple[float, ...]
    periodic: tuple[bool, ...]
    variable_box: bool = False

    @property
    def dimension(self) -> int:
        return len(self.box)


@dataclasses.dataclass
class Boundary:
    """Fixed boundary particles: inputs of the step, traced (differentiable) arrays.

    Attributes:
      position: (Nb, d) m.
      normal: (Nb, d) unit wall normal pointing into the fluid (Monaghan-Kos walls).
      mass: (Nb,) kg, rest density times the particle's volume (no-slip walls).
    """

    position: Any
    normal: Any
    mass: Any


@dataclasses.dataclass
class Params:
    """Physical parameters, all traced scalars or arrays (jax.grad and vmap see them).

    Attributes:
      gravity: (d,) body force per unit mass, m/s^2 (gravity at any tilt, or a driving force).
      rest_density: rho0, kg/m^3.
      sound_speed: c0, m/s.
      smoothing_length: h, m.
      kinematic_viscosity: nu, m^2/s (laminar viscosity).
      alpha: Monaghan artificial-viscosity coefficient (dimensionless).
      delta: density-diffusion coefficient (dimensionless, about 0.1).
      wall_strength: Lennard-Jones D, m^2/s^2.
      wall_range: Lennard-Jones r0 (and Monaghan-Kos r0), m.
      wall_p1, wall_p2: Lennard-Jones exponents, p1 > p2.
      boundary_spacing: spacing of boundary particles along the wall, m (Monaghan-Kos dp;
        the log-law wall's area per particle, dp^(d-1)).
      wall_roughness: the log-law wall's equivalent sand roughness k_s, m (0: the
        hydraulically smooth wall; used only by "lennard_jones+log_law").
      smagorinsky: SPS Cs (dimensionless, 0.12).
      blin: SPS C_I (dimensionless, 0.0066).
      filter_width: SPS/mixing-length filter width Delta, m (the particle spacing).
      mixing_length_cap: largest mixing length l_cap, m.
      mixing_length_origin: height above the bed where the mixing length starts to grow,
        l_m = min(kappa (z - z_bed - origin), l_cap), m (its zero-plane displacement).
      bed_level: height of the bed surface in the box frame (last axis), m; the mixing
        length grows from bed_level + mixing_length_origin.
      dt: time step, s.
      box: (d,) the simulation box, m. Along the periodic axes it is the period the
        minimum image and the wrap use, traced, so a case whose ``Domain.variable_box`` is
        set may change its periodic length between (or differentiate through) calls: the
        calibrator's periodic cell follows the roughness-row spacing this way. Elsewhere
        it equals ``Domain.box``.
      boundary: the boundary particles.
    """

    gravity: Any
    rest_density: Any
    sound_speed: Any
    smoothing_length: Any
    kinematic_viscosity: Any
    alpha: Any
    delta: Any
    wall_strength: Any
    wall_range: Any
    wall_p1: Any
    wall_p2: Any
    boundary_spacing: Any
    wall_roughness: Any
    smagorinsky: Any
    blin: Any
    filter_width: Any
    mixing_length_cap: Any
    mixing_length_origin: Any
    bed_level: Any
    dt: Any
    box: Any
    boundary: Boundary


@dataclasses.dataclass
class State:
    """Everything that evolves, for the fluid particles only.

    Attributes:
      position: (N, d) m, inside [0, box).
      velocity: (N, d) m/s.
      density: (N,) kg/m^3.
      mass: (N,) kg (constant).
      acceleration: (N, d) m/s^2 at the current position (kept for the leapfrog kick).
      density_rate: (N,) kg/m^3/s at the current position.
      wall_acceleration: (N, d) m/s^2, the part of ``acceleration`` the boundary particles
        exert; sum(mass * wall_acceleration) is the force of the walls on the fluid, N.
      wall_impulse: (d,) N s, the walls' force on the fluid integrated over time since t = 0
        (trapezoidal, matching the leapfrog's velocity update, so the fluid's momentum
        change equals it plus the body-force impulse): its change over a window divided by
        the window is the time-averaged wall force, free of the impulsive instantaneous
        values of repulsive walls.
      time: s.
      step: number of steps taken.
      shear_force: (d,) N, the part of the walls' force a wall-shear law exerts (the
        log-law wall's, ``WallModel.shear_acceleration``; zero without one).
      shear_impulse: (d,) N s, shear_force integrated like ``wall_impulse`` (its share of it).
    """

    position: Any
    velocity: Any
    density: Any
    mass: Any
    acceleration: Any
    density_rate: Any
    wall_acceleration: Any
    wall_impulse: Any
    time: Any
    step: Any
    shear_force: Any = 0.0     # (d,) once the integrator's init has run (a default for
    shear_impulse: Any = 0.0   # states built without them)


@dataclasses.dataclass
class Case:
    """A simulation ready to run: physics choices, domain, parameters and initial state.

    ``cutoff`` (m) is the neighbour-search radius (kernel support, wall range) and ``skin``
    (m) the neighbour list's extra margin; both are static. ``info`` is the builder's
    description, written to the output's metadata: a ``geometry.channel.ChannelInfo`` for
    a channel, (key, value) pairs (spacing, origin_offset, ...) for the validation cases;
    ``dict(case.info)`` reads either.
    """

    model: Model = dataclasses.static_field()
    domain: Domain = dataclasses.static_field()
    cutoff: float = dataclasses.static_field()
    skin: float = dataclasses.static_field()
    params: Params
    state: State
    info: Any = dataclasses.static_field(default=())

    @property
    def n_fluid(self) -> int:
        return int(self.state.position.shape[0])

    @property
    def n_boundary(self) -> int:
        return int(self.params.boundary.position.shape[0])

    @property
    def dtype(self):
        return self.state.position.dtype


def make_params(dtype, boundary_position, boundary_normal, boundary_mass, **scalars) -> Params:
    """Build ``Params`` with every entry cast to ``dtype`` (no silent float64 creep)."""
    cast = lambda x: jnp.asarray(x, dtype=dtype)  # noqa: E731
    boundary = Boundary(
        position=cast(np.asarray(boundary_position).reshape(-1, np.shape(boundary_position)[-1])),
        normal=cast(np.asarray(boundary_normal).reshape(-1, np.shape(boundary_position)[-1])),
        mass=cast(np.asarray(boundary_mass).reshape(-1)),
    )
    return Params(boundary=boundary, **{k: cast(v) for k, v in scalars.items()})
