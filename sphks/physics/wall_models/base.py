"""The interface of a wall model: a frozen, static object whose hooks the right-hand side
calls (``sphks.rhs``); the base class is a wall that does nothing.

A wall model is chosen once, when the step is built (``Model.wall`` names it in the
registry, ``wall_models.REGISTRY``); the step never asks which one it has. Its hooks:

- ``reach(wall_range)``: how far (m) its particles act, which sets the neighbour cutoff
  with the kernel's support (``geometry.common.assemble_case``).
- ``walls_are_sph``: its particles enter the SPH sums (continuity, pressure, artificial
  and laminar viscosity, the SPS stress, density summation) as particles of density
  ``WallState.density``; otherwise they enter none of them (laminar viscosity only with
  ``Model.wall_viscous``) and act only through ``pair_acceleration``.
- ``keeps_wall_rows``: the neighbour list keeps each wall particle's row of fluid
  neighbours, for a ``wall_state`` that reads the fluid near the wall.
- ``wall_state(flow, nbrs, passes, params) -> WallState``: between the density pass and
  the acceleration pass, the walls' density (kg/m^3) and their named per-particle data
  (a pytree of (..., n_boundary) arrays), which fluid particles gather from their wall
  neighbours in the acceleration pass (zero on fluid neighbours).
- ``relative_velocity(pairs)``: the v_i - v_j the viscous terms see (m/s).
- ``pair_acceleration(pairs, params)``: the wall's acceleration on i from j (m/s^2,
  (d, c, n), zero where j is no wall particle), or None for none.
- ``shear_acceleration(pairs, params)``: the part of ``pair_acceleration`` that a
  wall-shear law exerts (same shape), recorded apart (``State.shear_impulse``), or None
  for a wall without one. ``pairs.theirs`` holds
  the model's own ``WallState.data`` gathered from j, under its own names.
- ``shear_law``: whether ``shear_acceleration`` can be non-zero (False: the wall's
  ``State.shear_force`` and ``shear_impulse`` stay exactly zero).
- ``prepared(case)``: the model for a case (static sizes read from it); itself by default.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp


class WallState(NamedTuple):
    """The walls between the two passes: density (n_boundary,) kg/m^3 and ``data``, a
    named pytree of (..., n_boundary) arrays gathered by the fluid's wall neighbours."""

    density: Any
    data: Any


@dataclasses.dataclass(frozen=True)
class WallModel:
    """A wall that adds nothing: boundary particles at rest density, no force of their own."""

    walls_are_sph = False
    keeps_wall_rows = False
    shear_law = False

    def prepared(self, case) -> WallModel:
        return self

    def reach(self, wall_range: float) -> float:
        return 0.0

    def wall_state(self, flow, nbrs, passes, params) -> WallState:
        n_boundary = params.boundary.position.shape[0]
        return WallState(jnp.full((n_boundary,), params.rest_density, flow.density.dtype), {})

    def relative_velocity(self, pairs):
        return pairs.v_ij

    def pair_acceleration(self, pairs, params):
        return None

    def shear_acceleration(self, pairs, params):
        return None
