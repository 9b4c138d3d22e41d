"""Roughness rows land where the study's table says, in 2D and 3D, and move with (e, s)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sphks
from sphks.geometry import PRESETS, preset, roughness_particles, rows_of
from sphks.geometry.roughness import row_count

LENGTH, HC = 0.32, 0.01


@pytest.mark.parametrize("name", sorted(PRESETS))
@pytest.mark.parametrize("dimension", [2, 3])
def test_presets_in_a_channel(name, dimension):
    elevation, spacing = PRESETS[name]
    breadth = 0.1
    case = sphks.channel(dimension=dimension, length=LENGTH, breadth=breadth, depth=0.1,
                         spacing=0.02, roughness=preset(name, jnp.float64),
                         model=sphks.Model(dimension=dimension, wall="lennard_jones"),
                         options=sphks.PhysicsOptions(), dtype=jnp.float64)
    info = dict(case.info)
    offset = np.asarray(info["origin_offset"])
    n_rows = round(LENGTH / spacing)
    per_row = 1 if dimension == 2 else round(breadth / HC)
    assert info["n_roughness_particles"] == n_rows * per_row
    # the roughness layer the fluid cannot enter: the rows' crest plus the wall range (dx)
    assert info["roughness_top"] == pytest.approx(elevation + 0.02, abs=1e-9)
    rough = np.asarray(case.params.boundary.position)[-n_rows * per_row:] - offset
    np.testing.assert_allclose(rough[:, -1], elevation, atol=1e-12)   # raised e above the bed
    xs = np.unique(np.round(rough[:, 0], 9))
    np.testing.assert_allclose(xs, (np.arange(n_rows) + 0.5) * spacing, atol=1e-9)
    if dimension == 3:  # rows span the bed across the channel, h_c apart
        ys = np.unique(np.round(rough[:, 1], 9))
        np.testing.assert_allclose(np.diff(ys), HC, atol=1e-9)
        assert ys.min() > 0 and ys.max() < breadth


def test_positions_are_differentiable_in_elevation_and_spacing():
    layout = sphks.RoughnessLayout(jnp.asarray(0.01), jnp.asarray(0.08))

    def centroid(layout):
        pos, _ = roughness_particles(rows_of(layout, 4), bed_level=0.0, boundary_spacing=HC,
                                     breadth=0.05)
        return jnp.mean(pos, axis=0)

    jac = jax.jacobian(centroid)(layout)
    # d(mean z)/de = 1; d(mean x)/ds = mean(k + 1/2) = 2 for 4 rows
    assert float(jac.elevation[-1]) == pytest.approx(1.0)
    assert float(jac.spacing[0]) == pytest.approx(2.0)
    assert float(jac.elevation[0]) == 0.0


def test_spacing_must_fit_the_periodic_length():
    assert row_count(0.08, 0.32) == 4
    with pytest.raises(ValueError, match="does not fit"):
        row_count(0.09, 0.32)
