"""Lennard-Jones repulsive walls (Monaghan 1994; the reference study's eq. 1), and the same
repulsion along each wall particle's normal only (the repulsive part of a wall whose shear
another law sets)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from .. import walls
from ..vectors import dot
from .base import WallModel, WallState


@dataclasses.dataclass(frozen=True)
class LennardJones(WallModel):
    """f = D [(r0/r)^p1 - (r0/r)^p2] r_ij / r^2 from each wall particle within r0.

    Params: wall_strength D (m^2/s^2), wall_range r0 (m), wall_p1, wall_p2.
    """

    def reach(self, wall_range: float) -> float:
        return wall_range

    def pair_acceleration(self, pairs, params):
        # fluid-fluid pairs enter at r = far (no force, zero gradient): two fluid
        # particles can pass within microns of each other (the kernel has no hard
        # core), where the wall law overflows float32 and its masked gradient would
        # be NaN
        return jnp.where(pairs.from_wall, walls.lennard_jones(
            pairs.r_ij, jnp.where(pairs.from_wall, pairs.dist, pairs.far), params.wall_strength,
            params.wall_range, params.wall_p1, params.wall_p2), 0.0)


@dataclasses.dataclass(frozen=True)
class NormalLennardJones(LennardJones):
    """The Lennard-Jones force of each wall particle projected on its unit normal n_j
    (``Boundary.normal``): a = (f . n_j) n_j. It keeps the fluid out as the full force does
    but exerts no force along the wall.

    Why: on a row of discrete particles the full force has a tangential part that does not
    average out on a sliding fluid layer (the layer rides over the bumps of the summed
    potential); its drag grows with D. In the study's 2D cell (mixing-length closure,
    k_s = 20 mm, 2 s from the log-law profile) it was 7 % of the walls' drag at D = 10 and
    2.7 times the fluid's weight component at D = 40 (the first layer nearly locked), so
    that n doubled with D (docs/wall_shear.md). Combined with a shear law
    (``"lennard_jones+log_law"``) it leaves that law the wall's only shear stress.

    Params: as ``LennardJones``; the normals of ``Params.boundary``.
    """

    def wall_state(self, flow, nbrs, passes, params) -> WallState:
        rest = super().wall_state(flow, nbrs, passes, params)
        return rest._replace(data={"normal": params.boundary.normal.T})

    def pair_acceleration(self, pairs, params):
        n_j = pairs.theirs["normal"]
        full = super().pair_acceleration(pairs, params)
        return dot(full, n_j) * n_j
