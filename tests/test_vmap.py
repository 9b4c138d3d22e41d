"""The step is a pure function of (state, nbrs, params): vmapped members equal single runs."""

import jax
import jax.numpy as jnp
import numpy as np

import sphks
from sphks.driver import advance_fn
from sphks.step import make_simulation


def test_vmap_over_wall_strength_equals_members_run_one_by_one():
    case = sphks.hydrostatic_tank(width=0.06, fluid_depth=0.05, spacing=0.01,
                                  model=sphks.Model(wall="lennard_jones"),
                                  options=sphks.PhysicsOptions(alpha=0.05), dtype=jnp.float64)
    base = case.params.set(wall_range=jnp.asarray(0.013))
    sim = make_simulation(case)
    nbrs = sim.allocate(case.state, base, extra_capacity=8)
    advance = advance_fn(sim, 40)

    def member(strength):
        params = base.set(wall_strength=strength)
        state, final_nbrs = advance(sim.init(case.state, nbrs, params), nbrs, params)
        return state.position, final_nbrs.did_buffer_overflow

    strengths = jnp.array([5.0, 10.0, 20.0])
    batched, overflow = jax.jit(jax.vmap(member))(strengths)
    assert not bool(jnp.any(overflow))
    for k, strength in enumerate(strengths):
        single, _ = jax.jit(member)(strength)
        np.testing.assert_allclose(np.asarray(batched[k]), np.asarray(single), rtol=0, atol=1e-12)
    # members really differ: the wall strength changes the motion
    assert float(jnp.abs(batched[0] - batched[2]).max()) > 1e-6
