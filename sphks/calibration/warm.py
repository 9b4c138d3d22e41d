"""The calibration's measurements with their warm starts: ``WarmStarts`` measures layouts
for the loop (``evaluate``, ``evaluate_many``), each depth's batch (``DepthBatch``) in turn,
warm-started from the last iterate's flows, and keeps those flows, the calm ones (the last
iterate's that were not speeding up: a bisection away from a runaway layout starts from
them) and what ``--resume`` saves of them; the gradients that are not measured differences
(``adjoint_gradient``, ``law_gradient``)."""

from __future__ import annotations

import numpy as np

from ..analysis.channel_run import volume_depth
from ..calibration_settings import ROUGHNESS_SCALE, WALL_CONTROL, Settings, roughness_of
from ..geometry.cell import LayoutCell
from ..physics.wall_models.log_law import roughness_elasticity
from .ensemble import EnsembleFlow
from .gradient import GradientEstimator
from .loop import combined
from .measure import DepthBatch
from .records import Measured
from .resume import WarmStart


class WarmStarts:
    """The warm starts of one calibration: ``flow`` (the last iterate's flows, one per
    depth, or None before the first) at ``layout``, and ``calm`` (dict(flow, layout) of the
    last iterate that was neither speeding up nor ambiguous, or None). ``groups``: each
    depth's ``DepthBatch``; ``targets``: each condition's target n (several conditions:
    a measurement is their ``combined``)."""

    def __init__(self, groups: list[DepthBatch], settings: Settings, reference, targets: tuple):
        self.groups, self.settings, self.targets = groups, settings, targets
        self.several = len(targets) > 1
        self.flow, self.layout, self.calm = None, reference, None

    def measured(self, flows) -> Measured:
        """One ``Measured`` of every depth's flow: one condition's, or the conditions'
        ``combined`` over all the depths."""
        each = [m for g, f in zip(self.groups, flows) for m in g.conditions(f)]
        return each[0] if not self.several else combined(each, self.targets)

    def evaluate(self, values: dict, purpose: str) -> Measured:
        """The loop's ``evaluate``: every depth's batch at ``values``, warm-started (a
        bisection from the calm flows); "iterate", "settle" and "bisect" move the warm start."""
        settings = self.settings
        calm = purpose == "bisect" and self.calm
        flows, layout_from = ((self.calm["flow"], self.calm["layout"]) if calm
                              else (self.flow, self.layout))
        if flows is None:
            new = [g.measure(values, g.fresh(g.cell.case.state, 0), g.cell.reference,
                             settings.initial_spin_up, what=purpose) for g in self.groups]
        else:
            spin_up = settings.settle_spin_up if purpose == "settle" else settings.spin_up
            new = [g.measure(values, f.state, layout_from, spin_up, what=purpose)
                   for g, f in zip(self.groups, flows)]
        flows, layout = [f for f, _ in new], new[0][1]
        result = self.measured(flows)
        if purpose in ("iterate", "settle", "bisect"):
            self.flow, self.layout = flows, layout
            if not result.accelerating and not result.ambiguous:
                self.calm = dict(flow=flows, layout=layout)
        return result

    def evaluate_many(self, sides: list, purpose: str) -> list:
        """The finite differences' sides as one vmapped batch per depth (B replicas each,
        each side's members at its own k_s), each warm-started from the current flows (one
        by one where a side's rows would move by more than ``max_jump``)."""
        flows, layout_from = self.flow, self.layout
        e_from = float(layout_from.elevation)
        if flows is None or any(abs(v["elevation"] - e_from) > self.groups[0].max_jump
                                for v in sides):
            return [self.evaluate(v, purpose) for v in sides]
        each = [g.sides(f, layout_from, sides) for g, f in zip(self.groups, flows)]
        return [self.measured([per_depth[k] for per_depth in each]) for k in range(len(sides))]

    def restore(self, warm: dict) -> None:
        """The saved warm starts of the last finished iterate (``saved``'s, read back; several
        depths: each depth's under its own ``depth_<k>``)."""
        groups = self.groups
        per_depth = ([warm[f"depth_{k}"] for k in range(len(groups))]
                     if len(groups) > 1 else [warm])
        for name in ("current", "calm"):
            if name not in per_depth[0]:
                continue
            elevation, spacing = per_depth[0][name][:2]
            flow = [WarmStart(*w[name][2:]) for w in per_depth]
            layout = groups[0].layout({"elevation": elevation, "spacing": spacing})
            if name == "current":
                self.flow, self.layout = flow, layout
            else:
                self.calm = dict(flow=flow, layout=layout)

    def saved(self) -> dict:
        """What ``--resume`` keeps of the warm starts: {name: (elevation, spacing, state,
        nbrs)} of "current" and "calm" (several depths: {"depth_<k>": {name: ...}})."""
        current = dict(flow=self.flow, layout=self.layout)
        starts = [{name: (float(w["layout"].elevation), float(w["layout"].spacing),
                          w["flow"][k].state, w["flow"][k].nbrs)
                   for name, w in (("current", current), ("calm", self.calm))
                   if w is not None and w["flow"] is not None} for k in range(len(self.groups))]
        return (starts[0] if len(self.groups) == 1
                else {f"depth_{k}": w for k, w in enumerate(starts)})


def adjoint_gradient(warm: WarmStarts, cell: LayoutCell, settings: Settings):
    """The loop's ``adjoint(values, n)`` of reverse-mode windows started at the current
    steady state (``GradientEstimator``): dn/de and dn/ds; with B replicas their mean over
    the replicas (``GradientEstimator.over_replicas``) and under "half_width" each one's
    95 % half-width (1/m)."""
    estimator = GradientEstimator(warm.groups[0].runner.sim, cell,
                                  window_steps=settings.window_steps,
                                  checkpoint_steps=settings.checkpoint_steps,
                                  closure=settings.adjoint_closure)
    base_params = cell.case.params

    def adjoint(values: dict, n: float) -> dict:
        flow, layout = warm.flow[0], warm.layout
        params = cell.params(layout, base_params)
        if not isinstance(flow, EnsembleFlow):   # one trajectory
            g = estimator(flow.samples, layout, params, n)
            return {"elevation": g.dn_de, "spacing": g.dn_ds}
        g = estimator.over_replicas([f.samples for f in flow.flows], layout, params, n)
        return {"elevation": g.dn_de, "spacing": g.dn_ds,
                "half_width": {"elevation": g.elevation.half_width,
                               "spacing": g.spacing.half_width}}

    return adjoint


def law_gradient(cell: LayoutCell, slope: float):
    """The loop's ``adjoint(values, n)`` of the log law: dn/dw from the law's own uniform
    flow (w = ln(1 + k_s / K), dk_s/dw = k_s + K), at the measured n: a Newton step on
    ln n with the law's elasticity."""
    base_params = cell.case.params
    law_depth = volume_depth(np.asarray(cell.case.state.mass), float(cell.reference_length),
                             float(cell.case.info.breadth) or None,
                             float(base_params.rest_density))
    nu = float(base_params.kinematic_viscosity)

    def gradient(values: dict, n: float) -> dict:
        k_s = roughness_of(values[WALL_CONTROL])
        elasticity = float(roughness_elasticity(k_s, law_depth, slope, nu))
        return {WALL_CONTROL: n * elasticity * (k_s + ROUGHNESS_SCALE)}

    return gradient
