"""The no-slip generalised wall of Adami, Hu & Adams (2012)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from .. import walls
from ..eos import tait_density
from ..pairs import named_table
from .base import WallModel, WallState


@dataclasses.dataclass(frozen=True)
class NoSlip(WallModel):
    """Wall particles as SPH particles whose pressure and velocity are extrapolated from
    their fluid neighbours: p_w from the kernel-weighted fluid pressure plus the
    hydrostatic head, a wall density from p_w by the inverse Tait law, and the velocity
    2 v_wall - v~ (v_wall = 0) that the viscous terms see (the walls' data ``velocity``).
    """

    walls_are_sph = True
    keeps_wall_rows = True

    def wall_state(self, flow, nbrs, passes, params) -> WallState:
        n_fluid = flow.density.shape[0]
        h, rho0, c0 = params.smoothing_length, params.rest_density, params.sound_speed
        wall_position = params.boundary.position.T
        fluid = named_table(dict(position=flow.position, velocity=flow.velocity,
                                 density=flow.density, pressure=flow.pressure))

        def wall_terms(columns):
            is_fluid = columns < n_fluid
            f = fluid(columns)
            r_wf, _, dist = passes.geometry(wall_position, f["position"], is_fluid, params)
            w_wf = jnp.where(is_fluid, passes.kernel.value(dist, h), 0.0)
            return walls.adami_wall_sums_terms(w_wf, f["pressure"], f["density"],
                                               f["velocity"], r_wf, params.gravity)

        # Wall rows list fluid neighbours only (the mask drops boundary-boundary pairs).
        pressure, velocity = walls.adami_wall_state(passes.sums(
            wall_terms, jnp.minimum(nbrs.idx[n_fluid:], n_fluid), n_fluid),
            passes.kernel.value(0.0, h))
        return WallState(tait_density(pressure, rho0, c0), {"velocity": velocity})

    def relative_velocity(self, pairs):
        # the viscous terms see the wall's extrapolated velocity 2 v_w - v~
        return pairs.v_ij - pairs.theirs["velocity"]
