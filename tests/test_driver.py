"""The chunked driver: a forced neighbour-list overflow is redone, not truncated.

Both tests share one case (a block of fluid dropped on the bed of a tank: wall forces act
once it lands), its compiled step and its clean reference run.
"""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import sphks
from sphks.driver import run
from sphks.step import make_simulation

CHUNKS, STEPS = 4, 150


@pytest.fixture(scope="module")
def clean():
    """(case, simulation, the clean run's final state) of the dropped block."""
    case = sphks.falling_block(width=0.2, block_width=0.05, block_height=0.05, drop_height=0.015,
                               spacing=0.01, model=sphks.Model(wall="lennard_jones"),
                               options=sphks.PhysicsOptions(alpha=0.05), dtype=jnp.float64)
    sim = make_simulation(case)
    reference, _, reallocations = run(case, CHUNKS, STEPS, sim=sim)
    assert reallocations == 0                       # the proper list never overflows
    assert float(jnp.abs(reference.wall_acceleration).max()) > 1.0   # it hit the bed
    return case, sim, reference


def _overflows(sim, case, nbrs) -> bool:
    return bool(sim.neighbor_fn.update(
        jnp.concatenate([case.state.position, case.params.boundary.position]), nbrs
    ).did_buffer_overflow)


def test_overflowed_chunk_is_redone_and_matches_a_clean_run(clean):
    case, sim, reference = clean
    # An undersized list: allocated on the fluid spread to twice its spacing, so every
    # particle has about a quarter of its real neighbours; it overflows in the first chunk.
    centre = jnp.mean(case.state.position, axis=0)
    spread = case.state.set(position=centre + 2.0 * (case.state.position - centre))
    small = sim.allocate(spread, case.params)
    assert small.max_occupancy < sim.allocate(case.state, case.params).max_occupancy
    assert _overflows(sim, case, small)
    state, nbrs, reallocations = run(case, CHUNKS, STEPS, sim=sim, nbrs=small)
    assert reallocations >= 1
    assert not bool(nbrs.did_buffer_overflow)
    np.testing.assert_allclose(np.asarray(state.position), np.asarray(reference.position),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(state.velocity), np.asarray(reference.velocity),
                               rtol=0, atol=1e-10)
    assert int(state.step) == int(reference.step) == CHUNKS * STEPS


def test_overflow_inside_a_chunk_is_redone(clean):
    """A list sized exactly to the start overflows only as the fluid rearranges mid-chunk."""
    case, sim, reference = clean
    probe = sim.allocate(case.state, case.params)
    occupancy = int(jnp.max(jnp.sum(probe.idx < probe.idx.shape[0], axis=1)))
    tight = dataclasses.replace(probe, idx=probe.idx[:, :occupancy], max_occupancy=occupancy)
    assert tight.max_occupancy < probe.max_occupancy
    assert not _overflows(sim, case, tight)
    reports = []
    state, nbrs, reallocations = run(case, CHUNKS, STEPS, sim=sim, nbrs=tight,
                                     on_chunk=reports.append)
    assert reallocations >= 1 and reports[-1].reallocations == reallocations
    assert nbrs.max_occupancy > tight.max_occupancy
    np.testing.assert_allclose(np.asarray(state.position), np.asarray(reference.position),
                               rtol=0, atol=1e-12)
