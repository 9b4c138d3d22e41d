"""Turbulence closures on an imposed linear shear u = gamma z: gradient, |S|, nu_t, SPS stress."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sphks
from sphks.geometry import assemble_case
from sphks.geometry.common import lattice
from sphks.physics import turbulence

GAMMA, DX = 2.0, 0.01


def shear_case(turbulence_model, strain="particle", origin=0.0):
    fluid = lattice([0.0, 0.0], [0.3, 0.3], DX)
    velocity = np.zeros_like(fluid)
    velocity[:, 0] = GAMMA * fluid[:, 1]
    return assemble_case(
        model=sphks.Model(viscosity="laminar", turbulence=turbulence_model,
                          mixing_length_strain=strain),
        options=sphks.PhysicsOptions(kinematic_viscosity=1e-6, mixing_length_cap=0.02,
                                     mixing_length_origin=origin),
        fluid_position=fluid, boundary_position=np.zeros((0, 2)),
        boundary_normal=np.zeros((0, 2)), spacing=DX, boundary_spacing=DX,
        periodic=(False, False), periodic_length=(0.0, 0.0), gravity=(0.0, 0.0),
        expected_velocity=1.0, depth=0.3, fluid_velocity=velocity, dtype=jnp.float64,
        info=dict(bed_level=0.0))


def interior(case):
    x = np.asarray(case.state.position) - np.asarray(dict(case.info)["origin_offset"])
    return (x[:, 0] > 0.05) & (x[:, 0] < 0.25) & (x[:, 1] > 0.05) & (x[:, 1] < 0.25), x


def test_velocity_gradient_and_strain_of_a_linear_shear():
    case = shear_case("none")
    sim = sphks.make_simulation(case)
    nbrs = sim.allocate(case.state, case.params)
    # Rebuild the pair arrays the step uses and apply the closure's building blocks.
    idx = nbrs.idx
    x, v = case.state.position, case.state.velocity
    n = x.shape[0]
    valid = idx < n
    xj = jnp.take(x, jnp.minimum(idx, n - 1), axis=0)
    vj = jnp.take(v, jnp.minimum(idx, n - 1), axis=0)
    r = jnp.moveaxis(x[:, None, :] - xj, -1, 0)
    dist = jnp.sqrt(jnp.where(valid, jnp.sum(r**2, axis=0), 1.0))
    from sphks.physics.kernels import kernel
    k = kernel("wendland_c2", 2)
    grad_w = k.derivative_over_r(dist, case.params.smoothing_length) * r
    volume = jnp.where(valid, (case.state.mass / case.state.density)[0], 0.0)
    # the engine's pair layout: (neighbour slot, particle), vectors (d, slot, particle)
    terms = turbulence.velocity_gradient_terms(
        volume.T, jnp.moveaxis(vj - v[:, None, :], -1, 0).transpose(0, 2, 1),
        grad_w.transpose(0, 2, 1))
    g = jnp.sum(jnp.where(valid.T, terms, 0.0), axis=-2)
    s, magnitude = turbulence.strain_rate(g)
    inside, _ = interior(case)
    np.testing.assert_allclose(np.asarray(g[0, 1])[inside], GAMMA, rtol=0.01)
    np.testing.assert_allclose(np.asarray(g[1, 0])[inside], 0.0, atol=0.01 * GAMMA)
    np.testing.assert_allclose(np.asarray(magnitude)[inside], GAMMA, rtol=0.01)
    nu_t = turbulence.smagorinsky_viscosity(magnitude, 0.12, DX)
    np.testing.assert_allclose(np.asarray(nu_t)[inside], (0.12 * DX) ** 2 * GAMMA, rtol=0.02)
    tau = turbulence.sps_stress_over_density(s, magnitude, nu_t, 0.0066, DX)
    # shear stress tau_xz / rho = 2 nu_t S_xz = nu_t gamma; normal stress = -(2/3) C_I D^2 |S|^2
    np.testing.assert_allclose(np.asarray(tau[0, 1])[inside], (0.12 * DX) ** 2 * GAMMA**2, rtol=0.03)
    np.testing.assert_allclose(np.asarray(tau[0, 0])[inside],
                               -(2 / 3) * 0.0066 * DX**2 * GAMMA**2, rtol=0.03)


def test_mixing_length_grows_from_the_bed_and_is_capped():
    z = jnp.array([0.0, 0.01, 0.06, 0.2])   # kappa z = 0, 0.0041, 0.0246 (> cap), 0.082
    nu_t = turbulence.mixing_length_viscosity(jnp.full(4, GAMMA), z, cap=0.02)
    np.testing.assert_allclose(nu_t, [0.0, (0.41 * 0.01) ** 2 * GAMMA, 0.02**2 * GAMMA,
                                      0.02**2 * GAMMA], rtol=1e-12)


@pytest.mark.parametrize("closure, strain", [("sps", "particle"), ("mixing_length", "particle"),
                                             ("mixing_length", "layer")])
def test_uniform_shear_feels_no_net_force_in_the_bulk(closure, strain):
    """A linear shear has zero divergence of a uniform stress: interior accelerations vanish
    (the closures' sums are consistent), and total momentum is conserved."""
    case = shear_case(closure, strain)
    sim = sphks.make_simulation(case)
    nbrs = sim.allocate(case.state, case.params)
    d = jax.jit(sim.derivatives)(case.state.position, case.state.velocity, case.state.density,
                                 case.state.mass, nbrs, case.params)
    inside, x = interior(case)
    if closure == "mixing_length":  # nu_t is uniform only above the cap height 0.02/0.41
        inside = inside & (x[:, 1] > 0.1)
    a = np.asarray(d.acceleration)[inside]
    scale = (0.12 * DX) ** 2 * GAMMA**2 / DX if closure == "sps" else 0.02**2 * GAMMA**2 / DX
    assert np.abs(a).max() < 0.05 * scale
    total = np.asarray(jnp.sum(case.state.mass[:, None] * d.acceleration, axis=0))
    assert np.abs(total).max() < 1e-10 * float(jnp.sum(case.state.mass)) * scale


def test_strain_magnitude_has_a_finite_gradient_at_zero_strain():
    # A uniform flow has S = 0 exactly; d|S|/dG must not be inf * 0 = NaN there (it is 0),
    # and away from zero it is the analytic 2 S / |S| (simple shear: d|S|/dG_xz = 1).
    import jax
    import jax.numpy as jnp

    from sphks.physics.turbulence import strain_rate

    def magnitude(g):
        return strain_rate(g.reshape(2, 2, 1))[1][0]

    at_rest = jax.grad(magnitude)(jnp.zeros(4))
    assert bool(jnp.all(jnp.isfinite(at_rest))) and float(jnp.abs(at_rest).max()) == 0.0
    shear = jax.grad(magnitude)(jnp.array([0.0, 3.0, 0.0, 0.0]))   # G_xz = du/dz = 3
    assert float(magnitude(jnp.array([0.0, 3.0, 0.0, 0.0]))) == pytest.approx(3.0)
    assert float(shear[1]) == pytest.approx(1.0) and float(shear[2]) == pytest.approx(1.0)


def jittered_layers(dimension, n_along=16, n_layers=15, dx=0.02, z0=0.11, seed=0):
    """Particles on a lattice of ``n_layers`` horizontal layers, jittered by 0.1 dx."""
    rng = np.random.default_rng(seed)
    axes = [np.arange(n_along) * dx] * (dimension - 1) + [np.arange(n_layers) * dx + z0]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dimension)
    return grid + rng.normal(0.0, 0.1 * dx, grid.shape)


@pytest.mark.parametrize("dimension", [2, 3])
def test_layer_mean_shear_of_linear_and_quadratic_profiles(dimension):
    """A linear profile u = a z has |dU/dz| = a at every particle (the bed and surface layers
    included: one-sided differences are exact for it); u = b z^2 has 2 b z inside, to the
    layer width's linear-interpolation error."""
    x = jittered_layers(dimension)
    z = x[:, -1]
    mass = jnp.full(z.shape, 0.4)
    a, b = 3.0, 10.0
    for along in range(dimension - 1):   # the shear of any horizontal component
        velocity = np.zeros((dimension, z.size))
        velocity[along] = a * z
        shear = turbulence.layer_mean_shear(jnp.asarray(z), jnp.asarray(velocity), mass, 0.02, 30)
        np.testing.assert_allclose(np.asarray(shear), a, rtol=1e-9)
    velocity = np.zeros((dimension, z.size))
    velocity[0] = b * z**2
    velocity[-1] = 0.7   # the vertical component does not enter
    shear = np.asarray(turbulence.layer_mean_shear(jnp.asarray(z), jnp.asarray(velocity), mass,
                                                   0.02, 30))
    inside = (z > 0.14) & (z < 0.36)
    np.testing.assert_allclose(shear[inside], 2 * b * z[inside], atol=0.1 * 2 * b * 0.02)


def test_layer_mean_shear_averages_particle_noise_and_ignores_inert_particles():
    """Velocity noise of rms 0.15 m/s (the study channel's) barely moves the layer-mean
    shear of a 256-particle layer, while its particle-scale gradient, ~0.15 m/s over a
    spacing, is larger than the shear itself; massless padding particles carry no weight."""
    rng = np.random.default_rng(1)
    x = jittered_layers(3)
    z = x[:, -1]
    velocity = rng.normal(0.0, 0.15, (3, z.size))
    velocity[0] += 3.0 * z
    mass = jnp.full(z.shape, 0.4)
    shear = np.asarray(turbulence.layer_mean_shear(jnp.asarray(z), jnp.asarray(velocity), mass,
                                                   0.02, 30))
    inside = (z > 0.14) & (z < 0.36)
    assert abs(shear[inside].mean() - 3.0) < 0.15 and shear[inside].std() < 0.5
    assert 0.15 / 0.02 > 2 * 3.0   # the noise's own gradient scale dwarfs the shear
    padded_z = np.concatenate([z, [0.2, 0.25]])
    padded_v = np.concatenate([velocity, np.full((3, 2), 50.0)], axis=1)
    padded_m = jnp.concatenate([mass, jnp.zeros(2)])
    padded = turbulence.layer_mean_shear(jnp.asarray(padded_z), jnp.asarray(padded_v), padded_m,
                                         0.02, 30)
    np.testing.assert_allclose(np.asarray(padded)[:z.size], shear, rtol=1e-6)


def test_layer_mean_shear_has_finite_gradients():
    """Differentiable in the particles' heights and velocities, including at zero shear."""
    x = jittered_layers(2)
    z = jnp.asarray(x[:, -1])
    mass = jnp.full(z.shape, 0.4)

    def total(z, velocity):
        return jnp.sum(turbulence.layer_mean_shear(z, velocity, mass, 0.02, 30))

    for u in (jnp.zeros((2, z.size)), jnp.stack([3.0 * z + 0.1 * jnp.sin(40 * z), 0 * z])):
        gz, gv = jax.grad(total, argnums=(0, 1))(z, u)
        assert bool(jnp.all(jnp.isfinite(gz))) and bool(jnp.all(jnp.isfinite(gv)))
    # d/du of the summed shear of u = 3 z + eps: moving one particle's u changes its layers' means
    assert float(jnp.abs(gv).max()) > 0.0


@pytest.mark.parametrize("strain", ["particle", "layer"])
def test_mixing_length_starts_at_its_origin(strain):
    """Below its origin the mixing length is zero: with the origin above every particle the
    closure adds nothing (accelerations equal the laminar ones), with it at the bed it does."""
    def accelerations(case):
        sim = sphks.make_simulation(case)
        nbrs = sim.allocate(case.state, case.params)
        return np.asarray(sim.derivatives(case.state.position, case.state.velocity,
                                          case.state.density, case.state.mass, nbrs,
                                          case.params).acceleration)

    # a profile with curvature, so that any eddy viscosity leaves a net force
    base = shear_case("none")
    z = np.asarray(base.state.position)[:, 1]
    curved = np.asarray(base.state.velocity).copy()
    curved[:, 0] = 20.0 * (z - z.min()) ** 2
    with_velocity = lambda case: case.set(state=case.state.set(velocity=jnp.asarray(curved)))  # noqa: E731
    laminar = accelerations(with_velocity(base))
    above = accelerations(with_velocity(shear_case("mixing_length", strain, origin=1.0)))
    at_bed = accelerations(with_velocity(shear_case("mixing_length", strain, origin=0.0)))
    np.testing.assert_allclose(above, laminar, rtol=1e-12, atol=1e-12)
    assert np.abs(at_bed - laminar).max() > 1e3 * np.abs(laminar).max()
