"""Measuring a layout: one depth's batch of members (its slopes x replicas) at a layout.

``DepthBatch`` carries a state to a layout (the cell restretched, the rows moved in
stages), runs it until steady with the depth's ``SteadyRunner`` and turns the flows into
each condition's ``Measured`` (``measured_flow``).
"""

from __future__ import annotations

import math
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..batch import stack
from ..calibration_settings import WALL_CONTROL, Settings, roughness_of
from ..driver import Guards
from ..geometry.cell import LayoutCell, moving_at
from ..geometry.roughness import RoughnessLayout
from .ensemble import EnsembleFlow, regime_verdict, summarise
from .ensemble import replicas as stacked_replicas
from .records import Measured
from .steady import SteadyFlow, SteadyRunner


RUNAWAY_IMBALANCE = 0.25
"""An unsteady iterate counts as speeding up when the walls' drag falls short of the driving
weight by more than this fraction (S_f < 0.75 S, so dV/dt > 0.25 g S by the momentum
balance). A flow creeping towards its uniform state is within a few per cent of the balance;
the study cell's smooth bed, running away, holds S_f ~ 0.2-0.3 S."""


def speeding_up(flow: SteadyFlow, slope: float) -> bool:
    """Whether ``flow`` is unsteady and far from its uniform state, still speeding up: the
    walls' drag short of the driving weight by more than ``RUNAWAY_IMBALANCE``."""
    return not flow.steady and flow.energy_slope < (1.0 - RUNAWAY_IMBALANCE) * slope


def measured_flow(flow, *, objective: str, slope: float) -> Measured:
    """The ``Measured`` of a ``SteadyFlow`` (one trajectory) or an ``EnsembleFlow`` (B
    replicas: the means, the ensemble's error and interval, each replica's n and regime)."""
    flows = flow.flows if isinstance(flow, EnsembleFlow) else (flow,)
    friction = objective == "friction_n"
    values = [f.friction_n if friction else f.manning_n for f in flows]
    errors = [f.friction_error if friction else f.manning_error for f in flows]
    stats = summarise(values, errors)
    regimes = [f.cavity.regime if f.cavity is not None else "" for f in flows]
    mean = lambda name: float(np.mean([getattr(f, name) for f in flows]))  # noqa: E731
    steady = all(f.steady for f in flows)
    counts = {r: regimes.count(r) for r in regimes}
    return Measured(
        stats.mean, mean("bulk_velocity"), mean("depth"), mean("energy_slope"), steady,
        flows[0].simulated, mean("manning_n"), stats.standard_error / abs(stats.mean)
        if stats.mean else math.nan,
        speeding_up(flows[0]._replace(steady=steady, energy_slope=mean("energy_slope")), slope),
        max(counts, key=counts.get), float(np.mean([f.cavity.exchange_rate for f in flows]))
        if all(f.cavity is not None for f in flows) else math.nan,
        stats.relative_half_width, tuple(values), ",".join(regimes),
        regime_verdict(regimes, values, errors))


def _layout_of(values: dict, dtype, smooth: bool = False) -> RoughnessLayout:
    """The layout of ``values``; ``smooth``: the cell as built with every row parked below
    the bed (``geometry.cell.layout_params`` with rows = 0: the smooth bed)."""
    return RoughnessLayout(jnp.asarray(values["elevation"], dtype),
                           jnp.asarray(values["spacing"], dtype), rows=0 if smooth else None)


class DepthBatch:
    """One depth's share of every measurement: its layout cell and ``SteadyRunner``, and
    its members, each of its slopes' B replicas (condition by condition), run as one batch.
    A calibration has one per depth of ``calibration.depths`` (each cell built from the
    same config with geometry.depth set to it), else one; a layout's measurement runs
    them in turn. Every measurement is one batch (one member: a batch of one); its flow is
    an ``EnsembleFlow`` of the members' ``SteadyFlow``s, or with one member that member's
    ``SteadyFlow`` (one trajectory, unbatched, with its list and samples).

    ``slopes``: the bed slopes of its conditions; ``slope``: the runner's own (geometry.slope,
    used when the batch has one slope); ``smooth``: the rows parked (the wall control)."""

    def __init__(self, cell: LayoutCell, settings: Settings, slopes, *, slope: float,
                 guards: Guards, smooth: bool, on_chunk: Callable | None = None):
        self.on_chunk = on_chunk   # on_chunk(what, members, simulated, planned): progress
        self.cell, self.settings, self.slopes, self.smooth = cell, settings, tuple(slopes), smooth
        self.dtype = cell.case.dtype
        self.replicas = settings.replicas
        self.several = len(self.slopes) > 1
        self.size = self.replicas * len(self.slopes)   # the members of one measurement
        self.member_slopes = ([s for s in self.slopes for _ in range(self.replicas)]
                              if self.several else None)
        self.runner = SteadyRunner(cell, slope=slope, steps_per_chunk=settings.steps_per_chunk,
                                   tolerance=settings.steady_tolerance,
                                   n_samples=settings.gradient_windows, guards=guards,
                                   depth=settings.depth)
        self.base_params = cell.case.params
        self.max_jump = 0.2 * float(self.base_params.wall_range)   # m

    @property
    def depth(self) -> float:
        """The cell's flow depth geometry.depth, m."""
        return float(self.cell.case.info.depth)

    def layout(self, values: dict) -> RoughnessLayout:
        return _layout_of(values, self.dtype, smooth=self.smooth)

    def base_of(self, values: dict):
        """The cell's parameters with the wall's k_s of ``values`` (the layout is set apart)."""
        return self.base_params.set(wall_roughness=jnp.asarray(
            roughness_of(values[WALL_CONTROL]), self.base_params.wall_roughness.dtype))

    def _stages(self, values: dict, layout_from) -> tuple[float, int]:
        e_from = float(layout_from.elevation)
        return e_from, max(1, math.ceil(abs(values["elevation"] - e_from) / self.max_jump))

    def move(self, values: dict, states, layout_from):
        """Carry the members' stacked ``states`` to the layout ``values``: the cell is
        restretched at once, the rows are raised or lowered in steps of at most
        ``max_jump`` with one chunk (one batch) after each, so that a row never lands deep
        inside the fluid's wall range."""
        layout = self.layout(values)
        e_from, stages = self._stages(values, layout_from)
        states = jax.vmap(lambda s: self.cell.restretch(s, layout_from, layout))(states)
        for k in range(1, stages):
            stage = self.layout(dict(values, elevation=e_from + (values["elevation"] - e_from)
                                     * k / stages))
            states = self.runner.relax_batch(states, [stage] * self.size, self.base_of(values),
                                             slopes=self.member_slopes)
        return states, layout

    def _timed(self, what: str, members: int):
        """``measure_batch``'s ``on_time`` for the measurement ``what`` of ``members``
        members: ``on_chunk(what, members, simulated s, planned s)``, or None."""
        if self.on_chunk is None:
            return None
        return lambda simulated, planned: self.on_chunk(what, members, simulated, planned)

    def measure(self, values: dict, state, layout_from, spin_up: float, what: str = "iterate"):
        """The flow at ``values`` from ``state`` (the members' stacked states, or one
        member's state; every batch allocates its members' neighbour lists), and its layout
        (spin_up in s). ``what``: the measurement's name for ``on_chunk`` (the loop's
        purpose, or "confirmation")."""
        states, layout = self.move(values, _stacked(state), layout_from)
        flows = self.runner.measure_batch(states, [layout] * self.size, self.base_of(values),
                                          spin_up=spin_up, average=self.settings.average,
                                          slopes=self.member_slopes,
                                          on_time=self._timed(what, self.size))
        return _flow_of(flows), layout

    def _replicas(self, state, first: int):
        """Replicas ``first`` .. ``first + B - 1`` of ``state``, stacked (one replica:
        ``state`` itself)."""
        if self.replicas == 1:
            return stack([state])
        return stacked_replicas(state, self.replicas, seed=self.settings.seed,
                                spacing=float(self.cell.case.info.spacing),
                                length=float(self.cell.reference_length), first=first)

    def fresh(self, state, first: int):
        """The replicas ``first`` .. ``first + B - 1`` of a fresh ``state`` (reference
        cell), stacked, once per slope (one replica: ``state`` itself)."""
        return _joined([self._replicas(state, first)] * len(self.slopes))

    def confirmation_start(self, velocities):
        """The confirmation's fresh starts: each condition's B replicas (B .. 2B - 1; one
        replica: the state itself) moving at its own velocity (m/s), stacked."""
        return _joined([self._replicas(moving_at(self.cell.case.state, v), self.replicas)
                        for v in velocities])

    def split(self, flow) -> list:
        """Each condition's flow of a batch's flow (an ``EnsembleFlow`` of its B replicas;
        with B = 1 its ``SteadyFlow``)."""
        r = self.replicas
        return [_flow_of(_member_flows(flow)[k * r:(k + 1) * r]) for k in range(len(self.slopes))]

    def conditions(self, flow) -> list[Measured]:
        """Each condition's ``Measured`` of a batch's flow, in slope order."""
        return [measured_flow(f, objective=self.settings.objective, slope=s)
                for f, s in zip(self.split(flow), self.slopes)]

    def sides(self, flow, layout_from, sides: list) -> list:
        """The finite differences' sides as one vmapped batch of sides x members, each
        warm-started from ``flow`` (at ``layout_from``): each side's flow."""
        layouts = [self.layout(v) for v in sides]
        start = _stacked(flow.state)
        states = _joined([jax.vmap(lambda s, lay=lay: self.cell.restretch(s, layout_from, lay))(
            start) for lay in layouts])
        members = [lay for lay in layouts for _ in range(self.size)]
        flows = self.runner.measure_batch(
            states, members, self.base_of(sides[0]), spin_up=self.settings.spin_up,
            average=self.settings.average,
            slopes=self.member_slopes * len(sides) if self.several else None,
            roughness=[roughness_of(v[WALL_CONTROL]) for v in sides for _ in range(self.size)],
            on_time=self._timed("difference", len(members)))
        return [_flow_of(flows[k * self.size:(k + 1) * self.size]) for k in range(len(sides))]


def _stacked(state):
    """The members' stacked states of ``state``: itself, or one member's state as a batch
    of one (what a one-member batch's flow holds, ``_flow_of``)."""
    return state if state.position.ndim == 3 else stack([state])


def _joined(states: list):
    """Stacked members' states, one batch after another, as one batch."""
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *states)


def _flow_of(flows) -> SteadyFlow | EnsembleFlow:
    """The flow of a batch's members: an ``EnsembleFlow``, or one member's ``SteadyFlow``
    (one trajectory, unbatched: its state, list and samples, which the adjoint gradient
    and the progress file's warm start read)."""
    return flows[0] if len(flows) == 1 else EnsembleFlow(tuple(flows))


def _member_flows(flow) -> tuple:
    """The members' ``SteadyFlow``s of a flow (``_flow_of``)."""
    return flow.flows if isinstance(flow, EnsembleFlow) else (flow,)
