"""Density summation: a periodic lattice at rest sums to rho0 and feels no force; runs are deterministic."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sphks
from sphks.driver import run


@pytest.mark.parametrize("dimension", [2, 3])
def test_summation_density_of_a_lattice_is_rest_density(dimension):
    side = 0.1 if dimension == 2 else 0.06
    case = sphks.periodic_box(dimension=dimension, side=side, spacing=0.01, velocity_amplitude=1e-9,
                              model=sphks.Model(dimension=dimension, density_scheme="summation",
                                                viscosity="none"),
                              options=sphks.PhysicsOptions(), dtype=jnp.float64)
    sim = sphks.make_simulation(case)
    nbrs = sim.allocate(case.state, case.params)
    d = jax.jit(sim.derivatives)(case.state.position, case.state.velocity, case.state.density,
                                 case.state.mass, nbrs, case.params)
    np.testing.assert_allclose(np.asarray(d.density), 1000.0, rtol=0.006)  # sum W dV ~ 1
    np.testing.assert_allclose(np.asarray(d.density), float(d.density[0]), rtol=1e-10)  # uniform
    assert float(jnp.abs(d.acceleration).max()) < 1e-6
    assert float(jnp.abs(d.density_rate).max()) == 0.0


def test_runs_are_deterministic():
    def once():
        case = sphks.falling_block(width=0.2, block_width=0.05, block_height=0.05,
                                   drop_height=0.02, spacing=0.01,
                                   model=sphks.Model(wall="monaghan_kos"),
                                   options=sphks.PhysicsOptions(alpha=0.05))
        state, _, _ = run(case, 2, 100)
        return np.asarray(state.position), np.asarray(state.density)

    (p1, r1), (p2, r2) = once(), once()
    assert np.array_equal(p1, p2) and np.array_equal(r1, r2)
