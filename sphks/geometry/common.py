"""Shared pieces of the case builders: lattices, wall slabs and ``assemble_case``.

Builders place particles in physical coordinates (any origin) and hand them to
``assemble_case``, which fixes the simulation box, shifts every particle into
[0, box), derives h, c0, the masses, the hydrostatic initial density and the time step,
and returns a ``Case``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..case import Case, Domain, Model, State, make_params
from ..parameters import declarations, finite_numbers, number_range, numbers, parameter, positive
from ..physics.eos import GAMMA
from ..physics.kernels import kernel as make_kernel
from ..physics.wall_models import wall_model


NO_SLIP_LAYERS = 3   # layers of no-slip (Adami) wall particles behind a wall surface
GRAVITY = 9.81       # m/s^2


@dataclass(frozen=True)
class PhysicsOptions:
    """Physical and numerical parameters common to every case (SI units).

    Each field is declared once (``sphks.parameters.parameter``): its unit, allowed values,
    default and meaning, the config section that sets it and, for D and r0, a sweep's list
    of values. The config's [physics] keys (and ``cfl``, ``dt``, ``neighbor_skin`` of [run])
    and the reference in docs/config.md are generated from these declarations. ``None``
    means "from the case": the builder's gravity, c0 from its expected speed and depth,
    r0 = dx, l_cap = 0.09 x depth, dt from the CFL, viscous and body-force limits.
    """

    rest_density: float = parameter(1000.0, doc="rest density rho0", unit="kg/m^3",
                                    rule=positive(), section="physics")
    sound_speed: float | None = parameter(None, doc="numerical sound speed c0 (default: "
                                          "max(10 U, 10 sqrt(g H)) of the case)", unit="m/s",
                                          rule=positive(), section="physics")
    smoothing_ratio: float = parameter(1.5, doc="smoothing length h / dx",
                                       rule=number_range(1.0, 3.0), section="physics")
    kinematic_viscosity: float = parameter(1.0e-6, doc="laminar kinematic viscosity nu",
                                           unit="m^2/s", rule=number_range(0.0, 1e3),
                                           section="physics")
    alpha: float = parameter(0.01, doc="Monaghan artificial viscosity coefficient",
                             rule=number_range(0.0, 10.0), section="physics")
    delta: float = parameter(0.1, doc="density diffusion coefficient",
                             rule=number_range(0.0, 1.0), section="physics")
    gravity: tuple[float, ...] | None = parameter(
        None, doc="body force per unit mass, one component per axis (default: the case's)",
        unit="m/s^2", rule=finite_numbers("a list of finite numbers, one per axis"),
        section="physics")
    wall_strength: float = parameter(
        10.0, doc="Lennard-Jones strength D", unit="m^2/s^2", rule=number_range(0.0, 1e6),
        section="physics", sweep=numbers(0.0, 1e6, "a list of numbers > 0"),
        sweep_doc="Lennard-Jones D values (default: physics.wall_strength)")
    wall_range: float | None = parameter(
        None, doc="Lennard-Jones range r0 (default: dx)", unit="m", rule=positive(),
        section="physics", sweep=numbers(0.0, 10.0, "a list of numbers > 0"),
        sweep_doc="Lennard-Jones r0 values (default: physics.wall_range)")
    wall_p1: float = parameter(4.0, doc="Lennard-Jones repulsive exponent p1 (> p2)",
                               rule=number_range(0.0, 24.0), section="physics")
    wall_p2: float = parameter(2.0, doc="Lennard-Jones attractive exponent p2 (< p1)",
                               rule=number_range(0.0, 24.0), section="physics")
    wall_roughness: float = parameter(
        0.0, doc="equivalent sand roughness k_s of the log-law wall stress (wall = "
        "\"lennard_jones+log_law\"; 0: hydraulically smooth; the law saturates above about "
        "11 x the first fluid layers' height)", unit="m", rule=number_range(0.0, 0.2),
        section="physics", sweep=numbers(0.0, 0.2, "a list of numbers in [0.0, 0.2]", closed=True),
        sweep_doc="log-law wall roughness k_s values (default: physics.wall_roughness; "
        "wall = \"lennard_jones+log_law\")")
    smagorinsky: float = parameter(0.12, doc="SPS Smagorinsky constant Cs",
                                   rule=number_range(0.0, 1.0), section="physics")
    blin: float = parameter(0.0066, doc="SPS isotropic constant C_I",
                            rule=number_range(0.0, 1.0), section="physics")
    mixing_length_cap: float | None = parameter(
        None, doc="largest mixing length l_cap (default: 0.09 x the case's depth)", unit="m",
        rule=positive(), section="physics")
    mixing_length_origin: float = parameter(
        0.0, doc="height above the bed where the mixing length starts to grow (its "
        "zero-plane displacement)", unit="m", rule=number_range(0.0, 100.0), section="physics")
    cfl: float = parameter(0.2, doc="Courant number of the time step",
                           rule=number_range(0.0, 1.0, lo_open=True), section="run")
    dt: float | None = parameter(None, doc="fixed time step (default: from CFL, viscous and "
                                 "force limits)", unit="s", rule=positive(), section="run")
    neighbor_skin: float = parameter(0.3, doc="neighbour-list margin in units of dx",
                                     rule=number_range(0.0, 2.0), section="run")


SWEPT_PHYSICS = tuple(name for name, d in declarations(PhysicsOptions).items() if d.sweep)
"""The ``PhysicsOptions`` fields a sweep may vary (``Params`` entries of the same names)."""


def wall_gap(model: Model, options: PhysicsOptions, spacing: float) -> float:
    """Distance (m) from the wall surface to the first fluid particle centre."""
    if model.repulsive_wall:
        return options.wall_range if options.wall_range is not None else spacing
    return 0.5 * spacing


def default_dtype():
    """The dtype of a case built without one: float32."""
    return jnp.float32


def lattice(lower, upper, spacing) -> np.ndarray:
    """Cell-centred points of a regular lattice filling the box [lower, upper) (m)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    counts = np.maximum(np.round((upper - lower) / spacing).astype(int), 0)
    axes = [lower[d] + spacing * (np.arange(counts[d]) + 0.5) for d in range(len(lower))]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=-1)


def wall_layers(lower, upper, spacing, axis, side, layers) -> tuple[np.ndarray, np.ndarray]:
    """Boundary particles of a plane wall and their inward unit normals.

    The wall's fluid-facing surface is the plane ``x[axis] = lower[axis]`` (side=+1, fluid
    above) or ``upper[axis]`` (side=-1, fluid below); ``layers`` rows at ``spacing`` lie
    behind it, the first half a spacing behind the surface (the Adami/DBC layout) or, with
    ``layers=0``, one row exactly on the surface (the repulsive-wall layout). The other
    axes span [lower, upper] inclusive of both ends (so corners close).
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    dim = len(lower)
    axes = []
    for d in range(dim):
        if d == axis:
            surface = lower[d] if side > 0 else upper[d]
            if layers == 0:
                axes.append(np.array([surface]))
            else:
                axes.append(surface - side * spacing * (np.arange(layers) + 0.5))
        else:
            n = int(round((upper[d] - lower[d]) / spacing))
            axes.append(lower[d] + spacing * np.arange(n + 1))
    grid = np.meshgrid(*axes, indexing="ij")
    points = np.stack([g.ravel() for g in grid], axis=-1)
    normal = np.zeros_like(points)
    normal[:, axis] = side
    return points, normal


def merge_boundaries(parts, spacing) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate wall pieces, dropping particles duplicated where walls meet."""
    points = np.concatenate([p for p, _ in parts])
    normals = np.concatenate([n for _, n in parts])
    key = np.round(points / (0.25 * spacing)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    return points[first], normals[first]


def time_step(h, sound_speed, velocity, gravity_norm, nu, cfl, model: Model) -> float:
    """dt = min(CFL h/(c0 + U), 0.25 sqrt(h/|g|), 0.125 h^2/nu) (s); nu only if laminar."""
    limits = [cfl * h / (sound_speed + velocity)]
    if gravity_norm > 0:
        limits.append(0.25 * math.sqrt(h / gravity_norm))
    if model.laminar_viscosity and nu > 0:
        limits.append(0.125 * h**2 / nu)
    return float(min(limits))


def assemble_case(
    *,
    model: Model,
    options: PhysicsOptions,
    fluid_position: np.ndarray,
    boundary_position: np.ndarray,
    boundary_normal: np.ndarray,
    spacing: float,
    boundary_spacing: float,
    periodic: tuple[bool, ...],
    periodic_length: tuple[float, ...],
    gravity: tuple[float, ...],
    expected_velocity: float,
    depth: float,
    free_surface: np.ndarray | None = None,
    fluid_velocity: np.ndarray | None = None,
    dtype=jnp.float32,
    info: dict | None = None,
    variable_box: bool = False,
) -> Case:
    """A ``Case`` from particles in physical coordinates (see module docstring).

    spacing: fluid particle spacing dx (m); boundary_spacing: spacing along the walls (m).
    periodic_length: box length along each periodic axis (ignored elsewhere).
    gravity: default body force (m/s^2), overridden by ``options.gravity``.
    expected_velocity: the largest speed expected (m/s), for c0 and dt.
    depth: a characteristic fluid depth (m), for c0.
    free_surface: a point on the still free surface, for the hydrostatic initial density
    (None: uniform rest density).
    variable_box: read the periodic lengths from ``Params.box`` at call time (see ``Domain``).
    """
    dim = model.dimension
    fluid_position = np.asarray(fluid_position, float).reshape(-1, dim)
    boundary_position = np.asarray(boundary_position, float).reshape(-1, dim)
    g = np.asarray(options.gravity if options.gravity is not None else gravity, float)
    if g.shape != (dim,):
        raise ValueError(f"gravity must have {dim} components, got {g.tolist()}")
    h = options.smoothing_ratio * spacing
    support = make_kernel(model.kernel, dim).support * h
    r0 = options.wall_range if options.wall_range is not None else spacing
    cutoff = max(support, wall_model(model.wall).reach(r0))
    skin = options.neighbor_skin * spacing

    g_hydro = np.where(np.asarray(periodic), 0.0, g)
    c0 = options.sound_speed
    if c0 is None:
        c0 = max(10.0 * expected_velocity, 10.0 * math.sqrt(np.linalg.norm(g_hydro) * depth), 1e-12)
    dt = options.dt or time_step(h, c0, expected_velocity, float(np.linalg.norm(g)), 
                                 options.kinematic_viscosity, options.cfl, model)

    # Box: periodic axes as given; elsewhere the particles' extent plus a margin so that
    # nothing interacts across the wrap.
    everything = np.concatenate([fluid_position, boundary_position])
    margin = 2.0 * (cutoff + skin)
    offset = np.zeros(dim)
    box = np.zeros(dim)
    for d in range(dim):
        if periodic[d]:
            box[d] = periodic_length[d]
        else:
            offset[d] = margin - everything[:, d].min()
            box[d] = everything[:, d].max() - everything[:, d].min() + 2.0 * margin
    fluid_position = fluid_position + offset
    boundary_position = boundary_position + offset
    for d in range(dim):
        if periodic[d]:
            fluid_position[:, d] = np.mod(fluid_position[:, d], box[d])
            boundary_position[:, d] = np.mod(boundary_position[:, d], box[d])

    rho0 = options.rest_density
    if free_surface is not None:
        stiffness = c0**2 * rho0 / GAMMA
        head = (fluid_position - (np.asarray(free_surface) + offset)) @ g_hydro
        density = rho0 * (1.0 + rho0 * np.maximum(head, 0.0) / stiffness) ** (1.0 / GAMMA)
    else:
        density = np.full(len(fluid_position), rho0)
    mass = np.full(len(fluid_position), rho0 * spacing**dim)
    boundary_mass = np.full(len(boundary_position), rho0 * boundary_spacing**dim)
    velocity = np.zeros_like(fluid_position) if fluid_velocity is None else fluid_velocity

    params = make_params(
        dtype, boundary_position, boundary_normal, boundary_mass,
        gravity=g, rest_density=rho0, sound_speed=c0, smoothing_length=h,
        kinematic_viscosity=options.kinematic_viscosity, alpha=options.alpha,
        delta=options.delta, wall_strength=options.wall_strength, wall_range=r0,
        wall_p1=options.wall_p1, wall_p2=options.wall_p2,
        boundary_spacing=boundary_spacing, wall_roughness=options.wall_roughness,
        smagorinsky=options.smagorinsky, blin=options.blin,
        filter_width=spacing,
        mixing_length_cap=(options.mixing_length_cap if options.mixing_length_cap is not None
                           else 0.09 * depth),
        mixing_length_origin=options.mixing_length_origin,
        bed_level=offset[-1] + float((info or {}).get("bed_level", 0.0)), dt=dt, box=box,
    )
    cast = lambda x: jnp.asarray(x, dtype=dtype)  # noqa: E731
    n = len(fluid_position)
    state = State(
        position=cast(fluid_position), velocity=cast(velocity), density=cast(density),
        mass=cast(mass), acceleration=cast(np.zeros((n, dim))), density_rate=cast(np.zeros(n)),
        wall_acceleration=cast(np.zeros((n, dim))), wall_impulse=cast(np.zeros(dim)),
        shear_force=cast(np.zeros(dim)), shear_impulse=cast(np.zeros(dim)),
        time=cast(0.0),
        step=jnp.asarray(0, dtype=jnp.int32),
    )
    meta = dict(info or {})
    meta.update(spacing=spacing, boundary_spacing=boundary_spacing, origin_offset=offset.tolist())
    return Case(model=model, domain=Domain(tuple(float(b) for b in box), tuple(periodic),
                                          variable_box),
                cutoff=float(cutoff), skin=float(skin), params=params, state=state,
                info=tuple(sorted((k, _freeze(v)) for k, v in meta.items())))


def _freeze(value):
    if isinstance(value, (list, np.ndarray)):
        return tuple(np.asarray(value).tolist())
    return value
