"""The right-hand side: density rate, density and accelerations of the fluid particles,
composed from a wall model (``physics.wall_models``) and a turbulence closure
(``physics.closures``) chosen when the step is built.

Two passes over each fluid particle's neighbour row (``neighbours.neighbour_sums``):

1. the density pass: continuity with diffusion (or density summation), and the
   closure's pair terms (the velocity gradient);
2. between the passes, the closure's per-particle data (an eddy viscosity, a stress) and
   the wall model's state (wall density, data such as normals or an extrapolated
   velocity);
3. the acceleration pass: the symmetric pressure gradient, artificial and laminar
   viscosity (with the closure's pair viscosity), the closure's and the wall model's
   pair accelerations, in that order.

Each pass gathers one structure-of-arrays table of the neighbours' rows (position,
velocity, mass, density, and the models' named data; ``pairs.named_table``). The
neighbours' p/rho^2 follows from their gathered density by the Tait law (cheaper per
pair than another gathered row; for a wall model whose particles are SPH particles it
is the wall pressure, since the wall density is its Tait inverse).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from .neighbours import neighbour_sums
from .physics import density as density_terms
from .physics import viscosity as viscous_terms
from .physics.eos import tait_pressure
from .physics.kernels import kernel as make_kernel
from .physics.pairs import Flow, Pairs, Passes, join, named_table, zeros_for
from .physics.vectors import norm2


class Derivatives(NamedTuple):
    """Time derivatives at one configuration.

    acceleration (N, d) m/s^2; density_rate (N,) kg/m^3/s; wall_acceleration (N, d) m/s^2
    (the part due to boundary particles); density (N,) kg/m^3 (the density used, which
    differs from the input only with density summation); shear_acceleration (N, d) m/s^2:
    the part of wall_acceleration a wall-shear law exerts (``WallModel.shear_acceleration``;
    zero without one).
    """

    acceleration: jax.Array
    density_rate: jax.Array
    wall_acceleration: jax.Array
    density: jax.Array
    shear_acceleration: jax.Array | None = None


def make_derivatives(case, displacement: Callable, wall, closure,
                     neighbour_block: int | None = None) -> Callable:
    """``derivatives(position, velocity, density, mass, nbrs, params, density_dt=0.0)``.

    case: its model (kernel, viscosity, density scheme), domain and static sizes;
    displacement: the minimum image (``space.minimum_image``); wall, closure: prepared
    wall model and closure (``prepared(case)``); neighbour_block: neighbour columns
    summed together (None: by backend, ``neighbours.default_neighbour_block``).
    """
    model, domain = case.model, case.domain
    n_fluid, n_boundary = case.n_fluid, case.n_boundary
    n_total = n_fluid + n_boundary
    kern = make_kernel(model.kernel, model.dimension)
    variable_box = domain.variable_box
    periodic_axes = jnp.asarray(domain.periodic)
    far = 4.0 * case.cutoff
    summation = model.density_scheme == "summation"
    diffusion = model.density_diffusion
    walls_viscous = wall.walls_are_sph or model.wall_viscous

    def geometry(centre, neighbour_position, valid, params):
        """r_ij = x_i - x_j ((d, c, n)) for centres (d, n), r^2 and r; empty slots sit far away."""
        r_ij = displacement(centre[:, None, :], neighbour_position, axis=0,
                            box=params.box[:, None, None] if variable_box else None)
        r2 = jnp.where(valid, norm2(r_ij), far**2)
        return r_ij, r2, jnp.sqrt(r2)

    def sums(pair_terms, rows, pad_index):
        return neighbour_sums(pair_terms, rows, pad_index, neighbour_block)

    passes = Passes(kern, geometry, sums)

    def derivatives(position, velocity, density, mass, nbrs, params,
                    density_dt=0.0) -> Derivatives:
        """Density rate, new density and accelerations in two passes over the pairs.

        The density is advanced first, rho' = rho + density_dt * drho/dt (or summed), and
        the pressure forces use rho'. With the leapfrog this makes the (rho, v) acoustic
        pair a Stormer-Verlet update; evaluating both rates at the same state instead is
        a forward-Euler oscillator that slowly amplifies sound waves.
        """
        h, rho0, c0 = params.smoothing_length, params.rest_density, params.sound_speed
        boundary = params.boundary
        x_i, v_i = position.T, velocity.T  # (d, n)
        v_own = v_i[:, None, :]  # broadcasts against (d, c, n) pair vectors
        fluid_rows = nbrs.idx[:n_fluid]

        def table(particle_density, wall_density, theirs):
            """The pass's table over [fluid; boundary], walls at rest; ``theirs``: models' data."""
            return named_table(dict(
                position=join(position.T, boundary.position.T),
                velocity=join(velocity.T, jnp.zeros_like(boundary.position.T)),
                mass=join(mass, boundary.mass),
                density=join(particle_density, wall_density),
                theirs=theirs))

        def pairs(gather, columns) -> Pairs:
            """The kinematics of the pairs (i, columns[k, i]) from the pass's table."""
            valid = columns < n_total
            from_fluid = columns < n_fluid
            j = gather(columns)
            r_ij, r2, dist = geometry(x_i, j["position"], valid, params)
            dw_over_r = kern.derivative_over_r(dist, h)
            r2_eta = r2 + viscous_terms.REGULARISER * h**2
            m_j = j["mass"]
            rho_j = jnp.where(valid, j["density"], rho0)  # the padding column holds zeros
            # The volume m/rho is formed per pair (on XLA's CPU backend a gathered value
            # costs more than the division); padding columns hold m = 0.
            return Pairs(
                valid=valid, from_fluid=from_fluid, from_wall=valid & ~from_fluid,
                sph=valid if wall.walls_are_sph else from_fluid, r_ij=r_ij, dist=dist,
                far=far, r2_eta=r2_eta, grad_w=dw_over_r * r_ij,
                r_dot_grad_over_r2=dw_over_r * r2 / r2_eta, velocity_i=v_own,
                v_ij=v_own - j["velocity"], m_j=m_j, rho_j=rho_j, volume_j=m_j / rho_j,
                theirs=j["theirs"])

        # Pass 1: the density (continuity with diffusion, or summation) and the closure's
        # terms. Walls enter the continuity equation at rest with their nominal volume m/rho0.
        kinematics = table(density, jnp.full((n_boundary,), rho0, density.dtype), {})
        hydro_gravity = jnp.where(periodic_axes, 0.0, params.gravity)

        def density_terms_of(columns):
            p = pairs(kinematics, columns)
            terms = {"closure": closure.density_pass_terms(p)}
            if summation:
                terms["mass_w"] = jnp.where(p.sph, p.m_j * kern.value(p.dist, h), 0.0)
            else:
                rate = jnp.where(p.sph, density_terms.continuity_rate(
                    density, p.volume_j, p.v_ij, p.grad_w), 0.0)
                if diffusion != "none":
                    hydro = None
                    if diffusion == "fourtakas":
                        hydro = density_terms.hydrostatic_density_difference(
                            p.r_ij, hydro_gravity, rho0, c0)
                    rate = rate + jnp.where(p.from_fluid, density_terms.diffusion_rate(
                        density, p.rho_j, p.volume_j, p.r_dot_grad_over_r2, params.delta,
                        h, c0, hydro), 0.0)
                terms["rate"] = rate
            return terms

        first = sums(density_terms_of, fluid_rows, n_total)
        if summation:
            new_density = density_terms.summation_density(first["mass_w"], mass,
                                                          kern.value(0.0, h))
            density_rate = jnp.zeros_like(density)
        else:
            density_rate = first["rate"]
            new_density = density + density_dt * density_rate
        pressure = tait_pressure(new_density, rho0, c0)
        flow = Flow(x_i, v_i, mass, new_density, pressure)

        # Between the passes: the closure's per-particle data and the walls' state.
        own = closure.particle_data(first["closure"], flow, params)
        walls = wall.wall_state(flow, nbrs, passes, params)
        dynamics = table(new_density, walls.density, dict(
            closure=join(own, zeros_for(own, n_boundary)),
            wall=join(zeros_for(walls.data, n_fluid), walls.data)))

        # Pass 2: the accelerations.
        own_p_over_rho2 = pressure / new_density**2
        nu = params.kinematic_viscosity if model.laminar_viscosity else 0.0

        def acceleration_terms(columns):
            p = pairs(dynamics, columns)
            # each model sees its own gathered data; all see the wall's relative velocity
            v_ij = wall.relative_velocity(p._replace(theirs=p.theirs["wall"]))
            wall_pairs = p._replace(v_ij=v_ij, theirs=p.theirs["wall"])
            p = p._replace(v_ij=v_ij, theirs=p.theirs["closure"])
            sph, m_j, rho_j = p.sph, p.m_j, p.rho_j
            p_over_rho2_j = tait_pressure(rho_j, rho0, c0) / rho_j**2
            pair_acc = jnp.where(sph, -m_j * (own_p_over_rho2 + p_over_rho2_j), 0.0) * p.grad_w
            if model.artificial_viscosity:
                art = viscous_terms.artificial_viscosity(
                    params.alpha, h, c0, new_density, rho_j, m_j, v_ij, p.r_ij, p.r2_eta,
                    p.grad_w)
                pair_acc = pair_acc + jnp.where(sph, art, 0.0)
            eddy = closure.pair_viscosity(own, p)
            if model.laminar_viscosity or eddy is not None:
                lam = viscous_terms.laminar_viscosity(
                    nu if eddy is None else nu + eddy, new_density, rho_j, m_j, v_ij,
                    p.r_dot_grad_over_r2)
                pair_acc = pair_acc + jnp.where(p.valid if walls_viscous else p.from_fluid,
                                                lam, 0.0)
            for term in (closure.pair_acceleration(own, p, params),
                         wall.pair_acceleration(wall_pairs, params)):
                if term is not None:
                    pair_acc = pair_acc + term
            shear = wall.shear_acceleration(wall_pairs, params)
            return (pair_acc, jnp.where(p.from_wall, pair_acc, 0.0)) + (
                () if shear is None else (jnp.where(p.from_wall, shear, 0.0),))

        acceleration, wall_acc, *shear = sums(acceleration_terms, fluid_rows, n_total)
        shear_acc = shear[0].T if shear else jnp.zeros_like(wall_acc.T)
        return Derivatives(acceleration.T + params.gravity, density_rate, wall_acc.T, new_density,
                           shear_acc)

    return derivatives
