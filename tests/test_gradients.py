"""jax.grad through K steps against central finite differences (float64).

The scalar is the fluid's vertical momentum after K steps of a Lennard-Jones tank whose
bottom layer starts inside the wall range, so the wall force acts throughout; gradients
are taken with respect to the wall strength D and to the boundary particles' positions.
"""

import jax
import jax.numpy as jnp
import pytest

import sphks
from sphks.driver import advance_fn
from sphks.step import make_simulation

K = 60


@pytest.fixture(scope="module")
def setup():
    case = sphks.hydrostatic_tank(width=0.06, fluid_depth=0.05, spacing=0.01,
                                  model=sphks.Model(wall="lennard_jones", viscosity="artificial"),
                                  options=sphks.PhysicsOptions(alpha=0.05), dtype=jnp.float64)
    params = case.params.set(wall_range=jnp.asarray(0.013))  # fluid starts 0.01 m away
    sim = make_simulation(case)
    nbrs = sim.allocate(case.state, params, extra_capacity=8)  # room for the K steps
    advance = advance_fn(sim, K)

    def vertical_momentum(params):
        state = sim.init(case.state, nbrs, params)
        final, final_nbrs = advance(state, nbrs, params)
        return jnp.sum(final.mass * final.velocity[:, -1]), final_nbrs

    value_and_grad = jax.jit(jax.value_and_grad(vertical_momentum, has_aux=True))
    (value, final_nbrs), grads = value_and_grad(params)
    assert not bool(final_nbrs.did_buffer_overflow)
    return jax.jit(lambda p: vertical_momentum(p)[0]), params, value, grads


def central_difference(f, params, perturb, eps):
    return (f(perturb(params, eps)) - f(perturb(params, -eps))) / (2 * eps)


def test_gradient_wrt_wall_strength(setup):
    f, params, value, grads = setup
    fd = central_difference(f, params, lambda p, e: p.set(wall_strength=p.wall_strength + e), 1e-4)
    assert abs(float(grads.wall_strength)) > 1e-6  # the wall matters
    assert float(grads.wall_strength) == pytest.approx(float(fd), rel=1e-5)


def test_gradient_wrt_boundary_positions(setup):
    f, params, value, grads = setup
    # Raise the bed (the lowest boundary row) and push the left wall inwards.
    x, z = params.boundary.position[:, 0], params.boundary.position[:, -1]
    bed = (z < z.min() + 1e-9).astype(jnp.float64)
    left = (x < x.min() + 1e-9).astype(jnp.float64)
    zero = jnp.zeros_like(z)
    for direction in (jnp.stack([zero, bed], axis=1), jnp.stack([left, zero], axis=1)):
        def perturb(p, e, direction=direction):
            return p.set(boundary=p.boundary.set(position=p.boundary.position + e * direction))

        fd = central_difference(f, params, perturb, 1e-7)  # LJ is steep: small eps
        analytic = jnp.sum(grads.boundary.position * direction)
        assert abs(float(analytic)) > 1e-4
        assert float(analytic) == pytest.approx(float(fd), rel=1e-6)
    assert float(jnp.abs(grads.boundary.position).max()) > 1e-3


def coincident_pair_tank(dtype):
    """The walls' vertical force on the fluid (N/m) as a function of Params, for a small LJ
    tank whose fluid particle 1 sits 1e-9 m from particle 0 (0 in float32)."""
    case = sphks.hydrostatic_tank(width=0.06, fluid_depth=0.05, spacing=0.01,
                                  model=sphks.Model(wall="lennard_jones", viscosity="artificial"),
                                  options=sphks.PhysicsOptions(alpha=0.05), dtype=dtype)
    offset = jnp.asarray([1e-9, 0.0], dtype)
    state = case.state.set(position=case.state.position.at[1].set(case.state.position[0] + offset))
    params = case.params.set(wall_range=jnp.asarray(0.013, dtype))
    sim = make_simulation(case)
    nbrs = sim.allocate(state, params)

    def bed_push(params):
        d = sim.derivatives(state.position, state.velocity, state.density, state.mass, nbrs,
                            params)
        return jnp.sum(state.mass * d.wall_acceleration[:, -1])

    return bed_push, params


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_coincident_fluid_particles_leave_the_wall_gradient_finite(dtype):
    # Two fluid particles on top of each other (the kernel has no hard core, so they can
    # get there): the wall law evaluated on that fluid-fluid pair overflows, and the
    # masked inf used to turn its zero cotangent into NaN. The gradient w.r.t. D must be
    # finite and equal the float64 central difference.
    # jitted, as the steps run (op by op, the eager gradient took 20-40 s to compile)
    bed_push, params = coincident_pair_tank(dtype)
    grad = float(jax.jit(jax.grad(bed_push))(params).wall_strength)
    f64, p64 = coincident_pair_tank(jnp.float64)
    f64, eps = jax.jit(f64), 1e-3
    fd = (float(f64(p64.set(wall_strength=p64.wall_strength + eps)))
          - float(f64(p64.set(wall_strength=p64.wall_strength - eps)))) / (2 * eps)
    assert abs(fd) > 1e-3       # the wall pushes
    assert grad == pytest.approx(fd, rel=1e-5 if dtype == jnp.float32 else 1e-9)
