"""What the hooks of a wall model or a turbulence closure see.

The right-hand side (``sphks.rhs``) runs passes over each fluid particle's neighbour
row, a block of neighbour columns at a time; a block's pairs (i, j), i the row's fluid
particle and j its neighbour, reach the hooks as ``Pairs``: scalars (c, n), vectors
(d, c, n), component axis first, particle axis last. Per-particle data a model needs from
its neighbours travels as a named pytree of (..., n) arrays (particle axis last): the
right-hand side packs every field into the pass's one table (gathered once per pass) and
hands the model back the same names, each leaf (..., c, n).
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp


class Pairs(NamedTuple):
    """The pairs of one block of neighbour columns (SI; ``_j`` the neighbour's values).

    valid: j is a particle (not an empty slot); from_fluid / from_wall: j is a fluid / a
    boundary particle; sph: j enters the SPH sums (fluid, and walls whose model makes
    them SPH particles). r_ij = x_i - x_j (m, (d, c, n)); dist = |r_ij| (m; empty slots
    sit at ``far``); far: a distance beyond any interaction (m, a Python float);
    r2_eta = r^2 + eta^2 (m^2, eta^2 = viscosity.REGULARISER h^2); grad_w = grad_i W_ij
    (1/m^(d+1)); r_dot_grad_over_r2 = r_ij . grad_i W_ij / r2_eta (1/m^d); velocity_i: i's velocity (d, 1, n) m/s; v_ij =
    v_i - v_j (m/s, as the viscous terms see it); m_j (kg); rho_j (kg/m^3; rho0 in empty
    slots); volume_j = m_j / rho_j (m^d); theirs: the model's own named per-particle data
    gathered from j, each leaf (..., c, n) (zero where j does not carry it).
    """

    valid: Any
    from_fluid: Any
    from_wall: Any
    sph: Any
    r_ij: Any
    dist: Any
    far: float
    r2_eta: Any
    grad_w: Any
    r_dot_grad_over_r2: Any
    velocity_i: Any
    v_ij: Any
    m_j: Any
    rho_j: Any
    volume_j: Any
    theirs: Any


class Flow(NamedTuple):
    """The fluid particles in a pass, particle axis last (n = the fluid count).

    position (d, n) m; velocity (d, n) m/s; mass (n,) kg; density (n,) kg/m^3 (the density
    of this evaluation, advanced or summed); pressure (n,) Pa (Tait, from that density).
    """

    position: Any
    velocity: Any
    mass: Any
    density: Any
    pressure: Any


class Passes(NamedTuple):
    """The tools of the right-hand side's own passes, for a hook that runs a pass itself.

    kernel: the SPH kernel (``physics.kernels``: value(r, h), derivative_over_r(r, h)).
    geometry(centre (d, n), neighbour_position (d, c, n), valid (c, n), params) ->
    (r_ij, r^2, r): the minimum-image pair geometry, invalid pairs at ``far``.
    sums(pair_terms, rows (n, K), pad_index): ``neighbours.neighbour_sums`` with the
    right-hand side's block size.
    """

    kernel: Any
    geometry: Callable
    sums: Callable


def named_table(fields) -> Callable:
    """``gather(columns)`` over one table of ``fields``, built once.

    fields: a pytree of (..., n) arrays, the particle axis last, one dtype. They are
    stacked into one (F, n + 1) table (structure of arrays; the last column, zeros, is the
    padding slot a neighbour list's empty entries point at). gather((c, n) columns)
    returns the same pytree with each leaf (..., c, n): one gather per table, however
    many fields (on XLA's CPU backend a gathered row costs about what a few flops do).
    """
    leaves, treedef = jax.tree.flatten(fields)
    n = leaves[0].shape[-1]
    shapes = [leaf.shape[:-1] for leaf in leaves]
    table = jnp.pad(jnp.concatenate([leaf.reshape(-1, n) for leaf in leaves]), ((0, 0), (0, 1)))

    def gather(columns):
        rows = table.at[:, columns].get(mode="promise_in_bounds")
        parts, start = [], 0
        for shape in shapes:
            count = math.prod(shape)
            parts.append(rows[start:start + count].reshape(*shape, *columns.shape))
            start += count
        return treedef.unflatten(parts)

    return gather


def zeros_for(data, n: int):
    """The pytree ``data`` of (..., m) arrays as zeros for n particles ((..., n))."""
    return jax.tree.map(lambda a: jnp.zeros((*a.shape[:-1], n), a.dtype), data)


def join(first, second):
    """Two pytrees of the same structure joined along the particle axis (last)."""
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b], axis=-1), first, second)
