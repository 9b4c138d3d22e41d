"""SPH smoothing kernels.

A kernel is a radial function W(r, h) with compact support ``support * h`` and its
radial derivative dW/dr. Both are written in closed form (tests compare the
derivative with ``jax.grad`` and the normalisation with quadrature) and work for
any spatial dimension 2 or 3: the dimension only changes the normalisation
constant. Units: r and h in m, W in 1/m^d, dW/dr in 1/m^(d+1).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax.numpy as jnp


class Kernel(NamedTuple):
    """A smoothing kernel.

    ``value(r, h)`` = W; ``derivative(r, h)`` = dW/dr; ``derivative_over_r(r, h)`` =
    (dW/dr)/r (1/m^(d+2)), finite at r = 0, so grad_i W = derivative_over_r * r_ij
    needs no division; ``support``: support radius / h.
    """

    name: str
    dimension: int
    support: float
    value: Callable
    derivative: Callable
    derivative_over_r: Callable


def _wendland_c2(dimension: int) -> Kernel:
    # W = a_d / h^d (1 - q/2)^4 (2q + 1), q = r / h < 2 (Wendland 1995, Dehnen & Aly 2012).
    norm = {2: 7.0 / (4.0 * math.pi), 3: 21.0 / (16.0 * math.pi)}[dimension]

    def value(r, h):
        q = jnp.clip(r * (1.0 / h), 0.0, 2.0)  # one division per call, not per pair
        return norm / h**dimension * (1.0 - 0.5 * q) ** 4 * (2.0 * q + 1.0)

    def derivative(r, h):
        q = jnp.clip(r * (1.0 / h), 0.0, 2.0)  # one division per call, not per pair
        return norm / h ** (dimension + 1) * (-5.0 * q) * (1.0 - 0.5 * q) ** 3

    def derivative_over_r(r, h):
        q = jnp.clip(r * (1.0 / h), 0.0, 2.0)  # one division per call, not per pair
        return norm / h ** (dimension + 2) * (-5.0) * (1.0 - 0.5 * q) ** 3

    return Kernel("wendland_c2", dimension, 2.0, value, derivative, derivative_over_r)


def _cubic_spline(dimension: int) -> Kernel:
    # Monaghan & Lattanzio (1985) M4 spline, support 2h.
    norm = {2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi}[dimension]

    def value(r, h):
        q = jnp.clip(r * (1.0 / h), 0.0, 2.0)  # one division per call, not per pair
        inner = 1.0 - 1.5 * q**2 + 0.75 * q**3
        outer = 0.25 * (2.0 - q) ** 3
        return norm / h**dimension * jnp.where(q < 1.0, inner, outer)

    def derivative(r, h):
        q = jnp.clip(r * (1.0 / h), 0.0, 2.0)  # one division per call, not per pair
        inner = -3.0 * q + 2.25 * q**2
        outer = -0.75 * (2.0 - q) ** 2
        return norm / h ** (dimension + 1) * jnp.where(q < 1.0, inner, outer)

    def derivative_over_r(r, h):
        q = jnp.clip(r * (1.0 / h), 0.0, 2.0)  # one division per call, not per pair
        inner = -3.0 + 2.25 * q
        outer = -0.75 * (2.0 - q) ** 2 / jnp.maximum(q, 1.0)
        return norm / h ** (dimension + 2) * jnp.where(q < 1.0, inner, outer)

    return Kernel("cubic_spline", dimension, 2.0, value, derivative, derivative_over_r)


KERNELS = {"wendland_c2": _wendland_c2, "cubic_spline": _cubic_spline}


def kernel(name: str, dimension: int) -> Kernel:
    """The kernel called ``name`` ("wendland_c2" or "cubic_spline") in ``dimension`` 2 or 3."""
    if name not in KERNELS:
        raise ValueError(f"unknown kernel {name!r}; allowed: {sorted(KERNELS)}")
    if dimension not in (2, 3):
        raise ValueError(f"dimension must be 2 or 3, got {dimension}")
    return KERNELS[name](dimension)
