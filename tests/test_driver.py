"""The chunked driver: a forced neighbour-list overflow is redone, not truncated."""

import dataclasses

import jax.numpy as jnp
import numpy as np

import sphks
from sphks.driver import run
from sphks.step import make_simulation


def test_overflowed_chunk_is_redone_and_matches_a_clean_run():
    # A tank starts with hydrostatic pressure, so pressure and wall forces act from step 0.
    case = sphks.hydrostatic_tank(width=0.1, fluid_depth=0.1, spacing=0.01,
                                  model=sphks.Model(wall="lennard_jones"),
                                  options=sphks.PhysicsOptions(alpha=0.05), dtype=jnp.float64)
    sim = make_simulation(case)
    reference, _, clean_reallocations = run(case, 3, 40, sim=sim)
    # An undersized list: allocated on the fluid spread to twice its spacing, so every
    # particle has about a quarter of its real neighbours.
    centre = jnp.mean(case.state.position, axis=0)
    spread = case.state.set(position=centre + 2.0 * (case.state.position - centre))
    small = sim.allocate(spread, case.params)
    proper = sim.allocate(case.state, case.params)
    assert small.max_occupancy < proper.max_occupancy
    assert bool(sim.neighbor_fn.update(
        jnp.concatenate([case.state.position, case.params.boundary.position]), small
    ).did_buffer_overflow)
    state, nbrs, reallocations = run(case, 3, 40, sim=sim, nbrs=small)
    assert clean_reallocations == 0
    assert reallocations >= 1
    assert not bool(nbrs.did_buffer_overflow)
    np.testing.assert_allclose(np.asarray(state.position), np.asarray(reference.position),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(state.velocity), np.asarray(reference.velocity),
                               rtol=0, atol=1e-10)
    assert int(state.step) == int(reference.step) == 120
    assert float(jnp.abs(reference.wall_acceleration).max()) > 1.0  # the walls did act


def test_overflow_inside_a_chunk_is_redone():
    """A list sized exactly to the start overflows only as the fluid rearranges mid-chunk."""
    case = sphks.falling_block(width=0.2, block_width=0.05, block_height=0.05, drop_height=0.015,
                               spacing=0.01, model=sphks.Model(wall="lennard_jones"),
                               options=sphks.PhysicsOptions(alpha=0.05), dtype=jnp.float64)
    sim = make_simulation(case)
    reference, _, clean_reallocations = run(case, 4, 150, sim=sim)
    probe = sim.allocate(case.state, case.params)
    occupancy = int(jnp.max(jnp.sum(probe.idx < probe.idx.shape[0], axis=1)))
    tight = dataclasses.replace(probe, idx=probe.idx[:, :occupancy], max_occupancy=occupancy)
    assert tight.max_occupancy < probe.max_occupancy
    assert not bool(sim.neighbor_fn.update(
        jnp.concatenate([case.state.position, case.params.boundary.position]), tight
    ).did_buffer_overflow)
    reports = []
    state, nbrs, reallocations = run(case, 4, 150, sim=sim, nbrs=tight, on_chunk=reports.append)
    assert clean_reallocations == 0
    assert reallocations >= 1 and reports[-1].reallocations == reallocations
    assert nbrs.max_occupancy > tight.max_occupancy
    np.testing.assert_allclose(np.asarray(state.position), np.asarray(reference.position),
                               rtol=0, atol=1e-12)
    assert float(jnp.abs(reference.wall_acceleration).max()) > 1.0  # it hit the bed
