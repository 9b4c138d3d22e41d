"""The log-law wall stress (wall_models.log_law, wall = "lennard_jones+log_law").

A small periodic film (8 x 5 fluid particles, dx = 0.01 m) over a flat bed row: the law
against its implicit formula solved independently (scipy's brentq), the force it exerts
on an imposed shear against tau_w x bed length summed in numpy (and in 3D, periodic in x
and y, against tau_w x bed area along the mean velocity), the fluid's momentum
change against the wall impulse it reports, the Lennard-Jones wall untouched, the
gradient with respect to k_s against central differences (float64), vmap over k_s, and
bad config values.
"""

from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from sphks import Model, PhysicsOptions, assemble_case
from sphks.cli import EXIT_CONFIG, main
from sphks.config import ConfigError, validate
from sphks.driver import advance_fn
from sphks.physics import wall_models
from sphks.physics.kernels import kernel
from sphks.physics.wall_models import LogLawShear, NormalLennardJones
from sphks.physics.wall_models.log_law import KAPPA, friction_velocity, wall_stress
from sphks.step import make_simulation

DX = 0.01          # fluid spacing, m
DP = 0.005         # bed particle spacing, m
LENGTH = 0.08      # periodic length, m
LAYERS = 5
NU = 1.0e-6        # m^2/s
RHO = 1000.0       # kg/m^3
KS = 1.0e-3        # m


def film(wall: str, *, gravity=(0.0, 0.0), velocity=None, roughness=KS, viscosity="none"):
    """The film over a bed row at z = 0 (r0 = dx: the first layer at z = dx), float64."""
    x = DX * (np.arange(LENGTH / DX) + 0.5)
    z = DX * (np.arange(LAYERS) + 1.0)
    fluid = np.stack(np.meshgrid(x, z, indexing="ij"), axis=-1).reshape(-1, 2)
    bed_x = DP * np.arange(LENGTH / DP)
    bed = np.stack([bed_x, np.zeros_like(bed_x)], axis=1)
    normal = np.tile([0.0, 1.0], (len(bed), 1))
    if velocity is not None:
        velocity = np.stack([velocity(fluid[:, 1]), np.zeros(len(fluid))], axis=1)
    return assemble_case(
        model=Model(wall=wall, viscosity=viscosity),
        options=PhysicsOptions(wall_range=DX, sound_speed=10.0, dt=2e-4,
                               kinematic_viscosity=NU, wall_roughness=roughness),
        fluid_position=fluid, boundary_position=bed, boundary_normal=normal, spacing=DX,
        boundary_spacing=DP, periodic=(True, False), periodic_length=(LENGTH, 0.0),
        gravity=gravity, expected_velocity=1.0, depth=LAYERS * DX, fluid_velocity=velocity,
        dtype=jnp.float64)


def initialiser(case):
    """jit(state -> the first evaluation of ``case``'s step on ``state``)."""
    sim = make_simulation(case)
    nbrs = sim.allocate(case.state, case.params)
    return jax.jit(lambda state: sim.init(state, nbrs, case.params))


def law_root(u, y, ks, nu):
    """u* of u/u* = ln(y / (ks/30 + nu/(9 u*))) / kappa, by bracketing (independent)."""
    def residual(u_star):
        return u / u_star - np.log(y / (ks / 30.0 + nu / (9.0 * u_star))) / KAPPA
    return brentq(residual, 1e-6 * u, u, xtol=1e-15, rtol=1e-14)


@pytest.mark.parametrize("u, y, ks", [
    (1.0, 0.015, 0.0),       # smooth (y+ ~ 600)
    (0.3, 0.02, 2e-5),       # transitional (ks+ ~ 0.3)
    (2.0, 0.03, 1e-3),       # rough
    (1.0, 0.03, 0.05),       # very rough (ln(y/z0) ~ 2.9)
])
def test_the_friction_velocity_solves_the_blended_law(u, y, ks):
    u_star, log = friction_velocity(jnp.float64(u), jnp.float64(y), ks, NU)
    assert float(log) > 1.0
    assert float(u_star) == pytest.approx(law_root(u, y, ks, NU), rel=1e-9)


def test_the_law_has_the_smooth_and_rough_limits():
    u, y = 1.0, 0.02
    smooth, _ = friction_velocity(jnp.float64(u), jnp.float64(y), 0.0, NU)
    # the smooth law u/u* = ln(9 y u* / nu) / kappa
    assert u / float(smooth) == pytest.approx(np.log(9 * y * float(smooth) / NU) / KAPPA,
                                              rel=1e-9)
    rough, _ = friction_velocity(jnp.float64(u), jnp.float64(y), 5e-3, 0.0)
    assert float(rough) == pytest.approx(KAPPA * u / np.log(30 * y / 5e-3), rel=1e-12)
    # the viscous floor: tau >= rho nu u / y
    slow = wall_stress(jnp.float64(1e-6), jnp.float64(y), 0.0, NU, RHO)
    assert float(slow) == pytest.approx(RHO * NU * 1e-6 / y, rel=1e-12)


def profile(z):
    """The imposed shear u(z) (m/s)."""
    return 0.5 + 20.0 * z


@pytest.fixture(scope="module")
def evaluations():
    """The first evaluation (jitted, of a state) with the law alone, Lennard-Jones alone, its
    normal part alone and the law combined with that, on the film with the imposed shear
    u = 0.5 + 20 z (m/s)."""
    registry = wall_models.REGISTRY
    registry.register("test_log_law_only", LogLawShear())
    registry.register("test_normal_lj_only", NormalLennardJones())
    try:
        init = {wall: initialiser(film(wall, gravity=(0.0, -9.81), velocity=profile))
                for wall in ("test_log_law_only", "lennard_jones", "test_normal_lj_only",
                             "lennard_jones+log_law")}
    finally:
        del registry["test_log_law_only"], registry["test_normal_lj_only"]
    return init, film("lennard_jones+log_law", gravity=(0.0, -9.81), velocity=profile)


@pytest.fixture(scope="module")
def shear(evaluations):
    init, case = evaluations
    return {wall: f(case.state) for wall, f in init.items()}, case


def test_the_wall_force_on_an_imposed_shear_is_tau_w_times_the_bed_area(shear):
    states, case = shear
    position = np.asarray(case.state.position)
    u = np.asarray(case.state.velocity)[:, 0]
    mass = np.asarray(case.state.mass)
    bed = np.asarray(case.params.boundary.position)
    h = float(case.params.smoothing_length)
    w_of = kernel("wendland_c2", 2)
    expected = 0.0
    for xb, zb in bed:
        dx = (position[:, 0] - xb + LENGTH / 2) % LENGTH - LENGTH / 2
        w = mass * np.asarray(w_of.value(jnp.asarray(np.hypot(dx, position[:, 1] - zb)), h))
        y_mean, u_mean = (w * (position[:, 1] - zb)).sum() / w.sum(), (w * u).sum() / w.sum()
        u_star = law_root(u_mean, y_mean, KS, NU)
        tau = RHO * max(u_star**2, NU * u_mean / y_mean)
        expected -= tau * DP  # per unit depth: the bed particle stands for DP of bed
    force = mass @ np.asarray(states["test_log_law_only"].wall_acceleration)
    assert force[0] == pytest.approx(expected, rel=1e-9)
    assert abs(force[1]) < 1e-12 * abs(expected)
    # the combined wall is the sum of its parts
    lj = np.asarray(states["test_normal_lj_only"].wall_acceleration)
    both = np.asarray(states["lennard_jones+log_law"].wall_acceleration)
    np.testing.assert_allclose(both - lj, np.asarray(states["test_log_law_only"]
                                                     .wall_acceleration), rtol=0, atol=1e-12)


def _advance(case, steps):
    params = case.params
    sim = make_simulation(case)
    nbrs = sim.allocate(case.state, params, extra_capacity=8)
    state, nbrs = jax.jit(advance_fn(sim, steps))(sim.init(case.state, nbrs, params), nbrs,
                                                  params)
    assert not bool(nbrs.did_buffer_overflow)
    return state


def test_the_momentum_it_removes_is_the_wall_impulse_it_reports():
    # the law alone (no repulsion, a horizontal body force, fluid at rest density: nothing
    # acts across the film but the wall stress and the pressure of its own motion)
    wall_models.REGISTRY.register("test_log_law_only", LogLawShear())
    try:
        case = film("test_log_law_only", gravity=(0.5, 0.0), velocity=lambda z: 1.0 + 0 * z)
        state = _advance(case, 200)
    finally:
        del wall_models.REGISTRY["test_log_law_only"]
    mass = np.asarray(state.mass)
    gained = mass @ np.asarray(state.velocity - case.state.velocity)
    body = mass.sum() * np.array([0.5, 0.0]) * float(state.time)
    impulse = np.asarray(state.wall_impulse)
    # against the flow, about tau_w x bed length x time (u = 1 m/s at y ~ 0.015 m: u* ~
    # 0.068 m/s, tau_w ~ 4.6 Pa on 0.08 m of bed for 0.04 s)
    assert -0.02 < impulse[0] < -0.01
    np.testing.assert_allclose(gained, impulse + body, rtol=0,
                               atol=1e-10 * abs(impulse[0]))
    # the law alone: all of the walls' impulse is the law's, recorded apart too
    np.testing.assert_allclose(np.asarray(state.shear_impulse), impulse, rtol=1e-12,
                               atol=1e-15)


def test_the_lennard_jones_wall_is_untouched_by_the_roughness():
    case = film("lennard_jones", gravity=(0.5, -9.81), velocity=lambda z: 1.0 + 0 * z,
                viscosity="laminar")
    sim = make_simulation(case)
    nbrs = sim.allocate(case.state, case.params, extra_capacity=8)
    advance = jax.jit(advance_fn(sim, 50))

    def run(ks):
        params = case.params.set(wall_roughness=jnp.asarray(ks, jnp.float64))
        return advance(sim.init(case.state, nbrs, params), nbrs, params)[0]

    smooth, rough = run(0.0), run(0.05)
    assert np.array_equal(np.asarray(smooth.position), np.asarray(rough.position))
    assert np.array_equal(np.asarray(smooth.velocity), np.asarray(rough.velocity))
    # no wall-shear law: nothing recorded as its share
    assert np.all(np.asarray(rough.shear_impulse) == 0.0)
    assert np.abs(np.asarray(rough.wall_impulse)).max() > 0.0


def test_on_a_flat_bed_the_combined_walls_drag_is_the_laws():
    # the normal repulsion has no part along the bed: the walls' impulse along the flow is
    # the law's (recorded apart), the vertical one the repulsion's alone
    case = film("lennard_jones+log_law", gravity=(0.5, -9.81), velocity=lambda z: 1.0 + 0 * z,
                viscosity="laminar")
    state = _advance(case, 50)
    wall, law = np.asarray(state.wall_impulse), np.asarray(state.shear_impulse)
    assert wall[0] < 0.0 and wall[1] > 0.0
    assert law[0] == pytest.approx(wall[0], rel=1e-12)
    assert abs(law[1]) < 1e-12 * wall[1]


def test_the_normal_repulsion_is_the_lennard_jones_force_without_its_part_along_the_bed(
        evaluations):
    # flat bed, normals (0, 1): the same vertical force bitwise, none along the bed, where
    # the full force has one (the film moved by 0.3 bed spacings along the bed, off the
    # symmetric spots, and 0.2 dx down, into the wall range r0 = dx)
    init, case = evaluations
    position = case.state.position.at[:, 0].add(0.3 * DP).at[:, 1].add(-0.2 * DX)
    moved = case.state.set(position=position)
    full = np.asarray(init["lennard_jones"](moved).wall_acceleration)
    normal = np.asarray(init["test_normal_lj_only"](moved).wall_acceleration)
    assert np.array_equal(normal[:, 1], full[:, 1])
    assert np.all(normal[:, 0] == 0.0)
    assert np.abs(full[:, 0]).max() > 1e-3 * np.abs(full[:, 1]).max()


def test_on_fluid_at_rest_the_combined_wall_is_the_normal_repulsion_bitwise(evaluations):
    init, case = evaluations
    at_rest = case.state.set(velocity=jnp.zeros_like(case.state.velocity))
    lj, both = init["test_normal_lj_only"](at_rest), init["lennard_jones+log_law"](at_rest)
    assert np.array_equal(np.asarray(lj.acceleration), np.asarray(both.acceleration))
    assert np.array_equal(np.asarray(lj.wall_acceleration), np.asarray(both.wall_acceleration))


@pytest.fixture(scope="module")
def flowing():
    """x-momentum (kg m/s) after 30 steps of the combined wall under a tilted gravity, as a
    function of k_s (m), jitted once."""
    case = film("lennard_jones+log_law", gravity=(0.5, -9.81), velocity=lambda z: 1.0 + 0 * z,
                viscosity="laminar")
    sim = make_simulation(case)
    nbrs = sim.allocate(case.state, case.params, extra_capacity=8)
    advance = advance_fn(sim, 30)

    def momentum(ks):
        params = case.params.set(wall_roughness=ks)
        state, _ = advance(sim.init(case.state, nbrs, params), nbrs, params)
        return jnp.sum(state.mass * state.velocity[:, 0])

    return jax.jit(momentum)


def test_gradient_wrt_roughness_matches_central_differences(flowing):
    ks, eps = jnp.float64(KS), 1e-7
    grad = float(jax.grad(flowing)(ks))
    numeric = float(flowing(ks + eps) - flowing(ks - eps)) / (2 * eps)
    assert grad < 0.0  # a rougher wall slows the film
    assert grad == pytest.approx(numeric, rel=1e-5)


def test_vmap_over_roughness_equals_one_by_one(flowing):
    values = jnp.array([0.0, 1e-3, 1e-2])
    batched = jax.jit(jax.vmap(flowing))(values)
    singles = np.array([float(flowing(v)) for v in values])
    np.testing.assert_allclose(np.asarray(batched), singles, rtol=1e-13, atol=0)
    assert singles[0] > singles[1] > singles[2]


BASE = {"case": {"geometry": "channel", "dimension": 2, "spacing": 0.02,
                 "boundary_spacing": 0.01},
        "geometry": {"length": 0.32, "depth": 0.3, "slope": 0.01, "roughness": "none"},
        "model": {"viscosity": "laminar", "wall": "lennard_jones+log_law"},
        "run": {"end_time": 1.0, "output": "x.h5"}}


@pytest.mark.parametrize("value", [-1e-3, 0.5, float("nan"), float("inf")])
def test_a_bad_roughness_names_the_key_and_the_range(value):
    raw = copy.deepcopy(BASE)
    raw["physics"] = {"wall_roughness": value}
    with pytest.raises(ConfigError) as info:
        validate(raw)
    message = str(info.value)
    assert info.value.key == "physics.wall_roughness", message
    assert message.startswith(f"physics.wall_roughness = {value!r}"), message
    assert "a number in [0.0, 0.2]" in message


def test_a_bad_roughness_exits_2_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    config = tmp_path / "c.toml"
    config.write_text('[case]\ngeometry = "channel"\nspacing = 0.02\n[geometry]\n'
                      'length = 0.32\ndepth = 0.3\nslope = 0.01\n[model]\n'
                      'wall = "lennard_jones+log_law"\n[physics]\nwall_roughness = -0.001\n'
                      '[run]\nend_time = 1.0\noutput = "out.h5"\n')
    assert main(["run", str(config), "--quiet"]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "physics.wall_roughness = -0.001" in err and "[0.0, 0.2]" in err, err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


def test_the_law_uniform_flow_velocity_is_the_depth_mean_of_its_profile_and_its_elasticity():
    # U = (1/H) int_{z0}^{H} (u*/kappa) ln(z/z0) dz (+ the film below z0, O(z0/H)), by
    # quadrature; d ln n / d k_s against central differences of ln U (float64: conftest)
    from sphks.physics.wall_models.log_law import (KAPPA, NIKURADSE, SMOOTH_E,
                                                   roughness_elasticity, uniform_flow_velocity)

    depth, slope, nu, g = 0.1, 0.01, 1e-6, 9.81
    for k_s in (1e-4, 5e-3, 2e-2):
        u_star = np.sqrt(g * depth * slope)
        z0 = k_s / NIKURADSE + nu / (SMOOTH_E * u_star)
        z = np.geomspace(z0, depth, 200001)
        profile = u_star / KAPPA * np.log(z / z0)
        mean = np.trapezoid(profile, z) / depth
        assert float(uniform_flow_velocity(k_s, depth, slope, nu)) == pytest.approx(
            mean, rel=2 * z0 / depth + 1e-6)
        h = 1e-6 * k_s
        log_u = [np.log(float(uniform_flow_velocity(k, depth, slope, nu)))
                 for k in (k_s - h, k_s + h)]
        fd = -(log_u[1] - log_u[0]) / (2 * h)
        assert float(roughness_elasticity(k_s, depth, slope, nu)) == pytest.approx(
            fd, rel=1e-6)


def test_in_3d_the_wall_force_on_an_imposed_shear_is_tau_w_times_the_bed_area_along_u():
    # a 3D film periodic in x and y (8 x 8 x 5 fluid particles) over a bed plane of
    # particles DP apart, each standing for DP^2 of bed; the imposed shear has parts along x
    # and y, so each bed particle's force -tau_w DP^2 u_mean / |u_mean| tests the direction
    # in the plane too (one evaluation, no time stepping)
    side = LENGTH
    g = DX * (np.arange(side / DX) + 0.5)
    fluid = np.stack(np.meshgrid(g, g, DX * (np.arange(LAYERS) + 1.0), indexing="ij"),
                     axis=-1).reshape(-1, 3)
    b = DP * np.arange(side / DP)
    bed = np.stack(np.meshgrid(b, b, [0.0], indexing="ij"), axis=-1).reshape(-1, 3)
    z = fluid[:, 2]
    velocity = np.stack([0.5 + 20.0 * z, -0.2 + 8.0 * z, np.zeros_like(z)], axis=1)
    wall_models.REGISTRY.register("test_log_law_only_3d", LogLawShear())
    try:
        case = assemble_case(
            model=Model(dimension=3, wall="test_log_law_only_3d", viscosity="none"),
            options=PhysicsOptions(wall_range=DX, sound_speed=10.0, dt=2e-4,
                                   kinematic_viscosity=NU, wall_roughness=KS),
            fluid_position=fluid, boundary_position=bed,
            boundary_normal=np.tile([0.0, 0.0, 1.0], (len(bed), 1)), spacing=DX,
            boundary_spacing=DP, periodic=(True, True, False), periodic_length=(side, side, 0.0),
            gravity=(0.0, 0.0, -9.81), expected_velocity=1.0, depth=LAYERS * DX,
            fluid_velocity=velocity, dtype=jnp.float64)
        assert 2 * case.cutoff < side   # the minimum image holds
        state = initialiser(case)(case.state)
    finally:
        del wall_models.REGISTRY["test_log_law_only_3d"]
    position = np.asarray(case.state.position)
    mass = np.asarray(case.state.mass)
    h = float(case.params.smoothing_length)
    w_of = kernel("wendland_c2", 3)
    d = position[None] - np.asarray(case.params.boundary.position)[:, None]   # (bed, fluid, 3)
    d[..., :2] = (d[..., :2] + side / 2) % side - side / 2
    w = mass * np.asarray(w_of.value(jnp.asarray(np.linalg.norm(d, axis=-1)), h))
    y_mean = (w * d[..., 2]).sum(axis=1) / w.sum(axis=1)
    u_mean = (w @ velocity[:, :2]) / w.sum(axis=1)[:, None]
    expected = np.zeros(2)
    for y, u in zip(y_mean, u_mean):
        speed = np.hypot(*u)
        tau = RHO * max(law_root(speed, y, KS, NU) ** 2, NU * speed / y)
        expected -= tau * DP**2 * u / speed
    force = mass @ np.asarray(state.wall_acceleration)
    np.testing.assert_allclose(force[:2], expected, rtol=1e-9)
    assert abs(force[2]) < 1e-12 * np.abs(expected).max()
    np.testing.assert_allclose(np.asarray(state.shear_force), force, rtol=1e-12, atol=1e-15)
