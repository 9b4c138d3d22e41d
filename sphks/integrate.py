"""The time integrator: kick-drift-kick leapfrog (velocity Verlet), one force evaluation a step.

v_half = v + dt/2 a; x' = x + dt v_half; rho' = rho + dt drho/dt(x', v_half, rho);
a' = a(x', v_half, rho'); v' = v_half + dt/2 a'. Density is updated with the positions
(drift), so the acoustic (rho, v) pair is integrated symplectically. Positions stay
wrapped in the periodic box. The walls' force on the fluid is integrated alongside
(``State.wall_impulse``, trapezoidal like the velocity update), and a wall-shear law's
part of it on its own (``State.shear_impulse``).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp

from .case import Params, State


class Leapfrog(NamedTuple):
    """The integrator's pure functions.

    init_fn(state, nbrs, params) -> state with its derivatives filled in.
    step_fn(state, nbrs, params) -> (state, nbrs): one step, the list updated in between.
    drift(state, params) -> (v_half, x'); kick(state, v_half, x', nbrs, params) -> state:
    the two halves of ``step_fn`` around the list update, for batched runs that decide
    the rebuild for the whole batch.
    """

    init_fn: Callable
    step_fn: Callable
    drift: Callable
    kick: Callable


def shear_force(mass, d):
    """The wall-shear law's force on the fluid (N; per unit depth in 2D), sum m a_shear."""
    return jnp.sum(mass[:, None] * d.shear_acceleration, axis=0)


def leapfrog(derivatives: Callable, shift: Callable, update: Callable,
             variable_box: bool) -> Leapfrog:
    """The leapfrog of a right-hand side.

    derivatives(position, velocity, density, mass, nbrs, params, density_dt=0.0) ->
    ``rhs.Derivatives`` (the density advanced by density_dt first);
    shift(position, dr, traced_box=None): the periodic wrap (``space.periodic_shift``);
    update(position, nbrs, params): the neighbour list brought up to date;
    variable_box: wrap with the traced ``Params.box``.
    """

    def init_fn(state: State, nbrs, params: Params) -> State:
        d = derivatives(state.position, state.velocity, state.density, state.mass, nbrs, params)
        force = shear_force(state.mass, d)   # (d,): shapes static from here on
        return state.set(acceleration=d.acceleration, density_rate=d.density_rate,
                         wall_acceleration=d.wall_acceleration, density=d.density,
                         shear_force=force, shear_impulse=state.shear_impulse + 0 * force)

    def drift(state: State, params: Params):
        """The first half kick and the drift: (v_half, x')."""
        velocity_half = state.velocity + 0.5 * params.dt * state.acceleration
        position = shift(state.position, params.dt * velocity_half,
                         params.box if variable_box else None)
        return velocity_half, position

    def kick(state: State, velocity_half, position, nbrs, params: Params) -> State:
        """Derivatives at (x', v_half) with an up-to-date list, and the second half kick."""
        dt = params.dt
        d = derivatives(position, velocity_half, state.density, state.mass, nbrs, params, dt)
        force = shear_force(state.mass, d)
        return state.set(
            position=position,
            velocity=velocity_half + 0.5 * dt * d.acceleration,
            density=d.density,
            acceleration=d.acceleration,
            density_rate=d.density_rate,
            wall_acceleration=d.wall_acceleration,
            wall_impulse=state.wall_impulse + 0.5 * dt * jnp.sum(
                state.mass[:, None] * (state.wall_acceleration + d.wall_acceleration), axis=0),
            shear_force=force,
            shear_impulse=state.shear_impulse + 0.5 * dt * (state.shear_force + force),
            time=state.time + dt,
            step=state.step + 1,
        )

    def step_fn(state: State, nbrs, params: Params):
        velocity_half, position = drift(state, params)
        nbrs = update(position, nbrs, params)
        return kick(state, velocity_half, position, nbrs, params), nbrs

    return Leapfrog(init_fn, step_fn, drift, kick)
