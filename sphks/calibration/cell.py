"""The periodic channel cell whose length follows the row spacing: layouts as traced inputs.

A channel case built with ``n_rows`` evenly spaced rows at a reference spacing s0 (and
``variable_box``) is the reference cell. A layout ``(e, s)`` maps onto it continuously:
the whole cell is stretched along the flow by sigma = s / s0, so it always holds exactly
``n_rows`` rows s apart, and the rows are raised to ``e`` above the bed:

- periodic length L = sigma L0 (``Params.box``), boundary particles at x sigma (the rows
  then sit at (k + 1/2) s), row particles at z = bed + e;
- fluid particles at x sigma, their masses times sigma, so the water depth (fluid volume
  per unit bed area) and the density stay what they were.

Everything is jnp arithmetic, so ``jax.grad`` flows from (e, s) into the boundary
positions, the box and the fluid's positions and masses.

Limits: along the flow the fluid and the bed particles are sigma h_f and sigma h_c apart
right after a stretch (the fluid re-arranges itself within a few steps, the bed keeps the
stretched spacing), while the smoothing length stays h. The effective resolution along x
thus changes with sigma, which the wall model feels as a small change of the smooth-bed
resistance; the calibrator keeps sigma within ``spacing_bounds`` around s0 (default
0.75 s0 .. 1.5 s0) so the bed stays closer than the wall range r0.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp

from ..case import Case, Params, State
from ..geometry.roughness import RoughnessLayout


@dataclass(frozen=True)
class LayoutCell:
    """The reference cell (a channel ``Case``) and where its rows are.

    case: the channel built at ``reference`` = (e0, s0) with ``Domain.variable_box``.
    n_rows: rows in the cell; row particles are the last ``n_row_particles`` boundary
    particles. bed_level: the bed surface's height in the box frame (m).
    """

    case: Case
    reference: RoughnessLayout
    n_rows: int
    n_row_particles: int
    bed_level: float

    @property
    def reference_length(self) -> float:
        """L0, the reference cell's periodic length (m)."""
        return float(self.case.domain.box[0])

    def stretch(self, layout: RoughnessLayout):
        """sigma = s / s0 (traced)."""
        return layout.spacing / self.reference.spacing

    def params(self, layout: RoughnessLayout, base: Params | None = None) -> Params:
        """The case's parameters (or ``base``'s) with the cell stretched to ``layout``."""
        base = self.case.params if base is None else base
        ref = self.case.params
        sigma = self.stretch(layout).astype(ref.box.dtype)
        position = ref.boundary.position.at[:, 0].multiply(sigma)
        rows = slice(position.shape[0] - self.n_row_particles, None)
        position = position.at[rows, -1].set(
            jnp.asarray(self.bed_level, position.dtype) + layout.elevation.astype(position.dtype))
        boundary = base.boundary.set(position=position, mass=ref.boundary.mass * sigma)
        return base.set(boundary=boundary, box=ref.box.at[0].multiply(sigma))

    def restretch(self, state: State, old: RoughnessLayout, new: RoughnessLayout) -> State:
        """``state`` of the cell at layout ``old`` carried to layout ``new`` (x, mass scaled)."""
        ratio = (new.spacing / old.spacing).astype(state.position.dtype)
        return state.set(position=state.position.at[:, 0].multiply(ratio),
                         mass=state.mass * ratio)

    def initial_state(self, layout: RoughnessLayout) -> State:
        """The reference case's initial state, stretched to ``layout``."""
        return self.restretch(self.case.state, self.reference, layout)


def moving_at(state: State, velocity: float) -> State:
    """``state`` with every fluid particle moving at ``velocity`` (m/s) along the flow
    (the other components zero): a uniform start near an expected bulk velocity."""
    return state.set(velocity=state.velocity.at[:, 0].set(velocity))


def layout_cell(case: Case) -> LayoutCell:
    """The ``LayoutCell`` of a channel case with evenly spaced rows and a variable box."""
    info = dict(case.info)
    if info.get("geometry") != "channel":
        raise ValueError("a layout cell needs a channel case")
    if not case.domain.variable_box:
        raise ValueError("build the channel with variable_box=True to stretch its cell")
    n_row_particles = int(info.get("n_roughness_particles", 0))
    layout = info.get("layout")
    if n_row_particles == 0 or layout is None:
        raise ValueError("the channel needs evenly spaced roughness rows (a RoughnessLayout)")
    elevation, spacing, n_rows = layout
    dtype = case.dtype
    reference = RoughnessLayout(jnp.asarray(elevation, dtype), jnp.asarray(spacing, dtype))
    return LayoutCell(case=case, reference=reference, n_rows=int(n_rows),
                      n_row_particles=n_row_particles,
                      bed_level=float(case.params.bed_level))
