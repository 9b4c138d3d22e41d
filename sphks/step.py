"""The compiled physics: a case's choices become one pure ``step(state, nbrs, params)``.

``make_simulation`` composes the pieces, each its own module: the neighbour space
(``space``: minimum image, pair distance, periodic wrap), the neighbour lists and their
blocked row sums (``neighbours``), the right-hand side (``rhs``) with the wall
model and turbulence closure that ``Model.wall`` and ``Model.turbulence`` name in their
registries (``physics.wall_models``, ``physics.closures``), and the leapfrog
(``integrate``). The choices are values fixed here; the step never tests which it has.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

from jax_md import partition

from .case import Case
from .integrate import leapfrog
from .neighbours import neighbour_lists
from .physics import closures, wall_models
from .rhs import make_derivatives
from .space import minimum_image, periodic_shift


class Simulation(NamedTuple):
    """The compiled pieces of a case (all pure functions; jit/vmap/grad them freely).

    neighbor_fn: jax-md ``NeighborListFns`` over ``[fluid; boundary]`` positions.
    positions(fluid_position, params): those ``[fluid; boundary]`` positions.
    allocate(state, params): a neighbour list for the state.
    update(fluid_position, nbrs, params): the list brought up to date (rebuilt if needed).
    derivatives(position, velocity, density, mass, nbrs, params) -> Derivatives.
    init(state, nbrs, params) -> state with its derivatives filled in.
    step(state, nbrs, params) -> (state, nbrs): one leapfrog step.
    displacement, shift: the space functions of the domain (``space``).
    drift(state, params) -> (v_half, x'); kick(state, v_half, x', nbrs, params) -> state:
    the two halves of ``step`` around the list update, for batched runs that decide the
    rebuild for the whole batch (needs_rebuild(x', nbrs, params) -> bool;
    rebuild(x', nbrs, params) -> nbrs).
    """

    neighbor_fn: partition.NeighborListFns
    positions: Callable
    allocate: Callable
    update: Callable
    derivatives: Callable
    init: Callable
    step: Callable
    displacement: Callable
    shift: Callable
    drift: Callable
    kick: Callable
    needs_rebuild: Callable
    rebuild: Callable


def make_simulation(case: Case, neighbour_block: int | None = None) -> Simulation:
    """Compile-ready functions for ``case`` (its model, domain and static sizes).

    ``neighbour_block``: neighbour columns summed together (``neighbours.neighbour_sums``);
    None chooses by backend (``neighbours.default_neighbour_block``).
    """
    wall = wall_models.wall_model(case.model.wall).prepared(case)
    closure = closures.closure(case.model.turbulence).prepared(case)
    displacement = minimum_image(case.domain)
    shift = periodic_shift(case.domain, case.dtype)
    lists = neighbour_lists(case, displacement, keep_boundary_rows=wall.keeps_wall_rows)
    derivatives = make_derivatives(case, displacement, wall, closure, neighbour_block)
    integrator = leapfrog(derivatives, shift, lists.update, case.domain.variable_box)
    return Simulation(lists.neighbor_fn, lists.positions, lists.allocate, lists.update,
                      derivatives, integrator.init_fn, integrator.step_fn, displacement, shift,
                      integrator.drift, integrator.kick, lists.needs_rebuild, lists.rebuild)
