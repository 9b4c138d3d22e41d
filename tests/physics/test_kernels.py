"""Kernel normalisation and gradient, in 2D and 3D, for every kernel."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphks.physics.kernels import KERNELS, kernel

H = 0.013


@pytest.mark.parametrize("name", sorted(KERNELS))
@pytest.mark.parametrize("dimension", [2, 3])
def test_normalisation_integrates_to_one(name, dimension):
    k = kernel(name, dimension)
    r = np.linspace(0.0, k.support * H, 200001)
    w = np.asarray(k.value(jnp.asarray(r), H))
    shell = 2.0 * math.pi * r if dimension == 2 else 4.0 * math.pi * r**2
    integral = np.trapezoid(w * shell, r)
    assert integral == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("name", sorted(KERNELS))
@pytest.mark.parametrize("dimension", [2, 3])
def test_derivative_matches_autodiff_and_vanishes_outside_support(name, dimension):
    k = kernel(name, dimension)
    r = jnp.linspace(0.05 * H, 1.99 * H, 41)
    autodiff = jax.vmap(jax.grad(lambda x: k.value(x, H)))(r)
    np.testing.assert_allclose(k.derivative(r, H), autodiff, rtol=1e-10, atol=1e-12 / H**dimension)
    np.testing.assert_allclose(k.derivative_over_r(r, H) * r, k.derivative(r, H), rtol=1e-10)
    outside = jnp.array([2.0001 * H, 2.5 * H, 10 * H])
    assert np.all(np.asarray(k.value(outside, H)) == 0.0)
    assert np.all(np.asarray(k.derivative(outside, H)) == 0.0)
    assert np.all(np.asarray(k.derivative(r, H)) <= 0.0)  # monotone decreasing


@pytest.mark.parametrize("dimension", [2, 3])
def test_lattice_gradient_reproduces_a_linear_field(dimension):
    """-sum_j V (x_j - x_i) (x_ij . grad W) = I on a lattice at the default h = 1.5 dx.

    This first moment sets how exactly the pressure gradient balances gravity.
    """
    dx = 0.01
    k = kernel("wendland_c2", dimension)
    g = np.arange(-4, 5)
    pts = np.stack(np.meshgrid(*[g] * dimension, indexing="ij"), -1).reshape(-1, dimension) * dx
    r = np.linalg.norm(pts, axis=1)
    f = np.asarray(k.derivative_over_r(jnp.asarray(r), 1.5 * dx))
    moment = -(pts[:, 0] * pts[:, 0] * f).sum() * dx**dimension
    assert moment == pytest.approx(1.0, abs=0.005)
    partition = (np.asarray(k.value(jnp.asarray(r), 1.5 * dx)) * dx**dimension).sum()
    assert partition == pytest.approx(1.0, abs=0.006)
