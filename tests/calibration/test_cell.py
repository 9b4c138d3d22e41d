"""The layout cell: (e, s) -> boundary positions, periodic length, fluid masses (stretch)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphks import Model, PhysicsOptions, RoughnessLayout, channel
from sphks.calibration import layout_cell
from sphks.driver import advance_fn
from sphks.step import make_simulation

MODEL = Model(dimension=2, viscosity="laminar", wall="lennard_jones", turbulence="sps")
OPTIONS = PhysicsOptions(alpha=0.0, wall_range=0.01, sound_speed=20.0)
E0, S0 = 0.004, 0.04


def _channel(variable_box, dtype=jnp.float32):
    return channel(dimension=2, length=0.16, depth=0.05, slope=0.01, spacing=0.01,
                   boundary_spacing=0.005, initial_velocity=0.5, expected_velocity=2.0,
                   roughness=RoughnessLayout(jnp.asarray(E0, dtype), jnp.asarray(S0, dtype)),
                   model=MODEL, options=OPTIONS, variable_box=variable_box, dtype=dtype)


@pytest.fixture(scope="module")
def cell():
    return layout_cell(_channel(True, jnp.float64))


def test_reference_layout_reproduces_the_case(cell):
    case = cell.case
    params = cell.params(cell.reference)
    np.testing.assert_allclose(params.boundary.position, case.params.boundary.position, atol=1e-12)
    np.testing.assert_allclose(params.box, case.params.box, atol=1e-12)
    np.testing.assert_allclose(params.boundary.mass, case.params.boundary.mass)
    assert cell.n_rows == 4 and cell.n_row_particles == 4


def test_stretched_cell_places_rows_at_the_new_spacing_and_elevation(cell):
    layout = RoughnessLayout(jnp.asarray(0.007), jnp.asarray(0.05))
    params = cell.params(layout)
    rows = np.asarray(params.boundary.position[-cell.n_row_particles:])
    np.testing.assert_allclose(rows[:, 0], (np.arange(4) + 0.5) * 0.05, atol=1e-12)
    np.testing.assert_allclose(rows[:, 1], cell.bed_level + 0.007, atol=1e-12)
    assert float(params.box[0]) == pytest.approx(4 * 0.05)
    assert float(params.box[1]) == pytest.approx(cell.case.domain.box[1])
    bed = np.asarray(params.boundary.position[:-cell.n_row_particles])
    ref_bed = np.asarray(cell.case.params.boundary.position[:-cell.n_row_particles])
    np.testing.assert_allclose(bed[:, 0], ref_bed[:, 0] * 1.25, atol=1e-12)
    np.testing.assert_allclose(bed[:, 1], ref_bed[:, 1], atol=1e-12)


def test_restretch_keeps_the_fluid_per_unit_length_and_the_box(cell):
    new = RoughnessLayout(jnp.asarray(E0), jnp.asarray(0.03))
    state = cell.restretch(cell.case.state, cell.reference, new)
    box = float(cell.params(new).box[0])
    x = np.asarray(state.position[:, 0])
    assert x.min() >= 0.0 and x.max() < box
    per_length = float(jnp.sum(state.mass)) / box
    assert per_length == pytest.approx(float(jnp.sum(cell.case.state.mass)) / cell.reference_length,
                                       rel=1e-12)
    back = cell.restretch(state, new, cell.reference)
    np.testing.assert_allclose(back.position, cell.case.state.position, atol=1e-12)


def test_layout_is_differentiable(cell):
    def rows_and_box(e, s):
        params = cell.params(RoughnessLayout(e, s))
        return params.boundary.position[-cell.n_row_particles:], params.box[0]

    (drows_de, drows_ds), (dbox_de, dbox_ds) = jax.jacfwd(rows_and_box, argnums=(0, 1))(
        jnp.asarray(E0), jnp.asarray(S0))
    np.testing.assert_allclose(drows_de[:, 1], 1.0)
    np.testing.assert_allclose(drows_de[:, 0], 0.0)
    np.testing.assert_allclose(drows_ds[:, 0], np.arange(4) + 0.5, atol=1e-12)
    assert float(dbox_ds) == pytest.approx(4.0) and float(dbox_de) == 0.0


def test_minimum_image_uses_the_traced_box(cell):
    sim = make_simulation(cell.case)
    box = jnp.asarray([0.2, cell.case.domain.box[1]])
    a, b = jnp.asarray([0.001, 0.05]), jnp.asarray([0.199, 0.05])
    np.testing.assert_allclose(sim.displacement(a, b, box=box), [0.002, 0.0], atol=1e-12)
    # the static box (0.16 m) would wrap differently
    np.testing.assert_allclose(sim.displacement(a, b), [0.001 - 0.199 + 0.16, 0.0], atol=1e-12)


def test_variable_box_runs_the_same_physics_as_a_fixed_box():
    steps = 40
    results = []
    for variable in (False, True):
        case = _channel(variable, jnp.float64)
        sim = make_simulation(case)
        nbrs = sim.allocate(case.state, case.params)
        state = jax.jit(sim.init)(case.state, nbrs, case.params)
        state, nbrs = jax.jit(advance_fn(sim, steps))(state, nbrs, case.params)
        assert not bool(nbrs.did_buffer_overflow)
        results.append(state)
    np.testing.assert_allclose(results[1].position, results[0].position, atol=1e-9)
    np.testing.assert_allclose(results[1].velocity, results[0].velocity, atol=1e-7)
    np.testing.assert_allclose(results[1].wall_impulse, results[0].wall_impulse, rtol=1e-9)


def test_rows_in_use_keep_the_cell_and_park_the_rest(cell):
    """A spacing that divides the cell (2 rows of 0.08 m in 0.16 m) keeps its length: the
    rows in use move to x = (k + 1/2) s at the elevation, the other slots wait below the
    bed out of every fluid particle's reach; the elevation stays differentiable."""
    from sphks.geometry.cell import layout_params, parked_level

    def rows_of_layout(e):
        params = layout_params(cell, RoughnessLayout(e, 0.08, rows=2))
        return params.boundary.position[-cell.n_row_particles:], params

    rows, params = rows_of_layout(jnp.asarray(0.006))
    rows = np.asarray(rows)
    np.testing.assert_allclose(rows[:2, 0], [0.04, 0.12], atol=1e-12)
    np.testing.assert_allclose(rows[:2, 1], cell.bed_level + 0.006, atol=1e-12)
    reach = cell.case.cutoff + cell.case.skin
    assert np.all(rows[2:, 1] == parked_level(cell))
    assert parked_level(cell) < cell.bed_level - reach
    np.testing.assert_array_equal(params.box, cell.case.params.box)
    np.testing.assert_array_equal(params.boundary.mass, cell.case.params.boundary.mass)
    ref_bed = cell.case.params.boundary.position[:-cell.n_row_particles]
    np.testing.assert_array_equal(params.boundary.position[:-cell.n_row_particles], ref_bed)
    d_rows = jax.jacfwd(lambda e: rows_of_layout(e)[0])(jnp.asarray(0.006))
    np.testing.assert_allclose(d_rows[:2, 1], 1.0)
    np.testing.assert_allclose(d_rows[2:], 0.0)


def test_the_sweep_and_the_calibrator_map_a_layout_alike(cell):
    """The reference layout, as a sweep member (its rows in use) and as the calibrator's
    stretched cell (sigma = 1): one map, the same parameters."""
    from sphks.batch import Member, member_params

    member = Member(0.01, E0, S0, float(cell.case.params.wall_strength),
                    float(cell.case.params.wall_range))
    swept, calibrated = member_params(cell, member), cell.params(cell.reference)
    np.testing.assert_allclose(swept.boundary.position, calibrated.boundary.position,
                               atol=1e-12)
    np.testing.assert_array_equal(swept.box, calibrated.box)
    np.testing.assert_array_equal(swept.boundary.mass, calibrated.boundary.mass)


@pytest.mark.parametrize("dimension", [2, 3])
def test_the_builder_and_the_layout_map_place_the_reference_rows_alike(dimension):
    """The channel builder places its rows itself (before the cell exists); the one layout
    map reproduces them from the reference layout, stretched (sigma = 1) and with its rows
    in use, to 1e-12 m, and leaves the rest of the boundary where the builder put it."""
    from sphks.geometry.cell import layout_params

    case = channel(dimension=dimension, length=0.16, breadth=0.06, depth=0.05, slope=0.01,
                   spacing=0.01, boundary_spacing=0.005, initial_velocity=0.5,
                   expected_velocity=2.0,
                   roughness=RoughnessLayout(jnp.asarray(E0, jnp.float64),
                                             jnp.asarray(S0, jnp.float64)),
                   model=Model(dimension=dimension, viscosity="laminar", wall="lennard_jones",
                               turbulence="sps"), options=OPTIONS, variable_box=True,
                   dtype=jnp.float64)
    cell = layout_cell(case)
    built = np.asarray(case.params.boundary.position)
    assert cell.n_row_particles == (4 if dimension == 2 else 4 * 12)
    for layout in (cell.reference, RoughnessLayout(E0, S0, rows=cell.n_rows)):
        mapped = np.asarray(layout_params(cell, layout).boundary.position)
        np.testing.assert_allclose(mapped, built, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(mapped[:-cell.n_row_particles],
                                      built[:-cell.n_row_particles])
