"""Fully periodic box, no walls, no body force: total momentum conserved to round-off."""

import jax.numpy as jnp
import numpy as np
import pytest

import sphks
from sphks.driver import run


@pytest.mark.parametrize("dimension, closure", [(2, "none"), (3, "none"), (2, "sps"),
                                                (2, "mixing_length"), (3, "sps")])
def test_total_momentum_is_conserved(dimension, closure):
    side = 0.1 if dimension == 2 else 0.05
    case = sphks.periodic_box(dimension=dimension, side=side, spacing=0.01, velocity_amplitude=0.5,
                              model=sphks.Model(dimension=dimension, viscosity="artificial+laminar",
                                                turbulence=closure),
                              options=sphks.PhysicsOptions(alpha=0.1, kinematic_viscosity=1e-3),
                              dtype=jnp.float64)
    momentum = lambda s: np.asarray(jnp.sum(s.mass[:, None] * s.velocity, axis=0))  # noqa: E731
    scale = float(jnp.sum(case.state.mass * jnp.linalg.norm(case.state.velocity, axis=1)))
    state, _, _ = run(case, 4, 50)
    assert state.position.dtype == jnp.float64
    drift = np.abs(momentum(state) - momentum(case.state)).max()
    assert drift < 1e-12 * scale
    # the flow really evolved (viscosity and pressure acted)
    change = float(jnp.abs(state.velocity - case.state.velocity).max())
    assert change > 1e-3
