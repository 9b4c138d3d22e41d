"""The interface of a turbulence closure: a frozen, static object whose hooks the
right-hand side calls (``sphks.rhs``); the base class is no closure at all.

A closure is chosen once, when the step is built (``Model.turbulence`` names it in the
registry, ``closures.REGISTRY``); the step never asks which one it has. Its hooks:

- ``density_pass_terms(pairs)``: a pytree of pair terms ((..., c, n), zero where a pair
  does not count) summed over each fluid particle's neighbours in the density pass
  (the velocity gradient, for instance: ``velocity_gradient_terms``).
- ``particle_data(sums, flow, params)``: from those sums and the fluid's ``Flow``, the
  closure's named per-particle data, a pytree of (..., n_fluid) arrays (an eddy
  viscosity, a stress); each field is gathered from the neighbours in the acceleration
  pass (zero on wall neighbours).
- ``pair_viscosity(own, pairs)``: an eddy viscosity (m^2/s, (c, n)) the pair adds to
  the laminar viscosity in the laminar viscous term (which then runs even without
  laminar viscosity), or None.
- ``pair_acceleration(own, pairs, params)``: an acceleration on i from j (m/s^2,
  (d, c, n), masked by the closure), or None. ``own`` is ``particle_data``'s pytree for
  the row particles ((..., n)), ``pairs.theirs`` the same names gathered from j.
- ``prepared(case)``: the closure for a case (static sizes, checks); itself by default.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from .. import turbulence


def velocity_gradient_terms(pairs):
    """Pair terms of the SPH velocity gradient G[a, b] = sum_j V_j (v_j - v_i)_a (grad_i W)_b
    over the SPH neighbours ((d, d, c, n), 1/s; ``turbulence.velocity_gradient_terms``)."""
    return jnp.where(pairs.sph, turbulence.velocity_gradient_terms(
        pairs.volume_j, -pairs.v_ij, pairs.grad_w), 0.0)


@dataclasses.dataclass(frozen=True)
class Closure:
    """No turbulence closure: no pair terms, no per-particle data."""

    def prepared(self, case) -> Closure:
        return self

    def density_pass_terms(self, pairs):
        return {}

    def particle_data(self, sums, flow, params):
        return {}

    def pair_viscosity(self, own, pairs):
        return None

    def pair_acceleration(self, own, pairs, params):
        return None
