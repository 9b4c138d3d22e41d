"""The float32 gradient of the benchmark channel, shrunk: finite in every Params field and
in agreement with float64.

The case is ``benchmarks/bench_engine.py gradient``'s Poiseuille channel (no-slip walls,
laminar viscosity, the same spacing and smoothing length) cut to 0.25 m x 0.2 m (180 fluid
and 72 wall particles); the scalar is the fluid's x momentum after K steps from rest, the
gradient with respect to all of ``Params``. Its lattice puts wall particles exactly 2 h
(3 spacings) from fluid particles, as in the full channel: in float32 some of those pairs
land at q = 2 - 1e-7, where the no-slip wall's extrapolation divided by a weight sum of
~1e-26 whose square underflows, and the gradient was NaN in 9 fields after one step
(``physics.walls.WEIGHT_FLOOR``).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sphks
from sphks.driver import advance_fn

K = 5

# Per field, elementwise, |g32 - g64| <= RTOL |g64| + ATOL |M| / |theta| (theta the
# parameter's value, its largest element for an array, M the momentum). ATOL bounds the
# error of the sensitivity theta dM/dtheta by 1e-6 M: the float32 momentum itself agrees
# with float64 to 1.7e-7 relative, and the fields the momentum barely depends on
# (rest_density, sound_speed, delta: theta dM/dtheta under 2e-6 M, so their float32 values
# are rounding, e.g. rest_density 0.7 % off) differ by at most 1.3e-8 M. RTOL covers the
# fields that matter: measured, the largest relative difference is 4.4e-6 (smoothing_length;
# gravity, nu, dt, the boundary's positions and masses 4e-8 to 7e-7), and no field uses more
# than a tenth of its tolerance.
RTOL, ATOL = 1e-4, 1e-6


def channel(dtype):
    case = sphks.poiseuille(channel_width=0.25, length=0.2, spacing=0.0167, body_force=0.8,
                            model=sphks.Model(wall="no_slip", viscosity="laminar"),
                            options=sphks.PhysicsOptions(kinematic_viscosity=0.1), dtype=dtype)
    sim = sphks.make_simulation(case)
    nbrs = sim.allocate(case.state, case.params, extra_capacity=4)
    advance = advance_fn(sim, K)

    def momentum(params):
        state, _ = advance(sim.init(case.state, nbrs, params), nbrs, params)
        return jnp.sum(state.mass * state.velocity[:, 0])

    # one program per dtype, the value with the gradient: the two compilations are the
    # module's cost (~10-15 s each on a shared 2-core machine), the runs a few ms each
    return case, jax.jit(jax.value_and_grad(momentum))


@pytest.fixture(scope="module")
def gradients():
    out = {}
    for dtype in (jnp.float32, jnp.float64):
        case, value_and_grad = channel(dtype)
        value, grads = value_and_grad(case.params)
        out[dtype] = case, value_and_grad, float(value), grads
    return out


def fields(tree):
    """(name, leaf) of a Params pytree, boundary arrays as boundary.position etc."""
    paths, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(path), np.asarray(leaf)) for path, leaf in paths]


def test_float32_gradient_is_finite_in_every_field(gradients):
    case, _, value, grads = gradients[jnp.float32]
    assert case.n_fluid + case.n_boundary < 300
    assert np.isfinite(value)
    nan = [name for name, leaf in fields(grads) if not np.isfinite(leaf).all()]
    assert nan == []
    assert all(leaf.dtype == np.float32 for _, leaf in fields(grads))


def test_float32_gradient_agrees_with_float64(gradients):
    case32, _, m32, g32 = gradients[jnp.float32]
    case64, _, m64, g64 = gradients[jnp.float64]
    assert m32 == pytest.approx(m64, rel=1e-6)
    mattering = 0
    for (name, a), (_, b), (_, theta) in zip(fields(g32), fields(g64), fields(case64.params)):
        scale = np.max(np.abs(theta)) if np.any(theta) else 1.0
        tolerance = RTOL * np.abs(b) + ATOL * abs(m64) / scale
        worst = np.max(np.abs(a - b) - tolerance)
        assert worst <= 0, f"{name}: float32 {a.ravel()[:4]} against float64 {b.ravel()[:4]}"
        mattering += bool(np.max(np.abs(b)) * scale > 1e-3 * abs(m64))
    assert mattering >= 5  # gravity, h, nu, dt, the boundary: the comparison has teeth


@pytest.mark.parametrize("field, relative_eps", [("kinematic_viscosity", 1e-6),
                                                 ("smoothing_length", 1e-6)])
def test_float64_gradient_matches_central_differences(gradients, field, relative_eps):
    case, value_and_grad, _, grads = gradients[jnp.float64]
    theta = getattr(case.params, field)
    eps = relative_eps * float(theta)
    fd = (float(value_and_grad(case.params.set(**{field: theta + eps}))[0])
          - float(value_and_grad(case.params.set(**{field: theta - eps}))[0])) / (2 * eps)
    assert abs(fd) > 1e-3
    assert float(getattr(grads, field)) == pytest.approx(fd, rel=1e-6)
    # and float32 with it
    assert float(getattr(gradients[jnp.float32][3], field)) == pytest.approx(fd, rel=RTOL)
